"""pandapower nets with out-of-service elements, switches and fused buses.

References: pandapower's power flow (``res_bus``, ``res_line``, ``res_trafo``) for exact
measurements, and pandapower's own WLS estimator (``pandapower.estimation.estimate``) for
noisy bus and branch P/Q meters (the same least-squares objective in both tools).
"""

from __future__ import annotations

import copy
import functools
import warnings

import numpy as np
import pandas as pd
import pytest

import pmuse_opt as po
from pmuse_opt.errors import CaseError, MeasurementError
from pmuse_opt.interop import from_pandapower, to_pandapower

pp = pytest.importorskip("pandapower")  # an optional extra: the tests need it installed
import pandapower.networks as pn  # noqa: E402
from pandapower.estimation import estimate as pp_estimate  # noqa: E402


class _Exact:
    """A stand-in for a generator: no noise."""

    @staticmethod
    def standard_normal():
        return 0.0


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kw)


def _phasors(table):
    return table.vm_pu.values * np.exp(1j * np.deg2rad(table.va_degree.values))


def _append(net, rows):
    """Rows (type, element_type, value, std_dev, element, side) into ``net.measurement``."""
    cols = ["measurement_type", "element_type", "value", "std_dev", "element", "side"]
    new = pd.DataFrame(rows, columns=cols).assign(name=None)
    start = len(net.measurement)
    new.index = pd.RangeIndex(start, start + len(new))
    table = new if start == 0 else pd.concat([net.measurement, new[net.measurement.columns]])
    net.measurement = table[["name"] + cols]
    return start


def add_meters(net, sd, rng, *, v):
    """P/Q at every supplied bus (shunt power excluded) and at both ends of every branch
    with a power-flow result, |V| at every supplied bus when ``v``; values from ``res_*``."""
    sh = net.res_shunt.groupby(net.shunt.bus).sum() if len(net.shunt) else None
    rb = net.res_bus
    rows = []
    for b in net.bus.index:
        if not np.isfinite(rb.vm_pu[b]):
            continue
        p, q = rb.p_mw[b], rb.q_mvar[b]
        if sh is not None and b in sh.index:
            p, q = p - sh.p_mw[b], q - sh.q_mvar[b]
        rows.append(("p", "bus", p + sd * rng.standard_normal(), sd, b, None))
        rows.append(("q", "bus", q + sd * rng.standard_normal(), sd, b, None))
        if v:
            rows.append(("v", "bus", rb.vm_pu[b], sd / 100, b, None))
    for et, sides in (("line", ("from", "to")), ("trafo", ("hv", "lv"))):
        res, table = net[f"res_{et}"], net[et]
        for e in table.index:
            if not table.in_service[e] or not np.isfinite(res[f"p_{sides[0]}_mw"][e]):
                continue
            for s in sides:
                for m, unit in (("p", "mw"), ("q", "mvar")):
                    val = res[f"{m}_{s}_{unit}"][e]
                    rows.append((m, et, val + sd * rng.standard_normal(), sd, e, s))
    _append(net, rows)


def pmu_at_ext_grids(net, sd_v, sd_va):
    """|V| and angle at every ext_grid bus (fixes the angle of each island)."""
    for b in net.ext_grid.bus:
        pp.create_measurement(net, "v", "bus", net.res_bus.vm_pu[b], sd_v, b)
        pp.create_measurement(net, "va", "bus", net.res_bus.va_degree[b], sd_va, b)


# --- the edited nets -------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def _stored(name):
    return _quiet(getattr(pn, name))  # reading pandapower's JSON takes about a second


def _net(name):
    return copy.deepcopy(_stored(name))


def line_out():
    net = _net("case14")
    net.line.loc[3, "in_service"] = False
    return net


def trafo_out():
    net = _net("case14")
    net.trafo.loc[1, "in_service"] = False
    return net


def open_line_switch():
    net = _net("case14")
    pp.create_switch(net, int(net.line.to_bus[6]), 6, et="l", closed=False)
    return net


def bus_out():
    net = _net("case14")
    net.bus.loc[13, "in_service"] = False  # its two lines leave the case with it
    return net


def isolated_bus():
    net = _net("case30")
    at = (net.line.from_bus == 25) | (net.line.to_bus == 25)
    net.line.loc[at, "in_service"] = False  # bus 25 in service but not supplied
    return net


