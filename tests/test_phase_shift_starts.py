"""Distribution nets with clock-number transformers (Dyn5 150, Dyn11 330 or -30, a reversed
Yd at +30): the start at the shifters' angles (``Network.phase_shift``) and the power flow.

References: pypower's ``runpf`` from a start at the true angles, power-grid-model's and
pandapower's own power flows, and the least-squares definition of ``phase_shift`` solved with
numpy.
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest
from pypower.api import ppoption, runpf

import pmuse_opt as po


def _bus(i, typ, pd=0.0, qd=0.0, kv=20.0):
    return [i, typ, pd, qd, 0, 0, 1, 1.0, 0.0, kv, 1, 1.1, 0.9]


def _br(f, t, r, x, shift=0.0, tap=0.0):
    return [f, t, r, x, 0.0, 0, 0, 0, tap, shift, 1, -360, 360]


def _case(buses, branches):
    gen = [[1, 0, 0, 999, -999, 1.0, 10, 1, 999, -999] + [0] * 11]
    return {"version": "2", "baseMVA": 10.0, "bus": np.array(buses, float),
            "branch": np.array(branches, float), "gen": np.array(gen, float)}


def _runpf(ppc, va_deg):
    p = copy.deepcopy(ppc)
    p["bus"][:, 8] = va_deg
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r, ok = runpf(p, ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-12))
    assert ok
    return r["bus"][:, 7] * np.exp(1j * np.deg2rad(r["bus"][:, 8]))


def _two_substations(second):
    """A 110 kV bus feeding a 20 kV mesh through two Dyn11 transformers: 1 -> 2 written
    330 degrees, and ``second``: 1 -> 3 written -30, or reversed 3 -> 1 (from the LV side)
    at +30.  Every 20 kV bus is at +30 degrees without load; a Dyn5 (150) feeds bus 5."""
    buses = [_bus(1, 3, kv=110), _bus(2, 1, 3, 1), _bus(3, 1, 2, .8), _bus(4, 1, 1.5, .5),
             _bus(5, 1, 1, .3, kv=0.4)]
    t2 = _br(1, 3, .005, .08, shift=-30) if second == "-30" else _br(3, 1, .005, .08, shift=30)
    return _case(buses, [_br(1, 2, .005, .08, shift=330), t2, _br(2, 3, .05, .05),
                         _br(3, 4, .05, .05), _br(4, 5, .01, .12, shift=150)])


@pytest.mark.parametrize("second", ["-30", "reversed +30"])
def test_a_shift_written_330_is_minus_30_in_a_mesh(second):
    """330 and -30 are one shift: the start puts the 20 kV buses at +30 (the power flow's
    angles are 28 degrees there).  Before, the least squares shared 330 + 30 = 360 degrees
    round the loop (buses 2 and 3 at -205 and -95 degrees), the estimate from it took 9
    iterations against 5 from [1; 0], and solve_power_flow's retry from it (Newton fails from
    the case's zero angles) converged to a low-voltage solution (|V| = 0.03 at bus 5)."""
    ppc = _two_substations(second)
    net = po.load_case(ppc)
    np.testing.assert_allclose(np.rad2deg(net.phase_shift), [0, 30, 30, 30, -120], atol=1e-9)
    V = _runpf(ppc, [0, 30, 30, 30, -120])
    assert np.abs(V).min() > 0.9
    pf = po.solve_power_flow(net)
    np.testing.assert_allclose(pf.V, V, rtol=0, atol=1e-9)
    ms = po.synthesize(net, V, "scada", sigma=0.0)
    r = po.estimate(net, ms)
    r0 = po.estimate(net, ms, x0=np.r_[np.ones(5), np.zeros(5)])
    assert r.success and r0.success
    np.testing.assert_allclose(r.V, V, rtol=0, atol=1e-8)
    assert r.nit <= r0.nit, (r.nit, r0.nit)


def test_shifts_that_close_a_loop_by_a_whole_turn():
    """Two Dyn5 in series (150 + 150) and a clock-10 transformer (300, i.e. -60) in
    parallel with them: the loop's shifts add up to 360, and the low-voltage bus is at
    +60 degrees by either path.  Before, solve_power_flow (every bus at angle 0 in the
    case) returned a low-voltage solution 0.99 p.u. from runpf's."""
    ppc = _case([_bus(1, 3, kv=110), _bus(2, 1, 2, .6), _bus(3, 1, .5, .2, kv=0.4)],
                [_br(1, 2, .005, .08, shift=150), _br(2, 3, .01, .06, shift=150),
                 _br(1, 3, .01, .1, shift=300)])
    net = po.load_case(ppc)
    np.testing.assert_allclose(np.exp(1j * net.phase_shift),
                               np.exp(1j * np.deg2rad([0, -150, 60])), rtol=0, atol=1e-12)
    V = _runpf(ppc, [0, -150, 60])
    assert np.abs(V).min() > 0.9
    np.testing.assert_allclose(po.solve_power_flow(net).V, V, rtol=0, atol=1e-9)
    ms = po.synthesize(net, V, "scada", sigma=0.0)
    r = po.estimate(net, ms)
    r0 = po.estimate(net, ms, x0=np.r_[np.ones(3), np.zeros(3)])
    np.testing.assert_allclose(r.V, V, rtol=0, atol=1e-8)
    assert r.success and r.nit <= r0.nit, (r.nit, r0.nit)


