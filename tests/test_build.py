r"""Tests of pmuse_opt.build: Network + MeasurementSet -> QuadraticModel.

References
----------
* Direct complex evaluation written here from Ybus/Yf/Yt (not pmuse_opt.build's
  ``measurement_values``): ``S = V conj(Ybus V)``, ``S_f = V_f conj(Yf V)``,
  ``S_t = V_t conj(Yt V)``, ``I_f = Yf V``, ``I_t = Yt V``, ``|V|^2``.  Bar:
  1e-10 p.u. for every kind on case14 ... case300.
* pypower's ``runpf`` called directly: PF/QF/PT/QT columns (MW/baseMVA) and generator minus
  load per bus, to 1e-8 (the power-flow tolerance).
* Finite differences / the Kronecker formula for the Jacobian of built models.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import io

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

import pmuse_opt as po

CASES = ("case14", "case30", "case57", "case118", "case300")
# pypower.idx_brch: PF, QF, PT, QT columns of a solved branch table
PF, QF, PT, QT = 13, 14, 15, 16


@functools.lru_cache(maxsize=None)
def truth(name: str):
    net = po.load_case(name)
    return net, po.solve_power_flow(net).V


@functools.lru_cache(maxsize=None)
def runpf_direct(name: str):
    from pypower.ppoption import ppoption
    from pypower.runpf import runpf

    ppc = getattr(importlib.import_module(f"pypower.{name}"), name)()
    with contextlib.redirect_stdout(io.StringIO()):
        result, success = runpf(ppc, ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-10))
    assert success
    return result


def every_kind_records(net):
    """Every bus kind at every bus, every branch kind at both ends of every in-service branch."""
    recs = []
    for k in ("p_inj", "q_inj", "vm2", "v_re", "v_im"):
        recs += [{"kind": k, "bus": int(b), "value": 0.0, "sigma": 1.0} for b in net.bus_ids]
    rows = np.flatnonzero(net.branch[:, 10] > 0)
    for k in ("p_flow", "q_flow", "im2", "i_re", "i_im"):
        recs += [{"kind": k, "branch": int(r), "side": s, "value": 0.0, "sigma": 1.0}
                 for r in rows for s in ("from", "to")]
    return recs


def direct(net, V, ms):
    """Independent complex evaluation of every row of ``ms`` (vectorised)."""
    pos = {int(b): k for k, b in enumerate(net.bus_ids)}
    I = net.Ybus @ V
    S = V * np.conj(I)
    If, It = net.Yf @ V, net.Yt @ V
    f_pos = np.array([pos[int(b)] for b in net.branch[:, 0]])
    t_pos = np.array([pos[int(b)] for b in net.branch[:, 1]])
    Sf, St = V[f_pos] * np.conj(If), V[t_pos] * np.conj(It)
    bus_val = {"p_inj": S.real, "q_inj": S.imag, "vm2": np.abs(V) ** 2,
               "v_re": V.real, "v_im": V.imag}
    br_val = {("p_flow", "from"): Sf.real, ("p_flow", "to"): St.real,
              ("q_flow", "from"): Sf.imag, ("q_flow", "to"): St.imag,
              ("im2", "from"): np.abs(If) ** 2, ("im2", "to"): np.abs(It) ** 2,
              ("i_re", "from"): If.real, ("i_re", "to"): It.real,
              ("i_im", "from"): If.imag, ("i_im", "to"): It.imag}
    out = np.empty(len(ms))
    for i, k in enumerate(ms.kind):
        if k in bus_val:
            out[i] = bus_val[k][pos[int(ms.bus[i])]]
        else:
            out[i] = br_val[(k, ms.side[i])][int(ms.branch[i])]
    return out


@functools.lru_cache(maxsize=None)
def every_kind_model(name: str):
    net, V = truth(name)
    ms = po.MeasurementSet.from_records(every_kind_records(net), net=net)
    return net, V, ms, po.build_model(net, ms)


# ---------------------------------------------------------------------- the evaluation bar
@pytest.mark.parametrize("name", CASES)
def test_evaluate_every_kind_matches_direct_complex(name):
    """model.evaluate(z_pf) == direct complex values, every kind, to 1e-10 p.u.

    im2 (squared branch currents) reaches large values on case300 (|I|^2 up to 1.6e2 p.u.),
    so for it the bar is atol 1e-10 plus rtol 1e-12 of the value; see the next test for
    the rounding of the expanded form on case300's low-impedance branches.
    """
    net, V, ms, model = every_kind_model(name)
    L_in = int((net.branch[:, 10] > 0).sum())
    assert model.m == len(ms) == 5 * net.n_bus + 10 * L_in
    assert model.n == 2 * net.n_bus
    z = np.r_[V.real, V.imag, 1.0]
    h = model.evaluate(z)
    ref = direct(net, V, ms)
    for k in po.KINDS:
        sel = ms.kind == k
        assert sel.sum() > 0, k
        if k == "im2" and name == "case300":
            continue  # checked against its rounding bound below
        rtol = 1e-12 if k == "im2" else 0.0
        np.testing.assert_allclose(h[sel], ref[sel], rtol=rtol, atol=1e-10, err_msg=k)


@pytest.mark.parametrize("name", CASES)
def test_evaluate_im2_within_rounding_of_expanded_form(name):
    """im2 = z^T M z expands |I|^2 into products of size |Y_j|^2 |V|^2 that cancel.

    The rounding bound of that sum is ~ eps * c with c = (sum_j |Y_j| |V_j|)^2 (computed
    here from Yf/Yt).  On case300 branch 0 (x = 4.6e-4 p.u., |y_s| ~ 2e3) c ~ 2e7, so
    |I|^2 ~ 0.62 is only reproducible to ~4e-10 from any triplet form; measured 2.9e-10
    and 3.8e-10 for the two ends.  Bar: 1e-10 + 1e-12 |value| + 8 eps c.
    """
    net, V, ms, model = every_kind_model(name)
    sel = ms.kind == "im2"
    h = model.evaluate(np.r_[V.real, V.imag, 1.0])[sel]
    ref = direct(net, V, ms)[sel]
    absV = np.abs(V)
    c_from = (abs(net.Yf) @ absV) ** 2
    c_to = (abs(net.Yt) @ absV) ** 2
    c = np.where(ms.side[sel] == "from", c_from[ms.branch[sel]], c_to[ms.branch[sel]])
    bound = 1e-10 + 1e-12 * np.abs(ref) + 8 * np.finfo(float).eps * c
    assert np.all(np.abs(h - ref) <= bound)
    # and the bound is far tighter than any modelling error would be (|I|^2 >= 1e-2 mostly)
    assert bound.max() < 1e-7


@pytest.mark.parametrize("name", CASES)
def test_flows_and_injections_match_runpf(name):
    """Model flows vs runpf's own PF/QF/PT/QT (MW/baseMVA), injections vs gen - load, 1e-8."""
    net, V, ms, model = every_kind_model(name)
    h = model.evaluate(np.r_[V.real, V.imag, 1.0])
    res = runpf_direct(name)
    base = res["baseMVA"]
    for kind, side, col in (("p_flow", "from", PF), ("q_flow", "from", QF),
                            ("p_flow", "to", PT), ("q_flow", "to", QT)):
        sel = (ms.kind == kind) & (ms.side == side)
        np.testing.assert_allclose(h[sel], res["branch"][ms.branch[sel], col] / base,
                                   rtol=0, atol=1e-8, err_msg=f"{kind} {side}")
    gen = res["gen"][res["gen"][:, 7] > 0]
    pos = {int(b): k for k, b in enumerate(res["bus"][:, 0])}
    Sg = np.zeros(res["bus"].shape[0], dtype=complex)
    np.add.at(Sg, [pos[int(b)] for b in gen[:, 0]], gen[:, 1] + 1j * gen[:, 2])
    Snet = (Sg - (res["bus"][:, 2] + 1j * res["bus"][:, 3])) / base
    for kind, part in (("p_inj", np.real), ("q_inj", np.imag)):
        sel = ms.kind == kind
        rows = [pos[int(b)] for b in ms.bus[sel]]
        np.testing.assert_allclose(h[sel], part(Snet[rows]), rtol=0, atol=1e-8, err_msg=kind)