def split_busbar(closed):
    """case14 bus 3 split: a new bus 14 takes line 3-4 and trafo 3-8 and a load, joined to
    bus 3 by a bus-bus switch (open: two buses, both supplied; closed: fused)."""
    net = _net("case14")
    b = pp.create_bus(net, vn_kv=net.bus.vn_kv[3])
    net.line.loc[net.line.index[(net.line.from_bus == 3) & (net.line.to_bus == 4)],
                 "from_bus"] = b
    net.trafo.loc[net.trafo.index[net.trafo.hv_bus == 3][0], "hv_bus"] = b
    pp.create_load(net, b, 5.0, 2.0)
    pp.create_switch(net, 3, b, et="b", closed=closed)
    return net


def example_simple():
    """Fused buses, an open line switch, a PV gen, a shunt on a fused bus; no iron losses
    (a branch conductance has no MATPOWER column)."""
    net = _net("example_simple")
    net.trafo.pfe_kw, net.trafo.i0_percent = 0.0, 0.0
    return net


def oberrhein():
    """179 buses, 6 open line switches, two ext_grids (two islands)."""
    net = _net("mv_oberrhein")
    net.trafo.pfe_kw, net.trafo.i0_percent = 0.0, 0.0
    return net


NETS = {"line out": line_out, "trafo out": trafo_out, "open line switch": open_line_switch,
        "bus out": bus_out, "isolated bus": isolated_bus,
        "open bus-bus switch": lambda: split_busbar(False),
        "closed bus-bus switch": lambda: split_busbar(True),
        "example_simple": example_simple, "mv_oberrhein": oberrhein}


def solved(make):
    net = make()
    _quiet(pp.runpp, net, calculate_voltage_angles=True, tolerance_mva=1e-11, numba=False)
    return net


def groups(net):
    """pandapower bus -> its fused group's smallest index (NaN rows excluded)."""
    lookup = net._pd2ppc_lookups["bus"]
    first = {}
    for b in sorted(net.bus.index):
        first.setdefault(int(lookup[b]), b)
    return {b: first[int(lookup[b])] for b in net.bus.index}


@pytest.mark.parametrize("name", list(NETS))
def test_exact_meters_give_the_power_flow_state(name):
    net = solved(NETS[name])
    truth = net.res_bus.copy()
    add_meters(net, 1e-3, _Exact(), v=True)
    pmu_at_ext_grids(net, 1e-5, 1e-3)
    pnet, ms = from_pandapower(net)
    res = po.estimate(pnet, ms, tol=1e-14)
    assert res.success
    table = to_pandapower(net, res, pnet)
    supplied = truth.vm_pu.notna().values
    # NaN exactly where pandapower's power flow has no result (out of service, unsupplied)
    np.testing.assert_array_equal(table.vm_pu.notna().values, supplied)
    np.testing.assert_allclose(_phasors(table)[supplied], _phasors(truth)[supplied],
                               rtol=0, atol=1e-8)


@pytest.mark.parametrize("name", [n for n in NETS if n != "mv_oberrhein"])  # time
def test_noisy_estimate_equals_pandapower_wls(name):
    net = solved(NETS[name])
    truth = net.res_bus.copy()
    add_meters(net, 0.5, np.random.default_rng(7), v=False)
    pmu_at_ext_grids(net, 1e-7, 1e-7)  # both tools: the ext_grid voltages fixed
    assert _quiet(pp_estimate, net, init="flat", tolerance=1e-12,
                  maximum_iterations=100)["success"]
    ref = net.res_bus_est.copy()
    pnet, ms = from_pandapower(net)
    res = po.estimate(pnet, ms, tol=1e-14)
    assert res.success
    table = to_pandapower(net, res, pnet)
    supplied = truth.vm_pu.notna().values
    V, V_ref = _phasors(table)[supplied], _phasors(ref)[supplied]
    np.testing.assert_allclose(V, V_ref, rtol=0, atol=1e-6)
    assert np.abs(V - _phasors(truth)[supplied]).max() > 1e-4  # the noise did move it
    # bus powers: per fused group (pandapower puts a group's power on one of its buses)
    g = groups(net)
    key = [g[b] for b in net.bus.index[supplied]]
    ours = table.loc[supplied, ["p_mw", "q_mvar"]].groupby(key).sum()
    theirs = ref.loc[supplied, ["p_mw", "q_mvar"]].groupby(key).sum()
    np.testing.assert_allclose(ours.values, theirs.values, rtol=0, atol=1e-4)  # MW, MVAr