def test_phase_shift_in_a_mesh_is_its_least_squares_definition():
    """A ring with a reversed 10-degree shifter, parallel transformers at 150 and 147
    degrees (circulating flow), a three-winding transformer as a star (150, and 330 = -30)
    and a reversed Dyn5: the weighted least squares of the docstring (shifts in
    (-180, 180]) solved densely."""
    buses = [_bus(1, 3, kv=110)] + [_bus(i, 1, 1, .3) for i in range(2, 10)]
    brs = [_br(1, 2, .01, .05), _br(3, 2, .02, .04, shift=10, tap=1.02), _br(3, 4, .03, .05),
           _br(4, 1, .01, .06), _br(1, 5, .005, .08, shift=150),
           _br(1, 5, .006, .09, shift=147, tap=.98), _br(4, 6, .001, .03),
           _br(6, 7, .002, .05, shift=150), _br(6, 8, .002, .04, shift=330),
           _br(5, 9, .01, .1, shift=-150)]
    ppc = _case(buses, brs)
    b = ppc["branch"]
    f, t = b[:, 0].astype(int) - 1, b[:, 1].astype(int) - 1
    phi = np.angle(np.exp(1j * np.deg2rad(b[:, 9])))
    sw = np.hypot(b[:, 2], b[:, 3]) ** -0.5
    C = np.zeros((len(b), 9))
    C[np.arange(len(b)), f], C[np.arange(len(b)), t] = 1.0, -1.0
    theta = np.r_[0.0, np.linalg.lstsq(sw[:, None] * C[:, 1:], sw * phi, rcond=None)[0]]
    net = po.load_case(ppc)
    np.testing.assert_allclose(net.phase_shift, theta, rtol=0, atol=1e-12)
    V = _runpf(ppc, np.rad2deg(theta))
    np.testing.assert_allclose(po.solve_power_flow(net).V, V, rtol=0, atol=1e-9)


def _pgm_feeder():
    pgm = pytest.importorskip("power_grid_model")
    from power_grid_model import ComponentType as CT, DatasetType as DT, LoadGenType
    from power_grid_model import WindingType as WT, initialize_array as ia

    node = ia(DT.input, CT.node, 5)
    node["id"] = [1, 2, 3, 4, 5]
    node["u_rated"] = [110e3, 20e3, 20e3, 400, 400]
    ln = ia(DT.input, CT.line, 1)
    ln["id"], ln["from_node"], ln["to_node"] = 10, 2, 3
    ln["from_status"], ln["to_status"] = 1, 1
    ln["r1"], ln["x1"], ln["c1"], ln["tan1"] = 0.5, 0.4, 1e-7, 0.0
    tr = ia(DT.input, CT.transformer, 3)
    tr["id"] = [20, 21, 22]
    tr["from_node"], tr["to_node"] = [1, 3, 5], [2, 4, 2]   # the last reversed (from = LV)
    tr["from_status"], tr["to_status"] = 1, 1
    tr["u1"], tr["u2"] = [110e3, 20e3, 410], [20.5e3, 410, 20e3]
    tr["sn"], tr["uk"], tr["pk"] = [25e6, 0.63e6, 0.4e6], [0.1, 0.06, 0.04], [60e3, 6e3, 4e3]
    tr["i0"], tr["p0"] = 0.0, 0.0
    tr["winding_from"] = [WT.delta, WT.delta, WT.wye_n]
    tr["winding_to"] = [WT.wye_n, WT.wye_n, WT.delta]
    tr["clock"] = [11, 5, 7]
    tr["tap_side"] = [0, 1, 1]
    tr["tap_min"], tr["tap_max"], tr["tap_nom"] = [-5, -2, -2], [5, 2, 2], 0
    tr["tap_pos"], tr["tap_size"] = [2, 1, -2], [1650, 10, 500]
    ld = ia(DT.input, CT.sym_load, 4)
    ld["id"], ld["node"], ld["status"] = [30, 31, 32, 33], [2, 3, 4, 5], 1
    ld["type"] = LoadGenType.const_power
    ld["p_specified"], ld["q_specified"] = [3e6, 2e6, .3e6, .2e6], [1e6, .8e6, .1e6, .05e6]
    src = ia(DT.input, CT.source, 1)
    src["id"], src["node"], src["status"], src["u_ref"], src["sk"] = 40, 1, 1, 1.0, 1e15
    data = {CT.node: node, CT.line: ln, CT.transformer: tr, CT.sym_load: ld, CT.source: src}
    out = pgm.PowerGridModel(data).calculate_power_flow(error_tolerance=1e-12)
    vs = ia(DT.input, CT.sym_voltage_sensor, 1)
    vs["id"], vs["measured_object"], vs["u_sigma"], vs["u_measured"] = 50, 1, 100.0, 110e3
    data[CT.sym_voltage_sensor] = vs
    return data, out[CT.node]["u_pu"] * np.exp(1j * out[CT.node]["u_angle"])


