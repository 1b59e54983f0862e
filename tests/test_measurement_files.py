"""Measurement files in physical units (pmuse_opt.read_measurements, MeasurementSet.to_frame).

References: pypower's own power flow (``runpf`` on the case dict: bus voltages in p.u. and
kV, branch flows in MW/MVAr from its result table, generator outputs) written to a file by
the test in physical units, with branches named by their buses and circuit; against it the
per-unit path (``MeasurementSet.from_records`` with branch rows and per-unit values computed
here from the same power flow), the direct |V| objective (scipy's least_squares), and the
Cramér–Rao bound with the full covariance.
"""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pandas as pd
import pytest
from pypower.api import ppoption, runpf

import pmuse_opt as po
from pmuse_opt.errors import MeasurementError
from pmuse_opt.measurement_files import read_measurements

# pypower column indices
BUS_I, PD, QD, VM, VA, BASE_KV = 0, 2, 3, 7, 8, 9
GEN_BUS, PG, QG = 0, 1, 2
F_BUS, T_BUS, PF, QF, PT, QT = 0, 1, 13, 14, 15, 16


def _pypower_truth(net):
    ppc = copy.deepcopy(dict(net.ppc))
    res, ok = runpf(ppc, ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-12))
    assert ok
    return res


def _physical_rows(net, res, rng, rel_sigma=0.01, with_kv=True, noise=True):
    """Meters in MW / MVAr / kV written from pypower's result tables (not by pmuse)."""
    bus, gen, branch, base = res["bus"], res["gen"], res["branch"], res["baseMVA"]
    pg = np.zeros(bus.shape[0])
    qg = np.zeros(bus.shape[0])
    row_of = {int(b): k for k, b in enumerate(bus[:, BUS_I])}
    for g in gen:
        if g[7] > 0:  # GEN_STATUS
            pg[row_of[int(g[GEN_BUS])]] += g[PG]
            qg[row_of[int(g[GEN_BUS])]] += g[QG]
    vm = bus[:, VM]
    # V conj(Ybus V) = S_gen - S_load: the bus shunts are in Ybus
    p_inj = pg - bus[:, PD]
    q_inj = qg - bus[:, QD]
    circ = net.branch_circuit
    rows = []

    def noisy(x, s):
        return float(x + s * rng.standard_normal()) if noise else float(x)

    for k in range(bus.shape[0]):
        b = int(bus[k, BUS_I])
        for kind, val, unit in (("p_inj", p_inj[k], "MW"), ("q_inj", q_inj[k], "MVAr")):
            s = rel_sigma * base
            rows.append(dict(kind=kind, bus=b, value=noisy(val, s), sigma=s, unit=unit))
        if with_kv and bus[k, BASE_KV] > 0:
            kv = bus[k, BASE_KV]
            s = rel_sigma * kv
            rows.append(dict(kind="vm", bus=b, value=noisy(vm[k] * kv, s), sigma=s, unit="kV"))
        else:
            rows.append(dict(kind="vm", bus=b, value=noisy(vm[k], rel_sigma), sigma=rel_sigma,
                             unit="pu"))
    for r in np.flatnonzero(branch[:, 10] > 0):  # BR_STATUS
        f, t = int(branch[r, F_BUS]), int(branch[r, T_BUS])
        for side, p, q in (("from", branch[r, PF], branch[r, QF]),
                           ("to", branch[r, PT], branch[r, QT])):
            s = rel_sigma * base
            for kind, val, unit in (("p_flow", p, "MW"), ("q_flow", q, "MVAr")):
                rows.append(dict(kind=kind, from_bus=f, to_bus=t, circuit=int(circ[r]),
                                 side=side, value=noisy(val, s), sigma=s, unit=unit))
    return rows


def _per_unit_records(net, rows):
    """The same meters in per unit with branch rows, converted here (independently)."""
    kv = dict(zip(net.ppc["bus"][:, BUS_I].astype(int), net.ppc["bus"][:, BASE_KV]))
    circ = net.branch_circuit
    key = {(int(f), int(t), int(c)): r for r, (f, t, c) in
           enumerate(zip(net.branch[:, 0], net.branch[:, 1], circ))}
    out = []
    for r in rows:
        scale = {"MW": net.base_mva, "MVAr": net.base_mva, "pu": 1.0}.get(r["unit"])
        if r["unit"] == "kV":
            scale = kv[r["bus"]]
        v, s = r["value"] / scale, r["sigma"] / scale
        rec = {}
        if "bus" in r:
            rec["bus"] = r["bus"]
        else:
            rec["branch"] = key[r["from_bus"], r["to_bus"], r["circuit"]]
            rec["side"] = r["side"]
        if r["kind"] == "vm":
            rec.update(kind="vm2", value=v * v, sigma=2 * v * s)
        else:
            rec.update(kind=r["kind"], value=v, sigma=s)
        out.append(rec)
    return po.MeasurementSet.from_records(out, net=net)


