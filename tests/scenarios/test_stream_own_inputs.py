"""Streams a researcher builds or edits (``dataclasses.replace``) on another case: IEEE 14,
PMUs at 2, 6 and 9, SCADA every second."""

import dataclasses
import functools

import numpy as np
import pytest

from pmuse_opt.errors import ScenarioError
from pmuse_opt.scenarios import make_scenario, make_streams, monitor_states, run_estimators


@functools.lru_cache(maxsize=None)
def case14_stream():
    sc = make_scenario("case14", t_start=0.0, t_end=2.0, wind_bus=4, wind_on=0.5,
                       wind_off=1.5, seed=1)
    return sc, make_streams(sc, pmu=(2, 6, 9), scada_period=1.0, seed=3)


def test_intuitive_pastes_each_phasor_part_at_its_own_bus():
    """A PMU set listing its v_im rows in another bus order than its v_re rows: the intuitive
    estimate at a PMU bus is that bus's measured phasor (closed form, rows looked up by
    kind and bus), within a few sigma of the power-flow truth."""
    sc, st = case14_stream()
    p = st.pmu
    order = np.r_[np.flatnonzero(p.kind == "v_re"), np.flatnonzero(p.kind == "v_im")[::-1],
                  np.flatnonzero(~np.isin(p.kind, ("v_re", "v_im")))]
    own = dataclasses.replace(st, pmu=p.subset(order), pmu_values=st.pmu_values[:, order])
    run = run_estimators(own, names=("intuitive",), method="curvilinear", monitor_bus=9)
    net, N, k = sc.net, sc.net.n_bus, 10
    for b in (2, 6, 9):
        i = net.bus_index[b]
        re = own.pmu_values[k][(own.pmu.kind == "v_re") & (own.pmu.bus == b)][0]
        im = own.pmu_values[k][(own.pmu.kind == "v_im") & (own.pmu.bus == b)][0]
        np.testing.assert_allclose(run.states["intuitive"][k][[i, N + i]], [re, im],
                                   rtol=0, atol=1e-15)
        assert abs(run.states["intuitive"][k][N + i] - sc.V[k, i].imag) < 5 * 0.002


def _with(st, **arrays):
    return dataclasses.replace(st, **arrays)


def _nan_at(a, k, j):
    a = np.array(a, dtype=float)
    a[k, j] = np.nan
    return a


@pytest.mark.parametrize("edit, message", [
    (lambda st: {"pmu_values": _nan_at(st.pmu_values, 10, 0)},
     r"`streams.pmu_values` must be finite; frame 10, v_re at bus 2 is nan"),
    (lambda st: {"pmu_values": _nan_at(st.pmu_values, 30, 7)},
     r"`streams.pmu_values` must be finite; frame 30, i_re on branch"),
    (lambda st: {"scada_values": _nan_at(st.scada_values, 1, 3)},
     r"`streams.scada_values` must be finite; scan 1, p_inj at bus 4 is nan"),
    (lambda st: {"pmu_values": st.pmu_values[:50]},
     r"`streams.pmu_values` must be a real array of shape \(60, 30\).*got float64 \(50, 30\)"),
    (lambda st: {"scada_values": st.scada_values[:1]},
     r"`streams.scada_values` must be a real array of shape \(2, 122\)"),
    (lambda st: {"scada_frames": np.array([0, 30, 15]),
                 "scada_values": st.scada_values[[0, 1, 1]]},
     r"`streams.scada_frames` must be strictly increasing integer frame indices in \[0, 59\]"),
    (lambda st: {"scada_frames": np.array([0, 30, 30]),
                 "scada_values": st.scada_values[[0, 1, 1]]},
     r"`streams.scada_frames` must be strictly increasing"),
    (lambda st: {"scada_frames": np.array([0, 30, -1]),
                 "scada_values": st.scada_values[[0, 1, 1]]},
     r"`streams.scada_frames` must be strictly increasing"),
    (lambda st: {"scada_frames": np.array([0, 100])},
     r"`streams.scada_frames` must be strictly increasing integer frame indices in \[0, 59\]"),
    (lambda st: {"scada_frames": np.array([0, 60])},
     r"`streams.scada_frames` must be strictly increasing integer frame indices in \[0, 59\]"),
    (lambda st: {"scada_frames": np.array([0.0, 30.0])},
     r"`streams.scada_frames` must be strictly increasing integer"),
], ids=["nan-pmu", "nan-pmu-at-scan", "nan-scada", "pmu-rows", "scada-rows", "unsorted-scans",
        "repeated-scan", "negative-scan", "scan-past-end", "scan-at-end", "float-scans"])