def test_power_flow_of_a_pgm_feeder_with_dyn5_and_dyn11_is_pgms():
    """from_power_grid_model writes every bus at the source's angle: from there Newton
    converged to a low-voltage solution (|V| = 0.04 p.u. behind the Dyn5, 1.04 p.u. from
    PGM's); it starts at the shifters' angles.  PGM's source impedance (sk = 1e15 VA) is
    left out, hence 1e-7."""
    data, u = _pgm_feeder()
    net, _ = po.from_power_grid_model(data)
    assert np.abs(u).min() > 0.95
    np.testing.assert_allclose(po.solve_power_flow(net).V, u, rtol=0, atol=1e-7)


def test_power_flow_of_a_pandapower_net_with_a_dyn5_is_pandapowers():
    """The same with from_pandapower (its case is at angle 0 everywhere): pandapower's runpp
    from the true angles the reference (from its own flat start it also lands on the
    low-voltage solution)."""
    pp = pytest.importorskip("pandapower")
    import pandas as pd

    n = pp.create_empty_network(sn_mva=10)
    b = [pp.create_bus(n, vn_kv=v) for v in (110, 20, 20, 0.4)]
    pp.create_ext_grid(n, b[0], vm_pu=1.0, va_degree=0.0)
    pp.create_line_from_parameters(n, b[1], b[2], 1.0, r_ohm_per_km=0.5, x_ohm_per_km=0.4,
                                   c_nf_per_km=100, max_i_ka=1)
    pp.create_transformer_from_parameters(
        n, b[0], b[1], sn_mva=25, vn_hv_kv=110, vn_lv_kv=20.5, vk_percent=10,
        vkr_percent=0.24, pfe_kw=0, i0_percent=0, shift_degree=330, tap_side="hv",
        tap_neutral=0, tap_min=-5, tap_max=5, tap_step_percent=1.5, tap_pos=2)
    pp.create_transformer_from_parameters(
        n, b[2], b[3], sn_mva=0.63, vn_hv_kv=20, vn_lv_kv=0.41, vk_percent=6,
        vkr_percent=0.95, pfe_kw=0, i0_percent=0, shift_degree=150, tap_side="lv",
        tap_neutral=0, tap_min=-2, tap_max=2, tap_step_percent=2.5, tap_pos=1)
    for bb, p, q in zip(b[1:], [3, 2, .3], [1, .8, .1]):
        pp.create_load(n, bb, p_mw=p, q_mvar=q)
    n.res_bus = pd.DataFrame({"vm_pu": 1.0, "va_degree": [0.0, 30, 30, -120],
                              "p_mw": 0.0, "q_mvar": 0.0}, index=n.bus.index)
    pp.runpp(n, calculate_voltage_angles=True, init="results", tolerance_mva=1e-10)
    u = n.res_bus.vm_pu.to_numpy() * np.exp(1j * np.deg2rad(n.res_bus.va_degree.to_numpy()))
    assert np.abs(u).min() > 0.95
    net, _ = po.from_pandapower(n)
    np.testing.assert_allclose(po.solve_power_flow(net).V, u, rtol=0, atol=1e-8)


def test_phase_shift_is_zero_at_a_slack_that_is_not_the_first_bus():
    """The slack is the second bus, a Dyn5 (150) to the first and a Dyn11 (-30) to the
    third: radial, so theta_t = theta_f - phi from the slack at 0 (the docstring's slack at
    0, not the first bus), and the flat start is at the slack's angle 0."""
    ppc = _case([_bus(1, 1, 1, .3, kv=0.4), _bus(2, 3, kv=110), _bus(3, 1, 2, .5)],
                [_br(2, 1, .01, .12, shift=150), _br(2, 3, .005, .08, shift=-30)])
    ppc["gen"][:, 0] = 2
    net = po.load_case(ppc)
    np.testing.assert_allclose(np.rad2deg(net.phase_shift), [-150, 0, 30], rtol=0, atol=1e-9)
    x = net.flat_state()
    assert x[1] == 1.0 and x[4] == 0.0
    V = _runpf(ppc, [-150, 0, 30])
    np.testing.assert_allclose(po.solve_power_flow(net).V, V, rtol=0, atol=1e-9)
