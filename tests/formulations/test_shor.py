"""Shor SDP: tight on noise-free data, a valid lower bound on noisy data."""

import numpy as np
import pytest

import formulations as F
import pmuse_opt
from examples import sdp_certificate


def _setup(case, pmu, sigma):
    net = pmuse_opt.load_case(case)
    V = pmuse_opt.solve_power_flow(net).V
    ms = pmuse_opt.synthesize(net, V, "scada", pmu=pmu, sigma=sigma, rng=1)
    return net, V, pmuse_opt.build_model(net, ms), 1.0 / ms.sigma


@pytest.mark.parametrize("case,pmu,solver", [("case9", [1], "CLARABEL"),
                                             ("case14", [1], "CLARABEL"),
                                             ("case30", [1, 10, 12, 27], "SCS")])
def test_noise_free_relaxation_is_tight(case, pmu, solver):
    net, V, model, w = _setup(case, pmu, 0.0)
    form = F.ShorSDP(model)
    assert form.problem(solver).is_dpp()
    res = form.solve(F.SDPState(model, w), solver, accept_inaccurate=True)
    assert res.rank == 1
    truth = np.concatenate([V.real, V.imag])
    assert np.max(np.abs(res.x - truth)) <= 1e-5
    assert res.bound <= 1e-4


def test_noisy_bound_is_below_local_optimum_and_resolve_is_dpp():
    net, V, model, w = _setup("case9", [1], 0.01)
    form = F.ShorSDP(model)
    state = F.SDPState(model, w, net.flat_state())
    res = form.solve(state, "CLARABEL")
    local = form.twin(state)
    assert local.info["result"].success
    np.testing.assert_allclose(local.objective, local.info["result"].cost**2, rtol=1e-12)
    assert res.bound <= local.objective * (1 + 1e-6)
    assert res.objective_at_x >= local.objective * (1 - 1e-6)   # the rounded point is feasible
    # new targets are a parameter update, not a new problem
    ms2 = pmuse_opt.synthesize(net, V, "scada", pmu=[1], sigma=0.01, rng=2)
    res2 = form.solve(F.SDPState(model.with_target(ms2.value), w), "CLARABEL")
    assert len(form._problems) == 1 and res2.bound != res.bound


def test_sdp_state_is_checked():
    _, _, model, w = _setup("case9", [1], 0.0)
    _, _, other, w2 = _setup("case14", [1], 0.0)
    with pytest.raises(F.FormulationError, match="forms"):
        F.ShorSDP(model).solve(F.SDPState(other, w2))


def test_example_sdp_certificate():
    r = sdp_certificate.run("case9", pmu=(1,), sigma=0.01, seed=0)
    assert r["gap"] >= -1e-6 * r["local"]
    assert r["bound"] > 0 and r["local"] > r["bound"]
    np.testing.assert_allclose(r["rel_gap"], r["gap"] / r["local"])


def test_example_sdp_certificate_dense_and_chordal_agree():
    rd = sdp_certificate.run("case9", pmu=(1,), sigma=0.01, seed=0, sparsity="dense")
    rc = sdp_certificate.run("case9", pmu=(1,), sigma=0.01, seed=0, sparsity="chordal")
    np.testing.assert_allclose(rc["bound"], rd["bound"], rtol=1e-5)
    assert rd["blocks"] == 1 and rc["blocks"] > 1
    assert rc["rank"] > 1 and 0 < rc["rank_ratio"] < 0.1


def test_resolve_refuses_a_model_with_the_same_sizes_but_other_forms():
    # PMU at bus 1 or at bus 3 of case14: the same n, m and nnz, other forms.  Re-solving
    # the problem built for one with the other's model paired the built forms with the
    # new targets: a "bound" of 2378 above the WLS minimum 116 with status optimal.
    net = pmuse_opt.load_case("case14")
    V = pmuse_opt.solve_power_flow(net).V
    ms1, ms3 = (pmuse_opt.synthesize(net, V, "scada", pmu=[b], sigma=0.01, rng=3)
                for b in (1, 3))
    m1, m3 = pmuse_opt.build_model(net, ms1), pmuse_opt.build_model(net, ms3)
    assert (m1.n, m1.m, m1.nnz) == (m3.n, m3.m, m3.nnz)
    state = F.SDPState(m3, 1.0 / ms3.sigma)
    for form in (F.ShorSDP(m1, sparsity="chordal"), F.SOCPRelaxation(m1),
                 F.PenalizedSDP(m1)):
        with pytest.raises(F.FormulationError, match="other forms"):
            form.solve(state)
    # a copy with new targets is the documented way and still accepted
    form = F.ShorSDP(m1, sparsity="chordal")
    res = form.solve(F.SDPState(m1.with_target(m1.b * 1.001), 1.0 / ms1.sigma))
    assert res.status == "optimal"


def test_resolve_refuses_a_model_with_other_values_on_the_same_pattern():
    # the same triplet pattern (rows, ia, ib) with other values, e.g. other line parameters
    import dataclasses
    net = pmuse_opt.load_case("case14")
    V = pmuse_opt.solve_power_flow(net).V
    ms = pmuse_opt.synthesize(net, V, "scada", pmu=[1], sigma=0.01, rng=3)
    m1 = pmuse_opt.build_model(net, ms)
    m2 = dataclasses.replace(m1, vals=m1.vals * 1.01)
    with pytest.raises(F.FormulationError, match="other forms"):
        F.ShorSDP(m1, sparsity="chordal").solve(F.SDPState(m2, 1.0 / ms.sigma))