def test_bad_stream_arrays_are_refused_before_the_first_frame(edit, message):
    """A dropped frame given as NaN, scans out of order or out of the stream, arrays of the
    wrong shape: ScenarioError naming the item (before: NaN pasted into the intuitive
    estimate with success, an internal SingularSystem or a SolverError mid-run, scans used
    out of order silently, IndexError)."""
    sc, st = case14_stream()
    bad = _with(st, **edit(st))
    with pytest.raises(ScenarioError, match=message):
        run_estimators(bad, names=("intuitive", "linear-update"), method="curvilinear",
                       monitor_bus=9)
    with pytest.raises(ScenarioError, match=message):
        monitor_states(bad, monitor_bus=9)


def _phasors(net, ms, v):
    """PMU phasors of the Cartesian state ``v`` by hand: ``V``, ``I_f = Yf V``, ``I_t = Yt V``."""
    N = net.n_bus
    V = v[:N] + 1j * v[N:]
    If, It = net.Yf @ V, net.Yt @ V
    out = np.empty(len(ms))
    for j, (kd, b, br, sd) in enumerate(zip(ms.kind, ms.bus, ms.branch, ms.side)):
        if kd in ("v_re", "v_im"):
            z = V[net.bus_index[int(b)]]
        else:
            z = (If if sd == "from" else It)[br]
        out[j] = z.real if kd in ("v_re", "i_re") else z.imag
    return out


def test_hybrid_with_a_pmu_at_every_bus_is_the_linear_pmu_fit():
    """No bus is left for pseudo-measurements: the hybrid estimate is the weighted linear
    least-squares fit of the PMU frame alone (numpy's lstsq of ``W L v = W m``; before: a
    MeasurementError about empty records)."""
    sc, _ = case14_stream()
    net = sc.net
    st = make_streams(sc, pmu=tuple(int(b) for b in net.bus_ids), scada_period=1.0, seed=5)
    run = run_estimators(st, names=("hybrid",), method="curvilinear", monitor_bus=9)
    n = 2 * net.n_bus
    L = np.column_stack([_phasors(net, st.pmu, e) for e in np.eye(n)])  # linear in v
    w = 1.0 / st.pmu.sigma
    for k in (7, 45):
        ref = np.linalg.lstsq(w[:, None] * L, w * st.pmu_values[k], rcond=None)[0]
        np.testing.assert_allclose(run.states["hybrid"][k], ref, rtol=0, atol=1e-9)
        assert not run.failures["hybrid"][k]


def _whitener(ms):
    """``C^{-1/2}`` (inverse Cholesky factor, numpy) of the measurement errors' covariance,
    correlated pairs included."""
    C = np.diag(ms.sigma ** 2)
    for i in np.flatnonzero(ms.partner >= 0):
        j = ms.partner[i]
        C[i, j] = C[j, i] = ms.rho[i] * ms.sigma[i] * ms.sigma[j]
    return np.linalg.inv(np.linalg.cholesky(C))


def _correlated_stream():
    """The case14 stream with each PMU voltage's ``v_im`` paired to its ``v_re`` (rho 0.8):
    ``(scenario, streams, the paired PMU set, the streams with it)``."""
    sc, st = case14_stream()
    p = st.pmu
    partner, rho = np.full(len(p), -1), np.zeros(len(p))
    for b in (2, 6, 9):
        partner[(p.kind == "v_im") & (p.bus == b)] = np.flatnonzero((p.kind == "v_re")
                                                                    & (p.bus == b))[0]
        rho[(p.kind == "v_im") & (p.bus == b)] = 0.8
    pairs = dataclasses.replace(p, partner=partner, rho=rho)
    return sc, st, pairs, dataclasses.replace(st, pmu=pairs)


