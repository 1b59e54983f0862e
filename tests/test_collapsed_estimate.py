"""A converged estimate at the trivial stationary point V ~ 0 is not a success (a user
review: a 5-bus power-grid-model net, exact sensors, heavy load, estimated from flat,
ended at |V| 0-0.15 p.u. with success=True; power-grid-model's own estimate and pmuse from
the true voltages both reach the truth to 1e-12)."""

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.estimator import COLLAPSED_VM


def _pgm_net():
    pgm = pytest.importorskip("power_grid_model")
    from power_grid_model import ComponentType as C, DatasetType as D
    from power_grid_model import MeasuredTerminalType as MTT
    from pmuse_opt.interop.power_grid_model import from_power_grid_model

    def arr(c, n, **kw):
        a = pgm.initialize_array(D.input, c, n)
        for k, v in kw.items():
            a[k] = v
        return a

    inp = {
        C.node: arr(C.node, 5, id=[1, 2, 3, 4, 5], u_rated=[10.5e3, 10.5e3, 400, 400, 400]),
        C.line: arr(C.line, 3, id=[10, 11, 12], from_node=[1, 3, 4], to_node=[2, 4, 5],
                    from_status=1, to_status=1, r1=[0.25, 0.05, 0.04], x1=[0.2, 0.02, 0.02],
                    c1=[10e-6, 1e-7, 1e-7], tan1=0.0, i_n=1000),
        C.transformer: arr(C.transformer, 1, id=[20], from_node=[2], to_node=[3],
                           from_status=1, to_status=1, u1=10.5e3, u2=400, sn=1e6, uk=0.06,
                           pk=8e3, i0=0.0, p0=0.0, winding_from=2, winding_to=1, clock=5,
                           tap_side=0, tap_pos=2, tap_min=-5, tap_max=5, tap_nom=0,
                           tap_size=250),
        C.source: arr(C.source, 1, id=[30], node=[1], status=1, u_ref=1.02, u_ref_angle=0.1,
                      sk=1e20),
        C.sym_load: arr(C.sym_load, 2, id=[40, 41], node=[4, 5], status=1, type=0,
                        p_specified=[2e5, 1e5], q_specified=[5e4, 2e4]),
        C.sym_gen: arr(C.sym_gen, 1, id=[50], node=[5], status=1, type=0, p_specified=[6e4],
                       q_specified=[1e4]),
        C.shunt: arr(C.shunt, 1, id=[60], node=[4], status=1, g1=0.0, b1=0.05, g0=0, b0=0),
    }
    pf = pgm.PowerGridModel(inp).calculate_power_flow(symmetric=True, error_tolerance=1e-12)
    true_u = pf[C.node]["u_pu"] * np.exp(1j * pf[C.node]["u_angle"])
    objs = [(10, MTT.branch_from, C.line, "p_from", "q_from", 0),
            (20, MTT.branch_to, C.transformer, "p_to", "q_to", 0),
            (11, MTT.branch_to, C.line, "p_to", "q_to", 1),
            (40, MTT.load, C.sym_load, "p", "q", 0), (41, MTT.load, C.sym_load, "p", "q", 1),
            (50, MTT.generator, C.sym_gen, "p", "q", 0), (30, MTT.source, C.source, "p", "q", 0),
            (3, MTT.node, C.node, "p", "q", 2),
            (12, MTT.branch_from, C.line, "p_from", "q_from", 2)]
    inp[C.sym_voltage_sensor] = arr(
        C.sym_voltage_sensor, 5, id=[100, 101, 102, 103, 104], measured_object=[1, 2, 3, 4, 5],
        u_sigma=inp[C.node]["u_rated"] * 1e-3, u_measured=pf[C.node]["u"],
        u_angle_measured=np.nan)
    inp[C.sym_power_sensor] = arr(
        C.sym_power_sensor, len(objs), id=200 + np.arange(len(objs)),
        measured_object=[o[0] for o in objs], measured_terminal_type=[o[1] for o in objs],
        p_measured=[pf[o[2]][o[3]][o[5]] for o in objs],
        q_measured=[pf[o[2]][o[4]][o[5]] for o in objs], power_sigma=1e3)
    net, ms = from_power_grid_model(inp)[:2]
    return net, ms, true_u


def test_the_trivial_stationary_point_is_not_a_success():
    net, ms, true_u = _pgm_net()
    res = po.estimate(net, ms, tol=1e-13)
    if np.median(np.abs(res.V)) < COLLAPSED_VM:   # the flat start ran to V ~ 0
        assert not res.success and "trivial stationary point near V = 0" in res.message
    else:   # a start that reaches the truth must stay a success
        assert res.success and np.abs(res.V - true_u).max() < 1e-8
    # from the true voltages the same meters give the truth, a success
    good = po.estimate(net, ms, x0=true_u, tol=1e-13)
    assert good.success
    rot = np.exp(1j * (np.angle(good.V[0]) - np.angle(true_u[0])))
    assert np.abs(good.V - true_u * rot).max() < 1e-8