# --- meters on elements that are not in the converted case ------------------------------

def _meter_case(make, kind, etype, element, side=None):
    net = solved(make)
    add_meters(net, 0.5, np.random.default_rng(3), v=False)
    row = pp.create_measurement(net, kind, etype, 1.0, 0.5, element, side=side)
    return net, row


@pytest.mark.parametrize("make, etype, element, side, why", [
    (line_out, "line", 3, "from", "line 3 is out of service"),
    (trafo_out, "trafo", 1, "hv", "trafo 1 is out of service"),
    (bus_out, "bus", 13, None, "bus 13 is out of service"),
    (isolated_bus, "bus", 25, None, "bus 25 is not supplied"),
])
def test_meter_on_an_element_not_in_the_case_is_refused_or_skipped(make, etype, element,
                                                                    side, why):
    net, row = _meter_case(make, "p", etype, element, side)
    with pytest.raises(MeasurementError, match=rf"measurement {row}: {why}.*skip_out_of"):
        from_pandapower(net)
    # skipped, as pandapower's estimator skips it: the same estimate
    pnet, ms = from_pandapower(net, skip_out_of_service=True)
    assert _quiet(pp_estimate, net, init="flat", tolerance=1e-12,
                  maximum_iterations=100)["success"]
    ref = net.res_bus_est.copy()  # to_pandapower overwrites res_bus_est
    res = po.estimate(pnet, ms, tol=1e-14)
    table = to_pandapower(net, res, pnet)
    assert table is net.res_bus_est and table is not ref
    ok = net.res_bus.vm_pu.notna().values
    V = _phasors(table)[ok]
    np.testing.assert_allclose(V, _phasors(ref)[ok], rtol=0, atol=1e-6)
    assert np.abs(V - _phasors(net.res_bus)[ok]).max() > 1e-4  # the noise did move it


def test_line_at_an_out_of_service_bus_keeps_its_meters_as_in_pandapower():
    """pandapower keeps such a line, its end moved to an auxiliary bus (as an open switch):
    the meter at that end measures the (zero) flow there."""
    net = solved(bus_out)
    assert net.line.to_bus[14] == 13 and np.isfinite(net.res_line.p_to_mw[14])
    _append(net, [("p", "line", net.res_line.p_to_mw[14], 0.01, 14, "to")])
    pnet, ms = from_pandapower(net)
    f, t = pnet.branch[ms.branch[0], :2]
    assert int(f) == 12 and int(t) > net.bus.index.max()  # the auxiliary bus


def test_flow_meters_land_on_the_branch_pandapower_means():
    """The converted branch of each line meter joins that line's two buses."""
    net = solved(line_out)
    add_meters(net, 0.5, np.random.default_rng(0), v=False)
    pnet, ms = from_pandapower(net)
    lines = net.measurement[net.measurement.element_type == "line"]
    flows = np.flatnonzero(np.isin(ms.kind, ["p_flow", "q_flow"]))
    ends = {(int(f), int(t)) for f, t in pnet.branch[ms.branch[flows], :2]}
    expected = {(int(net.line.from_bus[e]), int(net.line.to_bus[e])) for e in lines.element}
    assert (3 not in set(lines.element)) and ends == expected | {
        (int(net.trafo.hv_bus[e]), int(net.trafo.lv_bus[e])) for e in net.trafo.index}


def test_fused_group_with_an_unmeasured_loaded_bus_is_refused():
    net = solved(lambda: split_busbar(True))
    row = pp.create_measurement(net, "p", "bus", net.res_bus.p_mw[3], 1.0, 3)
    pp.create_measurement(net, "v", "bus", 1.0, 0.01, 3)
    with pytest.raises(MeasurementError, match=rf"measurement {row}: .*bus 14 of the group"):
        from_pandapower(net)
    # with bus 14 measured too, the group's injection is the sum of the two
    pp.create_measurement(net, "p", "bus", net.res_bus.p_mw[14], 1.0, 14)
    _, ms = from_pandapower(net)
    k = list(ms.labels()).index("p_inj at bus 3")
    assert ms.value[k] == pytest.approx(-(net.res_bus.p_mw[3] + net.res_bus.p_mw[14])
                                        / net.sn_mva)
    assert ms.sigma[k] == pytest.approx(np.sqrt(2.0) / net.sn_mva)


