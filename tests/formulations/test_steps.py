"""Step formulations against their closed-form twins (random models) and the cross-check
harness (iterates, table, argument checks).  The accuracy goals on IEEE cases are in
``test_accuracy.py``."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import formulations as F
import pmuse_opt
from pmuse_opt.quadratic import QuadraticModel
from pmuse_opt.solvers import Problem, step_svd

M, N = 10, 4  # fixed sizes: one formulation instance is re-solved (DPP) for every example
_FORMS = {}


def _form(name, posing="reduced"):
    key = (name, posing)
    if key not in _FORMS:
        _FORMS[key] = F.get(name)(N, M, posing=posing)
    return _FORMS[key]


def _random_state(seed, scale):
    """The Algorithm I state of a random small quadratic model at a random point."""
    rng = np.random.default_rng(seed)
    forms = rng.standard_normal((M, N + 1, N + 1))
    model = QuadraticModel.from_dense(forms, target=rng.standard_normal(M))
    x = rng.standard_normal(N)
    prob = Problem(model, np.full(M, scale), x)
    return F.StepState.from_problem(prob, x)


common = settings(max_examples=15, deadline=None,
                  suppress_health_check=[HealthCheck.too_slow])


@common
@given(seed=st.integers(0, 10**6), scale=st.sampled_from([1.0, 10.0, 100.0]),
       posing=st.sampled_from(["reduced", "direct"]))
def test_tikhonov_equals_step8(seed, scale, posing):
    s = _random_state(seed, scale)
    form = _form("tikhonov", posing)
    tw = form.twin(s)
    for solver in ("CLARABEL", "OSQP"):
        res = form.solve(s, solver)
        assert res.status == "optimal"
        assert F.deviation(res, tw)[1] <= 1e-8
        np.testing.assert_allclose(res.objective, tw.objective, rtol=1e-8)


@common
@given(seed=st.integers(0, 10**6), scale=st.sampled_from([1.0, 10.0, 100.0]))
def test_trust_region_with_radius_of_step8_equals_step8(seed, scale):
    s = _random_state(seed, scale)
    form = _form("trust-region")
    tw = form.twin(s)
    np.testing.assert_allclose(s.radius, np.linalg.norm(tw.value), rtol=1e-10)  # (6) is ||y_(8)||
    for solver in ("CLARABEL", "SCS"):
        res = form.solve(s, solver)           # raises unless the status is optimal
        assert F.deviation(res, tw)[1] <= 1e-8
        np.testing.assert_allclose(res.objective, tw.objective, rtol=1e-8)


@common
@given(seed=st.integers(0, 10**6), scale=st.sampled_from([1.0, 10.0, 100.0]))
def test_eq5_literal_equals_secular_step(seed, scale):
    s = _random_state(seed, scale)
    form = _form("eq5-literal")
    tw = form.twin(s)
    for solver in ("CLARABEL", "SCS"):
        res = form.solve(s, solver)
        assert F.deviation(res, tw)[1] <= 1e-7
        np.testing.assert_allclose(res.objective, tw.objective, rtol=1e-10)


def test_eq5_literal_is_a_different_step_than_step8():
    """The printed (5) is not (8) (``tests/solvers/test_paper.py`` shows their different
    descent behaviour): the cross-check can tell them apart."""
    s = _random_state(1, 100.0)
    y8 = step_svd(s.A, s.eps, s.mu)[0]
    res = _form("eq5-literal").solve(s, "SCS")
    assert F.deviation(res.y, y8)[1] > 1e-2


def test_trust_region_with_a_smaller_radius_is_not_step8():
    s = _random_state(2, 10.0)
    y8 = step_svd(s.A, s.eps, s.mu)[0]
    res = _form("trust-region").solve(s, "SCS", radius=0.5 * np.linalg.norm(y8))
    np.testing.assert_allclose(np.linalg.norm(res.y), 0.5 * np.linalg.norm(y8), rtol=1e-6)
    assert F.deviation(res.y, y8)[1] > 0.1


@pytest.mark.parametrize("name", ["trust-region", "tikhonov"])
def test_reduced_posing_of_a_matrix_with_fewer_rows_than_unknowns(name):
    """m < n (fewer measurements than unknowns: the damped step is still defined).  The
    reduced posing set the n x n parameter to the m x n factor R: cvxpy's ValueError."""
    rng = np.random.default_rng(3)
    A, eps, mu = 50.0 * rng.standard_normal((6, 10)), 10.0 * rng.standard_normal(6), 30.0
    s = F.StepState(A, eps, mu)
    # step (8) by a dense least squares: min ||(eps; 0) - (A; sqrt(mu) I) y||
    y8 = np.linalg.lstsq(np.vstack([A, np.sqrt(mu) * np.eye(10)]), np.r_[eps, np.zeros(10)],
                         rcond=None)[0]
    res = F.get(name).for_state(s).solve(s, "CLARABEL")
    assert res.status == "optimal"
    assert F.deviation(res.y, y8)[1] <= 1e-8


