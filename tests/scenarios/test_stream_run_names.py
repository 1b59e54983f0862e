"""A StreamRun asked for an estimator it did not run, and PMU buses given as an iterator."""

import numpy as np
import pytest

from pmuse_opt.errors import ScenarioError
from pmuse_opt.scenarios import make_scenario, make_streams, run_estimators


def _scenario():
    return make_scenario("case14", t_end=0.5, rate=30.0, wind_bus=9, wind_on=0.1,
                         wind_off=0.3, seed=1)


def test_a_run_names_the_estimator_it_did_not_run():
    st = make_streams(_scenario(), pmu=(2, 6, 9), scada_period=0.25)
    run = run_estimators(st, names=["intuitive"], monitor_bus=9, method="curvilinear")
    for method in (run.voltages, run.error_to_truth):
        with pytest.raises(ScenarioError, match="'proposed' is not in this run"):
            method("proposed")
    assert run.error_to_truth("intuitive").shape == (st.n_frames,)


def test_pmu_buses_from_an_iterator_are_all_kept():
    sc = _scenario()
    listed = make_streams(sc, pmu=(2, 6, 9))
    lazy = make_streams(sc, pmu=iter((2, 6, 9)))
    assert lazy.pmu.bus.tolist() == listed.pmu.bus.tolist()
    with pytest.raises(ScenarioError, match="non-empty"):
        make_streams(sc, pmu=iter(()))


@pytest.mark.parametrize("t_end, rate, last", [(0.95, 30.0, 28 / 30), (1.0, 2.4, 2 / 2.4),
                                               (16.0, 30.0, 479 / 30)])
def test_make_scenario_has_every_instant_before_t_end(t_end, rate, last):
    """The docstring: every PMU instant of [t_start, t_end).  A count rounded to the nearest
    integer dropped the last one (0.95 s at 30 Hz ended at 0.9, not 0.9333)."""
    sc = make_scenario("case14", t_end=t_end, rate=rate)
    assert sc.t[-1] == pytest.approx(last) and sc.t[-1] < t_end
    assert sc.t.size == int(np.floor(t_end * rate - 1e-9)) + 1
