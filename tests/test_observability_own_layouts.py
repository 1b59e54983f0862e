"""Observability of a user's own network and meters against an independent reference.

Reference: the measurement functions written here from pypower's ``makeYbus`` (the case's
own tables, renumbered), their Jacobian by central differences (exact for these quadratic
functions up to rounding), ranks and Cramér–Rao bounds by numpy's SVD.  Cases: case14
(bus 8 is reached only by the lossless transformer 7-8) and a radial feeder with bus ids
not 1..N in shuffled order, a transformer, a parallel pair, an out-of-service tie and an
isolated bus.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from pypower.makeYbus import makeYbus

import pmuse_opt as po
from pmuse_opt.observability import WEIGHT_CAP, check_observability, restore_observability


def _feeder():
    def bus(i, typ, pd_=0.0, qd=0.0, bs=0.0):
        return [i, typ, pd_, qd, 0.0, bs, 1, 1.0, 0.0, 12.47, 1, 1.1, 0.9]

    def br(f, t, r, x, b=0.0, tap=0.0, st=1):
        return [f, t, r, x, b, 0, 0, 0, tap, 0.0, st, -360, 360]

    return {"baseMVA": 10.0,
            "bus": np.array([bus(70, 1, 1.0, 0.3), bus(10, 3), bus(40, 1, 2.0, 0.5),
                             bus(20, 1), bus(55, 4), bus(30, 1, 1.5, 0.4, bs=0.2),
                             bus(60, 1, 0.8, 0.2), bus(50, 1)], float),
            "gen": np.array([[10, 6.0, 2.0, 999, -999, 1.0, 100, 1, 999, -999]], float),
            "branch": np.array([br(10, 20, 0.001, 0.05, tap=1.02), br(20, 30, 0.01, 0.03, 0.001),
                                br(20, 30, 0.012, 0.035, 0.001), br(30, 40, 0.01, 0.02),
                                br(40, 50, 0.01, 0.02), br(50, 60, 0.01, 0.02),
                                br(60, 70, 0.01, 0.02), br(40, 70, 0.01, 0.02, st=0)], float)}


def _functions(ppc, ms):
    """``h(v)`` of the meters, ``v = [Re V; Im V]``, from makeYbus of the case's tables."""
    bus, branch = np.array(ppc["bus"], float), np.array(ppc["branch"], float)
    keep = bus[:, 1] != 4
    pos = {int(b): k for k, b in enumerate(bus[keep, 0])}
    b2, r2 = bus[keep].copy(), branch.copy()
    b2[:, 0] = np.arange(b2.shape[0])
    f = np.array([pos.get(int(v), 0) for v in branch[:, 0]])
    t = np.array([pos.get(int(v), 0) for v in branch[:, 1]])
    r2[:, 0], r2[:, 1] = f, t
    Y, Yf, Yt = (a.toarray() for a in makeYbus(ppc["baseMVA"], b2, r2))
    N = b2.shape[0]

    def h(v):
        V = v[:N] + 1j * v[N:]
        I, If, It = Y @ V, Yf @ V, Yt @ V
        out = []
        for k, b, r, s in zip(ms.kind, ms.bus, ms.branch, ms.side):
            if b >= 0:
                i = pos[int(b)]
                S = V[i] * np.conj(I[i])
                out.append({"p_inj": S.real, "q_inj": S.imag, "vm2": abs(V[i]) ** 2,
                            "v_re": V[i].real, "v_im": V[i].imag}[k])
            else:
                Ib, Vb = (If[r], V[f[r]]) if s == "from" else (It[r], V[t[r]])
                S = Vb * np.conj(Ib)
                out.append({"p_flow": S.real, "q_flow": S.imag, "im2": abs(Ib) ** 2,
                            "i_re": Ib.real, "i_im": Ib.imag}[k])
        return np.array(out)

    return h


def _differences(h, x, step=1e-3):
    J = np.empty((h(x).size, x.size))
    for j in range(x.size):
        e = np.zeros(x.size)
        e[j] = step
        J[:, j] = (h(x + e) - h(x - e)) / (2 * step)
    return J


def _jacobian(ppc, ms, x):
    """Central differences of the measurement functions (exact: they are quadratic)."""
    return _differences(_functions(ppc, ms), x)


def _rank(A):
    A = A / np.linalg.norm(A, axis=1)[:, None]
    s = np.linalg.svd(A, compute_uv=False)
    return int(np.sum(s > 1e-8 * s.max()))


