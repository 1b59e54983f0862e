"""Missing readings (NaN values) in Estimator.series / Estimator.estimate.

References: pypower's power flow (exact data give the truth without the missing rows), a
one-shot estimate of the rows that are left built from scratch, and the rank of a central-
difference Jacobian of the measurement functions at the flat start (numpy SVD) for which
missing readings leave the state undetermined."""

from __future__ import annotations

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.errors import NotObservableError, SolverError
from pmuse_opt.estimator import Estimator
from pmuse_opt.measurements import measurement_values

SIGMA = 0.01


@pytest.fixture(scope="module")
def c14():
    net = po.load_case("case14")
    return net, po.solve_power_flow(net).V


def _jacobian_rank(net, ms, V, fixed):
    """Numerical rank of d h / d [v_x; v_y] at V (central differences of the measurement
    functions, the columns ``fixed`` dropped), and the number of free columns."""
    N = net.n_bus
    x = np.concatenate([V.real, V.imag])
    cols = [k for k in range(2 * N) if k not in fixed]
    J = np.empty((len(ms), len(cols)))
    h = 1e-6
    for j, k in enumerate(cols):
        d = np.zeros(2 * N)
        d[k] = h
        up, dn = x + d, x - d
        J[:, j] = (measurement_values(net, up[:N] + 1j * up[N:], ms.kind, ms.bus, ms.branch,
                                      ms.side)
                   - measurement_values(net, dn[:N] + 1j * dn[N:], ms.kind, ms.bus,
                                        ms.branch, ms.side)) / (2 * h)
    s = np.linalg.svd(J, compute_uv=False)
    return int(np.sum(s > 1e-8 * s[0])), len(cols)


def _sparse_layout(net, V, exact):
    """A case14 SCADA layout with critical meters (a fixed 35 % draw of the full set)."""
    kw = dict(sigma=0.0, record_sigma=SIGMA) if exact else dict(sigma=SIGMA, rng=4)
    full = po.synthesize(net, V, "scada", **kw)
    rng = np.random.default_rng(3)
    for _ in range(2):  # the second draw of seed 3 has critical meters (checked below)
        keep = rng.random(len(full)) < 0.35
    return full.subset(keep)


def test_exact_series_with_missing_readings_gives_the_truth(c14):
    net, V = c14
    exact = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA)
    m = len(exact)
    rng = np.random.default_rng(0)
    values = np.tile(exact.value, (6, 1))
    values[rng.random(values.shape) < 0.15] = np.nan   # 15 % of the readings missing
    values[0] = exact.value                            # one complete snapshot
    out = Estimator(net, exact).series(values)
    np.testing.assert_array_equal(out.missing, np.isnan(values).sum(axis=1))
    assert out.missing[1:].min() > 0 and out.success.all()
    np.testing.assert_allclose(out.V, np.broadcast_to(V, out.V.shape), rtol=0, atol=1e-8)
    assert m == values.shape[1]


def test_missing_rows_are_left_out_not_fitted(c14):
    # noisy values: each snapshot equals a fresh one-shot estimate of the rows that are left,
    # and differs from the estimate with the reading put back (it is left out, not fitted)
    net, V = c14
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=1)
    values = np.tile(ms.value, (3, 1))
    values[1, [3, 40, 77]] = np.nan
    values[2, 5] = np.nan
    out = Estimator(net, ms).series(values, x0="flat")
    full = po.estimate(net, ms)
    for t in (1, 2):
        keep = ~np.isnan(values[t])
        ref = po.estimate(net, ms.subset(keep))
        np.testing.assert_allclose(out.V[t], ref.V, rtol=0, atol=1e-8)
        np.testing.assert_allclose(out.cost[t], ref.cost, rtol=1e-8)
        assert np.abs(out.V[t] - full.V).max() > 1e-6
    np.testing.assert_allclose(out.V[0], full.V, rtol=0, atol=1e-8)
    one = Estimator(net, ms).estimate(values[1])
    assert len(one.measurement_set) == len(ms) - 3
    np.testing.assert_allclose(one.V, out.V[1], rtol=0, atol=1e-8)