def test_correlated_pmu_phasors_are_whitened_in_every_target():
    """PMU phasors with correlated Cartesian parts (partner/rho, as read from polar data):
    the scan estimate, the proposed and the linear-update estimates are the generalized
    least-squares answers with the pairs' covariance (scipy's least_squares / numpy's lstsq
    on ``C^{-1/2}``-whitened residuals of the direct complex evaluation).  Before, the raw
    readings were the targets of whitened rows: 0.82 p.u. off the truth at the scan."""
    from scipy.optimize import least_squares

    from pmuse_opt.measurements import MeasurementSet, measurement_values

    sc, st, pairs, own = _correlated_stream()
    net, N = sc.net, sc.net.n_bus
    run = run_estimators(own, names=("linear-update", "proposed"), method="curvilinear",
                         monitor_bus=9)
    # the tracker weighs rows independently: refused by name, not a MeasurementError later
    with pytest.raises(ScenarioError, match="tracking estimator weighs rows independently"):
        run_estimators(own, names=("tracking",), method="curvilinear", monitor_bus=9)
    ms = MeasurementSet.concat([st.scada, pairs])

    def h(ms_, v):
        return measurement_values(net, v[:N] + 1j * v[N:], ms_.kind, ms_.bus, ms_.branch,
                                  ms_.side)

    def gls(W, target, x0):
        return least_squares(lambda v: W @ (target - h(ms, v)), x0, method="lm",
                             xtol=1e-15, ftol=1e-15, gtol=1e-15).x

    W = _whitener(ms)
    v_s = gls(W, np.concatenate([st.scada_values[0], st.pmu_values[0]]), sc.state(0))
    np.testing.assert_allclose(run.states["proposed"][0], v_s, rtol=0, atol=1e-8)
    assert np.abs(run.states["proposed"][0] - sc.state(0)).max() < 0.01
    k = 10
    Wk = W.copy()
    Wk[:len(st.scada)] *= run.scada_weight[k]
    ref = gls(Wk, np.concatenate([st.scada_values[0], st.pmu_values[k]]), v_s)
    np.testing.assert_allclose(run.states["proposed"][k], ref, rtol=0, atol=1e-8)
    # linear update: [W_s J_s; W_p L] dv = [0; W_p (m - L v_s)], Jacobians by central
    # differences (exact for these quadratic and linear functions up to rounding)
    eye = np.eye(2 * N) * 1e-5
    J = np.column_stack([(h(ms, v_s + e) - h(ms, v_s - e)) / 2e-5 for e in eye])
    ns = len(st.scada)
    A = np.vstack([J[:ns] / st.scada.sigma[:, None], _whitener(pairs) @ J[ns:]])
    rhs = np.concatenate([np.zeros(ns), _whitener(pairs) @ (st.pmu_values[k] - h(pairs, v_s))])
    dv = np.linalg.lstsq(A, rhs, rcond=None)[0]
    np.testing.assert_allclose(run.states["linear-update"][k], v_s + dv, rtol=0, atol=1e-7)