def _case14_bus8_magnitude_free():
    """case14's SCADA without what fixes |V| at bus 8 (its meters, q_inj at 7 and the
    transformer 7-8's rows but the p_flow at 7), with polar PMUs at buses 1 and 8 read as
    correlated pairs: at the flat start only v_re at bus 8 fixes |V_8|."""
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada")
    b78 = int(np.flatnonzero((net.branch[:, 0] == 7) & (net.branch[:, 1] == 8))[0])
    drop = ((ms.bus == 8) | ((ms.bus == 7) & (ms.kind == "q_inj"))
            | ((ms.branch == b78) & ~((ms.kind == "p_flow") & (ms.side == "from"))))
    V = pf.V
    pmu = po.read_measurements(pd.DataFrame([
        {"kind": "v_phasor", "bus": b, "value": abs(V[net.bus_index[b]]),
         "angle": np.degrees(np.angle(V[net.bus_index[b]])), "sigma": 0.002,
         "sigma_angle": 0.2, "unit": "pu deg"} for b in (1, 8)]), net)
    assert pmu.has_pairs and abs(pmu.rho[3]) > 0.1  # bus 8's pair is correlated
    return net, po.MeasurementSet.concat([ms.subset(np.flatnonzero(~drop)), pmu])


@pytest.mark.parametrize("method", ["dense", "sparse"])
def test_critical_reading_of_a_correlated_pmu_pair(method):
    """Removing a pair's first reading leaves the second's marginal row: critical then is
    decided on the meters' own rows (it was decided on the whitened second row, which
    holds the first: v_re at bus 8 was not listed, though without it bus 8 is
    unobservable)."""
    net, ms = _case14_bus8_magnitude_free()
    x = net.flat_state()
    J = _jacobian(net.ppc, ms, x)
    r = _rank(J)
    assert r == J.shape[1]  # observable (phasors: nothing fixed)
    ref = [i for i in range(len(ms)) if _rank(np.delete(J, i, axis=0)) < r]
    assert ms.describe(ref[0]) == "v_re at bus 8" and len(ref) == 1
    rep = check_observability(net, ms, method=method, weak_std=None)
    assert rep.observable
    assert rep.critical.tolist() == ref
    # and the library agrees that the set without it is unobservable at bus 8
    rest = check_observability(net, ms.subset(np.delete(np.arange(len(ms)), ref[0])),
                               weak_std=None)
    assert rest.deficiency == 1 and rest.unobservable_buses.tolist() == [8]


def test_restore_with_the_model_of_the_set_given():
    """``model=`` is one of the options restore_observability passes on: the restored set's
    check builds its own (it raised '`model` has ... m = 97; ... need m = 99')."""
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada").drop_buses(net, [7, 8, 9])
    res = restore_observability(net, ms, model=po.build_model(net, ms))
    plain = restore_observability(net, ms)
    assert res.added.labels() == plain.added.labels()
    N = net.n_bus
    J = np.delete(_jacobian(net.ppc, res.measurements, net.flat_state()), N + net.slack_index,
                  axis=1)
    assert res.observable and _rank(J) == J.shape[1]


def test_restore_adds_only_candidates_that_raise_the_rank():
    """At the flat start a vm2 row touches only v_re: when the null space is angles, no vm2
    candidate helps and none may be added (one of rounding size, 5e-16, was)."""
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada")
    rng = np.random.default_rng(11)
    N, x = net.n_bus, net.flat_state()
    cand = po.synthesize(net, pf.V, "scada")
    cand = cand.subset(np.flatnonzero(cand.kind == "vm2"))
    checked = 0
    for _ in range(40):
        sub = ms.subset(np.flatnonzero(rng.random(len(ms)) > rng.uniform(0.5, 0.9)))
        res = restore_observability(net, sub, candidates="vm2")
        if res.before.observable:
            continue
        J = np.delete(_jacobian(net.ppc, sub, x), N + net.slack_index, axis=1)
        C = np.delete(_jacobian(net.ppc, cand, x), N + net.slack_index, axis=1)
        gain = _rank(np.vstack([J, C])) - _rank(J)
        added = 0 if res.added is None else len(res.added)
        assert added == gain
        if added:
            A = np.delete(_jacobian(net.ppc, res.added, x), N + net.slack_index, axis=1)
            assert _rank(np.vstack([J, A])) - _rank(J) == added
        checked += gain == 0
    assert checked  # a pattern where no vm2 candidate helps was met