@pytest.mark.parametrize("exact", [True, False])
def test_a_missing_critical_reading_is_status_minus_5(c14, exact):
    net, V = c14
    lay = _sparse_layout(net, V, exact)
    critical = po.check_observability(net, lay).critical
    assert len(critical) > 0
    c = int(critical[0])
    keep = np.arange(len(lay)) != c
    # the reference: without reading c the Jacobian at flat (slack v_im held) loses rank
    N, s = net.n_bus, net.slack_index
    flat = np.ones(N, complex)
    rank_all, ncol = _jacobian_rank(net, lay, flat, [N + s])
    rank_sub, _ = _jacobian_rank(net, lay.subset(keep), flat, [N + s])
    assert rank_all == ncol and rank_sub < ncol
    values = np.tile(lay.value, (4, 1))
    values[1, c] = np.nan      # unobservable snapshot
    values[2, c] = np.nan      # the same pattern again (its verdict kept)
    out = Estimator(net, lay).series(values)
    np.testing.assert_array_equal(out.status[1:3], [-5, -5])
    assert not out.success[1:3].any() and np.isnan(out.V[1:3]).all()
    np.testing.assert_array_equal(out.missing, [0, 1, 1, 0])
    assert out.success[[0, 3]].all()
    flat = Estimator(net, lay).series(values, x0="flat")
    np.testing.assert_array_equal(flat.status[1:3], [-5, -5])
    ref = po.estimate(net, lay)
    np.testing.assert_allclose(flat.V[[0, 3]], np.stack([ref.V, ref.V]), rtol=0, atol=1e-8)
    if exact:
        np.testing.assert_allclose(out.V[3], V, rtol=0, atol=1e-8)
    with pytest.raises(NotObservableError, match=r"missing reading.*do not determine") as info:
        Estimator(net, lay).estimate(values[1])
    assert lay.describe(c) in str(info.value) and info.value.report is not None


def test_a_snapshot_without_readings_and_inf(c14):
    net, V = c14
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=2)
    m = len(ms)
    values = np.tile(ms.value, (2, 1))
    values[1] = np.nan
    out = Estimator(net, ms).series(values)
    assert out.status.tolist()[1] == -5 and out.missing[1] == m and out.success[0]
    with pytest.raises(NotObservableError, match="no reading is left"):
        Estimator(net, ms).estimate(values[1])
    values[1] = ms.value
    values[1, 7] = np.inf
    with pytest.raises(SolverError, match=r"finite \(NaN marks a missing reading\).*\(1, 7\)"):
        Estimator(net, ms).series(values)


def test_a_correlated_pair_with_one_row_missing(c14):
    # a polar PMU phasor is a correlated Cartesian pair: with v_im missing, v_re is an
    # ordinary meter with its own sigma (the exact values still give the truth)
    import pandas as pd

    net, V = c14
    scada = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA)
    recs = [dict(kind="v_phasor", bus=b, value=abs(V[net.bus_index[b]]),
                 angle=np.angle(V[net.bus_index[b]]), sigma=0.002, sigma_angle=0.01,
                 unit="pu rad") for b in (2, 6, 9)]
    ms = po.MeasurementSet.concat([scada, po.read_measurements(pd.DataFrame(recs), net)])
    assert ms.has_pairs
    i = int(np.flatnonzero((ms.kind == "v_im") & (ms.partner >= 0))[0])
    values = np.tile(ms.value, (2, 1))
    values[1, i] = np.nan
    out = Estimator(net, ms).series(values, x0="flat")
    assert out.success.all()
    np.testing.assert_allclose(out.V, np.broadcast_to(V, out.V.shape), rtol=0, atol=1e-8)
    noisy = ms.replace(value=ms.value + 1e-3 * np.random.default_rng(5).standard_normal(len(ms)))
    vals = np.tile(noisy.value, (2, 1))
    vals[1, i] = np.nan
    got = Estimator(net, noisy).series(vals, x0="flat")
    ref = po.estimate(net, noisy.subset(np.arange(len(ms)) != i))
    np.testing.assert_allclose(got.V[1], ref.V, rtol=0, atol=1e-8)


