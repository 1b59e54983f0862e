"""Step formulations on a user's own model (case14, SCADA + PMUs, zero injections),
against references computed here with numpy / scipy, not with the package's twins."""

import numpy as np
import pytest

import formulations as F
import pmuse_opt
from pmuse_opt.solvers import Problem


@pytest.fixture(scope="module")
def zero_injection_state():
    """case14, SCADA + PMUs at 2, 6, 9, sigma 0.01, the zero injection of bus 7 (p and q,
    weight 1e10), at the flat start: ||eps|| ~ 1e9, almost all of it fitted by the step."""
    net = pmuse_opt.load_case("case14")
    V = pmuse_opt.solve_power_flow(net).V
    ms = pmuse_opt.synthesize(net, V, "scada", pmu=[2, 6, 9], sigma=0.01, rng=1,
                              zero_injection=True)
    model = pmuse_opt.build_model(net, ms)
    prob = Problem(model, 1.0 / ms.sigma, net.flat_state())
    assert prob.precise.sum() == 2
    return F.StepState.from_problem(prob, net.flat_state()[prob.free])


@pytest.mark.parametrize("solver", F.Tikhonov.solvers())
def test_tikhonov_step_with_zero_injection_rows_is_the_ridge_solution(zero_injection_state,
                                                                      solver):
    # the objective at the step is ~6e-12 of ||eps||^2: scaled by ||eps||^2 it was below
    # the solvers' tolerances and Clarabel / OSQP / SCS ended `optimal` 59 % / 135 % / 3 %
    # off the step (objective 1.34 / 2.8 / 1.001 times the minimum)
    s = zero_injection_state
    A, eps, mu = s.dense, s.eps, s.mu
    n = A.shape[1]
    y_ref = np.linalg.lstsq(np.vstack([A, np.sqrt(mu) * np.eye(n)]), np.r_[eps, np.zeros(n)],
                            rcond=None)[0]
    f_ref = float(np.linalg.norm(eps - A @ y_ref) ** 2 + mu * y_ref @ y_ref)
    res = F.Tikhonov.for_state(s).solve(s, solver)
    assert res.status == "optimal"
    # OSQP (ADMM, polished) ends 6e-11 or 1.8e-5 off by the last bits of the scaling: the
    # step's Hessian has a condition number ~1e9 here
    tol = 1e-4 if solver == "OSQP" else 1e-8
    assert np.linalg.norm(res.y - y_ref) / np.linalg.norm(y_ref) <= tol
    np.testing.assert_allclose(res.objective, f_ref, rtol=1e-8)


def test_reduced_posing_keeps_the_residual_the_fit_cannot_reach(zero_injection_state):
    # c_perp was sqrt(||eps||^2 - ||c||^2): with ||eps|| ~ 1e9 it cancelled to 39.2 where
    # the least-squares residual is 34.8 (and to 0 on case9)
    s = zero_injection_state
    r_ls = np.linalg.norm(s.eps - s.dense @ np.linalg.lstsq(s.dense, s.eps, rcond=None)[0])
    np.testing.assert_allclose(s.reduced("qr")[2], r_ls, rtol=1e-6)


def test_eq5_step_multiplier_is_twice_mu_times_its_residual(zero_injection_state):
    # the optimality condition of (5): (A^T A + lam I) y = A^T eps with
    # lam = 2 mu ||eps - A y||; the secular residual from ||eps||^2 - ||c||^2 put lam
    # 0.29 % off it
    from pmuse_opt.solvers import eq5_step_svd

    s = zero_injection_state
    y, lam = eq5_step_svd(s.dense, s.eps, s.mu)
    np.testing.assert_allclose(lam, 2 * s.mu * np.linalg.norm(s.eps - s.dense @ y), rtol=1e-8)