def test_repeated_voltage_meters_are_merged_as_pandapower_does():
    net = _net("case14")
    pp.create_measurement(net, "v", "bus", 1.01, 0.01, 4)
    pp.create_measurement(net, "v", "bus", 1.04, 0.02, 4)
    _, ms = from_pandapower(net)
    mean = (1.01 / 0.01**2 + 1.04 / 0.02**2) / (1 / 0.01**2 + 1 / 0.02**2)
    sd = (1 / 0.01**2 + 1 / 0.02**2) ** -0.5
    assert len(ms) == 1
    assert ms.value[0] == pytest.approx(mean**2) and ms.sigma[0] == pytest.approx(2 * mean * sd)


def test_branch_conductance_is_refused():
    with pytest.raises(CaseError, match="trafo 0 has a shunt conductance"):
        from_pandapower(_net("example_simple"))  # pfe_kw = 14


def test_magnetising_current_alone_is_named_in_the_refusal():
    """pfe_kw = 0 but i0_percent > 0: pandapower's own conversion gives the transformer a
    shunt conductance (branch_g), so the refusal must name i0_percent, not only pfe_kw."""
    net = _net("example_simple")
    net.trafo["pfe_kw"] = 0.0
    net.trafo["i0_percent"] = 0.3
    to_ppc = pytest.importorskip("pandapower.converter.pypower.to_ppc").to_ppc
    assert np.any(np.asarray(to_ppc(net, init="flat")["branch_g"]) != 0)
    with pytest.raises(CaseError, match="trafo 0 has a shunt conductance.*i0_percent"):
        from_pandapower(net)


@pytest.mark.parametrize("out", ["line", "trafo"])
def test_branch_conductance_is_refused_with_a_branch_out_of_service(out):
    # pandapower 3.5 then gives branch_g per in-service row, not per row of its full branch
    # table: the check was skipped and the iron losses dropped (the estimate from exact
    # meters 1.9e-5 p.u. off pandapower's, which was 1.5e-12 off the power flow)
    net = _net("example_simple")  # pfe_kw = 14 on trafo 0
    if out == "line":
        net.line.loc[net.line.index[-1], "in_service"] = False
        match = "trafo 0 has a shunt conductance"
    else:
        net.trafo.loc[0, "in_service"] = False
        net.line.loc[net.line.index[0], "g_us_per_km"] = 5.0
        match = f"line {net.line.index[0]} has a shunt conductance"
    with pytest.raises(CaseError, match=match):
        from_pandapower(net)


# --- inputs that are not nets, and nets changed after the conversion --------------------

@pytest.mark.parametrize("bad", [None, {"bus": 1}, 42, "case14"])
def test_non_net_input_is_a_case_error(bad):
    with pytest.raises(CaseError, match="`pp_net` must be a pandapower net"):
        from_pandapower(bad)


def test_bad_option_and_empty_net_are_case_errors():
    with pytest.raises(CaseError, match="skip_out_of_service"):
        from_pandapower(_net("case14"), skip_out_of_service="yes")
    with pytest.raises(CaseError, match="no buses"):
        from_pandapower(pp.create_empty_network())


def _estimated():
    net = solved(lambda: _net("case14"))
    add_meters(net, 0.5, np.random.default_rng(1), v=False)
    pnet, ms = from_pandapower(net)
    return net, pnet, po.estimate(pnet, ms, tol=1e-14)


def test_to_pandapower_after_renumbering_is_a_case_error():
    net, pnet, res = _estimated()
    pp.toolbox.reindex_buses(net, {b: b + 100 for b in net.bus.index})
    for arg in (pnet, None):
        with pytest.raises(CaseError, match="renumbered"):
            to_pandapower(net, res, arg)
    net, pnet, res = _estimated()
    net.bus.index = net.bus.index[::-1]  # the tables no longer agree
    with pytest.raises(CaseError, match="pp_net"):
        to_pandapower(net, res, pnet)
    with pytest.raises(CaseError, match="`pp_net` must be a pandapower net"):
        to_pandapower({"bus": 1}, res, pnet)


def test_to_pandapower_after_a_renumbering_that_keeps_the_ids():
    """create_continuous_bus_index on a 0..n-1 index changes nothing: the right answer."""
    net, pnet, res = _estimated()
    before = to_pandapower(net, res, pnet).copy()
    pp.toolbox.create_continuous_bus_index(net)
    after = to_pandapower(net, res, pnet)
    np.testing.assert_array_equal(after.values, before.values)


