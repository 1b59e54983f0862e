"""Property: a random edit of a case table is refused, or the estimate from exact data is
the power-flow state.

Reference: pypower's Newton power flow (``solve_power_flow``) of the edited case gives the
true state; measurements synthesised from it without noise must give back that state to
1e-8 p.u. (``max |V - V_pf|``).  An edit may instead be refused by ``load_case`` with a
:class:`~pmuse_opt.CaseError`, or leave a case whose power flow does not converge
(:class:`~pmuse_opt.PowerFlowError`); nothing else is acceptable: no other exception,
no inaccurate estimate.
"""

from __future__ import annotations

import importlib

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import pmuse_opt as po

PMU = {"case9": (1, 5), "case14": (1, 6, 9), "case30": (1, 10, 12, 27)}

STATUS = [0.0, 1.0, -1.0, 0.5, 2.0, np.nan]
TAP = [0.0, 1.05, 0.95, -1.0, np.nan, np.inf, 1e-3]
IMPEDANCE = [1e-12, 1e-8, 1e-4, 0.0, -0.02, 0.05, 0.3, np.nan]
SHIFT = [0.0, 10.0, -30.0, np.nan, np.inf]
CHARGING = [0.0, 0.1, -0.05, np.nan]
BUS_ID = [0, -1, 2.5, "duplicate", 10_000]
BUS_TYPE = [0, 1, 2, 4, 5, np.nan]
BUS_VALUE = [0.0, 0.3, -0.2, np.nan, np.inf]  # Pd/Qd (x baseMVA), Gs/Bs, Vm, Va


def _case(name: str) -> dict:
    ppc = getattr(importlib.import_module(f"pypower.{name}"), name)()
    for table in ("bus", "gen", "branch"):
        ppc[table] = np.array(ppc[table], dtype=float)
    ppc["name"] = f"{name}_edited"
    return ppc


@st.composite
def edit(draw, ppc):
    """One edit of ``ppc`` (in place); returns its description."""
    n_br, n_bus = ppc["branch"].shape[0], ppc["bus"].shape[0]
    kind = draw(st.sampled_from(["status", "tap", "r", "x", "rx", "shift", "b", "bus_id",
                                 "bus_type", "bus_value", "gen_status", "end_bus"]))
    k = draw(st.integers(0, n_br - 1))
    i = draw(st.integers(0, n_bus - 1))
    br, bus = ppc["branch"], ppc["bus"]
    if kind == "status":
        br[k, 10] = v = draw(st.sampled_from(STATUS))
    elif kind == "tap":
        br[k, 8] = v = draw(st.sampled_from(TAP))
    elif kind in ("r", "x"):
        br[k, 2 if kind == "r" else 3] = v = draw(st.sampled_from(IMPEDANCE))
    elif kind == "rx":
        br[k, 2] = br[k, 3] = v = draw(st.sampled_from(IMPEDANCE))
    elif kind == "shift":
        br[k, 9] = v = draw(st.sampled_from(SHIFT))
    elif kind == "b":
        br[k, 4] = v = draw(st.sampled_from(CHARGING))
    elif kind == "bus_id":
        v = draw(st.sampled_from(BUS_ID))
        old = bus[i, 0]
        new = bus[(i + 1) % n_bus, 0] if v == "duplicate" else v
        bus[i, 0] = new
        for table, cols in (("branch", (0, 1)), ("gen", (0,))):
            for c in cols:
                ppc[table][ppc[table][:, c] == old, c] = new
    elif kind == "bus_type":
        bus[i, 1] = v = draw(st.sampled_from(BUS_TYPE))
    elif kind == "bus_value":
        col = draw(st.sampled_from([2, 3, 4, 5, 7, 8]))
        v = draw(st.sampled_from(BUS_VALUE))
        bus[i, col] = v * ppc["baseMVA"] if col in (2, 3, 4, 5) else v
        kind = f"bus column {col}"
    elif kind == "gen_status":
        g = draw(st.integers(0, ppc["gen"].shape[0] - 1))
        ppc["gen"][g, 7] = v = draw(st.sampled_from(STATUS))
        k = g
    else:  # end_bus: a branch end moved to another (or a missing) bus
        v = draw(st.sampled_from([float(bus[i, 0]), 999.0]))
        br[k, draw(st.sampled_from([0, 1]))] = v
    return f"{kind}[{k if kind != 'bus_type' else i}] = {v!r}"


@settings(max_examples=30)
@given(data=st.data())
def test_case_edit_is_refused_or_estimated_exactly(data):
    name = data.draw(st.sampled_from(sorted(PMU)), label="case")
    ppc = _case(name)
    edits = [data.draw(edit(ppc), label="edit") for _ in range(data.draw(st.integers(1, 2)))]
    try:
        net = po.load_case(ppc)
    except po.CaseError:
        return
    try:
        pf = po.solve_power_flow(net)
    except po.PowerFlowError:
        return
    pmu = [b for b in PMU[name] if b in net.bus_index]
    ms = po.synthesize(net, pf.V, "scada", pmu=pmu, sigma=0.0)
    res = po.estimate(net, ms)
    err = float(np.abs(res.V - pf.V).max())
    assert err <= 1e-8, (name, edits, err, res.success)


def test_unedited_cases_estimate_exactly():
    """The property's baseline: each unedited case loads and its estimate is exact."""
    for name in PMU:
        net = po.load_case(_case(name))
        pf = po.solve_power_flow(net)
        ms = po.synthesize(net, pf.V, "scada", pmu=list(PMU[name]), sigma=0.0)
        np.testing.assert_allclose(po.estimate(net, ms).V, pf.V, rtol=0, atol=1e-8)
