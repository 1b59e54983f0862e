"""A user's own case with what real cases have: bus numbers neither consecutive nor sorted,
baseMVA 50, the slack not bus 1 and at a non-zero angle, two generators on the slack and one
out of service, an isolated (type 4) bus first in the bus table, out-of-service branches (one
of them a zero-impedance bus tie), a parallel line, a reversed parallel transformer, phase
shifters, off-nominal taps, bus shunts and a different base kV at every bus.

Reference: pypower's ``runpf`` on the case dict (its bus voltages and its branch flows
PF, QF, PT, QT in MW/MVAr), called directly here; currents from those flows as
``|S_f| / (sqrt(3) kV_f |V_f|)``.
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pandas as pd
import pytest
from pypower.api import case14, ext2int, makeYbus, ppoption, runpf

import pmuse_opt as po


def _awkward_case14(tie=True, tie_r_x_tap=(0.0, 0.0, 0.0)):
    ppc = copy.deepcopy(case14())
    for k in ("gencost", "areas"):
        ppc.pop(k, None)
    bus, br, gen = ppc["bus"], ppc["branch"], ppc["gen"]
    new = {int(b): 1000 + 7 * int(b) ** 2 for b in bus[:, 0]}
    ext = np.vectorize(lambda b: new[int(b)])
    bus[:, 0], br[:, 0], br[:, 1], gen[:, 0] = ext(bus[:, 0]), ext(br[:, 0]), ext(br[:, 1]), \
        ext(gen[:, 0])
    br[:, 2:4] *= 0.5                      # per unit on baseMVA 50
    br[:, 4] /= 0.5
    bus[bus[:, 0] == new[1], 1] = 2        # the slack moves to bus 2, at 12.5 degrees
    bus[bus[:, 0] == new[2], 1] = 3
    bus[bus[:, 0] == new[2], 8] = 12.5
    bus[bus[:, 0] == new[9], 4] = 3.0      # GS (case14 has BS = 19 there)
    bus[:, 9] = 100.0 + 10.0 * np.arange(bus.shape[0])
    row = {(int(f), int(t)): r for r, (f, t) in enumerate(br[:, :2])}
    r = row[new[4], new[9]]
    br[r, 8], br[r, 9] = 0.97, -3.0
    r = row[new[5], new[6]]
    br[r, 9] = 4.0
    par = br[row[new[2], new[4]]].copy()
    par[2:5] *= (2.0, 1.5, 0.5)
    rev = br[row[new[4], new[7]]].copy()
    rev[[0, 1]] = rev[[1, 0]]
    rev[3] *= 1.7
    rev[8] = 1.02
    tie_row = br[0].copy()
    tie_row[[2, 3, 8]] = tie_r_x_tap          # an open bus tie: zero impedance (default)
    tie_row[4], tie_row[10] = 0.0, 0
    br[row[new[6], new[13]], 10] = 0
    iso = bus[0].copy()
    iso[[0, 1, 2, 3, 9]] = (5, 4, 0, 0, 345.0)
    to_iso = br[1].copy()
    to_iso[0], to_iso[10] = 5, 0
    ppc["bus"] = np.vstack([iso, bus])
    ppc["branch"] = np.vstack([br[:4], par, br[4:9]] + [tie_row] * tie + [rev, br[9:], to_iso])
    g2 = gen[gen[:, 0] == new[2]][0].copy()
    g2[1:3] = (10.0, 3.0)
    g3 = gen[gen[:, 0] == new[6]][0].copy()
    g3[[1, 7]] = (40.0, 0)
    ppc["gen"] = np.vstack([gen, g2, g3])
    ppc["baseMVA"] = 50.0
    return ppc, new


def _truth(ppc):
    res, ok = runpf(copy.deepcopy(ppc), ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-12))
    assert ok
    return res


def _voltages(net, res):
    bus = res["bus"]
    row = {int(b): k for k, b in enumerate(bus[:, 0])}
    r = [row[int(b)] for b in net.bus_ids]
    return bus[r, 7] * np.exp(1j * np.deg2rad(bus[r, 8])), {b: bus[row[b], 9] for b in row}


def test_tables_of_an_awkward_case_equal_runpf():
    ppc, new = _awkward_case14()
    net = po.load_case(ppc)
    pf = _truth(ppc)
    V, _ = _voltages(net, pf)
    assert net.slack_bus == new[2] and net.n_bus == 14
    ms = po.synthesize(net, V, "scada", sigma=0.0)
    res = po.estimate(net, ms)
    assert res.success
    bus, br = res.buses, res.branches
    np.testing.assert_array_equal(bus["bus"], net.bus_ids)
    np.testing.assert_allclose(bus["vm"], np.abs(V), rtol=0, atol=1e-10)
    np.testing.assert_allclose(bus["va_deg"], np.rad2deg(np.angle(V)), rtol=0, atol=1e-8)
    # injections: generation minus load (the shunts are part of the network, in Ybus)
    gen = pf["gen"][pf["gen"][:, 7] > 0]
    p = -pf["bus"][:, 2].copy()
    q = -pf["bus"][:, 3].copy()
    row = {int(b): k for k, b in enumerate(pf["bus"][:, 0])}
    np.add.at(p, [row[int(b)] for b in gen[:, 0]], gen[:, 1])
    np.add.at(q, [row[int(b)] for b in gen[:, 0]], gen[:, 2])
    r = [row[int(b)] for b in net.bus_ids]
    np.testing.assert_allclose(bus["p_inj_mw"], p[r], rtol=0, atol=1e-8)
    np.testing.assert_allclose(bus["q_inj_mvar"], q[r], rtol=0, atol=1e-8)
    b = pf["branch"]
    np.testing.assert_array_equal(br["from_bus"], b[:, 0])
    np.testing.assert_array_equal(br["to_bus"], b[:, 1])
    np.testing.assert_array_equal(br["in_service"], b[:, 10] > 0)
    for col, j in (("p_from_mw", 13), ("q_from_mvar", 14), ("p_to_mw", 15), ("q_to_mvar", 16)):
        np.testing.assert_allclose(br[col], b[:, j], rtol=0, atol=1e-8)
    np.testing.assert_allclose(br["loss_mw"], b[:, 13] + b[:, 15], rtol=0, atol=1e-8)
    np.testing.assert_allclose(br["loss_mvar"], b[:, 14] + b[:, 16], rtol=0, atol=1e-8)


def test_currents_and_kv_meters_with_an_isolated_bus_first():
    """Base kV by bus id: the isolated bus heads the bus table but is not in the state."""
    ppc, _ = _awkward_case14(tie=False)
    net = po.load_case(ppc)
    pf = _truth(ppc)
    V, kv = _voltages(net, pf)
    res = po.estimate(net, po.synthesize(net, V, "scada", sigma=0.0))
    b = pf["branch"]
    on = b[:, 10] > 0
    vf = np.array([abs(V[net.bus_index[int(f)]]) if f in net.bus_index else np.nan
                   for f in b[:, 0]])
    kvf = np.array([kv[int(f)] for f in b[:, 0]])
    i_ka = np.abs(b[:, 13] + 1j * b[:, 14]) / (np.sqrt(3) * kvf * vf)
    np.testing.assert_allclose(res.branches["i_from_ka"][on], i_ka[on], rtol=1e-8)
    vt = np.array([abs(V[net.bus_index[int(t)]]) for t in b[on, 1]])
    kvt = np.array([kv[int(t)] for t in b[on, 1]])
    np.testing.assert_allclose(res.branches["i_to_ka"][on],
                               np.abs(b[on, 15] + 1j * b[on, 16]) / (np.sqrt(3) * kvt * vt),
                               rtol=1e-8)
    # open branches carry no current (runpf's flows there are 0), also the one ending at
    # the isolated bus, which has no voltage in the state
    assert np.all(b[~on, 13:17] == 0) and (b[~on, 0] == 5).any()
    np.testing.assert_array_equal(res.branches["i_from_ka"][~on], 0.0)
    np.testing.assert_array_equal(res.branches["i_to_ka"][~on], 0.0)
    # the same open branch reversed: the isolated bus is its to end
    rev = copy.deepcopy(ppc)
    k = int(np.flatnonzero(rev["branch"][:, 0] == 5)[0])
    rev["branch"][k, [0, 1]] = rev["branch"][k, [1, 0]]
    b = _truth(rev)["branch"]
    assert (b[~on, 1] == 5).any() and np.all(b[~on, 13:17] == 0)
    net = po.load_case(rev)
    res = po.estimate(net, po.synthesize(net, V, "scada", sigma=0.0))
    np.testing.assert_array_equal(res.branches["i_from_ka"][~on], 0.0)
    np.testing.assert_array_equal(res.branches["i_to_ka"][~on], 0.0)
    np.testing.assert_array_equal(net.base_kv, [kv[int(b)] for b in net.bus_ids])
    # the same state from |V| meters in kV (each bus's own base kV) and P/Q meters in MW/MVAr
    rows = []
    for k, bid in enumerate(net.bus_ids):
        rows.append({"kind": "vm", "bus": int(bid), "value": abs(V[k]) * kv[int(bid)],
                     "sigma": 1e-3, "unit": "kV"})
        for kind, value in (("p_inj", res.buses["p_inj_mw"][k]),
                            ("q_inj", res.buses["q_inj_mvar"][k])):
            rows.append({"kind": kind, "bus": int(bid), "value": value, "sigma": 0.1,
                         "unit": "MW" if kind == "p_inj" else "MVAr"})
    for r in np.flatnonzero(on):
        f, t = int(b[r, 0]), int(b[r, 1])
        c = int(net.branch_circuit[r])
        for kind, j, unit in (("p_flow", 13, "MW"), ("q_flow", 14, "MVAr")):
            rows.append({"kind": kind, "from_bus": f, "to_bus": t, "circuit": c,
                         "side": "from", "value": b[r, j], "sigma": 0.1, "unit": unit})
    est = po.estimate(net, po.read_measurements(pd.DataFrame(rows), net))
    assert est.success
    np.testing.assert_allclose(est.V, V, rtol=0, atol=1e-8)


@pytest.mark.parametrize("r_x_tap", [(0.0, 0.0, 0.0), (0.01, 0.05, 1e-170)],
                         ids=["zero impedance", "TAP^2 underflows"])
def test_out_of_service_branch_leaves_the_admittances_finite(r_x_tap):
    """makeYbus divides an out-of-service row's zero status by its impedance and TAP^2."""
    ppc, _ = _awkward_case14(tie_r_x_tap=r_x_tap)
    tie = np.flatnonzero((ppc["branch"][:, 4] == 0) & (ppc["branch"][:, 10] == 0)
                         & (ppc["branch"][:, 0] == ppc["branch"][0, 0])
                         & (ppc["branch"][:, 1] == ppc["branch"][0, 1]))
    assert tie.size == 1
    net = po.load_case(ppc)
    # pypower's own admittances: ext2int drops the isolated bus and out-of-service rows
    # (its bus order is then net.bus_ids order)
    i2 = ext2int(copy.deepcopy(ppc))
    Ybus = makeYbus(i2["baseMVA"], i2["bus"], i2["branch"])[0].toarray()
    assert np.all(np.isfinite(net.Ybus.data))
    np.testing.assert_allclose(net.Ybus.toarray(), Ybus, rtol=0, atol=1e-12 * np.abs(Ybus).max())
    V, _ = _voltages(net, _truth(ppc))
    res = po.estimate(net, po.synthesize(net, V, "scada", sigma=0.0))
    assert res.success
    np.testing.assert_allclose(res.V, V, rtol=0, atol=1e-8)
    assert res.branches.loc[tie[0], ["p_from_mw", "q_to_mvar", "i_from_ka"]].eq(0).all()