def _count_builds(monkeypatch) -> list:
    """A list that gets an entry at every model the Estimators build."""
    import pmuse_opt.estimator as estimator_module

    built = []
    real = estimator_module.build_model
    monkeypatch.setattr(estimator_module, "build_model",
                        lambda *a, **k: built.append(1) or real(*a, **k))
    return built


def test_estimate_keeps_the_last_patterns_estimator(c14, monkeypatch):
    # a loop of estimate() with the same missing reading builds its smaller Estimator once
    # and gives each snapshot's own estimate (a one-shot estimate of the rows left)
    net, V = c14
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=6)
    est = Estimator(net, ms)
    built = _count_builds(monkeypatch)
    rng = np.random.default_rng(1)
    keep = np.arange(len(ms)) != 9
    for _ in range(3):
        vals = ms.value + SIGMA * rng.standard_normal(len(ms))
        vals[9] = np.nan
        got = est.estimate(vals)
        ref = po.estimate(net, ms.subset(keep).replace(value=vals[keep]))
        np.testing.assert_allclose(got.V, ref.V, rtol=0, atol=1e-8)
    assert len(built) == 1 + 3   # the first call's Estimator; the references' own three


def test_a_nullable_frame_with_pd_na_is_missing_readings(c14):
    # values from pandas' nullable dtypes (read_csv(dtype_backend="numpy_nullable")): pd.NA
    # is a missing reading as NaN is; a text cell is still refused
    import pandas as pd

    net, V = c14
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=8)
    vals = np.tile(ms.value, (2, 1))
    vals[1, 4] = np.nan
    frame = pd.DataFrame(vals, columns=list(ms.labels())).astype("Float64")
    assert frame.isna().to_numpy()[1, 4] and frame.dtypes.iloc[0] == "Float64"
    est = Estimator(net, ms)
    got = est.series(frame, x0="flat")
    ref = est.series(vals, x0="flat")
    np.testing.assert_array_equal(got.missing, [0, 1])
    np.testing.assert_allclose(got.V, ref.V, rtol=0, atol=0)
    text = frame.astype(object)
    text.iloc[0, 2] = "0.5"
    with pytest.raises(SolverError, match="must be an array of real numbers"):
        est.series(text)


def test_series_fit_test_flags_the_snapshot_with_a_gross_error(c14):
    # each snapshot's chi-square: J equals the residuals' own sum of squares computed from
    # the measurement functions at the estimate (precise zero injections left out),
    # dof = m - missing - (2N - 1); a 30-sigma error in one snapshot has p < 1e-6, the
    # clean ones are not flagged
    net, V = c14
    ms = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA, zero_injection=True)
    precise = ms.sigma < 1e-6
    assert precise.any()
    rng = np.random.default_rng(4)
    values = np.stack([ms.value + np.where(precise, 0.0, SIGMA * rng.standard_normal(len(ms)))
                       for _ in range(4)])
    values[2, 10] += 30 * SIGMA
    values[3, 20] = np.nan
    out = Estimator(net, ms).series(values, x0="flat")
    assert out.success.all()
    for t in range(4):
        keep = ~np.isnan(values[t])
        h = measurement_values(net, out.V[t], ms.kind, ms.bus, ms.branch, ms.side)
        r = ((values[t] - h) / ms.sigma)[keep & ~precise]
        np.testing.assert_allclose(out.chi2[t], r @ r, rtol=1e-6)
        # m - n: each precise row takes one residual and fixes one direction of the state
        assert out.dof[t] == keep.sum() - (2 * net.n_bus - 1)
    p = out.p_value
    assert p[2] < 1e-6 and np.all(p[[0, 1, 3]] > 1e-3)
    lav = Estimator(net, ms, criterion="lav").series(values[:1])
    assert np.isnan(lav.chi2).all() and np.isnan(lav.p_value).all()


