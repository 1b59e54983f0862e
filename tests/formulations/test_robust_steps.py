"""The robust step formulations ("lav-step", "huber-step") against their native twins.

Twins: the LAV LP by HiGHS (scipy.optimize.linprog) and the linearised Huber problem by a
finite Newton method; the cvxpy problems are solved by Clarabel / OSQP / SCS.
"""

from __future__ import annotations

import numpy as np
import pytest

import formulations as F
import pmuse_opt as po
from pmuse_opt.solvers._core import Problem
from pmuse_opt.solvers.huber import huber_objective

from ..conftest import PMU, case_truth


def _states(iterations=3, seed=0, gross=(7, 70)):
    """StepStates along a Gauss-Newton path on noisy case14 with two 30-sigma errors."""
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case14"], sigma=0.01, rng=seed)
    v = ms.value.copy()
    v[list(gross)] += 30 * ms.sigma[list(gross)]
    model = po.build_model(net, ms.replace(value=v))
    prob = Problem(model, 1.0 / ms.sigma, net.flat_state(), ())
    x = prob.z0[:-1].copy()
    out = []
    for _ in range(iterations):
        st = F.StepState.from_problem(prob, x)
        out.append(st)
        A = st.dense
        x = x + np.linalg.lstsq(A, st.eps, rcond=None)[0]
    return out


def test_registered_with_twins_and_dpp():
    for name in ("lav-step", "huber-step"):
        cls = F.get(name)
        assert cls.kind == "step" and cls.twin_name
        form = cls.for_state(_states(1)[0])
        for solver in form.solvers():
            assert form.problem(solver).is_dpp()


@pytest.mark.parametrize("solver", ["CLARABEL", "SCS"])
def test_lav_step_matches_highs(solver):
    form = None
    for st in _states():
        form = form or F.LavStep.for_state(st)
        twin = form.twin(st)
        res = form.solve(st, solver, accept_inaccurate=True)
        # the LP optimum can be a face, not a vertex (at the flat start: the y of the two
        # solvers differ by 5e-4 relative while their midpoint is optimal to 1e-12), so the
        # check is that each y is feasible and attains the other solver's optimal value
        tol = 1e-9 if solver == "CLARABEL" else 1e-6
        exact = float(np.sum(np.abs(st.eps - st.dense @ res.y)))
        assert exact == pytest.approx(twin.objective, rel=tol)
        assert res.objective == pytest.approx(twin.objective, rel=tol)
        assert np.max(np.abs(res.y)) <= st.radius * (1 + 1e-7)


@pytest.mark.parametrize("solver", ["CLARABEL", "OSQP", "SCS"])
def test_huber_step_matches_finite_newton(solver):
    form = None
    for st in _states():
        form = form or F.HuberStep.for_state(st)
        twin = form.twin(st)
        res = form.solve(st, solver, accept_inaccurate=True)
        assert res.objective == pytest.approx(twin.objective, rel=1e-6)
        ab, rel = F.deviation(res.y, twin.value)
        assert rel < (1e-6 if solver == "CLARABEL" else 1e-4)


def test_huber_step_twin_is_the_irls_fixed_point():
    # the minimiser of rho_c(eps - A y) is a fixed point of the IRLS weights
    st = _states(1)[0]
    y = F.HuberStep.for_state(st).twin(st).value
    r = st.eps - st.dense @ y
    w = np.minimum(1.0, 1.5 / np.abs(r))
    A = st.dense
    np.testing.assert_allclose(A.T @ (w * r), 0.0, atol=1e-8 * np.abs(A.T @ st.eps).max())


def test_shape_and_option_errors():
    st = _states(1)[0]
    with pytest.raises(F.FormulationError, match="shape"):
        F.LavStep(3, 5).solve(st)
    with pytest.raises(F.FormulationError, match="radius"):
        F.LavStep.for_state(st).solve(st, radius=-1.0)
    with pytest.raises(F.FormulationError, match="huber_c"):
        F.HuberStep(3, 5, huber_c=0.0)
    with pytest.raises(F.FormulationError, match="OSQP|cone|solver"):
        F.LavStep.for_state(st).solve(st, "NOPE")


def _flat_state(sigma, pmu, seed, zero_injection=False):
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=pmu, sigma=sigma, rng=seed,
                       zero_injection=zero_injection)
    fixed = [net.n_bus + net.slack_index] if zero_injection else ()
    prob = Problem(po.build_model(net, ms), 1.0 / ms.sigma, net.flat_state(), fixed)
    return F.StepState.from_problem(prob, prob.z0[:-1][prob.free])


