"""Scenario truth, streams and the four estimators on a short IEEE 30 run."""

import functools

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.scenarios import ESTIMATORS, make_scenario, make_streams, run_estimators
from pmuse_opt.scenarios.profiles import wind_profile


@functools.lru_cache(maxsize=None)
def short_run():
    sc = make_scenario("case30", t_start=0.0, t_end=4.0, seed=3)
    st = make_streams(sc, seed=4)
    return sc, st, run_estimators(st, method="curvilinear")


def test_wind_profile_window():
    t = np.linspace(0, 20, 601)
    w = wind_profile(t, wind_mw=40, wind_on=2, wind_off=14, gust=0.0)
    assert np.all(w[t < 2] == 0) and np.all(w[t >= 14] == 0)
    np.testing.assert_allclose(w[(t > 2.5) & (t < 13.5)], 40.0)


def test_truth_is_the_power_flow_of_each_instant():
    """Independent check: the scenario voltages balance the injections of that instant."""
    sc, st, run = short_run()
    net = sc.net
    k = 75  # t = 2.5 s: wind on
    S = sc.V[k] * np.conj(net.Ybus @ sc.V[k])
    bus = net.ppc["bus"]
    pq = (bus[:, 1] == 1)
    load = bus[:, 2] * sc.load_scale[k]
    load[bus[:, 0] == 4] -= sc.wind_mw[k]
    np.testing.assert_allclose(S.real[pq], -load[pq] / net.base_mva, atol=1e-8)
    assert sc.wind_mw[k] > 30


def test_streams_timing_and_noise():
    sc, st, run = short_run()
    np.testing.assert_array_equal(st.scada_frames, [0, 60])
    assert st.n_frames == 120 and st.pmu_values.shape == (120, len(st.pmu))
    exact = po.build_model(sc.net, st.pmu).evaluate(np.append(sc.state(10), 1.0))
    resid = (st.pmu_values[10] - exact) / st.pmu.sigma
    assert 0.3 < np.std(resid) < 3.0  # noise of the stated sigma, not zero, not huge


def test_estimators_agree_at_scans_and_differ_between():
    sc, st, run = short_run()
    for k in st.scada_frames:
        for n in ESTIMATORS:
            np.testing.assert_allclose(run.states[n][k], run.states["proposed"][k])
    k = 30
    assert np.linalg.norm(run.states["intuitive"][k] - run.states["proposed"][k]) > 1e-4


def test_intuitive_uses_the_pmu_voltages():
    sc, st, run = short_run()
    k = 45
    N = sc.net.n_bus
    pos = sc.net.bus_positions(st.pmu.bus[st.pmu.kind == "v_re"])
    np.testing.assert_allclose(run.states["intuitive"][k][pos],
                               st.pmu_values[k][st.pmu.kind == "v_re"])
    np.testing.assert_allclose(run.states["intuitive"][k][N + pos],
                               st.pmu_values[k][st.pmu.kind == "v_im"])


def test_estimates_track_the_truth():
    """All but the intuitive estimator stay within a few noise levels of the truth."""
    sc, st, run = short_run()
    for n in ("linear-update", "hybrid", "proposed"):
        assert np.median(run.error_to_truth(n)) < 0.05
    assert np.median(run.error_to_truth("intuitive")) > np.median(run.error_to_truth("proposed"))


def test_unknown_estimator_and_monitor_bus():
    sc, st, run = short_run()
    with pytest.raises(po.PmuseError, match="unknown estimator"):
        run_estimators(st, names=("kalman",))
    with pytest.raises(po.PmuseError, match="has no PMU"):
        run_estimators(st, monitor_bus=2)