@pytest.mark.parametrize("solver", ["CLARABEL", "HIGHS"])
def test_lav_step_with_zero_injection_rows_reaches_the_lp_minimum(zero_injection_state,
                                                                   solver):
    # scipy's linprog of min 1^T (u + v) s.t. A y + u - v = eps, |y_j| <= r, u, v >= 0;
    # divided by max |eps_i| (1e9, a zero injection) the cvxpy LP ended `optimal`
    # 2.6e-3 (HiGHS) / 7.3e-4 (Clarabel) above it
    from scipy.optimize import linprog

    s = zero_injection_state
    A, eps, r = s.dense, s.eps, s.radius
    m, n = A.shape
    lp = linprog(np.r_[np.zeros(n), np.ones(2 * m)], A_eq=np.hstack([A, np.eye(m), -np.eye(m)]),
                 b_eq=eps, bounds=[(-r, r)] * n + [(0, None)] * (2 * m), method="highs")
    assert lp.status == 0
    res = F.LavStep.for_state(s).solve(s, solver)
    assert res.status == "optimal"
    assert np.max(np.abs(res.y)) <= r * (1 + 1e-9)
    np.testing.assert_allclose(np.abs(eps - A @ res.y).sum(), lp.fun, rtol=1e-7)
    np.testing.assert_allclose(res.objective, lp.fun, rtol=1e-7)


@pytest.mark.parametrize("field", ["A", "eps"])
def test_step_state_refuses_complex_data(zero_injection_state, field):
    # a complex eps was cast to its real part (a numpy warning) and a complex A accepted
    s = zero_injection_state
    A, eps = s.dense, s.eps
    kw = {"A": A + 1e-3j if field == "A" else A, "eps": eps + 1e-3j if field == "eps" else eps}
    with pytest.raises(F.FormulationError, match=f"`{field}` must hold real numbers"):
        F.StepState(kw["A"], kw["eps"], s.mu)


def test_crosscheck_refuses_a_formulation_named_twice():
    # it was solved twice per iterate, its summary counting 2 solves of a 1-iteration run
    net = pmuse_opt.load_case("case9")
    V = pmuse_opt.solve_power_flow(net).V
    ms = pmuse_opt.synthesize(net, V, "scada", pmu=[4], sigma=0.01, rng=0)
    model = pmuse_opt.build_model(net, ms)
    with pytest.raises(F.FormulationError, match="`names` lists a formulation twice"):
        F.crosscheck(model, net.flat_state(), weights=1 / ms.sigma, iterations=1,
                     names=("tikhonov", "tikhonov"))


def test_crosscheck_summary_does_not_count_an_uncompared_pair_as_inf():
    # case14 with zero injections at the flat start: huber_step finds no minimiser, every
    # huber-step row is twin-failed (no solve, nothing compared); the summary said inf,
    # what it says of a failed solve
    net = pmuse_opt.load_case("case14")
    V = pmuse_opt.solve_power_flow(net).V
    ms = pmuse_opt.synthesize(net, V, "scada", pmu=[2, 6, 9], sigma=0.01, rng=1,
                              zero_injection=True)
    model = pmuse_opt.build_model(net, ms)
    rep = F.crosscheck(model, net.flat_state(), weights=1 / ms.sigma, iterations=1,
                       solvers=("CLARABEL",), names=("huber-step", "tikhonov"))
    assert rep.statuses("huber-step", "CLARABEL") == {"twin-failed": 1}
    assert np.isnan(rep.max_rel("huber-step", "CLARABEL"))
    assert np.isnan(rep.max_abs("huber-step", "CLARABEL"))


def test_reduced_posing_by_cholesky_keeps_the_residual_the_fit_cannot_reach():
    # factor='cholesky' computes c_perp from its own factor (eps - A R^-1 c): the
    # least-squares residual of numpy's lstsq, on case14 with SCADA + PMUs at the flat start
    net = pmuse_opt.load_case("case14")
    V = pmuse_opt.solve_power_flow(net).V
    ms = pmuse_opt.synthesize(net, V, "scada", pmu=[2, 6, 9], sigma=0.01, rng=1)
    model = pmuse_opt.build_model(net, ms)
    prob = Problem(model, 1.0 / ms.sigma, net.flat_state())
    s = F.StepState.from_problem(prob, net.flat_state()[prob.free])
    r_ls = np.linalg.norm(s.eps - s.dense @ np.linalg.lstsq(s.dense, s.eps, rcond=None)[0])
    assert r_ls < 0.5 * s.eps_norm
    np.testing.assert_allclose(s.reduced("cholesky")[2], r_ls, rtol=1e-6)