@pytest.mark.parametrize("dtype", ["Float64", "double[pyarrow]"])
def test_a_nullable_frame_without_pd_na_and_nullable_sigma(c14, dtype):
    # a complete file read with dtype_backend="numpy_nullable" or "pyarrow" (no pd.NA
    # anywhere) is an object array too: it was refused as 'dtype object', as was every
    # nullable sigma frame
    import pandas as pd

    net, V = c14
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=8)
    vals = np.tile(ms.value, (2, 1))
    sig = np.tile(ms.sigma, (2, 1))
    cols = list(ms.labels())
    frame = pd.DataFrame(vals, columns=cols).astype(dtype)
    sframe = pd.DataFrame(sig, columns=cols).astype(dtype)
    assert np.asarray(frame).dtype == object and not frame.isna().to_numpy().any()
    est = Estimator(net, ms)
    got = est.series(frame, sframe, x0="flat")
    ref = est.series(vals, sig, x0="flat")
    np.testing.assert_array_equal(got.missing, [0, 0])
    np.testing.assert_allclose(got.V, ref.V, rtol=0, atol=0)
    # a pd.NA sigma is no sigma: refused naming the entry
    sframe.iloc[1, 3] = pd.NA
    with pytest.raises(SolverError, match=r"`sigma` entry \(1, 3\)"):
        est.series(frame, sframe, x0="flat")


def _leaf_outage(net, ms):
    """case30's rows that see bus 26 (a leaf on bus 25): its meters, the line's flows and
    bus 25's injections; without them bus 26 alone is undetermined."""
    def sees(i, b):
        if ms.branch[i] >= 0:
            return b in (int(net.branch[ms.branch[i], 0]), int(net.branch[ms.branch[i], 1]))
        return int(ms.bus[i]) == b
    return np.array([sees(i, 26) or (int(ms.bus[i]) == 25 and ms.kind[i] in ("p_inj", "q_inj"))
                     for i in range(len(ms))])


def test_partial_estimates_the_buses_the_readings_determine():
    # exact readings of case30, the rows that see leaf bus 26 missing in one snapshot:
    # status -5 by default; with partial=True the truth (pypower) at every other bus, V NaN
    # at the buses the central-difference Jacobian's null space touches (bus 26 alone)
    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA)
    out26 = _leaf_outage(net, ms)
    vals = np.tile(ms.value, (3, 1))
    vals[1, out26] = np.nan
    est = Estimator(net, ms)
    np.testing.assert_array_equal(est.series(vals).status, [1, -5, 1])
    res = est.series(vals, partial=True)
    assert res.success.all() and res.status[1] > 0
    N, s = net.n_bus, net.slack_index
    left = ms.subset(~out26)
    J = np.empty((len(left), 2 * N))
    for k in range(2 * N):
        d = np.zeros(2 * N)
        d[k] = 1e-6
        up, dn = (np.concatenate([V.real, V.imag]) + d, np.concatenate([V.real, V.imag]) - d)
        J[:, k] = (measurement_values(net, up[:N] + 1j * up[N:], left.kind, left.bus,
                                      left.branch, left.side)
                   - measurement_values(net, dn[:N] + 1j * dn[N:], left.kind, left.bus,
                                        left.branch, left.side)) / 2e-6
    J = np.delete(J, N + s, axis=1)              # the slack's angle is the reference
    _, sv, vt = np.linalg.svd(J)
    null = vt[np.sum(sv > 1e-8 * sv[0]):]
    weight = np.insert(np.sum(null ** 2, axis=0), N + s, 0.0)
    touched = (weight[:N] + weight[N:]) > 1e-10
    assert null.shape[0] == 2
    np.testing.assert_array_equal(np.isnan(res.V[1]), touched)
    np.testing.assert_array_equal(net.bus_ids[touched], [26])
    np.testing.assert_array_equal(res.unobserved, [0, 1, 0])
    np.testing.assert_allclose(res.V[:, ~touched], np.tile(V[~touched], (3, 1)), rtol=0,
                               atol=1e-8)
    assert not np.isnan(res.V[[0, 2]]).any()