def test_linear_update_linearizes_a_pmu_row_that_is_not_a_phasor():
    """A PMU set with a power flow and a squared magnitude beside the phasors: the linear
    update is numpy's lstsq of ``[W_s J_s; W_p L] dv = [0; W_p (m - h_p(v_s))]`` with both
    Jacobians at the scan estimate (central differences of the direct complex evaluation).
    Before, ``L`` was taken at the flat start: 0.21 p.u. off that step."""
    from pmuse_opt.measurements import MeasurementSet, measurement_values

    sc, st = case14_stream()
    net, N = sc.net, sc.net.n_bus
    extra = MeasurementSet.from_records([
        {"kind": "p_flow", "branch": 0, "side": "from", "value": 0.0, "sigma": 0.002,
         "source": "pmu"},
        {"kind": "vm2", "bus": 4, "value": 0.0, "sigma": 0.002, "source": "pmu"}])
    pmu = MeasurementSet.concat([st.pmu, extra])

    def h(ms, v):
        return measurement_values(net, v[:N] + 1j * v[N:], ms.kind, ms.bus, ms.branch,
                                  ms.side)

    extra_values = np.array([h(extra, sc.state(k)) for k in range(sc.t.size)])
    extra_values += 0.002 * np.random.default_rng(0).standard_normal(extra_values.shape)
    own = dataclasses.replace(st, pmu=pmu, pmu_values=np.hstack([st.pmu_values, extra_values]))
    run = run_estimators(own, names=("linear-update",), method="curvilinear", monitor_bus=9)
    v_s, k = run.states["linear-update"][30], 45
    eye = np.eye(2 * N) * 1e-5
    Js = np.column_stack([(h(st.scada, v_s + e) - h(st.scada, v_s - e)) / 2e-5 for e in eye])
    L = np.column_stack([(h(pmu, v_s + e) - h(pmu, v_s - e)) / 2e-5 for e in eye])
    ws, wp = 1 / st.scada.sigma, 1 / pmu.sigma
    A = np.vstack([ws[:, None] * Js, wp[:, None] * L])
    rhs = np.concatenate([np.zeros(len(ws)), wp * (own.pmu_values[k] - h(pmu, v_s))])
    dv = np.linalg.lstsq(A, rhs, rcond=None)[0]
    np.testing.assert_allclose(run.states["linear-update"][k], v_s + dv, rtol=0, atol=1e-7)


@pytest.mark.parametrize("fast_frames", [True, False], ids=["frame-solver", "solve"])
def test_correlated_pmu_phasors_are_whitened_in_the_hybrid_and_on_the_solve_path(fast_frames):
    """The hybrid's PMU rows with correlated parts, and the proposed estimator's frames
    through ``solve`` (``fast_frames=False``, the path of the default method "paper"): the
    generalized least-squares answers (scipy's least_squares on ``C^{-1/2}``-whitened
    residuals of the direct complex evaluation; the hybrid's pseudo-measurements
    ``p_inj, q_inj, vm2`` at the non-PMU buses from the scan estimate, median SCADA sigma)."""
    from scipy.optimize import least_squares

    from pmuse_opt.measurements import MeasurementSet, measurement_values

    sc, st, pairs, own = _correlated_stream()
    net, N = sc.net, sc.net.n_bus
    run = run_estimators(own, names=("hybrid", "proposed"), method="curvilinear",
                         monitor_bus=9, fast_frames=fast_frames)

    def h(ms_, v):
        return measurement_values(net, v[:N] + 1j * v[N:], ms_.kind, ms_.bus, ms_.branch,
                                  ms_.side)

    def gls(ms_, W, target, x0):
        return least_squares(lambda v: W @ (target - h(ms_, v)), x0, method="lm",
                             xtol=1e-15, ftol=1e-15, gtol=1e-15).x

    ms = MeasurementSet.concat([st.scada, pairs])
    W = _whitener(ms)
    v_s = gls(ms, W, np.concatenate([st.scada_values[0], st.pmu_values[0]]), sc.state(0))
    k = 10
    Wk = W.copy()
    Wk[:len(st.scada)] *= run.scada_weight[k]
    ref = gls(ms, Wk, np.concatenate([st.scada_values[0], st.pmu_values[k]]), v_s)
    np.testing.assert_allclose(run.states["proposed"][k], ref, rtol=0, atol=1e-8)
    sigma = float(np.median(st.scada.sigma))
    pseudo = MeasurementSet.from_records(
        [{"kind": kd, "bus": int(b), "value": 0.0, "sigma": sigma}
         for kd in ("p_inj", "q_inj", "vm2") for b in net.bus_ids if int(b) not in (2, 6, 9)])
    both = MeasurementSet.concat([pseudo, pairs])
    Wh = np.zeros((len(both), len(both)))
    Wh[:len(pseudo), :len(pseudo)] = np.eye(len(pseudo)) / sigma
    Wh[len(pseudo):, len(pseudo):] = _whitener(pairs)
    ref = gls(both, Wh, np.concatenate([h(pseudo, v_s), st.pmu_values[k]]), v_s)
    np.testing.assert_allclose(run.states["hybrid"][k], ref, rtol=0, atol=1e-8)


