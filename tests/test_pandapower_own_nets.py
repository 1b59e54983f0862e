"""pandapower nets built by hand as a user brings them: several reference buses (a second
ext_grid, a slack gen) and an ext_grid at an angle, with phase-shifting transformers.

Reference: pandapower's own power flow (``runpp``, ``calculate_voltage_angles``).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.errors import CaseError
from pmuse_opt.interop import from_pandapower, to_pandapower

pp = pytest.importorskip("pandapower")  # an optional extra: the tests need it installed


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kw)


def _runpp(net):
    _quiet(pp.runpp, net, calculate_voltage_angles=True, tolerance_mva=1e-11, numba=False,
           init="dc")
    return net.res_bus.vm_pu.to_numpy() * np.exp(1j * np.deg2rad(net.res_bus.va_degree))


def _two_sources(slack_gen):
    """110 kV ring fed at bus 0 (ext_grid at 10 degrees) and bus 3 (a second ext_grid at 7
    degrees, or with ``slack_gen`` a slack gen at 0 degrees on the 20 kV bus 5); a Yd
    (30 degrees) to 20 kV and a Dyn5 (150 degrees) to 0.4 kV."""
    net = pp.create_empty_network(sn_mva=10.0)
    b = [pp.create_bus(net, kv) for kv in (110.0, 110.0, 110.0, 110.0, 20.0, 20.0, 0.4)]
    pp.create_ext_grid(net, b[0], vm_pu=1.02, va_degree=10.0)
    if slack_gen:
        pp.create_gen(net, b[5], 3.0, vm_pu=1.01, slack=True)
    else:
        pp.create_ext_grid(net, b[3], vm_pu=1.01, va_degree=7.0)
    for f, t, km in ((0, 1, 10.0), (1, 2, 15.0), (2, 3, 20.0)):
        pp.create_line_from_parameters(net, b[f], b[t], km, 0.06, 0.4, 9.0, 0.6)
    pp.create_transformer_from_parameters(net, b[1], b[4], 40.0, 110.0, 20.0, 0.5, 12.0, 0.0,
                                          0.0, shift_degree=30.0)
    pp.create_transformer_from_parameters(net, b[2], b[5], 25.0, 110.0, 20.0, 0.5, 12.0, 0.0,
                                          0.0)
    pp.create_line_from_parameters(net, b[4], b[5], 4.0, 0.2, 0.35, 10.0, 0.4)
    pp.create_transformer_from_parameters(net, b[4], b[6], 0.63, 20.0, 0.4, 1.0, 6.0, 0.0, 0.0,
                                          shift_degree=150.0)
    pp.create_load(net, b[4], 4.0, 1.2)
    pp.create_load(net, b[5], 3.0, 1.0)
    pp.create_load(net, b[6], 0.3, 0.1)
    return net


@pytest.mark.parametrize("slack_gen", [False, True], ids=["second ext_grid", "slack gen"])
def test_power_flow_keeps_every_reference_angle(slack_gen):
    """pandapower holds the angle of every ext_grid and slack gen; solve_power_flow's start
    at the shifters' angles overwrote them with the first slack's frame (the second
    ext_grid's 7 degrees became 10, the slack gen's 0 became 10 + its shift; Newton then
    reached a low-voltage solution, |dV| 0.93 and 0.92 p.u. off runpp's, reported as a
    success)."""
    net = _two_sources(slack_gen)
    ref = _runpp(net)
    ours, _ = from_pandapower(net)
    np.testing.assert_array_equal(ours.bus_ids, net.bus.index.values)
    pf = po.solve_power_flow(ours)
    np.testing.assert_allclose(pf.V, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("va", [150.0, -170.0])
def test_ext_grid_at_an_angle_behind_dyn5_transformers(va):
    """An ext_grid at 150 degrees feeding two Dyn5 (150) transformers in series: to_ppc
    writes the other buses at 0, not at the slack's angle, so solve_power_flow started from
    the case's angles and Newton reached a low-voltage solution (|V| = 0.043 p.u. at the
    0.4 kV bus, 0.95 p.u. off runpp's) without a warning."""
    net = pp.create_empty_network()
    b = [pp.create_bus(net, kv) for kv in (110.0, 20.0, 20.0, 0.4)]
    pp.create_ext_grid(net, b[0], va_degree=va)
    for hv, lv, sn, vn in ((b[0], b[1], 40.0, (110.0, 20.0)), (b[2], b[3], 0.63, (20.0, 0.4))):
        pp.create_transformer_from_parameters(net, hv, lv, sn_mva=sn, vn_hv_kv=vn[0],
                                              vn_lv_kv=vn[1], vk_percent=8.0,
                                              vkr_percent=0.8, pfe_kw=0.0, i0_percent=0.0,
                                              shift_degree=150.0)
    pp.create_line_from_parameters(net, b[1], b[2], length_km=3.0, r_ohm_per_km=0.2,
                                   x_ohm_per_km=0.35, c_nf_per_km=10.0, max_i_ka=0.4)
    pp.create_load(net, b[2], p_mw=5.0, q_mvar=1.0)
    pp.create_load(net, b[3], p_mw=0.3, q_mvar=0.1)
    ref = _runpp(net)
    assert np.abs(ref).min() > 0.95
    ours, _ = from_pandapower(net)
    pf = po.solve_power_flow(ours)
    np.testing.assert_allclose(pf.V, ref, rtol=0, atol=1e-9)


