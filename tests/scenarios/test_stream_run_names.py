"""A StreamRun asked for an estimator it did not run, and PMU buses given as an iterator."""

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