def test_partial_does_not_depend_on_the_restoring_values():
    # noisy readings: the determined buses are the estimate of the rows left plus any two
    # rows that fix bus 26 (|V|^2 = 0.81 and P = -0.05 there, estimated from scratch), as
    # a critical set is fitted exactly (Estimator._restored); dof the rows left's m - n + 2
    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=6)
    out26 = _leaf_outage(net, ms)
    vals = ms.value[None, :].copy()
    vals[0, out26] = np.nan
    res = Estimator(net, ms).series(vals, partial=True)
    fix26 = po.MeasurementSet.from_records([
        {"kind": "vm2", "bus": 26, "value": 0.81, "sigma": 1.0, "source": "pseudo"},
        {"kind": "p_inj", "bus": 26, "value": -0.05, "sigma": 1.0, "source": "pseudo"}])
    ref = po.estimate(net, po.MeasurementSet.concat([ms.subset(~out26), fix26]))
    keep = net.bus_ids != 26
    np.testing.assert_allclose(res.V[0, keep], ref.V[keep], rtol=0, atol=1e-8)
    assert abs(ref.V[net.bus_index[26]] - V[net.bus_index[26]]) > 0.05   # far from it
    assert int(res.dof[0]) == int(np.count_nonzero(~out26)) - (2 * net.n_bus - 1) + 2
    assert 1e-3 < float(res.p_value[0]) < 1.0


def test_partial_arguments(c14):
    net, V = c14
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=0)
    with pytest.raises(SolverError, match="`partial` must be True or False"):
        Estimator(net, ms).series(ms.value[None, :], partial="yes")
    none = np.full((1, len(ms)), np.nan)    # nothing left to restore: -5 still
    res = Estimator(net, ms).series(none, partial=True)
    assert res.status.tolist() == [-5] and res.unobserved.tolist() == [net.n_bus]


def test_snapshot_is_the_set_that_estimate_estimates(c14):
    # Estimator.snapshot(values): the layout's rows with those values, NaN ones left out;
    # po.estimate of it equals Estimator.estimate of the values; inf is refused, named
    net, V = c14
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=3)
    est = Estimator(net, ms)
    v = ms.value.copy()
    v[[4, 9]] = np.nan
    snap = est.snapshot(v)
    assert len(snap) == len(ms) - 2 and np.array_equal(snap.value, np.delete(ms.value, [4, 9]))
    np.testing.assert_allclose(po.estimate(net, snap).V, est.estimate(v).V, rtol=0, atol=1e-10)
    assert Estimator(net, snap, **est.settings).method == est.method
    v[3] = np.inf
    with pytest.raises(SolverError, match="`values` must be finite"):
        est.snapshot(v)


def _heavy_case30():
    """case30 and pypower's power flow of its loads (and PV generation) 1.3 times the
    case's: the pseudo rows' scheduled values (the case's) are not the truth's."""
    heavy = po.load_case("case30").ppc
    heavy = {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
             for k, v in heavy.items()}
    heavy["bus"][:, 2:4] *= 1.3        # PD, QD
    heavy["gen"][1:, 1] *= 1.3         # PG of the PV generators follows the load
    return po.load_case("case30"), po.solve_power_flow(po.load_case(heavy)).V