@pytest.mark.parametrize("case", ["case14", "case57", "case118"])
@pytest.mark.parametrize("fmt", ["csv", "parquet", "frame"])
def test_physical_file_equals_the_per_unit_path(case, fmt, tmp_path):
    net = po.load_case(case)
    res = _pypower_truth(net)
    rows = _physical_rows(net, res, np.random.default_rng(3))
    frame = pd.DataFrame(rows)
    if fmt == "csv":
        src = tmp_path / "meters.csv"
        frame.to_csv(src, index=False)
    elif fmt == "parquet":
        src = tmp_path / "meters.parquet"
        frame.to_parquet(src)
    else:
        src = frame
    ms = read_measurements(src, net)
    ref = _per_unit_records(net, rows)
    assert len(ms) == len(ref)
    np.testing.assert_array_equal(ms.kind, ref.kind)
    np.testing.assert_array_equal(ms.branch, ref.branch)
    np.testing.assert_allclose(ms.value, ref.value, rtol=1e-14, atol=1e-15)
    a, b = po.estimate(net, ms), po.estimate(net, ref)
    assert a.success and b.success
    np.testing.assert_allclose(a.V, b.V, rtol=0, atol=1e-10)
    # and the exact file (no noise) gives pypower's own voltages
    exact = read_measurements(pd.DataFrame(_physical_rows(net, res, None, noise=False)), net)
    V = res["bus"][:, VM] * np.exp(1j * np.deg2rad(res["bus"][:, VA]))
    np.testing.assert_allclose(po.estimate(net, exact).V, V, rtol=0, atol=1e-8)


@pytest.mark.parametrize("case", ["case57", "case118"])
def test_parallel_circuits_are_told_apart(case):
    """Exact flows of each circuit of a parallel pair, from pypower's table: the file path
    puts them on the right rows, so the residuals at the truth vanish."""
    net = po.load_case(case)
    res = _pypower_truth(net)
    circ = net.branch_circuit
    par = np.flatnonzero(circ > 1)
    assert par.size
    rows = []
    for r in par:
        first = np.flatnonzero((net.branch[:, 0] == net.branch[r, 0])
                               & (net.branch[:, 1] == net.branch[r, 1]))[0]
        for rr in (first, r):
            rows.append(dict(kind="p_flow", from_bus=int(net.branch[rr, 0]),
                             to_bus=int(net.branch[rr, 1]), circuit=int(circ[rr]), side="from",
                             value=float(res["branch"][rr, PF]), sigma=1.0, unit="MW"))
    ms = read_measurements(pd.DataFrame(rows), net)
    V = res["bus"][:, VM] * np.exp(1j * np.deg2rad(res["bus"][:, VA]))
    h = po.build_model(net, ms).evaluate(np.r_[V.real, V.imag, 1.0])
    np.testing.assert_allclose(h * net.base_mva, [r["value"] for r in rows], atol=1e-6)
    # the flows of at least one pair differ (else the check could not see a swap)
    vals = np.array([r["value"] for r in rows]).reshape(-1, 2)
    assert np.max(np.abs(vals[:, 0] - vals[:, 1])) > 0.1


def test_round_trip_is_exact(tmp_path):
    net = po.load_case("case118")
    res = _pypower_truth(net)
    ms = read_measurements(pd.DataFrame(_physical_rows(net, res, np.random.default_rng(1))),
                           net)
    for with_net in (True, False):
        frame = ms.to_frame(net) if with_net else ms.to_frame()
        for how in ("frame", "csv", "parquet"):
            if how == "frame":
                src = frame
            elif how == "csv":
                src = tmp_path / "back.csv"
                frame.to_csv(src, index=False)
            else:
                src = tmp_path / "back.parquet"
                frame.to_parquet(src)
            back = read_measurements(src, net)
            for f in ("kind", "bus", "branch", "side", "value", "sigma", "source"):
                np.testing.assert_array_equal(getattr(back, f), getattr(ms, f), err_msg=f)
            np.testing.assert_array_equal(np.isnan(back.t), np.isnan(ms.t))


# ---------------------------------------------------------------------- errors
def _one(**row):
    base = dict(kind="p_inj", bus=1, value=1.0, sigma=0.1, unit="MW")
    base.update(row)
    return pd.DataFrame([base])