def test_island_whose_only_type3_bus_has_no_generator_is_refused():
    """pypower's power flow holds as reference only a type-3 bus with an in-service
    generator (bustypes): an island whose type-3 bus has none has no reference, and runpf
    fails on it; load_case must refuse it, naming the island's buses."""
    ppc = copy.deepcopy(case14())
    ppc.pop("gencost")
    br = ppc["branch"]
    for f, t in ((4, 7), (7, 9)):                  # island {7, 8}
        br[(br[:, 0] == f) & (br[:, 1] == t), 10] = 0
    ppc["gen"] = ppc["gen"][ppc["gen"][:, 0] != 8]
    ppc["bus"][ppc["bus"][:, 0] == 8, 1] = 3
    ppc["bus"][ppc["bus"][:, 0] == 7, 2:4] = (10.0, 2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, ok = runpf(copy.deepcopy(ppc), ppoption(VERBOSE=0, OUT_ALL=0))
    assert not ok
    with pytest.raises(po.CaseError, match=r"2 bus\(es\) \(7, 8\) are not connected to a "
                                           r"reference \(type 3\) bus with an in-service"):
        po.load_case(ppc)


def test_a_meter_on_the_isolated_bus_is_refused_as_isolated():
    """Bus 5 is in the case's bus table as type 4: a meter or a PMU there is refused saying
    so, not as a bus the case does not have (a bus id the case lacks keeps that message)."""
    ppc, _ = _awkward_case14(tie=False)
    assert ppc["bus"][0, 0] == 5 and ppc["bus"][0, 1] == 4
    net = po.load_case(ppc)
    row = {"kind": "vm", "bus": 5, "value": 345.0, "sigma": 1.0, "unit": "kV"}
    with pytest.raises(po.MeasurementError, match=r"row 0 \(vm\): `bus` = 5 is an isolated "
                                                  r"\(type 4\) bus of "):
        po.read_measurements(pd.DataFrame([row]), net)
    with pytest.raises(po.MeasurementError, match=r"`bus` = 6 is not a bus of .* \(bus ids "
                                                  r"range 1007\.\."):
        po.read_measurements(pd.DataFrame([dict(row, bus=6)]), net)
    with pytest.raises(po.PmuseError, match=r"`existing PMU bus` 5 is an isolated \(type 4\)"):
        po.place_pmus(net, existing=[5])
    # a set built in code (not read from a file) says the same when checked
    ms = po.MeasurementSet.from_records([{"kind": "vm2", "bus": 5, "value": 1.0,
                                          "sigma": 0.01}])
    with pytest.raises(po.MeasurementError, match=r"`bus` = 5 is an isolated \(type 4\) bus"):
        ms.check_against(net)


def test_wind_at_the_isolated_bus_is_refused_as_isolated():
    """make_scenario's wind at the type-4 bus 5: runpf takes no injection there (the
    voltages with 40 MW of wind there are those without), so the scenario had no wind event
    and said nothing; it is refused as the meters there are."""
    from pmuse_opt.scenarios.profiles import make_scenario

    ppc, _ = _awkward_case14(tie=False)
    windy = copy.deepcopy(ppc)
    windy["bus"][0, 2] -= 40.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        (r0, ok0), (r1, ok1) = (runpf(copy.deepcopy(p), ppoption(VERBOSE=0, OUT_ALL=0))
                                for p in (ppc, windy))
    assert ok0 and ok1
    np.testing.assert_array_equal(r1["bus"][:, 7:9], r0["bus"][:, 7:9])
    net = po.load_case(ppc)
    with pytest.raises(po.ScenarioError, match=r"`wind_bus` 5 is an isolated \(type 4\) bus"):
        make_scenario(net, t_end=0.1, wind_bus=5)


def test_a_flow_meter_on_a_parallel_pair_needs_its_circuit():
    """The awkward case has two branches 1028 -> 1112 (circuits 1 and 2, different
    impedances).  A meter row without `circuit` on that pair is ambiguous: read as circuit 1
    it moved the second line's meters onto the first, and these exact meters gave a state
    7e-3 p.u. and 0.38 degrees from runpf's (on a case whose parallel lines differ less, the
    chi-square test of the fit did not see it).  It is refused, naming the row; with
    `circuit` the exact meters give runpf's state."""
    ppc, new = _awkward_case14(tie=False)
    net = po.load_case(ppc)
    pf = _truth(ppc)
    V, kv = _voltages(net, pf)
    b = pf["branch"]
    f, t = new[2], new[4]
    pair = np.flatnonzero((b[:, 0] == f) & (b[:, 1] == t))
    assert pair.size == 2 and list(net.branch_circuit[pair]) == [1, 2]
    rows = []
    for k, bid in enumerate(net.bus_ids):
        rows.append({"kind": "vm", "bus": int(bid), "value": abs(V[k]) * kv[int(bid)],
                     "sigma": 0.5, "unit": "kV"})
    for r in np.flatnonzero(b[:, 10] > 0):
        for kind, side, j, unit in (("p_flow", "from", 13, "MW"), ("q_flow", "from", 14, "MVAr"),
                                    ("p_flow", "to", 15, "MW"), ("q_flow", "to", 16, "MVAr")):
            rows.append({"kind": kind, "from_bus": int(b[r, 0]), "to_bus": int(b[r, 1]),
                         "circuit": int(net.branch_circuit[r]), "side": side,
                         "value": b[r, j], "sigma": 0.5, "unit": unit})
    frame = pd.DataFrame(rows)
    est = po.estimate(net, po.read_measurements(frame, net))
    assert est.success
    np.testing.assert_allclose(est.V, V, rtol=0, atol=1e-8)
    on_pair = (frame["from_bus"] == f) & (frame["to_bus"] == t)
    first = int(np.flatnonzero(on_pair)[0])
    no_circuit = frame.copy()
    no_circuit.loc[on_pair, "circuit"] = np.nan
    with pytest.raises(po.MeasurementError, match=rf"row {first} \(p_flow\): {f} -> {t} has "
                                                  rf"circuits 1\.\.2 in .*give `circuit`"):
        po.read_measurements(no_circuit, net)
    # a branch with one circuit still takes the default
    single = (frame["from_bus"].notna() & ~on_pair).to_numpy()
    no_circuit.loc[single, "circuit"] = np.nan
    no_circuit = no_circuit[~on_pair]
    assert po.read_measurements(no_circuit, net).branch.tolist() == \
        po.read_measurements(frame[~on_pair], net).branch.tolist()


def test_power_flow_with_bus_ids_near_2_to_the_40():
    """pypower's ext2int allocates max(BUS_I) + 1 entries; the ids are the user's labels."""
    ppc = copy.deepcopy(case14())
    ppc.pop("gencost", None)
    big = {int(b): 2 ** 40 + 977 * int(b) ** 2 for b in ppc["bus"][:, 0]}
    relabel = np.vectorize(lambda b: big[int(b)])
    mine = copy.deepcopy(ppc)
    for table, cols in (("bus", [0]), ("gen", [0]), ("branch", [0, 1])):
        for j in cols:
            mine[table][:, j] = relabel(mine[table][:, j])
    pf = po.solve_power_flow(po.load_case(mine))
    ref = _truth(ppc)
    np.testing.assert_allclose(pf.V, ref["bus"][:, 7] * np.exp(1j * np.deg2rad(ref["bus"][:, 8])),
                               rtol=0, atol=1e-9)
    # the result's tables carry the case's own ids, and runpf's flows
    np.testing.assert_array_equal(pf.ppc["bus"][:, 0], mine["bus"][:, 0])
    np.testing.assert_array_equal(pf.ppc["branch"][:, :2], mine["branch"][:, :2])
    np.testing.assert_array_equal(pf.ppc["gen"][:, 0], mine["gen"][:, 0])
    np.testing.assert_allclose(pf.ppc["branch"][:, 13:17], ref["branch"][:, 13:17], atol=1e-6)


def test_a_dyn5_shift_is_the_unshifted_case_rotated():
    """150 degrees (a Dyn5 transformer) on the three transformers of case14, which are the
    whole cut between buses 1-5 and 6-14: the power flow is case14's with buses 6-14
    turned by -150 degrees (runpf on case14 itself the reference), and SCADA values, which
    do not see the rotation, give that estimate.  From the case's angles Newton did not
    converge, and the estimate from [1; 0] took 11 iterations against case14's 4."""
    import networkx as nx

    plain = copy.deepcopy(case14())
    plain.pop("gencost", None)
    tr = plain["branch"][:, 8] != 0
    g = nx.Graph([tuple(r[:2].astype(int)) for r in plain["branch"][~tr]])
    assert {frozenset(c) for c in nx.connected_components(g)} == {
        frozenset(range(1, 6)), frozenset(range(6, 15))}
    shifted = copy.deepcopy(plain)
    shifted["branch"][tr, 9] = 150.0
    ref = _truth(plain)
    V0 = ref["bus"][:, 7] * np.exp(1j * np.deg2rad(ref["bus"][:, 8]))
    turn = np.where(ref["bus"][:, 0] >= 6, np.exp(-1j * np.deg2rad(150.0)), 1.0)
    net0, net = po.load_case(plain), po.load_case(shifted)
    np.testing.assert_allclose(np.rad2deg(net.phase_shift), np.rad2deg(np.angle(turn)),
                               atol=1e-12)
    np.testing.assert_array_equal(net0.flat_state(), np.r_[np.ones(14), np.zeros(14)])
    pf = po.solve_power_flow(net)
    np.testing.assert_allclose(pf.V, V0 * turn, rtol=0, atol=1e-9)
    ms0 = po.synthesize(net0, V0, "scada", sigma=0.01, rng=1)
    ms = po.synthesize(net, V0 * turn, "scada", sigma=0.01, rng=1)
    np.testing.assert_allclose(ms.value, ms0.value, rtol=0, atol=1e-12)
    r0, r = po.estimate(net0, ms0), po.estimate(net, ms)
    assert r0.success and r.success
    np.testing.assert_allclose(r.V, r0.V * turn, rtol=0, atol=1e-8)
    assert r.nit <= r0.nit + 1, (r.nit, r0.nit)
