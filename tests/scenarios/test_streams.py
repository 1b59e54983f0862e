"""Scenario truth, streams and the four streaming estimators on a short IEEE 30 run."""

import dataclasses
import functools

import numpy as np
import pytest
from scipy.optimize import least_squares

import pmuse_opt as po
import pmuse_opt.scenarios.estimators.runner as runner
from pmuse_opt.errors import ScenarioError
from pmuse_opt.scenarios import (ESTIMATORS, FrameEstimate, StreamEstimator, make_scenario,
                                 make_streams, run_estimators)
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
    bus = net.ppc["bus"]
    pq = (bus[:, 1] == 1)
    for k in (0, 75, 119):  # t = 2.5 s: wind on
        S = sc.V[k] * np.conj(net.Ybus @ sc.V[k])
        load = bus[:, 2] * sc.load_scale[k]
        load[bus[:, 0] == 4] -= sc.wind_mw[k]
        np.testing.assert_allclose(S.real[pq], -load[pq] / net.base_mva, atol=1e-8)
    assert sc.wind_mw[75] > 30


def test_warm_start_gives_the_same_power_flows():
    """The warm-started Newton power flows equal the ones started from the case's voltages."""
    cold = make_scenario("case30", t_start=2.0, t_end=2.5, seed=3, warm_start=False)
    warm = make_scenario("case30", t_start=2.0, t_end=2.5, seed=3)
    np.testing.assert_allclose(warm.V, cold.V, rtol=0, atol=1e-9)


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
            if n in run.answered_scan:   # the tracker fuses the scan with its prior
                continue
            np.testing.assert_array_equal(run.states[n][k], run.states["proposed"][k])
    assert run.answered_scan == ("tracking",)
    k0 = int(st.scada_frames[1])
    assert np.linalg.norm(run.states["tracking"][k0] - run.states["proposed"][k0]) > 1e-6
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
    others = np.setdiff1d(np.arange(N), pos)
    v_s = run.states["proposed"][0]  # the scan estimate at frame 0
    np.testing.assert_array_equal(run.states["intuitive"][k][others], v_s[others])


def _dense_jacobian(model, x, eps=1e-7):
    """Central finite differences of the model's values (an independent Jacobian)."""
    z = np.append(x, 1.0)
    J = np.empty((model.m, x.size))
    for j in range(x.size):
        d = np.zeros_like(z)
        d[j] = eps
        J[:, j] = (model.evaluate(z + d) - model.evaluate(z - d)) / (2 * eps)
    return J


def test_linear_update_is_the_stacked_least_squares_step():
    """``dv`` of the linear update against numpy's lstsq of
    ``[W_s J_s; W_p L] dv = [0; W_p dm]``."""
    sc, st, run = short_run()
    v_s = run.states["proposed"][0]
    k = 40
    Js = _dense_jacobian(po.build_model(sc.net, st.scada), v_s)
    model_pmu = po.build_model(sc.net, st.pmu)
    L = _dense_jacobian(model_pmu, v_s)
    dm = st.pmu_values[k] - model_pmu.evaluate(np.append(v_s, 1.0))
    ws, wp = 1 / st.scada.sigma, 1 / st.pmu.sigma
    A = np.vstack([ws[:, None] * Js, wp[:, None] * L])
    rhs = np.concatenate([np.zeros(len(st.scada)), wp * dm])
    dv = np.linalg.lstsq(A, rhs, rcond=None)[0]
    np.testing.assert_allclose(run.states["linear-update"][k] - v_s, dv, rtol=0, atol=1e-7)


