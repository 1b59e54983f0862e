"""pandapower nets in and out, against pandapower's own power flow and WLS estimator."""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.build import measurement_values
from pmuse_opt.errors import CaseError, MeasurementError
from pmuse_opt.interop import from_pandapower, to_pandapower

pp = pytest.importorskip("pandapower")  # an optional extra: the tests need it installed
import pandapower.networks as pn  # noqa: E402
from pandapower.estimation import estimate as pp_estimate  # noqa: E402


def solved(net_fn):
    net = net_fn()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pp.runpp(net, calculate_voltage_angles=True)
    return net


def truth(net):
    return net.res_bus.vm_pu.values * np.exp(1j * np.deg2rad(net.res_bus.va_degree.values))


def add_pq_measurements(net, sd_mw, rng):
    """Bus P/Q without the shunt power (what pandapower's estimator models) and line flows."""
    sh = net.res_shunt.groupby(net.shunt.bus).sum() if len(net.shunt) else None
    for b in net.bus.index:
        p, q = net.res_bus.p_mw[b], net.res_bus.q_mvar[b]
        if sh is not None and b in sh.index:
            p, q = p - sh.p_mw[b], q - sh.q_mvar[b]
        pp.create_measurement(net, "p", "bus", p + sd_mw * rng.standard_normal(), sd_mw, b)
        pp.create_measurement(net, "q", "bus", q + sd_mw * rng.standard_normal(), sd_mw, b)
    for ln in net.line.index:
        for side in ("from", "to"):
            for m in ("p", "q"):
                v = net.res_line[f"{m}_{side}_{'mw' if m == 'p' else 'mvar'}"][ln]
                pp.create_measurement(net, m, "line", v + sd_mw * rng.standard_normal(), sd_mw,
                                      ln, side=side)