@pytest.mark.parametrize("sigma, pmu, seed", [(1e-4, [1, 6, 9], 1), (1e-3, [2], 5),
                                              (0.01, [1, 6, 9], 1)])
def test_huber_twin_reaches_the_minimum_where_few_rows_are_inside(sigma, pmu, seed):
    """At the flat start with small sigmas most residuals are outside [-c, c]: the inlier
    Gram matrix is singular along the way.  The twin (finite Newton with an exact line
    search) must reach the minimum that Clarabel's QP and scipy's L-BFGS-B (started from
    the twin's point, the gradient test 1e-12) find; the earlier twin stopped at 65 906
    against 30 557 (first case) and 9 971 against 2 467 (second) without a word."""
    from scipy.optimize import minimize

    st = _flat_state(sigma, pmu, seed)
    form = F.HuberStep.for_state(st)
    twin = form.twin(st)
    A, eps = st.dense, st.eps

    def f(y):
        return huber_objective(eps - A @ y, 1.5)

    def grad(y):
        return -A.T @ np.clip(eps - A @ y, -1.5, 1.5)

    ref = minimize(f, twin.value, jac=grad, method="L-BFGS-B",
                   options=dict(maxiter=20000, ftol=1e-16, gtol=1e-12))
    clarabel = form.solve(st, "CLARABEL")
    assert twin.objective == pytest.approx(f(clarabel.y), rel=1e-9)
    assert twin.objective <= ref.fun * (1 + 1e-12)
    # first-order optimality: A^T psi(r) = 0 up to rounding of the start's gradient
    g0 = np.abs(grad(np.zeros_like(twin.value))).max()
    assert np.abs(grad(twin.value)).max() <= 1e-11 * g0


def test_huber_twin_refuses_a_point_it_cannot_show_optimal():
    """Zero-injection rows (sigma 1e-10 against 0.01) outside [-c, c] at the flat start:
    the finite Newton steps stall (Clarabel's minimum 178.17, the twin's point above
    2 800).  The twin raises instead of returning that point, and the cross-check reports
    the formulation as twin-failed with no deviation, not as a deviation of every solver."""
    st = _flat_state(0.01, None, 1, zero_injection=True)
    with pytest.raises(po.SolverError, match="no minimiser"):
        F.HuberStep.for_state(st).twin(st)
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1, zero_injection=True)
    rep = F.crosscheck(po.build_model(net, ms), net.flat_state(), weights=1.0 / ms.sigma,
                       iterations=1, names=("huber-step",), solvers=("CLARABEL",),
                       fixed=[net.n_bus + net.slack_index])
    (row,) = rep.rows
    assert row.status == "twin-failed" and np.isnan(row.rel_dev)
    assert "twin-failed" in rep.render()


def test_crosscheck_arguments_that_would_compare_nothing_are_refused():
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case14"], sigma=0.01, rng=0)
    model, x0, w = po.build_model(net, ms), net.flat_state(), 1.0 / ms.sigma
    # a string was split into one-letter names ("unknown formulation 't'")
    with pytest.raises(F.FormulationError, match=r"one name: pass \('tikhonov',\)"):
        F.crosscheck(model, x0, weights=w, iterations=1, names="tikhonov")
    # HiGHS takes LPs only: a QP named with it gave an empty report and no error
    with pytest.raises(F.FormulationError, match="no solver of \\['HIGHS'\\] accepts the QP"):
        F.crosscheck(model, x0, weights=w, iterations=1, names=("tikhonov",),
                     solvers=("HIGHS",))
    # the default set with HiGHS keeps the LP it can solve
    rep = F.crosscheck(model, x0, weights=w, iterations=1, solvers=("HIGHS",))
    assert {r.formulation for r in rep.rows} == {"lav-step"}


def test_crosscheck_step_norm_of_the_lp_is_the_norm_of_its_step():
    """``step_norm`` is ``||y_twin||`` (docs/sweeps.md: ``formulation_step_norm``); for the
    LP, compared by its optimal value, it was that value: 205 at the flat start of case14
    where the step has length 0.91 inside the box ``||y||_inf <= Delta = 0.39``."""
    from scipy.optimize import linprog
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case14"], sigma=0.0)
    model, x0, w = po.build_model(net, ms), net.flat_state(), 1.0 / ms.sigma
    rep = F.crosscheck(model, x0, weights=w, iterations=1, names=("lav-step",),
                       solvers=("HIGHS",))
    (row,) = rep.rows
    st = F.StepState.from_problem(Problem(model, w, x0, ()), x0)
    A, m, n, D = st.dense, st.shape[0], st.shape[1], st.radius
    lp = linprog(np.r_[np.zeros(n), np.ones(m)], A_ub=np.block([[-A, -np.eye(m)], [A, -np.eye(m)]]),
                 b_ub=np.r_[-st.eps, st.eps], bounds=[(-D, D)] * n + [(0, None)] * m,
                 method="highs-ipm")
    assert lp.status == 0 and row.step_norm <= np.sqrt(n) * D
    # the optimum may be a face: the interior-point and simplex steps differ by 4e-5 here
    np.testing.assert_allclose(row.step_norm, np.linalg.norm(lp.x[:n]), rtol=1e-2)