def test_a_bus_with_an_element_at_zero_power_is_not_a_zero_injection():
    """A load of exactly 0 MW in service, an sgen at 0 (PV at night), and a load and an
    sgen that cancel: pandapower's estimator keeps these buses out of its zero injections
    (``zero_injection="no_inj_bus"``: only buses without load, sgen, storage, ... elements),
    as from_power_grid_model does; they were in Network.zero_injection_buses, so place_pmus
    and synthesize(zero_injection=True) held their injection at 0 with sigma 1e-10."""
    net = _two_sources(False)
    b = [pp.create_bus(net, 20.0) for _ in range(4)]
    for f, t in ((4, b[0]), (b[0], b[1]), (b[1], b[2]), (b[2], b[3])):
        pp.create_line_from_parameters(net, f, t, 1.0, 0.2, 0.35, 10.0, 0.4)
    pp.create_load(net, b[0], 0.0, 0.0)                        # 0 MW, in service
    pp.create_sgen(net, b[1], 0.0, 0.0)                        # 0 MW, in service
    pp.create_load(net, b[2], 0.5, 0.1)
    pp.create_sgen(net, b[2], 0.5, 0.1)                        # cancels the load
    pp.create_load(net, b[3], 1.0, 0.2, in_service=False)      # nothing in service
    # pandapower's rule: an in-service bus without an in-service injecting element
    elements = ("load", "sgen", "gen", "ext_grid", "storage", "ward", "xward", "motor")
    fed = set().union(*(net[t].bus[net[t].in_service].tolist() for t in elements))
    no_inj = sorted(set(net.bus.index) - fed)
    assert no_inj == [1, 2, b[3]]
    ref = _runpp(net)
    ours, _ = from_pandapower(net)
    np.testing.assert_array_equal(ours.zero_injection_buses, no_inj)
    np.testing.assert_allclose(po.solve_power_flow(ours).V, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("element", ["line", "impedance"])
def test_a_branch_between_fused_buses_is_refused_by_name(element):
    """A line or a series reactor (impedance) bypassed by a closed bus-bus switch: pandapower
    fuses both ends and its power flow runs; a pmuse Network has no branch from a bus to
    itself.  The refusal named only pandapower's internal branch row ("table `branch` row 4
    connects bus 4 to itself"), not the element."""
    net = _two_sources(False)
    b = pp.create_bus(net, 20.0)
    pp.create_switch(net, 4, b, et="b", closed=True)
    pp.create_load(net, b, 1.0, 0.3)
    if element == "line":
        e = pp.create_line_from_parameters(net, 4, b, 0.5, 0.2, 0.35, 300.0, 0.4)
    else:
        e = pp.create_impedance(net, 4, b, 0.01, 0.05, 10.0)
    _runpp(net)  # pandapower accepts the net
    with pytest.raises(CaseError, match=rf"{element} {e} connects buses that closed bus-bus "
                                        rf"switches fuse into one \(\[4, {b}\]\)"):
        from_pandapower(net)


def test_trafo3w_magnetising_branch_is_refused_by_name():
    """pandapower's branch table holds three rows per trafo3w (the hv, mv and lv blocks):
    the refusal of a magnetising branch named "branch row 8 of pandapower's branch table"
    instead of the element."""
    net = _two_sources(False)
    mv, lv = pp.create_bus(net, 20.0), pp.create_bus(net, 10.0)
    for idx, pfe in ((0, 0.0), (7, 20.0)):  # the second has iron losses
        pp.create_transformer3w_from_parameters(
            net, 2, mv, lv, 110.0, 20.0, 10.0, 30.0, 20.0, 10.0, 10.0, 12.0, 8.0, 0.4, 0.3,
            0.3, pfe, 0.0, index=idx)
    pp.create_load(net, lv, 2.0, 0.6)
    _runpp(net)
    with pytest.raises(CaseError, match=r"`pp_net`: trafo3w 7 \(hv winding\) has a shunt "
                                        r"conductance"):
        from_pandapower(net)


def _three_winding(with_out_of_service):
    """110 kV line to a 110/20/10 kV trafo3w (index 7) with loads at its mv and lv buses, a
    shifted one (index 2), and with ``with_out_of_service`` a third out of service."""
    net = pp.create_empty_network(sn_mva=5.0)
    b = [pp.create_bus(net, kv, index=i)
         for kv, i in ((110.0, 4), (110.0, 9), (20.0, 2), (10.0, 30), (20.0, 11), (10.0, 12))]
    pp.create_ext_grid(net, b[0], vm_pu=1.02, va_degree=5.0)
    pp.create_line_from_parameters(net, b[0], b[1], 12.0, 0.06, 0.4, 9.0, 0.6)
    pp.create_transformer3w_from_parameters(net, b[1], b[2], b[3], 110.0, 20.0, 10.0, 40.0,
                                            25.0, 15.0, 10.0, 11.0, 9.0, 0.4, 0.5, 0.3, 0.0,
                                            0.0, index=7)
    pp.create_transformer3w_from_parameters(net, b[1], b[4], b[5], 110.0, 20.0, 10.0, 30.0,
                                            20.0, 10.0, 12.0, 10.0, 8.0, 0.5, 0.4, 0.4, 0.0,
                                            0.0, shift_mv_degree=30.0, shift_lv_degree=150.0,
                                            index=2)
    if with_out_of_service:
        pp.create_transformer3w_from_parameters(net, b[1], b[2], b[3], 110.0, 20.0, 10.0, 40.0,
                                                25.0, 15.0, 10.0, 11.0, 9.0, 0.4, 0.5, 0.3,
                                                0.0, 0.0, index=5, in_service=False)
    for bus, p, q in ((b[2], 6.0, 2.0), (b[3], 3.0, 1.0), (b[4], 4.0, 1.5), (b[5], 2.0, 0.4)):
        pp.create_load(net, bus, p, q)
    return net


@pytest.mark.parametrize("case", ["in service", "one off", "lv bus off"])
def test_to_pandapower_writes_trafo3w_flows_of_the_power_flow(case):
    """With exact meters the res_trafo3w_est written equals runpp's res_trafo3w (MW, MVAr,
    kA, p.u., degrees at the three windings and the star point); to_pandapower wrote no
    res_trafo3w_est (pandapower's empty table stayed, or the rows of a previous pandapower
    estimate, silently beside this estimate's res_bus_est)."""
    net = _three_winding(case == "one off")
    if case == "lv bus off":  # to_ppc drops trafo3w 7's lv winding, the two others stay
        net.bus.loc[30, "in_service"] = False
        net.load.loc[net.load.bus == 30, "in_service"] = False
    _runpp(net)
    ref = net.res_trafo3w.copy()
    ours, _ = from_pandapower(net)
    V = po.solve_power_flow(ours).V
    ms = po.synthesize(ours, V, "scada", sigma=0.0)
    res = po.estimate(ours, ms, tol=1e-13)
    assert res.success
    to_pandapower(net, res, ours)
    est = net.res_trafo3w_est
    assert list(est.index) == list(net.trafo3w.index)
    cols = [c for c in est.columns if c != "loading_percent"]
    assert len(cols) == 19 and set(cols) <= set(ref.columns)
    on = net.trafo3w.in_service.to_numpy()
    if case == "lv bus off":  # runpp writes 0 MW, 0 MVAr at the dropped winding, pmuse NaN
        assert est.loc[7, ["p_lv_mw", "q_lv_mvar"]].isna().all()
        ref.loc[7, ["p_lv_mw", "q_lv_mvar"]] = np.nan
    np.testing.assert_allclose(est.loc[on, cols].to_numpy(float),
                               ref.loc[on, cols].to_numpy(float), rtol=0, atol=1e-7)
    # not in the converted case: NaN, as res_line_est / res_trafo_est write it
    assert est.loc[~on, cols].isna().all().all()