def test_estimate_equals_pandapower_wls_on_case30():
    net = solved(pn.case30)
    add_pq_measurements(net, 1.0, np.random.default_rng(0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert pp_estimate(net, init="flat", tolerance=1e-12, maximum_iterations=100)["success"]
    ref = net.res_bus_est.copy()
    pnet, ms = from_pandapower(net)
    np.testing.assert_array_equal(pnet.bus_ids, net.bus.index.values)
    assert pnet.slack_bus == int(net.ext_grid.bus.iloc[0])
    res = po.estimate(pnet, ms, tol=1e-14)
    assert res.success
    V_ref = ref.vm_pu.values * np.exp(1j * np.deg2rad(ref.va_degree.values))
    assert np.abs(res.V - V_ref).max() < 1e-6
    table = to_pandapower(net, res, pnet)
    assert table.shape == ref.shape and list(table.columns) == list(ref.columns)
    np.testing.assert_array_equal(table.index, ref.index)
    np.testing.assert_allclose(table.values, ref.values, atol=1e-5)  # MW, MVAr, degrees
    assert net.res_bus_est is table


def test_network_and_conversions_match_power_flow_truth_case14():
    """Exact measurements from pandapower's power flow become our exact measurements."""
    net = solved(pn.case14)
    V = truth(net)
    rb, rl, rt = net.res_bus, net.res_line, net.res_trafo
    pp.create_measurement(net, "v", "bus", rb.vm_pu[3], 0.01, 3)
    pp.create_measurement(net, "v", "bus", rb.vm_pu[4], 0.01, 4)
    pp.create_measurement(net, "va", "bus", rb.va_degree[4], 0.1, 4)
    pp.create_measurement(net, "p", "bus", rb.p_mw[2], 1.0, 2)   # no shunt at bus 2
    pp.create_measurement(net, "i", "line", rl.i_from_ka[1], 0.01, 1, side="from")
    pp.create_measurement(net, "p", "trafo", rt.p_hv_mw[0], 1.0, 0, side="hv")
    pp.create_measurement(net, "q", "trafo", rt.q_lv_mvar[0], 1.0, 0,
                          side=int(net.trafo.lv_bus[0]))
    pnet, ms = from_pandapower(net)
    # the converted network reproduces pandapower's power flow (mismatch at the truth)
    S = V * np.conj(pnet.Ybus @ V)
    pf = po.solve_power_flow(pnet)
    np.testing.assert_allclose(pf.V, V, atol=1e-8)
    expected = measurement_values(pnet, V, ms.kind, ms.bus, ms.branch, ms.side)
    np.testing.assert_allclose(ms.value, expected, atol=1e-9)
    kinds = dict(zip(ms.labels(), ms.sigma))
    assert kinds["vm2 at bus 3"] == pytest.approx(2 * rb.vm_pu[3] * 0.01)
    trafo_row = net._pd2ppc_lookups["branch"]["trafo"][0]  # trafo 0 = this branch row
    assert {"v_re at bus 4", "v_im at bus 4", "p_inj at bus 2", "im2 on branch 1 (from)",
            f"p_flow on branch {trafo_row} (from)", f"q_flow on branch {trafo_row} (to)"
            } <= set(kinds)
    assert np.isfinite(S).all()


def test_unpaired_angle_and_bad_side_are_refused():
    net = pn.case14()
    pp.create_measurement(net, "va", "bus", 1.0, 0.1, 5)
    with pytest.raises(MeasurementError, match="angle without the magnitude"):
        from_pandapower(net)
    net = pn.case14()
    pp.create_measurement(net, "p", "line", 1.0, 0.1, 0, side=7)
    with pytest.raises(MeasurementError, match="not an end of line 0"):
        from_pandapower(net)


def _set_cell(column, value, row=0):
    def edit(net):
        net.measurement[column] = net.measurement[column].astype(object)
        net.measurement.at[row, column] = value
    return edit


@pytest.mark.parametrize("edit, pattern", [
    # ValueError / TypeError from float() before
    (_set_cell("value", "abc"), r"measurement 0: value 'abc' must be a real number"),
    (_set_cell("value", None), r"measurement 0: value None must be a real number"),
    (_set_cell("value", 1 + 1j), r"measurement 0: value \(1\+1j\) must be a real number"),
    (_set_cell("std_dev", None), r"measurement 0: std_dev None must be a real number"),
    # ZeroDivisionError in the merge of rows before
    (_set_cell("std_dev", 1e-200), r"measurement 0: std_dev 1e-200 is outside"),
    (_set_cell("std_dev", 1e200), r"measurement 0: std_dev 1e\+200 is outside"),
    # squared: read as |V| = 1.02 and |I| = 0.1 kA before
    (_set_cell("value", -1.02), r"measurement 0: a magnitude \(v\) must be >= 0; got -1.02"),
    (_set_cell("value", -0.1, row=2), r"measurement 2: a magnitude \(i\) must be >= 0"),
    # True read as bus 1 / as the end at bus 1 before
    (_set_cell("element", True), r"measurement 0: element True must be an integer index"),
    (_set_cell("side", True, row=1), r"measurement 1: side True of line 0 must be one of"),
])
def test_measurement_cells_that_are_not_numbers_are_refused_by_row(edit, pattern):
    net = pn.case14()
    pp.create_measurement(net, "v", "bus", 1.02, 0.01, 3)
    pp.create_measurement(net, "p", "line", 10.0, 0.5, 0, side="from")
    pp.create_measurement(net, "i", "line", 0.1, 0.01, 0, side="to")
    edit(net)
    with pytest.raises(MeasurementError, match=pattern):
        from_pandapower(net)


def test_missing_pandapower_raises_case_error(monkeypatch):
    net = pn.case14()
    monkeypatch.setitem(sys.modules, "pandapower", None)
    with pytest.raises(CaseError, match="pandapower is not installed"):
        from_pandapower(net)


def test_branch_result_tables_equal_pandapower_estimator():
    """res_line_est / res_trafo_est written by to_pandapower equal pandapower's own
    estimator's tables at the same (noisy) WLS estimate."""
    net = solved(pn.case14)
    add_pq_measurements(net, 1.0, np.random.default_rng(3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert pp_estimate(net, init="flat", tolerance=1e-12, maximum_iterations=100)["success"]
    ref_line, ref_trafo = net.res_line_est.copy(), net.res_trafo_est.copy()
    pnet, ms = from_pandapower(net)
    res = po.estimate(pnet, ms, tol=1e-14)
    to_pandapower(net, res, pnet)
    for ours, ref, ends in ((net.res_line_est, ref_line, ("from", "to")),
                            (net.res_trafo_est, ref_trafo, ("hv", "lv"))):
        assert len(ref) and list(ours.index) == list(ref.index)
        cols = [c for c in ours.columns if c in ref.columns]
        assert {f"p_{ends[0]}_mw", f"q_{ends[1]}_mvar", "pl_mw", f"i_{ends[0]}_ka",
                f"vm_{ends[1]}_pu"} <= set(cols)
        # MW, MVAr, kA, p.u., degrees at two estimates 1e-8 p.u. apart (measured 2e-8)
        np.testing.assert_allclose(ours[cols].to_numpy(float), ref[cols].to_numpy(float),
                                   rtol=0, atol=1e-6)


def test_a_failed_estimate_writes_nan_tables():
    """A failed estimate (non-finite voltages) writes NaN rows, as its own `buses` and
    `branches` tables do; it is not an error (2ef6979's finite check in the public
    branch_table raised SolverError naming `V` here)."""
    import dataclasses

    net = solved(pn.case14)
    pnet, _ = from_pandapower(net)
    ms = po.synthesize(pnet, po.solve_power_flow(pnet).V, "scada", sigma=0.01, rng=0)
    bad = dataclasses.replace(po.estimate(pnet, ms), V=np.full(pnet.n_bus, np.nan + 0j))
    table = to_pandapower(net, bad, pnet)
    assert table.vm_pu.isna().all() and table.p_mw.isna().all()
    assert net.res_line_est.p_from_mw.isna().all() and net.res_trafo_est.p_hv_mw.isna().all()