@pytest.mark.parametrize("row, match", [
    (dict(kind="p_injection"), "kind"),
    (dict(bus=999), "bus` = 999"),
    (dict(sigma=0.0), "sigma"),
    (dict(sigma=-1.0), "sigma"),
    (dict(value=np.inf), "finite"),
    (dict(value=np.nan), "`value` is empty"),
    (dict(kind=" "), "`kind` is empty"),
    (dict(sigma=None), "no column `sigma`"),
    (dict(unit="kV"), "unit"),
    (dict(unit="furlongs"), "unknown unit"),
    (dict(kind="p_flow", bus=None, from_bus=1, to_bus=2, side="sideways"), "side"),
    (dict(kind="p_flow", bus=None, from_bus=1, to_bus=3, side="from"), "no branch 1 -> 3"),
    (dict(kind="p_flow", bus=None, from_bus=2, to_bus=1, side="from"), "swap"),
    (dict(kind="p_flow", bus=None, from_bus=1, to_bus=2, circuit=2, side="from"),
     "circuits 1..1"),
    (dict(kind="vm", unit="kV", value=130.0, sigma=1.0), "base kV"),
    (dict(kind="v_phasor", unit="pu deg", value=1.0, sigma=0.01), "angle"),
    (dict(kind="v_phasor", unit="pu deg", value=1.0, sigma=0.01, angle=3.0, sigma_angle=0.0),
     "sigma_angle"),
    (dict(angle=1.0), "v_phasor/i_phasor rows only"),
    (dict(kind="p_flow", from_bus=1, to_bus=2, side="from"), "not `bus`"),
])
def test_bad_rows_name_the_row(row, match):
    net = po.load_case("case14")
    with pytest.raises(MeasurementError, match=match):
        read_measurements(_one(**{k: v for k, v in row.items() if v is not None}).pipe(
            lambda d: d.drop(columns=[k for k, v in row.items() if v is None])), net)


def test_bad_sources_and_columns(tmp_path):
    net = po.load_case("case14")
    with pytest.raises(MeasurementError, match="not a file"):
        read_measurements(tmp_path / "missing.csv", net)
    with pytest.raises(MeasurementError, match="CSV or Parquet"):
        read_measurements(42, net)
    with pytest.raises(MeasurementError, match="unknown column"):
        read_measurements(_one(sigam=1.0), net)
    with pytest.raises(MeasurementError, match="no column `sigma`"):
        read_measurements(_one().drop(columns=["sigma"]), net)
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"PAR1 not really")
    with pytest.raises(MeasurementError, match="could not be read"):
        read_measurements(bad, net)
    csv = tmp_path / "rows.csv"
    pd.concat([_one(), _one(bus=77)]).to_csv(csv, index=False)
    with pytest.raises(MeasurementError, match=r"row 1 of rows.csv \(line 3\)"):
        read_measurements(csv, net)


# ---------------------------------------------------------------------- polar phasors
PMU_BUSES = [1, 2, 6, 10, 12, 15, 19, 24, 27, 29]
SIGMA_M, SIGMA_A = 0.002, 0.01  # |V| to 0.2 % and the angle to 0.01 rad (TVE-style)


def _polar_covariance(m, a, s_m, s_a):
    """The Cartesian pair's error moments about the true phasor, written here from
    E[m^2] = m^2 + s_m^2, E cos e = exp(-s_a^2/2), E cos^2 e = (1 + exp(-2 s_a^2)) / 2:
    along the phasor E[(m cos e - m0)^2], across it E[m^2 sin^2 e] (to first order s_m^2
    and m^2 s_a^2)."""
    import mpmath

    with mpmath.workdps(50):  # the moments cancel to s_m^2 beside m^2: 50 digits
        m_, s_m_, s_a_ = mpmath.mpf(float(m)), mpmath.mpf(float(s_m)), mpmath.mpf(float(s_a))
        E2 = m_ ** 2 + s_m_ ** 2
        c1, c2 = mpmath.exp(-s_a_ ** 2 / 2), (1 + mpmath.exp(-2 * s_a_ ** 2)) / 2
        along = float(E2 * c2 - 2 * m_ * m_ * c1 + m_ * m_)
        across = float(E2 * (1 - c2))
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return R @ np.diag([along, across]) @ R.T


def _pmu_frame(net, V, rng):
    pos = net.bus_index
    recs = []
    for b in PMU_BUSES:
        v = V[pos[b]]
        recs.append(dict(kind="v_phasor", bus=b, value=abs(v) + SIGMA_M * rng.standard_normal(),
                         angle=np.angle(v) + SIGMA_A * rng.standard_normal(), sigma=SIGMA_M,
                         sigma_angle=SIGMA_A, unit="pu rad"))
    return pd.DataFrame(recs)