@pytest.mark.parametrize("name", ["case14", "case300"])
def test_synthesized_exact_data_have_zero_residual(name):
    """Full SCADA + PMU data with sigma 0: build_model reproduces synthesize's values."""
    net, V = truth(name)
    ms = po.synthesize(net, V, "scada", pmu=net.bus_ids[::7], sigma=0.0)
    model = po.build_model(net, ms)
    h = model.evaluate(np.r_[V.real, V.imag, 1.0])
    np.testing.assert_allclose(h, ms.value, rtol=1e-12, atol=1e-10)
    np.testing.assert_array_equal(model.b, ms.value)  # the target is the measured values
    assert model.labels == ms.labels()


def test_out_of_service_branch_measurement_is_an_error():
    ppc = importlib.import_module("pypower.case14").case14()
    ppc["branch"] = ppc["branch"].copy()
    ppc["branch"][3, 10] = 0
    net = po.load_case(ppc)
    V = po.solve_power_flow(net).V
    good = po.synthesize(net, V, "scada+pmu:2,4")
    assert 3 not in good.branch
    po.build_model(net, good)
    bad = po.MeasurementSet.concat([good, po.MeasurementSet.from_records(
        [{"kind": "p_flow", "branch": 3, "side": "from", "value": 0.1, "sigma": 0.01}])])
    with pytest.raises(po.MeasurementError,
                       match=rf"measurement {len(good)} \(p_flow\): branch 3 is out of service"):
        po.build_model(net, bad)
    with pytest.raises(po.MeasurementError, match=r"branch 3 is out of service"):
        po.MeasurementSet.from_records(bad.to_records(), net=net)