def _case(name, pmu):
    net = pmuse_opt.load_case(name)
    ms = pmuse_opt.synthesize(net, pmuse_opt.solve_power_flow(net).V, "scada", pmu=list(pmu))
    return net, ms, pmuse_opt.build_model(net, ms)


def test_crosscheck_compares_at_the_iterates_of_algorithm_1():
    """The twin's step norms are Algorithm I's steps, as ``pmuse_opt.solve`` records them."""
    net, ms, model = _case("case14", (1,))
    rep = F.crosscheck(model, net.flat_state(), weights=1 / ms.sigma, iterations=3,
                       solvers=("CLARABEL",), names=["tikhonov"])
    ref = pmuse_opt.solve(model, net.flat_state(), weights=1 / ms.sigma, method="paper",
                          step="svd", max_iter=3)
    np.testing.assert_allclose([r.step_norm for r in rep.rows], ref.history.step[1:],
                               rtol=1e-10)
    assert [r.iteration for r in rep.rows] == [0, 1, 2]


def test_crosscheck_with_fixed_coordinates():
    net, ms, model = _case("case14", (1,))
    fixed = [model.n // 2]                  # the v_im of the first bus
    rep = F.crosscheck(model, net.flat_state(), weights=1 / ms.sigma, iterations=2,
                       solvers=("CLARABEL",), names=["tikhonov"], fixed=fixed)
    ref = pmuse_opt.solve(model, net.flat_state(), weights=1 / ms.sigma, method="paper",
                          step="svd", max_iter=2, fixed=fixed)
    np.testing.assert_allclose([r.step_norm for r in rep.rows], ref.history.step[1:],
                               rtol=1e-10)
    assert max(r.rel_dev for r in rep.rows) <= 1e-8


def test_crosscheck_case_table():
    rep = F.crosscheck_case("case14", (1,), iterations=2, solvers=("CLARABEL", "OSQP"),
                            names=["trust-region", "tikhonov", "eq5-literal"])
    assert isinstance(rep, F.CrosscheckReport)
    assert rep.pairs() == [("trust-region", "CLARABEL"), ("tikhonov", "CLARABEL"),
                           ("tikhonov", "OSQP"), ("eq5-literal", "CLARABEL")]
    assert len(rep.rows) == 2 * 4
    text = rep.render()
    assert text.startswith("crosscheck case14: SCADA + PMU [1]")
    assert "tikhonov      OSQP" in text and "max rel dev" in text
    assert len(rep.render(per_iteration=True).splitlines()) > len(text.splitlines()) + 8


@pytest.mark.parametrize("kw, match", [
    (dict(case=14), "`case`"),
    (dict(case="case14", pmu=3), "`pmu`"),
    (dict(case="case14", pmu=(1.5,)), "`pmu`"),
    (dict(case="case14", iterations=0), "`iterations`"),
    (dict(case="case14", iterations=2.5), "`iterations`"),
    (dict(case="case14", solvers="CLARABEL"), "`solvers`"),
    (dict(case="case14", solvers=("MOSEK",)), "`solvers`"),
    (dict(case="case14", sigma=-0.1), "`sigma`"),
    (dict(case="case14", sigma=float("nan")), "`sigma`"),
])
def test_crosscheck_case_rejects_bad_arguments(kw, match):
    with pytest.raises(F.FormulationError, match=match):
        F.crosscheck_case(**kw)


def test_crosscheck_rejects_bad_arguments():
    net, ms, model = _case("case9", (1,))
    with pytest.raises(F.FormulationError, match="step formulations"):
        F.crosscheck(model, net.flat_state(), weights=1 / ms.sigma, iterations=1,
                     names=["shor-sdp"])
    with pytest.raises(F.FormulationError, match="iterations"):
        F.crosscheck(model, net.flat_state(), weights=1 / ms.sigma, iterations=0)