def test_a_setting_the_solver_does_not_take_is_a_formulation_error():
    st = _states(1)[0]
    with pytest.raises(F.FormulationError,
                       match="refused the settings .*unrecognized solver setting 'foo'"):
        F.HuberStep.for_state(st).solve(st, "CLARABEL", foo=1)


@pytest.mark.parametrize("make, match", [
    (lambda st: F.StepState(st.A, st.eps, "1"), "`mu`"),
    (lambda st: F.StepState(st.A, np.where(np.arange(st.eps.size) == 3, np.nan, st.eps),
                            st.mu), "`eps` must be finite; entry 3"),
    (lambda st: F.LavStep.for_state(st).solve(st, radius="1"), "`radius`"),
    (lambda st: F.HuberStep(st.shape[1], huber_c="a"), "`huber_c`"),
    (lambda st: F.Tikhonov("a"), "`n`"),
    # LavStep("18", 67) and LavStep(18.7, 67) were built (int() of them), m=nan a ValueError
    (lambda st: F.LavStep(str(st.shape[1]), st.shape[0]), "positive integers"),
    (lambda st: F.LavStep(st.shape[1] + 0.7, st.shape[0]), "positive integers"),
    (lambda st: F.HuberStep(st.shape[1], float("nan")), "positive integers"),
    (lambda st: F.get(["x"]), "unknown formulation"),
])
def test_non_numbers_get_the_formulations_error(make, match):
    st = _states(1)[0]
    with pytest.raises(F.FormulationError, match=match):
        make(st)


def test_huber_twin_at_a_converged_wls_estimate():
    """At the WLS estimate with every weighted residual inside [-c, c] (over-stated sigma),
    y = 0 is nearly the Huber minimiser: the gradient at y = 0 is itself at rounding level,
    so 1e-12 of it cannot be reached and the twin raised "no minimiser" (crosscheck:
    twin-failed) where one Newton step reaches the minimum Clarabel finds."""
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 6, 9], sigma=0.002, record_sigma=0.01,
                       rng=0)
    res = po.estimate(net, ms)
    prob = Problem(po.build_model(net, ms), 1.0 / ms.sigma, res.x, ())
    st = F.StepState.from_problem(prob, res.x[prob.free])
    assert np.abs(st.eps).max() < 1.5
    form = F.HuberStep.for_state(st)
    twin = form.twin(st)
    assert twin.objective == pytest.approx(form.solve(st, "CLARABEL").objective, rel=1e-6)
    # a minimiser at the start: y = 0 returned, not a SolverError
    rng = np.random.default_rng(0)
    A = rng.standard_normal((20, 4))
    Q = np.linalg.qr(A)[0]
    e = 0.3 * rng.standard_normal(20)
    from pmuse_opt.solvers.huber import huber_step
    y, _ = huber_step(A, e - Q @ (Q.T @ e), 1.5)
    assert np.abs(y).max() < 1e-12


def test_huber_twin_says_when_its_minimiser_is_not_unique():
    """Every row outside [-c, c] at the minimiser: the objective is flat on a face
    (c|10 - y1| + c|10 + y1| for |y1| < 8.5), the inlier Gram matrix singular, and the
    cross-check must compare optimal values (info["unique"] False)."""
    A = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    st = F.StepState(A, np.array([10.0, -10.0, 10.0, -10.0]), 1.0)
    tw = F.HuberStep(2, 4).twin(st)
    assert tw.info["unique"] is False
    assert tw.objective == pytest.approx(4 * (1.5 * 10 - 0.5 * 1.5 ** 2))
    st = F.StepState(A, np.array([1.0, 0.5, -1.0, 0.2]), 1.0)
    assert F.HuberStep(2, 4).twin(st).info["unique"] is True


def test_step_state_refuses_a_non_finite_matrix():
    import scipy.sparse as sp
    st = _states(1)[0]
    A = st.dense.copy()
    A[2, 1] = np.inf
    for a in (A, sp.csr_matrix(A)):
        with pytest.raises(F.FormulationError, match="`A` must be finite"):
            F.StepState(a, st.eps, st.mu)