def test_subset_of_to_frame_keeps_its_pairs(tmp_path):
    """Rows dropped from ``MeasurementSet.to_frame`` (a bad meter removed, a filter on
    ``time``): the DataFrame's ``partner`` names the pair's first row by its index label,
    so the pair stays the phasor's two parts with the closed-form rho.
    Before, the label was read as a position of the renumbered frame: with two rows
    dropped above it, the phasor's ``i_im`` was paired with the next ``p_inj``."""
    net = po.load_case("case30")
    m, a, s_m, s_a = 0.5, np.deg2rad(-14.0), 0.002, 0.01
    rows = [dict(kind="p_inj", bus=b, value=0.1 * b, sigma=0.01) for b in (1, 2, 3)]
    rows.append(dict(kind="i_phasor", from_bus=1, to_bus=2, side="from", value=m,
                     angle=np.rad2deg(a), sigma=s_m, sigma_angle=np.rad2deg(s_a),
                     unit="pu deg"))
    rows += [dict(kind="p_inj", bus=b, value=0.1 * b, sigma=0.01) for b in (4, 5)]
    frame = read_measurements(pd.DataFrame(rows), net).to_frame(net)
    assert frame.kind.tolist()[3:5] == ["i_re", "i_im"]
    C = _polar_covariance(m, a, s_m, s_a)
    rho = C[0, 1] / np.sqrt(C[0, 0] * C[1, 1])
    sub = frame.drop(index=[0, 1])
    sub.to_parquet(tmp_path / "sub.parquet")  # keeps the index
    for source in (sub, tmp_path / "sub.parquet"):
        ms = read_measurements(source, net)
        assert ms.kind.tolist() == ["p_inj", "i_re", "i_im", "p_inj", "p_inj"]
        assert ms.partner.tolist() == [-1, -1, 1, -1, -1]
        np.testing.assert_allclose(ms.rho[2], rho, rtol=1e-13)
        np.testing.assert_allclose(ms.value[1:3], [m * np.cos(a), m * np.sin(a)], rtol=1e-14)
    with pytest.raises(MeasurementError, match=r"`partner` = 3 is not a label of its index"):
        read_measurements(frame.drop(index=[3]), net)
    # two subsets concatenated without renumbering: label 3 names two rows
    with pytest.raises(MeasurementError, match=r"`partner` = 3 is the label of rows 1 and 6"):
        read_measurements(pd.concat([sub, sub]), net)
    # docs/measurements.md's `frame[frame.time == t]` on two snapshots written as one frame
    # (before: the second snapshot's `partner` = 10 'is not a row of `source` (0..6)')
    snaps = [pd.DataFrame([dict(r, time=t) for r in rows]) for t in (0.0, 60.0)]
    both = po.MeasurementSet.concat([read_measurements(f, net) for f in snaps]).to_frame(net)
    for t in (0.0, 60.0):
        ms = read_measurements(both[both.time == t], net)
        assert ms.partner.tolist() == [-1, -1, -1, -1, 3, -1, -1]
        np.testing.assert_allclose(ms.rho[4], rho, rtol=1e-13)


def test_polar_phasor_covariance_is_the_closed_form():
    """The pair's covariance, rebuilt from the stored sigmas and rho, is the closed form
    written here, and a degree-valued angle reads as the same radians."""
    net = po.load_case("case30")
    m, a = 1.02, np.deg2rad(-14.0)
    rows = pd.DataFrame([dict(kind="v_phasor", bus=5, value=m, angle=-14.0, sigma=0.003,
                              sigma_angle=np.rad2deg(0.02), unit="pu deg")])
    ms = read_measurements(rows, net)
    assert list(ms.kind) == ["v_re", "v_im"] and ms.partner.tolist() == [-1, 0]
    C = _polar_covariance(m, a, 0.003, 0.02)
    s = ms.sigma
    got = np.array([[s[0] ** 2, ms.rho[1] * s[0] * s[1]], [ms.rho[1] * s[0] * s[1], s[1] ** 2]])
    np.testing.assert_allclose(got, C, rtol=1e-13)
    np.testing.assert_allclose(ms.value, [m * np.cos(a), m * np.sin(a)], rtol=1e-14)
    diag = read_measurements(rows, net, correlated=False)
    assert diag.partner.tolist() == [-1, -1]
    np.testing.assert_allclose(diag.sigma, ms.sigma, rtol=0)
    # the whitened model: weighted residuals of the pair are L^{-1} r (closed form)
    model = po.build_model(net, ms)
    V = po.solve_power_flow(net).V
    z = np.r_[V.real, V.imag, 1.0]
    r = ms.value - np.array([V[net.bus_index[5]].real, V[net.bus_index[5]].imag])
    L = np.linalg.cholesky(C)
    np.testing.assert_allclose((model.b - model.evaluate(z)) / ms.sigma,
                               np.linalg.solve(L, r), rtol=1e-10, atol=1e-14)