def test_build_model_checks_buses_and_type():
    net, _ = truth("case14")
    ms = po.MeasurementSet.from_records(
        [{"kind": "vm2", "bus": 1, "value": 1.0, "sigma": 0.01},
         {"kind": "v_re", "bus": 15, "value": 1.0, "sigma": 0.01}])
    with pytest.raises(po.MeasurementError, match=r"measurement 1 \(v_re\): field `bus` = 15"):
        po.build_model(net, ms)
    ms = po.MeasurementSet.from_records(
        [{"kind": "im2", "branch": 20, "side": "to", "value": 1.0, "sigma": 0.01}])
    with pytest.raises(po.MeasurementError, match=r"measurement 0 \(im2\): field `branch` = 20"):
        po.build_model(net, ms)
    with pytest.raises(po.MeasurementError, match="`measurements` must be a MeasurementSet"):
        po.build_model(net, [{"kind": "vm2", "bus": 1, "value": 1.0, "sigma": 0.01}])


def test_phasor_kinds_are_linear_and_scada_kinds_homogeneous():
    """PMU forms have no quadratic part; SCADA forms have no linear or constant part."""
    net, V, ms, model = every_kind_model("case30")
    rng = np.random.default_rng(5)
    y = rng.normal(size=model.n)
    q = model.evaluate(np.r_[y, 0.0])  # pure quadratic part
    h1, h2 = model.evaluate(np.r_[y, 1.0]), model.evaluate(np.r_[2 * y, 1.0])
    phasor = np.isin(ms.kind, ["v_re", "v_im", "i_re", "i_im"])
    np.testing.assert_array_equal(q[phasor], 0.0)
    np.testing.assert_allclose(h2[phasor], 2 * h1[phasor], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(q[~phasor], h1[~phasor], rtol=1e-12, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(theta=st.floats(-np.pi, np.pi))
def test_scada_is_rotation_invariant_pmu_is_not(theta):
    """Quadratic measurements are invariant under V -> e^{j theta} V."""
    net, V, ms, model = every_kind_model("case14")
    Vr = V * np.exp(1j * theta)
    h, hr = (model.evaluate(np.r_[W.real, W.imag, 1.0]) for W in (V, Vr))
    quad = ~np.isin(ms.kind, ["v_re", "v_im", "i_re", "i_im"])
    np.testing.assert_allclose(hr[quad], h[quad], rtol=1e-12, atol=1e-11)
    sel = ms.kind == "v_re"
    np.testing.assert_allclose(hr[sel], Vr.real, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("name", ["case14", "case30"])
def test_built_jacobian_kron_formula_and_finite_differences(name):
    """Built model: jacobian == 2 W Atil [I kron z][I;0] (W = diag(1/sigma)) == FD."""
    net, V = truth(name)
    ms = po.synthesize(net, V, "scada+pmu:" + ",".join(str(b) for b in net.bus_ids[::5]),
                       sigma=0.01, rng=2)
    model = po.build_model(net, ms)
    n, N1 = model.n, model.n + 1
    z = np.r_[V.real, V.imag, 1.0] + np.r_[np.random.default_rng(1).normal(0, 0.05, n), 0.0]
    w = 1.0 / ms.sigma
    K = model.kron_matrix()
    formula = 2 * sp.diags(w) @ K @ sp.kron(sp.eye(N1), sp.csr_matrix(z[:, None])) \
        @ sp.vstack([sp.eye(n), sp.csr_matrix((1, n))])
    J = model.jacobian(z).toarray()
    np.testing.assert_allclose(w[:, None] * J, formula.toarray(), rtol=1e-13, atol=1e-9)
    step = 1e-4
    fd = np.column_stack([(model.evaluate(z + step * e) - model.evaluate(z - step * e)) / (2 * step)
                          for e in np.eye(N1)[:n]])
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-7 * np.abs(fd).max())


def test_state_voltage_round_trip():
    _, V = truth("case57")
    v = po.voltage_to_state(V)
    np.testing.assert_array_equal(v, np.r_[V.real, V.imag])
    np.testing.assert_array_equal(po.state_to_voltage(v), V)
    np.testing.assert_array_equal(po.state_to_voltage(np.r_[v, 1.0]), V)


def test_kind_codes_of_strings_too_narrow_for_any_kind():
    """No kind is one or two characters long: such arrays code as -1 (not an error)."""
    from pmuse_opt.build import _kind_codes

    np.testing.assert_array_equal(_kind_codes(np.array(["x", "ab"])), [-1, -1])
    np.testing.assert_array_equal(_kind_codes(np.array(["vm2", "x"])), [2, -1])