def _zeroed(st, k, bus=None):
    """``st`` with PMU frame ``k`` filled with zeros (every PMU, or the rows metered at
    ``bus``): a dropout as a data source fills it."""
    pv = np.array(st.pmu_values, dtype=float)
    if bus is None:
        pv[k] = 0.0
    else:
        net = st.scenario.net
        pv[k, st.pmu.located_at(net) == net.bus_index[bus]] = 0.0
    return _with(st, pmu_values=pv)


def test_a_dropout_filled_with_zeros_is_refused_by_the_snapshot_estimators():
    """A PMU frame of zeros (docs/tracking.md: a voltage phasor below DROPOUT_VM is a
    dropout): the snapshot estimators refuse it before the first frame, naming the frame
    and the PMU (before: pasted or fitted as readings, 1.07 p.u. from the power-flow truth
    for the intuitive estimate with one PMU zeroed, 3.8 with the whole frame, with
    success); a frame whose every PMU is a dropout is refused for the tracker too (before:
    a MeasurementError at that frame, mid-run), and the tracker leaves a single zeroed PMU
    out, within a few sigma of the truth."""
    sc, st = case14_stream()
    one, whole = _zeroed(st, 10, bus=6), _zeroed(st, 10)
    for name in ("intuitive", "linear-update", "hybrid", "proposed"):
        with pytest.raises(ScenarioError, match=r"frame 10, the PMU at bus 6 reads \|V\| = 0 "
                                                r"p\.u\., below 0\.1"):
            run_estimators(one, names=(name, "tracking"), method="curvilinear",
                           monitor_bus=9)
    with pytest.raises(ScenarioError, match="frame 10, the PMU at bus 2 reads"):
        run_estimators(whole, names=("intuitive",), method="curvilinear", monitor_bus=9)
    with pytest.raises(ScenarioError, match="every PMU of frame 10 reads below 0.1"):
        run_estimators(whole, names=("tracking",), method="curvilinear", monitor_bus=9)
    run = run_estimators(one, names=("tracking",), method="curvilinear", monitor_bus=9)
    err = np.abs(run.states["tracking"][10] - sc.state(10)).max()
    assert err < 5 * 0.002


def test_a_dropout_at_the_monitor_bus_reaches_the_monitor_as_the_held_reading():
    """The monitor takes a dropout's frames as held values (its docstring): a zeroed frame
    of the monitored PMU (bus 9, frame 200 of a 12 s case14 stream) gives the monitor's
    states of the same monitor fed by hand with frame 199's reading there.  Before, the
    zero (a step of the whole reading) raised a false alarm at frame 209 (none without the
    dropout) and cut the SCADA weight from 0.99 to 0.86."""
    from pmuse_opt.scenarios import scenario_monitor

    sc = make_scenario("case14", t_start=0.0, t_end=12.0, wind_on=50.0, wind_off=60.0,
                       seed=1)
    st = make_streams(sc, pmu=(2, 6, 9), scada_period=2.0, seed=3)
    own = _zeroed(st, 200, bus=9)
    col = int(np.flatnonzero((st.pmu.kind == "v_im") & (st.pmu.bus == 9))[0])
    held = st.pmu_values[:, col].copy()
    held[200] = held[199]
    mon, scans = scenario_monitor(sc.rate), set(int(f) for f in st.scada_frames)
    ref = [mon.update(float(t), float(v), scada=k in scans)
           for k, (t, v) in enumerate(zip(sc.t, held))]
    got = monitor_states(own, monitor_bus=9)
    assert not any(s.alarm for s in got)
    np.testing.assert_allclose([s.weight for s in got], [s.weight for s in ref], rtol=1e-12)