def test_correlated_weights_beat_the_diagonal_and_reach_the_bound():
    """case30, full SCADA (sigma 0.01) and 10 PMUs in polar form, 200 seeds: the estimate
    with the pair covariance reaches the Cramer-Rao bound of the full covariance (within
    5 %, Monte Carlo with the first-order error as control variate) and has a lower mean
    squared error than the diagonal approximation on the same noise."""
    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    z = np.r_[V.real, V.imag, 1.0]
    err = {True: [], False: []}
    linear = []
    bound = None
    for seed in range(200):
        rng = np.random.default_rng(seed)
        scada = po.synthesize(net, V, "scada", sigma=0.01, rng=rng)
        pmu = _pmu_frame(net, V, rng)
        for corr in (True, False):
            ms = po.MeasurementSet.concat([scada, read_measurements(pmu, net, correlated=corr)])
            res = po.estimate(net, ms)
            assert res.success
            err[corr].append(np.sum(np.abs(res.V - V) ** 2))
            if corr:
                if bound is None:
                    bound = po.crlb(net, ms, V)
                model = po.build_model(net, ms)
                linear.append(np.sum(bound.linear_error(model.b - model.evaluate(z)) ** 2))
    e_corr, e_diag, lin = (np.array(x) for x in (err[True], err[False], linear))
    mse_cv = bound.trace + np.mean(e_corr - lin)  # E||delta||^2 = trace exactly
    assert abs(mse_cv / bound.trace - 1) < 0.05, mse_cv / bound.trace
    assert e_corr.mean() < e_diag.mean()
    # the diagonal weights' own first-order MSE, tr(C_d J^T W_d^2 S W_d^2 J C_d), dense
    # (case30 is small), exceeds the bound with the full covariance
    ms_d = po.MeasurementSet.concat([po.synthesize(net, V, "scada", sigma=0.01, rng=0),
                                     read_measurements(_pmu_frame(net, V, np.random.default_rng(0)),
                                                       net, correlated=False)])
    J = po.build_model(net, ms_d).jacobian(z).toarray()
    wd = 1.0 / ms_d.sigma
    S = np.diag(ms_d.sigma ** 2)  # the true covariance keeps the pairs' cross terms
    pm = read_measurements(_pmu_frame(net, V, np.random.default_rng(0)), net)
    off = len(ms_d) - len(pm)
    for j in np.flatnonzero(pm.partner >= 0):
        a, b = off + pm.partner[j], off + j
        S[a, b] = S[b, a] = pm.rho[j] * pm.sigma[j] * pm.sigma[pm.partner[j]]
    F = J.T @ (wd[:, None] ** 2 * J)
    Cd = np.linalg.inv(F)
    Md = Cd @ J.T @ np.diag(wd ** 2)
    sandwich = np.trace(Md @ S @ Md.T)
    assert sandwich > 1.01 * bound.trace, sandwich / bound.trace


def test_magnitudes_squared_to_first_order_match_the_direct_objective():
    """|V| meters become vm2 with sigma 2|V|sigma (first order): the estimate is the
    minimiser of the direct |V| objective up to O(sigma^2) (scipy's least_squares on the
    residuals (|V| - vm)/sigma beside the other meters, from the same data)."""
    from scipy.optimize import least_squares

    net = po.load_case("case14")
    res = _pypower_truth(net)
    sigma = 0.01
    rows = _physical_rows(net, res, np.random.default_rng(8), rel_sigma=sigma)
    rows.append(dict(kind="v_phasor", bus=1, value=float(res["bus"][0, VM]),
                     angle=float(res["bus"][0, VA]), sigma=0.002, sigma_angle=0.1,
                     unit="pu deg"))
    ms = read_measurements(pd.DataFrame(rows), net)
    est = po.estimate(net, ms)
    model = po.build_model(net, ms)
    is_vm = ms.kind == "vm2"
    vm = np.array([r["value"] for r in rows if r["kind"] == "vm"])
    pos = np.array([net.bus_index[r["bus"]] for r in rows if r["kind"] == "vm"])
    N = net.n_bus
    w = 1.0 / ms.sigma

    def residual(x):
        r = w * (model.b - model.evaluate(np.append(x, 1.0)))
        r[is_vm] = (vm - np.hypot(x[pos], x[N + pos])) / sigma
        return r

    direct = least_squares(residual, np.r_[est.V.real, est.V.imag], xtol=1e-15, ftol=1e-15,
                           gtol=1e-15).x
    diff = np.max(np.abs(direct[:N] + 1j * direct[N:] - est.V))
    assert diff < 5 * sigma ** 2, diff
    assert diff > 0  # the two objectives do differ (at second order)