@pytest.mark.parametrize("name", ["proposed", "hybrid"])
def test_solver_estimators_reach_the_wls_minimiser(name):
    """The frame's estimate is where scipy's least_squares ends from the previous estimate."""
    sc, st, run = short_run()
    k = 20
    if name == "proposed":
        ms = po.MeasurementSet.concat([st.scada, st.pmu])
        target = np.concatenate([st.scada_values[0], st.pmu_values[k]])
        w = np.concatenate([run.scada_weight[k] / st.scada.sigma, 1 / st.pmu.sigma])
    else:
        v_s = run.states["proposed"][0]
        N = sc.net.n_bus
        pmu_buses = set(st.pmu.bus[st.pmu.kind == "v_re"].tolist())
        recs = [{"kind": kd, "bus": int(b), "value": 0.0, "sigma": float(np.median(st.scada.sigma))}
                for kd in ("p_inj", "q_inj", "vm2") for b in sc.net.bus_ids if b not in pmu_buses]
        pseudo = po.MeasurementSet.from_records(recs)
        ms = po.MeasurementSet.concat([pseudo, st.pmu])
        # pseudo-measurement values: direct complex evaluation at the scan estimate
        V = v_s[:N] + 1j * v_s[N:]
        S = V * np.conj(sc.net.Ybus @ V)
        pos = sc.net.bus_positions(pseudo.bus)
        vals = np.where(pseudo.kind == "p_inj", S.real[pos],
                        np.where(pseudo.kind == "q_inj", S.imag[pos], np.abs(V[pos]) ** 2))
        target = np.concatenate([vals, st.pmu_values[k]])
        w = 1 / ms.sigma
    model = po.build_model(sc.net, ms)
    ref = least_squares(lambda x: w * (target - model.evaluate(np.append(x, 1.0))),
                        run.states[name][k - 1], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    np.testing.assert_allclose(run.states[name][k], ref.x, rtol=0, atol=1e-8)


def test_estimates_track_the_truth():
    """All but the intuitive estimator stay within a few noise levels of the truth."""
    sc, st, run = short_run()
    for n in ("linear-update", "hybrid", "proposed"):
        assert np.median(run.error_to_truth(n)) < 0.05
    assert np.median(run.error_to_truth("intuitive")) > np.median(run.error_to_truth("proposed"))


def test_start_skips_estimates_but_not_the_monitor():
    sc, st, run = short_run()
    late = run_estimators(st, method="curvilinear", names=("intuitive",), start=60)
    assert np.isnan(late.states["intuitive"][:60]).all()
    assert np.isfinite(late.states["intuitive"][60:]).all()
    assert [s.weight for s in late.monitor] == [s.weight for s in run.monitor]


class _Frozen(StreamEstimator):
    """A test estimator: the scan estimate, unchanged between scans."""

    name = "frozen"

    def update(self, frame):
        return FrameEstimate(self.scan_state, iterations=frame.index)


def test_protocol_drives_a_new_estimator(monkeypatch):
    """An estimator is one subclass and one registry entry; the runner calls scan/update."""
    sc, st, run = short_run()
    monkeypatch.setattr(runner, "ESTIMATORS", {**ESTIMATORS, "frozen": _Frozen})
    out = run_estimators(st, names=("frozen",))
    v_s = run.states["proposed"][0]
    np.testing.assert_array_equal(out.states["frozen"][1:60], np.tile(v_s, (59, 1)))
    np.testing.assert_array_equal(out.iterations["frozen"][61:], np.arange(61, 120))


@pytest.mark.parametrize("kwargs, message", [
    ({"names": ("kalman",)}, r"unknown estimator\(s\) \['kalman'\]"),
    ({"names": "proposed"}, "`names` must be a sequence of estimator names"),
    ({"names": ()}, "`names` must list distinct estimators, at least one"),
    ({"names": ("hybrid", "hybrid")}, "`names` must list distinct estimators"),
    ({"method": "newton"}, "`method` must be one of"),
    ({"monitor_bus": 2}, r"`monitor_bus` 2 has no PMU \(PMU buses: \[1, 10, 12, 27\]\)"),
    ({"monitor_bus": True}, "`monitor_bus` True has no PMU"),
    ({"max_iter": 0}, "`max_iter` must be an integer >= 1; got 0"),
    ({"max_iter": 2.5}, "`max_iter` must be an integer >= 1; got 2.5"),
    ({"start": 30}, "`start` 30 is not a SCADA scan frame"),
    ({"start": 500}, r"`start` must be an integer in \[0, 119\]; got 500"),
    ({"monitor": "sa"}, "`monitor` must be a SituationalAwareness or None; got str"),
    ({"progress": "yes"}, "`progress` must be True or False"),
])
def test_run_estimators_validates_before_the_loop(kwargs, message):
    sc, st, run = short_run()
    with pytest.raises(ScenarioError, match=message):
        run_estimators(st, **kwargs)


def test_run_estimators_rejects_streams_without_a_first_scan():
    sc, st, run = short_run()
    bad = dataclasses.replace(st, scada_frames=np.array([30, 90]),
                              scada_values=st.scada_values)
    with pytest.raises(ScenarioError, match="must start with a SCADA scan at frame 0; its first "
                                            "scan is at frame 30"):
        run_estimators(bad)
    with pytest.raises(ScenarioError, match="`streams` must be a Streams"):
        run_estimators(sc)


@pytest.mark.parametrize("kwargs, message", [
    ({"rate": 0.0}, "`rate` must be positive; got 0.0"),
    ({"t_end": -1.0}, "`t_end` must exceed `t_start`"),
    ({"wind_on": 15.0}, "`wind_off` must exceed `wind_on`"),
    ({"gust": float("nan")}, "`gust` must be a finite real number; got nan"),
    ({"seed": -1}, "`seed` must be an integer >= 0; got -1"),
    ({"wind_bus": 99}, "`wind_bus` 99 is not a bus of case30"),
    ({"case": 30}, "`case` must be a case name, a .m path or a Network; got int"),
    ({"warm_start": "no"}, "`warm_start` must be True or False"),
])
def test_make_scenario_rejects_bad_arguments(kwargs, message):
    with pytest.raises(ScenarioError, match=message):
        make_scenario(**{"case": "case30", "t_end": 0.1, **kwargs})


@pytest.mark.parametrize("kwargs, message", [
    ({"scada_period": 0}, "`scada_period` must be positive; got 0"),
    ({"sigma_pmu": float("inf")}, "`sigma_pmu` must be a finite real number; got inf"),
    ({"seed": 1.5}, "`seed` must be an integer >= 0; got 1.5"),
    ({"pmu": ()}, "`pmu` must be a non-empty sequence of bus ids"),
])
def test_make_streams_rejects_bad_arguments(kwargs, message):
    sc, st, run = short_run()
    with pytest.raises(ScenarioError, match=message):
        make_streams(sc, **kwargs)
    with pytest.raises(ScenarioError, match="`scenario` must be a Scenario"):
        make_streams(st)
