"""``from_power_grid_model``: PGM input data in, Network and MeasurementSet out.

References: power-grid-model's own power flow (the truth of the PGM network, exact sensors
are taken from it) and power-grid-model's own state estimator (Newton-Raphson).  The PGM
inputs are built here from MATPOWER cases by a small builder of this test (lines where both
ends have the same base voltage, transformers with tap changers where the case has a tap,
generic branches otherwise), independently of the importer.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.errors import CaseError, MeasurementError

pgm = pytest.importorskip("power_grid_model",
                          reason="power-grid-model is not installed (extra pmuse_opt[pgm])")
from power_grid_model import (AngleMeasurementType, CalculationMethod,  # noqa: E402
                              ComponentType as CT, DatasetType, LoadGenType,
                              MeasuredTerminalType as MTT, PowerGridModel, WindingType,
                              initialize_array)

from pmuse_opt.interop.power_grid_model import from_power_grid_model  # noqa: E402

F = 50.0
KV = np.array([13.8, 33.0, 132.0, 345.0])


def _arr(comp, n):
    return initialize_array(DatasetType.input, comp, int(n))


def pgm_network(case, *, seed=0, id_offset=0, transformers=True, magnetising=False,
                lines=True, zero_loads=False):
    """A PGM input (no sensors) of a MATPOWER case; returns (data, info).

    Base voltages are drawn per bus (seeded), so that lines, transformers and generic
    branches all occur.  Impedances are converted with the to-bus base (PGM's convention).
    """
    net = po.load_case(case)
    pf = po.solve_power_flow(net)
    bus, gen, br = (np.asarray(pf.ppc[k], dtype=float) for k in ("bus", "gen", "branch"))
    S = pf.ppc["baseMVA"] * 1e6
    n = bus.shape[0]
    bid = bus[:, 0].astype(np.int64)
    row = {int(b): r for r, b in enumerate(bid)}
    kv = np.random.default_rng(seed).choice(KV, n)
    U = kv * 1e3
    node = _arr(CT.node, n)
    node["id"] = bid + id_offset
    node["u_rated"] = U
    nid = node["id"]
    next_id = iter(range(int(nid.max()) + 1, 10**9))

    def take(k):
        return np.array([next(next_id) for _ in range(k)], dtype=np.int64)

    on = br[:, 10] > 0
    f = np.array([row[int(b)] for b in br[:, 0]])
    t = np.array([row[int(b)] for b in br[:, 1]])
    tap = np.where(br[:, 8] == 0, 1.0, br[:, 8])
    zb = U[t] ** 2 / S
    is_line = lines & on & (U[f] == U[t]) & (br[:, 8] == 0) & (br[:, 9] == 0)
    zabs = np.hypot(br[:, 2], br[:, 3])
    is_tr = (transformers & on & ~is_line & (br[:, 4] == 0) & (br[:, 9] == 0) & (br[:, 3] > 0)
             & (br[:, 2] >= 0) & (zabs < 0.9) & (tap != 1))
    is_gb = on & ~is_line & ~is_tr
    data = {CT.node: node}
    li = np.flatnonzero(is_line)
    ln = _arr(CT.line, li.size)
    ln["id"] = take(li.size)
    ln["from_node"], ln["to_node"] = nid[f[li]], nid[t[li]]
    ln["from_status"], ln["to_status"] = 1, 1
    ln["r1"], ln["x1"] = br[li, 2] * zb[li], br[li, 3] * zb[li]
    ln["c1"] = br[li, 4] / zb[li] / (2 * np.pi * F)
    ln["tan1"] = 0.0
    data[CT.line] = ln
    ti = np.flatnonzero(is_tr)
    tr = _arr(CT.transformer, ti.size)
    tr["id"] = take(ti.size)
    tr["from_node"], tr["to_node"] = nid[f[ti]], nid[t[ti]]
    tr["from_status"], tr["to_status"] = 1, 1
    tr["u1"], tr["u2"], tr["sn"] = U[f[ti]], U[t[ti]], S
    tr["uk"] = zabs[ti]
    tr["pk"] = br[ti, 2] * S
    tr["i0"], tr["p0"] = (0.02, 0.004 * S) if magnetising else (0.0, 0.0)
    tr["winding_from"], tr["winding_to"], tr["clock"] = WindingType.wye_n, WindingType.wye_n, 0
    tr["tap_side"] = 0
    up = tap[ti] > 1                    # tap_max > tap_min: increasing the position raises u1
    tr["tap_min"] = np.where(up, -5, 5)
    tr["tap_max"] = np.where(up, 5, -5)
    tr["tap_nom"], tr["tap_pos"] = 0, 2
    tr["tap_size"] = np.abs(tap[ti] - 1) * U[f[ti]] / 2
    data[CT.transformer] = tr
    gi = np.flatnonzero(is_gb)
    gb = _arr(CT.generic_branch, gi.size)
    gb["id"] = take(gi.size)
    gb["from_node"], gb["to_node"] = nid[f[gi]], nid[t[gi]]
    gb["from_status"], gb["to_status"] = 1, 1
    gb["r1"], gb["x1"] = br[gi, 2] * zb[gi], br[gi, 3] * zb[gi]
    gb["g1"], gb["b1"] = 0.0, br[gi, 4] / zb[gi]
    gb["k"] = tap[gi] * U[t[gi]] / U[t[gi]]
    gb["theta"] = np.deg2rad(br[gi, 9])
    data[CT.generic_branch] = gb
    k = np.flatnonzero((bus[:, 4] != 0) | (bus[:, 5] != 0))
    sh = _arr(CT.shunt, k.size)
    sh["id"] = take(k.size)
    sh["node"], sh["status"] = nid[k], 1
    sh["g1"], sh["b1"] = bus[k, 4] * 1e6 / U[k] ** 2, bus[k, 5] * 1e6 / U[k] ** 2
    data[CT.shunt] = sh
    k = np.flatnonzero((bus[:, 2] != 0) | (bus[:, 3] != 0) | zero_loads)
    ld = _arr(CT.sym_load, k.size)
    ld["id"] = take(k.size)
    ld["node"], ld["status"], ld["type"] = nid[k], 1, LoadGenType.const_power
    ld["p_specified"], ld["q_specified"] = bus[k, 2] * 1e6, bus[k, 3] * 1e6
    data[CT.sym_load] = ld
    slack = np.flatnonzero(bus[:, 1] == 3)[0]
    # generation per bus from the solved state (pypower's QG is NaN at some shared buses):
    # S_gen = V conj(Ybus V) + S_load, in the case's bus order
    V = pf.V
    s_gen = (V * np.conj(net.Ybus @ V)) * S + (bus[:, 2] + 1j * bus[:, 3]) * 1e6
    gk = np.flatnonzero((np.isin(bus[:, 1], (2, 3)) | (np.abs(s_gen) > 1e-3))
                        & (np.arange(n) != slack))
    sg = _arr(CT.sym_gen, gk.size)
    sg["id"] = take(gk.size)
    sg["node"], sg["status"], sg["type"] = nid[gk], 1, LoadGenType.const_power
    sg["p_specified"], sg["q_specified"] = s_gen[gk].real, s_gen[gk].imag
    data[CT.sym_gen] = sg
    src = _arr(CT.source, 1)
    src["id"] = take(1)
    src["node"], src["status"] = nid[slack], 1
    src["u_ref"], src["u_ref_angle"] = bus[slack, 7], np.deg2rad(bus[slack, 8])
    src["sk"] = 1e15      # PGM's default 1e10 VA cannot feed case2869pegase's 130 GW
    data[CT.source] = src
    return data, {"take": take, "slack_node": int(nid[slack]), "U": U}


def power_flow(data):
    out = PowerGridModel(data, system_frequency=F).calculate_power_flow(
        error_tolerance=1e-12, max_iterations=50)
    nd = out[CT.node]
    return out, nd["u_pu"] * np.exp(1j * nd["u_angle"])


def add_sensors(data, info, out, *, pmu_nodes=(), currents=False, sigma=0.01, rng=None,
                appliance_nodes=0, noise=0.0):
    """Sensors whose values are PGM's power-flow results (plus noise ``noise`` x sigma)."""
    take = info["take"]
    rng = np.random.default_rng(rng)
    node = data[CT.node]
    U = node["u_rated"]
    nd = out[CT.node]
    n = node.size

    def noisy(x, s):
        return x + noise * s * rng.standard_normal(np.shape(x))

    vs = _arr(CT.sym_voltage_sensor, n)
    vs["id"] = take(n)
    vs["measured_object"] = node["id"]
    vs["u_sigma"] = sigma * U
    vs["u_measured"] = noisy(nd["u"], sigma * U)
    pm = np.isin(node["id"], pmu_nodes)
    vs["u_angle_measured"][pm] = noisy(nd["u_angle"][pm], sigma)
    data[CT.sym_voltage_sensor] = vs
    S = 100e6
    sens = []
    for comp in (CT.line, CT.generic_branch, CT.transformer):
        tb = data[comp]
        if not tb.size:
            continue
        if comp == CT.transformer and tb["p0"].any():
            continue               # shunt conductance: flows are not representable
        res = out[comp]
        for side, mtt in (("from", MTT.branch_from), ("to", MTT.branch_to)):
            sel = np.arange(tb.size) if side == "from" else np.arange(0, tb.size, 3)
            sens.append((tb["id"][sel], mtt, res[f"p_{side}"][sel], res[f"q_{side}"][sel]))
    # injections: node sensors, and appliance sensors at the first `appliance_nodes` nodes
    # with appliances; from the appliance outputs (generator positive)
    inj = np.zeros(n, dtype=complex)
    has = np.zeros(n, dtype=bool)
    pos = {int(i): k for k, i in enumerate(node["id"])}
    appl = []
    for comp, sign, mtt in ((CT.source, 1, MTT.source), (CT.sym_gen, 1, MTT.generator),
                            (CT.sym_load, -1, MTT.load)):
        tb = data[comp]
        if not tb.size:
            continue
        k = np.array([pos[int(i)] for i in tb["node"]])
        s = out[comp]["p"] + 1j * out[comp]["q"]
        np.add.at(inj, k, sign * s)
        has[k] = True
        appl.append((tb["id"], k, mtt, s))
    with_appl = np.flatnonzero(has)
    by_appl = with_appl[:appliance_nodes]
    node_sens = np.setdiff1d(with_appl, by_appl)
    sens.append((node["id"][node_sens], MTT.node, inj.real[node_sens], inj.imag[node_sens]))
    for ids, k, mtt, s in appl:
        sel = np.isin(k, by_appl)
        sens.append((ids[sel], mtt, s.real[sel], s.imag[sel]))
    m = sum(x[0].size for x in sens)
    ps = _arr(CT.sym_power_sensor, m)
    ps["id"] = take(m)
    ps["measured_object"] = np.concatenate([x[0] for x in sens])
    ps["measured_terminal_type"] = np.concatenate([np.full(x[0].size, x[1]) for x in sens])
    ps["p_sigma"] = ps["q_sigma"] = sigma * S
    ps["p_measured"] = noisy(np.concatenate([x[2] for x in sens]), sigma * S)
    ps["q_measured"] = noisy(np.concatenate([x[3] for x in sens]), sigma * S)
    data[CT.sym_power_sensor] = ps
    if currents:
        tb = data[CT.generic_branch]
        res = out[CT.generic_branch]
        upos = np.array([pos[int(i)] for i in tb["from_node"]])
        sel = np.arange(0, tb.size, 2)
        cs = _arr(CT.sym_current_sensor, sel.size)
        cs["id"] = take(sel.size)
        cs["measured_object"] = tb["id"][sel]
        cs["measured_terminal_type"] = MTT.branch_from
        cs["angle_measurement_type"] = AngleMeasurementType.global_angle
        cs["i_measured"] = res["i_from"][sel]
        cs["i_angle_measured"] = (nd["u_angle"][upos[sel]]
                                  - np.arctan2(res["q_from"][sel], res["p_from"][sel]))
        cs["i_sigma"] = sigma * S / (np.sqrt(3) * U[upos[sel]])
        cs["i_angle_sigma"] = sigma
        data[CT.sym_current_sensor] = cs
    return data


def outputs_at(data, net, V):
    """PGM-style results at the state V from the MATPOWER case (pmuse's ``load_case`` of the
    case file, not the importer): node voltages, generic-branch flows (all branches are
    generic branches here, in branch-table order) and appliance powers (W, var).  PGM's
    power flow does not converge from its flat start on case2869pegase."""
    from pmuse_opt.measurements import measurement_values

    S = net.base_mva * 1e6
    nb = net.n_branch
    rows = np.arange(nb)
    out = {CT.node: {"u": np.abs(V) * data[CT.node]["u_rated"], "u_angle": np.angle(V)}}
    res = {}
    for side in ("from", "to"):
        for q in ("p", "q"):
            res[f"{q}_{side}"] = S * measurement_values(
                net, V, np.full(nb, f"{q}_flow"), np.full(nb, -1), rows, np.full(nb, side))
    out[CT.generic_branch] = res
    s_inj = V * np.conj(net.Ybus @ V) * S
    pos = {int(i): k for k, i in enumerate(data[CT.node]["id"])}
    for comp in (CT.sym_load, CT.sym_gen):
        tb = data[comp]
        out[comp] = {"p": tb["p_specified"], "q": tb["q_specified"]}
    load = np.zeros(len(V), dtype=complex)
    np.add.at(load, [pos[int(i)] for i in data[CT.sym_load]["node"]],
              data[CT.sym_load]["p_specified"] + 1j * data[CT.sym_load]["q_specified"])
    gen = np.zeros(len(V), dtype=complex)
    np.add.at(gen, [pos[int(i)] for i in data[CT.sym_gen]["node"]],
              data[CT.sym_gen]["p_specified"] + 1j * data[CT.sym_gen]["q_specified"])
    k = pos[int(data[CT.source]["node"][0])]
    src = s_inj[k] + load[k] - gen[k]
    out[CT.source] = {"p": np.array([src.real]), "q": np.array([src.imag])}
    return out


def _aligned(V, V_ref, k):
    """V turned so that its angle at position k is V_ref's (SCADA fixes no rotation)."""
    return V * np.exp(1j * (np.angle(V_ref[k]) - np.angle(V[k])))


def _positions(net, data):
    """Position in ``net.bus_ids`` of each PGM node row (bus id = node id + shift)."""
    ids = data[CT.node]["id"].astype(np.int64)
    return net.bus_positions(ids + max(0, 1 - int(ids.min())))


@pytest.mark.parametrize("case, kw", [
    ("case14", {"id_offset": -1}),                                 # node ids 0..13
    ("case57", {"seed": 3, "magnetising": True}),                  # i0, p0 on transformers
])
def test_exact_scada_gives_pgm_power_flow(case, kw):
    data, info = pgm_network(case, **kw)
    assert data[CT.line].size and data[CT.transformer].size and data[CT.generic_branch].size
    out, V_pf = power_flow(data)
    add_sensors(data, info, out, appliance_nodes=4)
    net, ms = from_power_grid_model(data)
    assert {"p_inj", "p_flow", "vm2"} <= set(ms.kind)
    est = po.estimate(net, ms, tol=1e-12)
    assert est.success
    pos = _positions(net, data)
    V = est.V[pos]
    k = int(np.flatnonzero(data[CT.node]["id"] == info["slack_node"])[0])
    np.testing.assert_allclose(_aligned(V, V_pf, k), V_pf, atol=1e-8)
    if case == "case14":
        np.testing.assert_array_equal(net.bus_ids, np.arange(1, 15))


def test_exact_phasors_give_pgm_power_flow():
    """Voltage phasors and global-angle current phasors fix the rotation: no alignment."""
    data, info = pgm_network("case14", seed=5)
    out, V_pf = power_flow(data)
    add_sensors(data, info, out, pmu_nodes=(1, 6, 9), currents=True)
    net, ms = from_power_grid_model(data)
    assert {"v_re", "i_re"} <= set(ms.kind)
    est = po.estimate(net, ms, tol=1e-12)
    np.testing.assert_allclose(est.V[_positions(net, data)], V_pf, atol=1e-8)


def test_noisy_scada_case2869pegase_agrees_with_pgm_state_estimation():
    """Noisy SCADA (sigma 0.01 p.u.): pmuse's WLS against PGM's Newton-Raphson WLS.

    The objectives differ in the |V| sensors only (PGM: ``(m - |V|)/s``; here ``(m^2 -
    |V|^2)/(2 m s)``), a second-order difference: measured 1.7e-4 p.u. at most here
    (seed 7), the noise itself moves both estimates by 2.4e-3 from the truth.
    """
    data, info = pgm_network("case2869pegase", transformers=False, lines=False,
                             zero_loads=True)
    mp = po.load_case("case2869pegase")
    V_pf = po.solve_power_flow(mp).V                                   # pypower's truth
    out = outputs_at(data, mp, V_pf)
    add_sensors(data, info, out, noise=1.0, rng=7)
    net, ms = from_power_grid_model(data, base_mva=100.0)
    est = po.estimate(net, ms)
    assert est.success
    se = PowerGridModel(data, system_frequency=F).calculate_state_estimation(
        calculation_method=CalculationMethod.newton_raphson, error_tolerance=1e-10,
        max_iterations=50)
    nd = se[CT.node]
    V_se = nd["u_pu"] * np.exp(1j * nd["u_angle"])
    k = int(np.flatnonzero(data[CT.node]["id"] == info["slack_node"])[0])
    V = _aligned(est.V[_positions(net, data)], V_se, k)
    gap = np.abs(V - V_se).max()
    err = np.abs(V - _aligned(V_pf, V, k)).max()
    assert 1e-7 < gap < 3e-4, gap        # different objectives, only slightly
    assert err > 10 * gap                # far closer to each other than to the truth
    print(f"case2869pegase: max |V_pmuse - V_PGM| = {gap:.2e}, to the truth {err:.2e}")


def test_batch_values_per_scenario():
    data, info = pgm_network("case14", seed=2)
    out, _ = power_flow(data)
    add_sensors(data, info, out, pmu_nodes=(3,), appliance_nodes=2)
    net, ms = from_power_grid_model(data)
    rng = np.random.default_rng(11)
    T = 4
    vs, ps = data[CT.sym_voltage_sensor], data[CT.sym_power_sensor]
    uv = initialize_array(DatasetType.update, CT.sym_voltage_sensor, (T, vs.size))
    uv["id"] = vs["id"]
    uv["u_measured"] = vs["u_measured"] * (1 + 0.01 * rng.standard_normal((T, vs.size)))
    # sparse power-sensor update: scenario t changes the first t+1 sensors' P (Q kept)
    chunks = []
    for t in range(T):
        c = initialize_array(DatasetType.update, CT.sym_power_sensor, t + 1)
        c["id"] = ps["id"][:t + 1]
        c["p_measured"] = 1e6 * (t + 1) * np.arange(1, t + 2)
        chunks.append(c)
    indptr = np.r_[0, np.cumsum([c.size for c in chunks])]
    upd = {CT.sym_voltage_sensor: uv,
           CT.sym_power_sensor: {"indptr": indptr, "data": np.concatenate(chunks)}}
    net2, ms2, values = from_power_grid_model(data, update_data=upd)
    assert values.shape == (T, len(ms))
    np.testing.assert_array_equal(ms2.kind, ms.kind)
    U = data[CT.node]["u_rated"]
    for t in range(T):
        # expected values written out from the update, not from the importer
        exp = ms.value.copy()
        vm = np.flatnonzero(ms.kind == "vm2")
        mag = np.flatnonzero(np.isnan(vs["u_angle_measured"]))
        np.testing.assert_allclose(values[t, vm], (uv["u_measured"][t, mag] / U[
            np.searchsorted(data[CT.node]["id"], vs["measured_object"][mag])]) ** 2,
            rtol=1e-14)
        # the first power-sensor rows follow the voltage rows: p of sensor j at row 2j
        first = int(np.flatnonzero(ms.kind == "p_flow")[0])
        for j in range(t + 1):
            exp[first + 2 * j] = (t + 1) * (j + 1)        # 1e6 W on 1 MVA
        rest = np.setdiff1d(np.arange(len(ms)), np.r_[vm, np.flatnonzero(ms.kind == "v_re"),
                                                      np.flatnonzero(ms.kind == "v_im")])
        np.testing.assert_allclose(values[t, rest], exp[rest], rtol=1e-14, atol=1e-15)
    # a sigma change or a network component in the update is refused
    bad = uv.copy()
    bad["u_sigma"] = 1.0
    with pytest.raises(MeasurementError, match="u_sigma"):
        from_power_grid_model(data, update_data={CT.sym_voltage_sensor: bad})
    ld = initialize_array(DatasetType.update, CT.sym_load, (T, data[CT.sym_load].size))
    with pytest.raises(MeasurementError, match="sym_load"):
        from_power_grid_model(data, update_data={CT.sym_load: ld})


def test_nodes_with_loads_of_unknown_power_are_not_zero_injections():
    """A state-estimation input may leave the loads' and generators' powers NaN (they are
    read as 0); such a node's injection is still unknown, and PGM takes only nodes without
    load, generator or source as zero injections.  Reference: those nodes from the input
    arrays, and the rank of the Kirchhoff equations ``Ybus[z, U] V_U = -Ybus[z, known]
    V_known`` of these zero injections over the buses ``U`` that the PMUs of ``place_pmus``
    do not cover (every bus determined: full column rank)."""
    data, info = pgm_network("case14", seed=1)
    out, _ = power_flow(data)
    add_sensors(data, info, out)
    for comp in (CT.sym_load, CT.sym_gen):
        data[comp]["p_specified"] = data[comp]["q_specified"] = np.nan
    net, ms = from_power_grid_model(data)
    nid = data[CT.node]["id"]
    fed = np.concatenate([data[c]["node"][data[c]["status"] == 1]
                          for c in (CT.source, CT.sym_load, CT.sym_gen)])
    zi = np.setdiff1d(nid, fed) + max(0, 1 - int(nid.min()))   # PGM's zero injections
    assert zi.size and zi.size < 4
    np.testing.assert_array_equal(np.sort(po.zero_injection_buses(net)), zi)
    np.testing.assert_array_equal(np.sort(ms.bus[ms.source == "pseudo"]), np.repeat(zi, 2))
    Y = net.Ybus.toarray()

    def observes(pos):
        covered = (np.abs(Y[list(pos)]) > 0).any(axis=0)
        M = Y[np.ix_(net.bus_positions(zi), np.flatnonzero(~covered))]
        return np.linalg.matrix_rank(M) == M.shape[1]

    pl = po.place_pmus(net)
    assert observes(net.bus_positions(pl.buses))
    # and minimal: no placement of one PMU fewer observes every bus (exhaustive)
    assert not any(observes(c) for c in itertools.combinations(range(net.n_bus), pl.count - 1))


@pytest.mark.parametrize("ends", ["both", "one"])
def test_a_node_cut_off_from_the_source_is_named_by_its_node_id(ends):
    """Opening every branch to a node (both ends, or only one end of each: a branch in
    service at one end ties nothing): PGM's power flow leaves it at u = 0 (reference);
    the refusal names that node by its PGM id (node ids 0..13 here, so the bus id would be
    the id + 1) and not by MATPOWER's remedies."""
    data, info = pgm_network("case14", id_offset=-1)
    nid = data[CT.node]["id"]
    cut = int(nid[-1])
    opened = [cut]
    for comp in (CT.line, CT.generic_branch, CT.transformer):
        t = data[comp]
        at = (t["from_node"] == cut) | (t["to_node"] == cut)
        t["from_status"][at] = 0
        if ends == "both":
            t["to_status"][at] = 0
        opened += t["id"][at].tolist()
    out, _ = power_flow(data)
    assert out[CT.node]["u_pu"][-1] == 0.0 and np.all(out[CT.node]["u_pu"][:-1] > 0.5)
    add_sensors(data, info, out)
    for comp in (CT.sym_voltage_sensor, CT.sym_power_sensor):   # meters on what was cut
        data[comp] = data[comp][~np.isin(data[comp]["measured_object"], opened)]
    with pytest.raises(CaseError, match=rf"node id {cut} \(row {nid.size - 1}\) has no path") \
            as exc:
        from_power_grid_model(data)
    assert "BUS_TYPE" not in str(exc.value)


def _small():
    data, info = pgm_network("case14", seed=1)
    out, _ = power_flow(data)
    return add_sensors(data, info, out)


def test_bad_inputs_raise_the_projects_errors():
    with pytest.raises(CaseError, match="input_data"):
        from_power_grid_model(None)
    with pytest.raises(CaseError, match="node"):
        from_power_grid_model({})
    data = _small()
    with pytest.raises(CaseError, match="asym_load"):
        from_power_grid_model({**data, CT.asym_load: _arr(CT.asym_load, 0)})
    with pytest.raises(CaseError, match="not a power-grid-model component"):
        from_power_grid_model({**data, "bogus": _arr(CT.node, 1)})
    with pytest.raises(CaseError, match="structured numpy array"):
        from_power_grid_model({**data, CT.line: [1, 2]})
    d = dict(data)
    d[CT.line] = data[CT.line].copy()
    d[CT.line]["r1"][2] = np.nan
    with pytest.raises(CaseError, match=r"'line' row 2 \(id \d+\): `r1` must be finite"):
        from_power_grid_model(d)
    d[CT.line] = data[CT.line].copy()
    d[CT.line]["to_node"][0] = data[CT.sym_load]["id"][0]
    with pytest.raises(CaseError, match="'line' row 0 .* must be the id of a node; it is a "
                                        "sym_load"):
        from_power_grid_model(d)
    d = dict(data)
    d[CT.node] = data[CT.node].copy()
    d[CT.node]["id"][1] = data[CT.line]["id"][0]
    with pytest.raises(CaseError, match="already used"):
        from_power_grid_model(d)
    d = dict(data)
    d[CT.source] = data[CT.source].copy()
    d[CT.source]["status"] = 0
    with pytest.raises(CaseError, match="no in-service `source`"):
        from_power_grid_model(d)
    d = dict(data)
    d[CT.transformer] = data[CT.transformer].copy()
    d[CT.transformer]["uk"][0] = 1.5
    with pytest.raises(CaseError, match="'transformer' row 0 .*`uk`"):
        from_power_grid_model(d)
    # sensors
    d = dict(data)
    d[CT.sym_voltage_sensor] = data[CT.sym_voltage_sensor].copy()
    d[CT.sym_voltage_sensor]["u_sigma"][3] = -1
    with pytest.raises(MeasurementError, match="'sym_voltage_sensor' row 3 .*u_sigma"):
        from_power_grid_model(d)
    ps = data[CT.sym_power_sensor]
    for field, val, msg in (("measured_terminal_type", MTT.shunt, "shunt"),
                            ("p_measured", np.nan, "p_measured"),
                            ("q_sigma", np.nan, "p_sigma"),
                            ("measured_object", data[CT.node]["id"][0], "must be a line")):
        d = dict(data)
        d[CT.sym_power_sensor] = ps.copy()
        d[CT.sym_power_sensor][field][0] = val
        with pytest.raises(MeasurementError, match=msg):
            from_power_grid_model(d)
    # a flow sensor on a branch that is open at one end
    d = dict(data)
    gb_id = ps["measured_object"][0]
    comp = next(c for c in (CT.line, CT.generic_branch, CT.transformer)
                if gb_id in data[c]["id"])
    d[comp] = data[comp].copy()
    d[comp]["to_status"][np.flatnonzero(data[comp]["id"] == gb_id)[0]] = 0
    with pytest.raises(MeasurementError, match="not in service at both ends"):
        from_power_grid_model(d)
    # a local-angle current sensor; an appliance sensor while another appliance is unmeasured
    cs = _arr(CT.sym_current_sensor, 1)
    cs["id"] = 10**6
    cs["measured_object"] = data[CT.generic_branch]["id"][0]
    cs["measured_terminal_type"] = MTT.branch_from
    cs["angle_measurement_type"] = AngleMeasurementType.local_angle
    cs["i_measured"], cs["i_angle_measured"], cs["i_sigma"], cs["i_angle_sigma"] = 1, 0, 1, 1
    with pytest.raises(MeasurementError, match="local_angle"):
        from_power_grid_model({**data, CT.sym_current_sensor: cs})
    src = data[CT.source]
    extra = _arr(CT.sym_load, 1)
    extra["id"], extra["node"], extra["status"] = 10**6 + 1, src["node"][0], 1
    extra["type"] = LoadGenType.const_power
    asens = _arr(CT.sym_power_sensor, 1)
    asens["id"], asens["measured_object"] = 10**6 + 2, src["id"][0]
    asens["measured_terminal_type"] = MTT.source
    asens["p_measured"] = asens["q_measured"] = 0.0
    asens["power_sigma"] = 1e6
    d = {**data, CT.sym_load: np.concatenate([data[CT.sym_load], extra]),
         CT.sym_power_sensor: np.concatenate([ps, asens])}
    with pytest.raises(MeasurementError, match="is not measured"):
        from_power_grid_model(d)
    for bad in (0, -1.0, np.inf, True, "1"):
        with pytest.raises(CaseError, match="base_mva"):
            from_power_grid_model(data, base_mva=bad)
    with pytest.raises(MeasurementError, match="update_data"):
        from_power_grid_model(data, update_data=[])