@pytest.mark.parametrize("row, match", [
    (dict(value=135.0, sigma=0.5), "135.0 pu is a voltage of 135 p.u., above 3 p.u.; a value "
                                   "in kV needs unit = 'kV'"),
    (dict(value=135.0, sigma=0.5, unit="pu"), "above 3 p.u."),
    (dict(value=3.0001, sigma=0.01, unit="pu"), "above 3 p.u."),
    (dict(kind="vm2", value=9.5, sigma=0.01), "voltage of 3.082 p.u."),
    (dict(kind="v_phasor", value=140.0, sigma=0.5, angle=-3.0, sigma_angle=0.01,
          unit="pu deg"), "above 3 p.u."),
    (dict(kind="v_re", value=-3.5, sigma=0.01), "above 3 p.u."),
    (dict(value=1.0, sigma=0.004, unit="kV"), "per-unit value"),
    (dict(value=0.099 * 135, sigma=0.004, unit="kV"), "per-unit value"),
    # the sign checks come first: their message names the cause
    (dict(kind="vm2", value=-5.0, sigma=0.01), "must be >= 0"),
    (dict(kind="v_phasor", value=-1.0, sigma=0.004, angle=-3.0, sigma_angle=0.01,
          unit="kV deg"), "must be positive"),
    (dict(kind="v_phasor", value=1.02, sigma=0.004, angle=-3.0, sigma_angle=0.01,
          unit="kV deg"), "per-unit value"),
])
def test_voltages_of_the_wrong_scale_are_refused(row, match):
    # case30's bus 3 has base kV 135: a reading in kV taken for p.u. (a missing or wrong
    # unit) is a voltage of about 135 p.u., a p.u. reading labelled kV one of 0.0076 p.u.
    net = po.load_case("case30")
    base = dict(kind="vm", bus=3, unit=None)
    base.update(row)
    frame = pd.DataFrame([{k: v for k, v in base.items() if v is not None}])
    with pytest.raises(MeasurementError, match=r"row 0\b.*" + re.escape(match)):
        read_measurements(frame, net)


def test_voltages_of_the_right_scale_are_read():
    net = po.load_case("case30")
    kv = float(net.ppc["bus"][2, 9])
    frame = pd.DataFrame([
        dict(kind="vm", bus=3, value=3.0, sigma=0.004, unit="pu"),
        dict(kind="vm", bus=3, value=0.2, sigma=0.004),
        dict(kind="vm", bus=3, value=0.98 * kv, sigma=0.5, unit="kV"),
        dict(kind="vm", bus=3, value=0.101 * kv, sigma=0.5, unit="kV"),
        dict(kind="vm2", bus=3, value=0.0, sigma=0.01),
        dict(kind="vm2", bus=3, value=9.0, sigma=0.01),
        dict(kind="v_re", bus=3, value=0.01, sigma=0.01),    # a part: no lower bound
        dict(kind="v_phasor", bus=3, value=2.9 * kv, angle=-3.0, sigma=0.5,
             sigma_angle=0.01, unit="kV deg"),
    ])
    ms = read_measurements(frame, net)
    np.testing.assert_allclose(ms.value[:7], [9.0, 0.04, 0.98 ** 2, 0.101 ** 2, 0.0, 9.0, 0.01],
                               rtol=1e-12)


@pytest.mark.parametrize("eol", ["\n", "\r\n"])
def test_the_line_of_a_bad_row_counts_blank_lines(tmp_path, eol):
    # pandas skips blank lines, so the row's position alone misses them
    text = eol.join(["kind,bus,value,sigma,unit", "", "p_inj,1,1.0,0.1,MW", "   ",
                     "p_inj,2,1.0,0.1,MW", "", "p_inj,999,1.0,0.1,MW", ""])
    path = tmp_path / "meters.csv"
    path.write_bytes(text.encode())
    line = 1 + text.split(eol).index("p_inj,999,1.0,0.1,MW")
    assert line == 7
    with pytest.raises(MeasurementError, match=r"row 2 of meters.csv \(line 7\)"):
        read_measurements(path, po.load_case("case14"))


@pytest.mark.parametrize("eol", ["\n", "\r\n"])
def test_the_line_of_a_bad_row_after_a_quoted_cell_over_two_lines(tmp_path, eol):
    # a quoted cell holding a line break makes one row of two lines; a tab-only line is
    # blank to pandas; the row's line is where it starts
    text = eol.join(["kind,bus,value,sigma,unit,source", 'p_inj,1,1.0,0.1,MW,"scada', '"',
                     "\t", "", "p_inj,999,1.0,0.1,MW,scada", ""])
    path = tmp_path / "meters.csv"
    path.write_bytes(text.encode())
    assert pd.read_csv(path).shape[0] == 2
    line = 1 + text.split(eol).index("p_inj,999,1.0,0.1,MW,scada")
    assert line == 6
    with pytest.raises(MeasurementError, match=r"row 1 of meters.csv \(line 6\)"):
        read_measurements(path, po.load_case("case14"))