def test_dyn5_transformers_power_flow_and_estimate_equal_runpp():
    """Two 150-degree (Dyn5) transformers in series, as distribution nets have them:
    pandapower's runpp (calculate_voltage_angles) is the reference.  Newton from the
    case's angles (0 everywhere) did not converge; the flat start is at the shifters'
    angles (0, -150, -150, -300 degrees)."""
    net = pp.create_empty_network()
    b = [pp.create_bus(net, kv) for kv in (110.0, 20.0, 20.0, 0.4)]
    pp.create_ext_grid(net, b[0])
    for hv, lv, sn, vn in ((b[0], b[1], 40.0, (110.0, 20.0)), (b[2], b[3], 0.63, (20.0, 0.4))):
        pp.create_transformer_from_parameters(net, hv, lv, sn_mva=sn, vn_hv_kv=vn[0],
                                              vn_lv_kv=vn[1], vk_percent=8.0,
                                              vkr_percent=0.8, pfe_kw=0.0, i0_percent=0.0,
                                              shift_degree=150.0)
    pp.create_line_from_parameters(net, b[1], b[2], length_km=3.0, r_ohm_per_km=0.2,
                                   x_ohm_per_km=0.35, c_nf_per_km=10.0, max_i_ka=0.4)
    pp.create_load(net, b[2], p_mw=5.0, q_mvar=1.0)
    pp.create_load(net, b[3], p_mw=0.3, q_mvar=0.1)
    _quiet(pp.runpp, net, calculate_voltage_angles=True, tolerance_mva=1e-11, numba=False)
    ref = net.res_bus.vm_pu.to_numpy() * np.exp(1j * np.deg2rad(net.res_bus.va_degree))
    ours, _ = _quiet(from_pandapower, net)
    np.testing.assert_allclose(np.rad2deg(ours.phase_shift), [0.0, -150.0, -150.0, -300.0],
                               atol=1e-12)
    pf = po.solve_power_flow(ours)
    np.testing.assert_allclose(pf.V, ref, rtol=0, atol=1e-8)
    res = po.estimate(ours, po.synthesize(ours, ref, "scada", sigma=0.0))
    assert res.success and res.nit <= 6, res.nit
    np.testing.assert_allclose(res.V, ref, rtol=0, atol=1e-8)


def test_dyn5_islands_each_with_an_ext_grid_power_flow_equals_runpp():
    """Two islands, each an ext_grid behind a 150-degree transformer; the second island's
    first bus is on the 20 kV side.  ``phase_shift`` rooted that island at its first bus
    (its ext_grid bus at +150, the 20 kV buses at 0), the power flow started there and
    did not converge (mv_oberrhein's second ext_grid likewise); rooted at the island's
    ext_grid, the start is -150 degrees behind each transformer."""
    net = pp.create_empty_network()
    for kv in (110.0, 20.0, 20.0, 20.0, 110.0, 20.0):
        pp.create_bus(net, kv)
    for hv, lv in ((0, 1), (4, 3)):
        pp.create_ext_grid(net, hv)
        pp.create_transformer_from_parameters(net, hv, lv, sn_mva=25.0, vn_hv_kv=110.0,
                                              vn_lv_kv=20.0, vkr_percent=0.4,
                                              vk_percent=12.0, pfe_kw=0.0, i0_percent=0.0,
                                              shift_degree=150.0)
    for f, t in ((1, 2), (3, 5)):
        pp.create_line_from_parameters(net, f, t, length_km=2.0, r_ohm_per_km=0.1,
                                       x_ohm_per_km=0.3, c_nf_per_km=10.0, max_i_ka=1.0)
        pp.create_load(net, t, p_mw=3.0, q_mvar=1.0)
    _quiet(pp.runpp, net, calculate_voltage_angles=True, tolerance_mva=1e-11, numba=False)
    ref = net.res_bus.vm_pu.to_numpy() * np.exp(1j * np.deg2rad(net.res_bus.va_degree))
    ours, _ = _quiet(from_pandapower, net)
    np.testing.assert_array_equal(ours.bus_ids, np.arange(6))
    np.testing.assert_allclose(np.rad2deg(ours.phase_shift), [0, -150, -150, -150, 0, -150],
                               atol=1e-12)
    np.testing.assert_allclose(po.solve_power_flow(ours).V, ref, rtol=0, atol=1e-8)