def test_partial_with_a_fixed_coordinate_of_the_undetermined_bus():
    # Estimator(fixed=[v_im of bus 26]): the rows left leave one coordinate of bus 26
    # undetermined, not two, so one pseudo row is the critical set.  Restored without the
    # fixed coordinate, two were added: not both fitted (chi2 0.011 of exact readings), the
    # determined buses 1e-6 off pypower's truth, dof one above the redundancy.  By hand:
    # exact readings of loads 1.3 times the case's (the pseudo rows' scheduled values
    # wrong) give the truth at the 29 other buses and chi2 0; dof = m - rank of the
    # central-difference Jacobian at the truth without the slack's v_im and the fixed one
    net, V = _heavy_case30()
    N, i26 = net.n_bus, net.bus_index[26]
    ms = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA)
    out26 = _leaf_outage(net, ms)
    vals = np.tile(ms.value, (2, 1))
    vals[1, out26] = np.nan
    res = Estimator(net, ms, fixed=[N + i26]).series(vals, partial=True)
    assert res.success[1] and res.unobserved[1] == 1 and np.isnan(res.V[1, i26])
    keep = net.bus_ids != 26
    np.testing.assert_allclose(res.V[1, keep], V[keep], rtol=0, atol=1e-8)
    assert res.chi2[1] < 1e-12
    rank, free = _jacobian_rank(net, ms.subset(~out26), V, [N + net.slack_index, N + i26])
    assert free - rank == 1
    assert int(res.dof[1]) == int(np.count_nonzero(~out26)) - rank


def test_partial_where_flat_sees_less_than_the_solution_characterisation():
    # leaf bus 13 on the lossless branch 12-13 (r = 0) without the P rows that see it (and
    # bus 12's P injection): at flat the Q rows do not see its angle (dQ/dv_im = 0 on a
    # lossless line at v_im = 0), at the truth they do (numpy rank of the central-difference
    # Jacobian 59 of 59), so the rows left determine every bus -- up to the sign of the
    # line's angle (Q depends on its cosine).  partial=True takes the verdict at flat, as
    # the -5 of partial=False does: bus 13 NaN, and the pseudo P injection there (the
    # case's 0.37 p.u., not the truth's) is not critical at the solution, so it is fitted
    # against the rows: chi2 0.012 of exact readings, bus 12 1.8e-6 off pypower's truth
    # (1e-3 of its standard deviation at sigma 0.01).  What this asserts is that behaviour.
    net, V = _heavy_case30()
    N = net.n_bus
    ms = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA)

    def sees(i, b):
        if ms.branch[i] >= 0:
            return b in (int(net.branch[ms.branch[i], 0]), int(net.branch[ms.branch[i], 1]))
        return int(ms.bus[i]) == b
    drop = np.array([ms.kind[i] in ("p_inj", "p_flow") and (
        sees(i, 13) or (ms.kind[i] == "p_inj" and int(ms.bus[i]) == 12))
        for i in range(len(ms))])
    assert _jacobian_rank(net, ms.subset(~drop), V, [N + net.slack_index]) == (59, 59)
    vals = np.tile(ms.value, (2, 1))
    vals[1, drop] = np.nan
    res = Estimator(net, ms).series(vals, partial=True)
    assert res.success[1]
    fin = ~np.isnan(res.V[1])
    np.testing.assert_array_equal(net.bus_ids[~fin], [13])
    off = np.max(np.abs(res.V[1, fin] - V[fin]))
    assert 1e-7 < off < 1e-5 and 1e-3 < res.chi2[1] < 0.1


def test_restoring_rows_are_one_per_undetermined_direction():
    # case30 without the rows that see leaf bus 26: two directions (|V| and angle there),
    # two pseudo rows; with bus 26's v_im held (fixed=), one; none for a complete snapshot
    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=2)
    v = ms.value.copy()
    v[_leaf_outage(net, ms)] = np.nan
    rows = Estimator(net, ms).restoring_rows(v)
    assert len(rows) == 2 and set(rows.source) == {"pseudo"}
    held = Estimator(net, ms, fixed=[net.n_bus + net.bus_index[26]]).restoring_rows(v)
    assert len(held) == 1
    assert Estimator(net, ms).restoring_rows(ms.value) is None