@pytest.mark.parametrize("rows, col", [
    # a pair of |V| rows: the file's rho 0.5 was dropped (read as uncorrelated, rho 0)
    ([dict(kind="vm", bus=1, value=1.06, sigma=0.01),
      dict(kind="vm", bus=2, value=1.045, sigma=0.01, partner=0, rho=0.5)], "partner"),
    ([dict(kind="im", from_bus=1, to_bus=2, side="from", value=1.5, sigma=0.01, rho=0.3)],
     "rho"),
    # a polar phasor: its pair's rho comes from sigma and sigma_angle; a given one was dropped
    ([dict(kind="v_phasor", bus=1, value=1.06, sigma=0.01, angle=0.0, sigma_angle=0.1,
           unit="pu deg", rho=0.6)], "rho"),
    ([dict(kind="p_inj", bus=2, value=0.2, sigma=0.01),
      dict(kind="i_phasor", from_bus=1, to_bus=2, side="from", value=1.5, sigma=0.01,
           angle=-10.0, sigma_angle=0.1, unit="pu deg", partner=0, rho=0.2)], "partner"),
])
def test_a_correlation_on_a_converted_row_is_refused(rows, col):
    # a vm/im row becomes vm2/im2 and a polar phasor two Cartesian rows paired by the
    # reader: a `partner`/`rho` there is not read; it was dropped without a word
    net = po.load_case("case14")
    with pytest.raises(MeasurementError, match=rf"row {len(rows) - 1} \({rows[-1]['kind']}\): "
                       rf"`{col}` is not read"):
        read_measurements(pd.DataFrame(rows), net)
    # the same pair in the model's kinds is read with its rho
    ms = read_measurements(pd.DataFrame([
        dict(kind="vm2", bus=1, value=1.06 ** 2, sigma=0.02),
        dict(kind="vm2", bus=2, value=1.045 ** 2, sigma=0.02, partner=0, rho=0.5)]), net)
    assert ms.partner.tolist() == [-1, 0] and ms.rho.tolist() == [0.0, 0.5]


def test_a_polar_phasor_near_zero_is_read_and_a_singular_pair_refused_naming_its_row():
    # |I| = 1e-16 pu beside sigma 0.01: the linearised covariance was rank one (rho = +-1
    # in float64, refused; at other angles rho = 1 - 1e-16 was accepted: a direction held
    # 1e8 times tighter than sigma).  Across the phasor the product e_m e_a keeps its
    # variance (m^2 + s_m^2) s_a^2: the pair is read with the closed form
    net = po.load_case("case14")
    rows = [dict(kind="p_inj", bus=2, value=0.2, sigma=0.01),
            dict(kind="i_phasor", from_bus=1, to_bus=2, side="from", value=1e-16, sigma=0.01,
                 angle=-10.0, sigma_angle=0.1, unit="pu deg")]
    for angle in (-10.0, 10.0, 30.0):
        rows[1]["angle"] = angle
        ms = read_measurements(pd.DataFrame(rows), net)
        C = _polar_covariance(1e-16, np.deg2rad(angle), 0.01, np.deg2rad(0.1))
        assert ms.kind.tolist() == ["p_inj", "i_re", "i_im"]
        np.testing.assert_allclose(ms.sigma[1:] ** 2, np.diag(C), rtol=1e-12)
        np.testing.assert_allclose(ms.rho[2], C[0, 1] / np.sqrt(C[0, 0] * C[1, 1]),
                                   rtol=1e-12)
    # an angle error so small that nothing is left across the phasor: rank one, refused
    rows[1].update(angle=-10.0, sigma_angle=1e-12)
    with pytest.raises(MeasurementError, match=r"row 1 \(i_phasor\).*covariance is singular"):
        read_measurements(pd.DataFrame(rows), net)


@pytest.mark.parametrize("ratio", [0.01, 0.5, 1.0, 3.0])
def test_polar_pair_chi_square_is_honest_when_sigma_is_near_the_magnitude(ratio):
    """Monte Carlo of the polar error model (m + e_m, a + e_a), the pair's covariance taken
    at the measured values as a file gives them: the whitened error of the Cartesian pair
    against the true phasor is at most chi-square with 2 dof (a share beyond its 95 %
    quantile of at most 8 %, 4 000 draws: MC sd 0.004 at 5 %).  Now 5.7 % (mean 1.94) at
    s_m = m / 2, 1.2 % (1.16) at s_m = m.  The linearised covariance gave 10.7 % (mean 363)
    and 12.8 % (191): draws whose measured m is near 0 had the direction across the phasor
    known almost exactly."""
    net = po.load_case("case14")
    rng = np.random.default_rng(7)
    m0, a0, s_a, n = 0.2, np.deg2rad(30.0), 0.01, 4000   # |V| below 3 p.u. in every draw
    s_m = ratio * m0
    m = m0 + s_m * rng.standard_normal(n)
    a = a0 + s_a * rng.standard_normal(n)
    keep = m > 0                                   # a file's magnitude is not negative
    frame = pd.DataFrame(dict(kind="v_phasor", bus=(1 + np.arange(n) % 14)[keep],
                              value=m[keep], angle=a[keep], sigma=s_m, sigma_angle=s_a,
                              unit="pu rad"))
    ms = read_measurements(frame, net)
    e = ms.value.reshape(-1, 2) - m0 * np.array([np.cos(a0), np.sin(a0)])
    s1, s2, rho = ms.sigma[0::2], ms.sigma[1::2], ms.rho[1::2]
    # the pair's whitened chi-square, (u^2 - 2 rho u v + v^2) / (1 - rho^2)
    u, v = e[:, 0] / s1, e[:, 1] / s2
    chi = (u * u - 2 * rho * u * v + v * v) / (1 - rho * rho)
    tail = np.mean(chi > -2 * np.log(0.05))        # chi-square 2 dof: 95 % at 5.991
    assert tail <= 0.08, (tail, chi.mean())
    assert chi.mean() <= 2.3, chi.mean()
    if ratio <= 0.01:                              # where first order holds: chi-square 2
        assert abs(chi.mean() - 2) < 0.15 and 0.04 <= tail <= 0.06, (tail, chi.mean())