def test_a_dropout_before_start_only_reaches_the_monitor():
    """Frames before ``start`` are not estimated (only the monitor is fed, with a dropout
    held at the last reading): a PMU or a whole frame zeroed there is no reason to refuse
    the run (before: refused as if frame 10 were estimated).  From ``start`` on the states
    are those of the stream without the dropout, within a few sigma of the power-flow
    truth."""
    sc, st = case14_stream()
    start = int(st.scada_frames[1])
    clean = run_estimators(st, names=("intuitive",), method="curvilinear", monitor_bus=9,
                           start=start)
    for own in (_zeroed(st, 10, bus=6), _zeroed(st, 10)):
        run = run_estimators(own, names=("intuitive", "tracking"), method="curvilinear",
                             monitor_bus=9, start=start)
        np.testing.assert_allclose(run.states["intuitive"][start:],
                                   clean.states["intuitive"][start:], rtol=0, atol=1e-12)
        for k in (start, start + 1):  # the PMU sigma 0.002; later the held SCADA drifts
            assert np.abs(run.states["intuitive"][k] - sc.state(k)).max() < 5 * 0.002
        for k in (start, start + 1, st.n_frames - 1):
            assert np.abs(run.states["tracking"][k] - sc.state(k)).max() < 5 * 0.002
    with pytest.raises(ScenarioError, match=f"frame {start + 1}, the PMU at bus 6 reads"):
        run_estimators(_zeroed(st, start + 1, bus=6), names=("intuitive",),
                       method="curvilinear", monitor_bus=9, start=start)


def test_a_monitor_fed_before_is_refused_not_continued():
    """``monitor`` must be fresh (the docstring): one already fed by ``monitor_states`` over
    the same stream failed at frame 0 with the monitor's "`t` must increase strictly", and
    one fed over an earlier stream was carried on silently, with that stream's lag, history
    and alarms (here its alarm count).  Both are refused before the first frame."""
    from pmuse_opt.scenarios import scenario_monitor

    sc, st = case14_stream()
    used = scenario_monitor(sc.rate)
    monitor_states(st, monitor=used, monitor_bus=9)
    with pytest.raises(ScenarioError, match=r"`monitor` must be fresh; it has been fed 60"):
        run_estimators(st, names=("intuitive",), method="curvilinear", monitor=used,
                       monitor_bus=9)
    earlier = scenario_monitor(sc.rate)
    for k in range(10):
        earlier.update(-10.0 + k / sc.rate, float(k % 3))
    with pytest.raises(ScenarioError, match="must be fresh"):
        monitor_states(st, monitor=earlier, monitor_bus=9)
    # a fresh one is taken and gives the states of the default monitor
    got = monitor_states(st, monitor=scenario_monitor(sc.rate), monitor_bus=9)
    ref = monitor_states(st, monitor_bus=9)
    assert [s.weight for s in got] == [s.weight for s in ref]


def test_a_pmu_frame_in_kv_is_refused_before_the_first_frame():
    """One PMU frame whose voltage phasor is in kV (138 kV read as p.u.): every estimator
    refuses the stream up front, naming the frame, the row and the bus (before: the snapshot
    estimators fitted it, and a run with the tracker stopped at that frame with the
    Tracker's error, after the frames before it)."""
    sc, st = case14_stream()
    pv = np.array(st.pmu_values, dtype=float)
    row = int(np.flatnonzero((np.asarray(st.pmu.kind) == "v_re")
                             & (np.asarray(st.pmu.bus) == 6))[0])
    pv[12, row] *= 138.0
    bad = _with(st, pmu_values=pv)
    for names in (("tracking",), ("intuitive",), ("proposed", "hybrid")):
        with pytest.raises(ScenarioError, match=rf"frame 12, row {row} \(v_re at bus 6\) is a "
                                                r"voltage phasor part of .* above 3 p\.u\."):
            run_estimators(bad, names=names, method="curvilinear", monitor_bus=9)