def test_estimate_partial_of_a_set_with_an_undetermined_leaf():
    # case30's exact readings without the rows that see leaf bus 26: estimate refuses;
    # partial=True gives pypower's truth at the other 29 buses, NaN at 26 (info), the bus
    # table's standard deviations those of the rows plus any two rows that fix bus 26
    # (crlb at the truth, 1e-9), a NaN row for bus 26, and the network picture draws it
    # grey as unobservable; an observable set is the same with or without partial
    from pmuse_opt.errors import NotObservableError as NOE

    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA)
    left = ms.subset(~_leaf_outage(net, ms))
    with pytest.raises(NOE, match="unobservable bus"):
        po.estimate(net, left)
    res = po.estimate(net, left, partial=True)
    keep = net.bus_ids != 26
    assert res.success and res.info["unobserved"].tolist() == [26]
    assert np.isnan(res.V[~keep]).all()
    np.testing.assert_allclose(res.V[keep], V[keep], rtol=0, atol=1e-8)
    fix26 = po.MeasurementSet.from_records([
        {"kind": "vm2", "bus": 26, "value": 0.9, "sigma": 0.3, "source": "pseudo"},
        {"kind": "q_inj", "bus": 26, "value": 0.1, "sigma": 0.2, "source": "pseudo"},
    ])
    bound = po.crlb(net, po.MeasurementSet.concat([left, fix26]), V)
    table = res.buses
    assert table.loc[~keep, "vm"].isna().all() and table.loc[~keep, "vm_std"].isna().all()
    np.testing.assert_allclose(table.loc[keep, "vm_std"].to_numpy(),
                               np.sqrt(bound.magnitude_variance[keep]), rtol=1e-6)
    import matplotlib
    matplotlib.use("Agg")
    fig = po.plot_network(net, res)
    assert any("unobservable bus: 1" in t.get_text() for t in fig.axes[0].get_legend().get_texts())
    full = po.estimate(net, ms, partial=True)
    np.testing.assert_array_equal(full.V, po.estimate(net, ms).V)
    assert "unobserved" not in full.info
    with pytest.raises(SolverError, match="`partial` must be True or False"):
        Estimator(net, ms).estimate(partial=1)


def test_warm_start_after_a_partial_estimate():
    # a partial estimate's V is NaN at bus 26: x0="warm" after it had raised SolverError
    # "`x0` must be finite" (the start was taken from V); it starts from the solver's state
    # and gives pypower's truth, with or without partial, on the layout and on the rows left
    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA)
    out26 = _leaf_outage(net, ms)
    keep = net.bus_ids != 26
    est = Estimator(net, ms)
    vals = ms.value.copy()
    vals[out26] = np.nan
    assert est.estimate(vals, partial=True).info["unobserved"].tolist() == [26]
    again = est.estimate(vals, x0="warm", partial=True)
    np.testing.assert_allclose(again.V[keep], V[keep], rtol=0, atol=1e-8)
    np.testing.assert_allclose(est.estimate(x0="warm").V, V, rtol=0, atol=1e-8)
    sub = Estimator(net, ms.subset(~out26))
    sub.estimate(partial=True)
    np.testing.assert_allclose(sub.estimate(x0="warm", partial=True).V[keep], V[keep],
                               rtol=0, atol=1e-8)
    with pytest.raises(NotObservableError, match="unobservable bus"):
        sub.estimate(x0="warm")