@pytest.mark.parametrize("ratio, s_a", [(0.001, 0.1), (0.01, 0.3), (0.01, 1.0), (0.3, 1.0)])
def test_polar_pair_moments_hold_for_a_large_angle_error(ratio, s_a):
    """sigma_angle is accepted up to 1 rad; where m s_a^2 is not small beside s_m the
    error along the phasor, m (cos e_a - 1) ~ -m e_a^2 / 2, outgrows s_m: the pair's
    covariance R diag(s_m^2, (m^2 + s_m^2) s_a^2) R^T held it to s_m^2 (at s_m = 0.001 m,
    s_a = 0.1 rad a chi-square mean of 76 for 2, 51 % beyond the 95 % quantile; at
    s_m = 0.01 m, s_a = 1 rad 3500 and 83 %).  References: a Monte Carlo of the polar
    error model, its moments about the true phasor (truth given as the reading) and the
    pair's chi-square (the covariance at the measured values)."""
    net = po.load_case("case14")
    rng = np.random.default_rng(11)
    m0, a0, n = 1.0, np.deg2rad(-14.0), 200000   # moments to 1 % (the e_a^4 term)
    s_m = ratio * m0
    m = m0 + s_m * rng.standard_normal(n)
    a = a0 + s_a * rng.standard_normal(n)
    e = np.stack([m * np.cos(a), m * np.sin(a)], 1) - m0 * np.array([np.cos(a0), np.sin(a0)])
    mc = e.T @ e / n                                     # second moments about the truth
    truth = read_measurements(pd.DataFrame([dict(kind="v_phasor", bus=1, value=m0, angle=a0,
                                                 sigma=s_m, sigma_angle=s_a, unit="pu rad")]),
                              net)
    s1, s2, rho = truth.sigma[0], truth.sigma[1], truth.rho[1]
    C = np.array([[s1 * s1, rho * s1 * s2], [rho * s1 * s2, s2 * s2]])
    R = np.array([[np.cos(a0), -np.sin(a0)], [np.sin(a0), np.cos(a0)]])
    np.testing.assert_allclose(np.diag(R.T @ C @ R), np.diag(R.T @ mc @ R), rtol=0.05)
    keep = slice(0, 4000)
    frame = pd.DataFrame(dict(kind="v_phasor", bus=1 + np.arange(4000) % 14,
                              value=m[keep], angle=a[keep], sigma=s_m, sigma_angle=s_a,
                              unit="pu rad"))
    ms = read_measurements(frame, net)
    u, v = e[keep, 0] / ms.sigma[0::2], e[keep, 1] / ms.sigma[1::2]
    r = ms.rho[1::2]
    chi = (u * u - 2 * r * u * v + v * v) / (1 - r * r)
    assert abs(chi.mean() - 2) < 0.3, chi.mean()


@pytest.mark.parametrize("row, match", [
    # case30: total load sum |PD + j QD| 221.1 MVA, generators' PMAX 80 + 80 + 50 + 55 + 30 + 40
    # = 335 MW (by hand from the case file): five times that is 1675 MVA
    (dict(value=21700.0, sigma=100.0), "21700.0 MW is 2.17e+04 MW/MVAr, 64.8 times"),
    (dict(value=21.7, sigma=0.1, unit="pu"), "21.7 pu is 2170 MW/MVAr, 6.48 times"),
    (dict(kind="q_flow", bus=None, from_bus=1, to_bus=2, side="from", value=-1700.0,
          sigma=1.0, unit="MVAr"), "5.07 times the case's whole load and generation (335 MVA)"),
])
def test_powers_of_the_wrong_scale_are_refused(row, match):
    net = po.load_case("case30")
    base = dict(kind="p_inj", bus=2, unit="MW")
    base.update(row)
    frame = pd.DataFrame([{k: v for k, v in base.items() if v is not None}])
    with pytest.raises(MeasurementError, match=r"row 0\b.*" + re.escape(match) +
                       r".*kW given as MW"):
        read_measurements(frame, net)
    ok = pd.DataFrame([dict(kind="p_inj", bus=2, value=-1600.0, sigma=1.0, unit="MW"),
                       dict(kind="p_flow", from_bus=1, to_bus=2, side="from", value=16.0,
                            sigma=0.1, unit="pu")])
    np.testing.assert_allclose(read_measurements(ok, net).value, [-16.0, 16.0])