def test_weak_buses_where_the_fisher_information_defeats_cholesky():
    """A feeder's meters with zero injections at sigma 1e-10: the Fisher information's
    condition number is 2e17, Cholesky fails, and the report said 'observable' with no weak
    bus although four buses have a Cramér–Rao std of 9.4 p.u."""
    ppc = _feeder()
    net = po.load_case(ppc)
    pf = po.solve_power_flow(net)
    full = po.synthesize(net, pf.V, "scada", zero_injection=True)
    want = (["q_inj at bus 70", "q_inj at bus 10", "q_inj at bus 40", "vm2 at bus 20",
             "vm2 at bus 30"]
            + [f"p_flow on branch {b} ({s})" for b, s in
               [(0, "from"), (0, "to"), (1, "from"), (1, "to"), (2, "from"), (2, "to"),
                (4, "from"), (4, "to"), (6, "to")]]
            + [f"q_flow on branch {b} ({s})" for b, s in
               [(0, "from"), (1, "from"), (1, "to"), (2, "to"), (4, "from"), (5, "to")]]
            + [f"{k} at bus {b}" for k in ("p_inj", "q_inj") for b in (20, 50)])
    labels = full.labels()
    ms = full.subset([labels.index(w) for w in want])
    assert np.all(ms.sigma[-4:] == 1e-10)
    N = net.n_bus
    x = np.concatenate([pf.V.real, pf.V.imag])
    free = np.delete(np.arange(2 * N), N + net.slack_index)
    w = 1.0 / ms.sigma
    w = np.minimum(w, WEIGHT_CAP * np.median(w))  # the documented cap
    _, s, Vt = np.linalg.svd(w[:, None] * _jacobian(ppc, ms, x)[:, free], full_matrices=False)
    var = np.zeros(2 * N)
    var[free] = np.sum((Vt / s[:, None]) ** 2, axis=0)
    std = np.sqrt(var[:N] + var[N:])
    weak = std > 0.05
    assert weak.sum() == 4 and std.max() > 9
    # the sparse path (forced) of so few unknowns gave 5e149 p.u., and listed bus 10 (0.0037)
    for method in ("auto", "sparse"):
        rep = check_observability(net, ms, x0=x, method=method)
        assert rep.status == "weakly observable"
        assert sorted(rep.weak_buses.tolist()) == sorted(net.bus_ids[weak].tolist())
        got = dict(zip(rep.weak_buses.tolist(), rep.weak_std))
        for b, sd in zip(net.bus_ids[weak], std[weak]):
            assert got[int(b)] == pytest.approx(sd, rel=1e-3)


def test_weak_std_at_a_state_whose_slack_angle_is_not_zero():
    """case118's slack (bus 69) is at 30 degrees: the check at ``x0 = V`` zeroed the slack's
    v_im without rotating the state (the slack at 0.896 p.u., angle 0, beside neighbours at
    30 degrees), and its Cramér–Rao std at buses 1-5 came out 30-46 % high.  Reference: the
    bound in polar coordinates with the slack's angle fixed, std^2 = var|V| + |V|^2 var(angle)."""
    net = po.load_case("case118")
    pf = po.solve_power_flow(net)
    V, N, s = pf.V, net.n_bus, net.slack_index
    assert abs(np.degrees(np.angle(V[s])) - 30) < 1e-9
    ms = po.synthesize(net, V, "scada")
    ms = ms.subset(np.flatnonzero(np.random.default_rng(0).random(len(ms)) > 0.7))
    h = _functions(net.ppc, ms)
    vm, th = np.abs(V), np.angle(V)
    keep = np.delete(np.arange(2 * N), N + s)  # the slack's angle is fixed

    def h_polar(y):
        z = np.concatenate([vm, th])
        z[keep] = y
        return h(np.concatenate([z[:N] * np.cos(z[N:]), z[:N] * np.sin(z[N:])]))

    J = _differences(h_polar, np.concatenate([vm, th])[keep], step=1e-5)
    _, sv, Vt = np.linalg.svd(J / ms.sigma[:, None], full_matrices=False)
    var = np.zeros(2 * N)
    var[keep] = np.sum((Vt / sv[:, None]) ** 2, axis=0)
    std = np.sqrt(var[:N] + vm ** 2 * var[N:])
    rep = check_observability(net, ms, x0=V, weak_std=1e-9)  # every bus listed
    assert rep.observable and rep.weak_buses.size == N
    got = dict(zip(rep.weak_buses.tolist(), rep.weak_std))
    lib = np.array([got[int(b)] for b in net.bus_ids])
    assert np.max(np.abs(lib / std - 1)) < 1e-4