def test_partial_keeps_the_patterns_estimator_and_verdict(c14, monkeypatch):
    # estimate(values, partial=True) with a missing reading that leaves the state
    # determined built two Estimators at every call (the partial and the missing-readings
    # path overwrote each other's kept pattern): one, as without partial; the kept
    # verdicts do not leak between the two paths
    net, V = c14
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=6)
    est = Estimator(net, ms)
    built = _count_builds(monkeypatch)
    rng = np.random.default_rng(1)
    keep = np.arange(len(ms)) != 9
    for _ in range(3):
        vals = ms.value + SIGMA * rng.standard_normal(len(ms))
        vals[9] = np.nan
        got = est.estimate(vals, partial=True)
        assert "unobserved" not in got.info
        ref = po.estimate(net, ms.subset(keep).replace(value=vals[keep]))
        np.testing.assert_allclose(got.V, ref.V, rtol=0, atol=1e-8)
    assert len(built) == 1 + 3   # the pattern's Estimator once; the references' own three
    # a pattern that leaves bus 8 (a leaf on bus 7) undetermined: refused without partial,
    # restored with it, refused again without, in either order
    sees8 = ((ms.bus == 8) | (ms.bus == 7) & np.isin(ms.kind, ("p_inj", "q_inj"))
             | np.isin(ms.branch, np.flatnonzero((net.branch[:, 0] == 8)
                                                 | (net.branch[:, 1] == 8))))
    vals = ms.value.copy()
    vals[sees8] = np.nan
    for first in (False, True):
        e = Estimator(net, ms)
        for partial in (first, not first, first):
            if partial:
                assert e.estimate(vals, partial=True).info["unobserved"].tolist() == [8]
            else:
                with pytest.raises(NotObservableError):
                    e.estimate(vals)


def test_partial_needs_the_observability_check(c14):
    # with check_observability=False partial=True had been ignored silently (a bus the
    # meters do not determine came back at its start, success True)
    net, V = c14
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=0)
    est = Estimator(net, ms, check_observability=False)
    with pytest.raises(SolverError, match="`partial=True` needs the observability check"):
        est.estimate(partial=True)
    with pytest.raises(SolverError, match="`partial=True` needs the observability check"):
        est.series(ms.value[None, :], partial=True)


def test_partial_with_nothing_left_to_estimate_is_not_observable():
    # case30 without the slack's meters, its lines' flows and its neighbours' (2, 3)
    # injections: the slack's voltage, and with it every bus, is undetermined (a null space
    # of 2 touching all 30); partial=True had returned every bus NaN with success True; now
    # -5 in a series and NotObservableError from estimate, as without partial
    from pmuse_opt.errors import NotObservableError as NOE

    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=0)
    sees = np.array([(ms.bus[i] in (2, 3) and ms.kind[i] in ("p_inj", "q_inj"))
                     or ms.bus[i] == 1
                     or (ms.branch[i] >= 0 and 1 in net.branch[ms.branch[i], :2])
                     for i in range(len(ms))])
    assert po.check_observability(net, ms.subset(~sees)).unobservable_buses.size == 30
    vals = np.tile(ms.value, (2, 1))
    vals[1, sees] = np.nan
    res = Estimator(net, ms).series(vals, partial=True)
    assert res.status.tolist()[1] == -5 and not res.success[1]
    assert res.unobserved.tolist() == [0, net.n_bus]
    with pytest.raises(NOE):
        po.estimate(net, ms.subset(~sees), partial=True)


def test_normalised_residuals_of_a_partial_estimate_name_its_set():
    # the set a partial estimate fitted holds its pseudo rows: the readings alone are
    # refused with a hint, its measurement_set gives residuals (NaN where undefined)
    from pmuse_opt.errors import BadDataError
    from pmuse_opt.residuals import normalised_residuals

    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=1)
    left = ms.subset(~_leaf_outage(net, ms))
    res = po.estimate(net, left, partial=True)
    with pytest.raises(BadDataError, match="pass `result.measurement_set`"):
        normalised_residuals(net, left, res)
    nr = normalised_residuals(net, res.measurement_set, res)
    assert len(nr.normalised) == len(left) + 2
