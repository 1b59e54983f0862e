"""Robust criteria: LAV (successive LPs) and Huber (IRLS), called on a Problem directly.

References: an LP / QP solved by cvxpy (Clarabel) on linear (PMU-only) models, where
both criteria are convex; scipy.optimize.least_squares with ``loss="huber"`` (its loss is
``2 h_c``) on the nonlinear SCADA model; the same LAV run with every LP rebuilt cold by
scipy.optimize.linprog; the power-flow truth and the Cramér–Rao metric (the gain matrix at
the truth) for the accuracy goals.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from scipy.optimize import least_squares

import pmuse_opt as po
from pmuse_opt.errors import SolverError
from pmuse_opt.solvers import Problem
from pmuse_opt.solvers.huber import huber_objective, huber_weights, solve_huber
from pmuse_opt.solvers.lav import LavStepLP, lav_step, solve_lav

from ..conftest import PMU, case_truth

OPTS = dict(tol=0.0, xtol=1e-10, max_iter=100)


def _problem(name, *, plan="scada", pmu=None, seed=0, gross=(), size=50.0):
    net, pf = case_truth(name)
    ms = po.synthesize(net, pf.V, plan, pmu=pmu, sigma=0.01, rng=seed)
    if len(gross):
        v = ms.value.copy()
        v[list(gross)] += size * ms.sigma[list(gross)]
        ms = ms.replace(value=v)
    model = po.build_model(net, ms)
    return net, pf, ms, model, Problem(model, 1.0 / ms.sigma, net.flat_state(), ())


def _err(net, pf, x):
    return float(np.linalg.norm(x[:net.n_bus] + 1j * x[net.n_bus:] - pf.V))


def _linear_reference(model, w, kind):
    """The convex problem on a linear model h = H x (+ 0): cvxpy, Clarabel."""
    n = model.n
    H = model.jacobian(np.append(np.zeros(n), 1.0))  # h = l^T x: the Jacobian is l
    x = cp.Variable(n)
    r = cp.multiply(w, model.b - H @ x)
    obj = cp.norm1(r) if kind == "lav" else cp.sum(cp.huber(r, 1.5)) / 2
    cp.Problem(cp.Minimize(obj)).solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                                       tol_feas=1e-12)
    return x.value


@pytest.mark.parametrize("kind", ["lav", "huber"])
def test_linear_model_matches_cvxpy(kind):
    # PMU-only with a PMU at every bus: every measurement is linear in the state
    net, pf = case_truth("case14")
    _, _, ms, model, prob = _problem("case14", plan=list(net.bus_ids), seed=1, gross=(3, 17))
    res = (solve_lav if kind == "lav" else solve_huber)(prob, **OPTS)
    assert res.success
    ref = _linear_reference(model, 1.0 / ms.sigma, kind)
    np.testing.assert_allclose(res.x, ref, atol=1e-7)


def test_huber_matches_scipy_least_squares_huber_loss():
    net, pf, ms, model, prob = _problem("case30", pmu=PMU["case30"], seed=2, gross=(10, 100))
    res = solve_huber(prob, **OPTS)
    w = 1.0 / ms.sigma

    def fun(x):
        return w * (model.b - model.evaluate(np.append(x, 1.0)))

    def jac(x):
        return -(model.jacobian(np.append(x, 1.0)).multiply(w[:, None])).toarray()

    ref = least_squares(fun, net.flat_state(), jac=jac, loss="huber", f_scale=1.5,
                        xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=500)
    np.testing.assert_allclose(res.x, ref.x, atol=1e-8)
    assert {10, 100} <= set(res.info["rejected"].tolist())


def test_lav_is_stationary_for_an_independent_lp():
    # at the LAV estimate the linearised LP (no trust region) has the zero step: cvxpy
    net, pf, ms, model, prob = _problem("case30", pmu=PMU["case30"], seed=3, gross=(20, 200))
    res = solve_lav(prob, **OPTS)
    assert res.success and res.status in (2, 3)
    A = prob.jacobian(res.x)
    eps = prob.residual(res.x)
    y = cp.Variable(A.shape[1])
    cp.Problem(cp.Minimize(cp.norm1(eps - A @ y)), [cp.norm_inf(y) <= 1.0]).solve(
        solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    np.testing.assert_allclose(np.sum(np.abs(eps - A @ y.value)), np.sum(np.abs(eps)),
                               rtol=1e-7)
    # a vertex: at least n residuals (of 296) are zero
    assert np.sum(np.abs(eps) < 1e-7) >= A.shape[1]
    assert {20, 200} <= set(res.info["rejected"].tolist())


def test_lav_step_matches_cvxpy():
    net, pf, ms, model, prob = _problem("case30", pmu=PMU["case30"], seed=4)
    x = prob.z0[:-1]
    A, eps = prob.jacobian(x), prob.residual(x)
    y, val = lav_step(A, eps, 0.05)
    yv = cp.Variable(A.shape[1])
    p = cp.Problem(cp.Minimize(cp.norm1(eps - A @ yv)), [cp.norm_inf(yv) <= 0.05])
    p.solve(solver="CLARABEL")
    assert val == pytest.approx(p.value, rel=1e-6)


@pytest.mark.parametrize("name", ["case30", "case118"])
def test_two_50_sigma_errors_within_3x_of_clean_wls(name):
    rng = np.random.default_rng(5)
    net, pf, ms, model, _ = _problem(name, pmu=PMU[name], seed=6)
    gross = tuple(rng.choice(len(ms), 2, replace=False).tolist())
    clean = _err(net, pf, po.estimate(net, ms).x)
    _, _, bad, _, prob_l = _problem(name, pmu=PMU[name], seed=6, gross=gross)
    _, _, _, _, prob_h = _problem(name, pmu=PMU[name], seed=6, gross=gross)
    lav, hub = solve_lav(prob_l, **OPTS), solve_huber(prob_h, **OPTS)
    assert lav.success and hub.success
    assert _err(net, pf, lav.x) <= 3 * clean
    assert _err(net, pf, hub.x) <= 3 * clean
    assert set(gross) <= set(lav.info["rejected"].tolist())
    assert set(gross) <= set(hub.info["rejected"].tolist())


def test_efficiency_on_clean_data_case30():
    # Goal: LAV and Huber within 1.3x of the WLS error on clean data, through the public
    # route (estimate(criterion=...), started from the WLS estimate), over 30 seeds.
    # Measured in the information metric d^T G d (d = x - x_true, G the gain matrix at the
    # truth; E = n for WLS, the Cramer-Rao bound), a mean over all n directions that is
    # stable to a few per cent (LAV: 1.225, bootstrap 95 % interval [1.20, 1.25] over 50
    # seeds); LAV's asymptotic efficiency 2/pi gives sqrt(pi/2) = 1.25 there.
    # ||V - V_true|| is not used for LAV: 87 % of its square lies along one direction (the
    # common rotation, fixed by 4 PMUs), so its ratio is that of two scalar estimates and
    # wanders: bootstrap 95 % interval over 50 seeds [1.04, 1.30] on case30 and
    # [1.14, 1.46] on case118 (benchmarks/bad_data.py --sections robust).
    net, pf = case_truth("case30")
    x_true = np.concatenate([pf.V.real, pf.V.imag])
    G = None
    info = {"wls": [], "lav": [], "huber": []}
    sq = {"wls": [], "lav": [], "huber": []}
    for seed in range(30):
        ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case30"], sigma=0.01, rng=100 + seed)
        if G is None:
            A = po.build_model(net, ms).jacobian(np.append(x_true, 1.0)).toarray() \
                / ms.sigma[:, None]
            G = A.T @ A
        for crit in info:
            d = po.estimate(net, ms, criterion=crit).x - x_true
            info[crit].append(d @ G @ d)
            sq[crit].append(d @ d)
    mean = {k: float(np.mean(v)) for k, v in info.items()}
    # WLS attains the bound: mean d'Gd = n = 60 within its sampling error (sd ~ sqrt(2 n / 30))
    assert abs(mean["wls"] - G.shape[0]) < 4 * np.sqrt(2 * G.shape[0] / 30)
    assert np.sqrt(mean["lav"] / mean["wls"]) <= 1.3
    assert np.sqrt(mean["lav"] / mean["wls"]) >= 1.1   # LAV does lose efficiency
    assert np.sqrt(mean["huber"] / mean["wls"]) <= 1.05  # Huber c = 1.5: 0.95 efficiency
    assert np.sqrt(np.mean(sq["huber"]) / np.mean(sq["wls"])) <= 1.3
    # characterisation, not the goal: LAV in ||V - V_true|| is 1.24 on these 30 seeds; the
    # benchmark's 95 % intervals reach 1.46
    assert np.sqrt(np.mean(sq["lav"]) / np.mean(sq["wls"])) <= 1.6


def test_interacting_errors_robust_fits_within_3x_of_clean():
    # Two conforming errors on one branch: +20 sigma on p_flow (from), -20 sigma on p_flow
    # (to) -- together they look like a change of that flow.  Goal: LAV and Huber within 3x
    # of the clean WLS error.  What LNR removes is characterised in tests/test_baddata.py.
    net, pf = case_truth("case30")
    for seed, br in ((0, 14), (1, 33), (2, 3)):
        ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case30"], sigma=0.01, rng=700 + seed)
        fr, to = (int(np.flatnonzero((ms.kind == "p_flow") & (ms.branch == br)
                                     & (ms.side == side))[0]) for side in ("from", "to"))
        v = ms.value.copy()
        v[fr] += 20 * ms.sigma[fr]
        v[to] -= 20 * ms.sigma[to]
        bad = ms.replace(value=v)
        clean = _err(net, pf, po.estimate(net, ms).x)
        for crit in ("lav", "huber"):
            res = po.estimate(net, bad, criterion=crit)
            assert res.success
            assert _err(net, pf, res.x) <= 3 * clean, (crit, br)
            assert {fr, to} <= set(res.info["rejected"].tolist()), (crit, br)


def test_warm_started_lav_equals_the_cold_linprog_run():
    # the same trust-region iteration with every LP rebuilt cold by scipy's linprog (the
    # primal inequality form, another HiGHS build) against the warm-started dual form:
    # the same iterates, far fewer simplex pivots
    net, pf, ms, model, _ = _problem("case30", pmu=PMU["case30"], seed=12, gross=(30,))
    runs = {lp: solve_lav(Problem(model, 1.0 / ms.sigma, net.flat_state(), ()), **OPTS, lp=lp)
            for lp in ("highspy", "linprog")}
    hs, lin = runs["highspy"], runs["linprog"]
    # two LP codes: a stopping test decided a rounding apart may take one more step
    assert hs.success and lin.success and abs(hs.nit - lin.nit) <= 1
    np.testing.assert_allclose(hs.x, lin.x, atol=1e-9)
    assert hs.info["objective"] == pytest.approx(lin.info["objective"], rel=1e-12)
    assert hs.info["simplex_iterations"] < lin.info["simplex_iterations"] / 2
    # the first LP by the interior-point method (no basis yet), every later one warm
    assert hs.info["ipm_solves"] == 1 and lin.info["ipm_solves"] == 0


def test_lav_step_lp_re_solves_like_a_fresh_one():
    # one LavStepLP through a sequence of points and radii (warm basis, bounds changed in
    # place) gives the optimal value of a fresh LP at each: cvxpy / Clarabel
    net, pf, ms, model, prob = _problem("case14", pmu=PMU["case14"], seed=13, gross=(4,))
    lp = LavStepLP(model.m, prob.n_free)
    x = prob.z0[:-1].copy()
    for radius in (0.2, 0.05, 0.01):
        A, eps = prob.jacobian(x), prob.residual(x)
        lp.linearise(A, eps)
        for r in (radius, radius / 4):
            y, val = lp.step(r)
            yv = cp.Variable(A.shape[1])
            ref = cp.Problem(cp.Minimize(cp.norm1(eps - A @ yv)), [cp.norm_inf(yv) <= r])
            ref.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
            assert val == pytest.approx(ref.value, rel=1e-7)
            assert np.max(np.abs(y)) <= r * (1 + 1e-9)
        x = x + y
    assert lp.solves == 6
    with pytest.raises(SolverError, match="shape"):
        lp.linearise(A[:-1], eps[:-1])
    with pytest.raises(SolverError, match="radius"):
        lp.step(0.0)


def test_huber_newton_step_reaches_the_irls_estimate_in_fewer_iterations():
    # the two steps minimise the same objective: the same estimate, to the tolerance;
    # IRLS converges linearly, the Newton step superlinearly once the inliers settle
    net, pf, ms, model, _ = _problem("case118", pmu=PMU["case118"], seed=15, gross=(8, 800))
    runs = {step: solve_huber(Problem(model, 1.0 / ms.sigma, net.flat_state(), ()), **OPTS,
                              step=step) for step in ("newton", "irls")}
    assert runs["newton"].success and runs["irls"].success
    np.testing.assert_allclose(runs["newton"].x, runs["irls"].x, atol=1e-9)
    assert runs["newton"].info["objective"] == pytest.approx(runs["irls"].info["objective"],
                                                             rel=1e-12)
    # the contraction of the last three steps (above rounding): Newton's once the inlier set
    # has settled against IRLS's linear rate (measured: about 0.007 against 0.46)
    tail = {k: r.history.step[1:][r.history.step[1:] > 1e-11][-4:] for k, r in runs.items()}
    rate = {k: float(np.median(s[1:] / s[:-1])) for k, s in tail.items()}
    assert rate["newton"] < 0.1 * rate["irls"]
    assert runs["newton"].nit < runs["irls"].nit


def test_huber_with_zero_injection_constraints():
    # zero-injection pseudo-measurements (sigma 1e-10) are constraints: Huber keeps them
    # exact and, with a corner far beyond every residual, is the WLS estimate (curvilinear)
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case30"], sigma=0.01, rng=14,
                       zero_injection=True)
    pseudo = np.flatnonzero(ms.source == "pseudo")
    assert pseudo.size == 2 * len(net.zero_injection_buses) > 0
    wls = po.estimate(net, ms)
    wide = po.estimate(net, ms, criterion="huber", huber_c=1e6)
    assert wide.success
    np.testing.assert_allclose(wide.x, wls.x, atol=1e-8)
    v = ms.value.copy()
    gross = [3, 120]
    v[gross] += 50 * ms.sigma[gross]
    bad = ms.replace(value=v)
    res = po.estimate(net, bad, criterion="huber")
    assert res.success
    model = po.build_model(net, bad)
    np.testing.assert_allclose(model.evaluate(np.append(res.x, 1.0))[pseudo], 0.0, atol=1e-9)
    assert set(gross) <= set(res.info["rejected"].tolist())
    assert not set(pseudo) & set(res.info["downweighted"].tolist())
    assert _err(net, pf, res.x) <= 3 * _err(net, pf, wls.x)


def test_huber_weights_and_objective_closed_form():
    eps = np.array([-4.0, -1.5, 0.0, 1.0, 3.0])
    np.testing.assert_allclose(huber_weights(eps, 1.5), [1.5 / 4, 1, 1, 1, 0.5])
    assert huber_objective(eps, 1.5) == pytest.approx(
        (1.5 * 4 - 1.125) + 1.125 + 0 + 0.5 + (4.5 - 1.125))


@pytest.mark.parametrize("fn,kw,match", [(solve_huber, {"huber_c": 0.0}, "huber_c"),
                                         (solve_huber, {"threshold": -1.0}, "threshold"),
                                         (solve_lav, {"radius": 0.0}, "radius"),
                                         (solve_lav, {"threshold": float("inf")}, "threshold"),
                                         (solve_lav, {"lp": "glpk"}, "lp"),
                                         (solve_huber, {"step": "lbfgs"}, "step")])
def test_invalid_options(fn, kw, match):
    *_, prob = _problem("case14", pmu=PMU["case14"])
    with pytest.raises(SolverError, match=match):
        fn(prob, **OPTS, **kw)


def test_lav_step_checks_lp_then_the_shape_of_a_by_name():
    """`lp` is refused before `A` is looked at (a list `A` made an AttributeError), a 1-D
    `A` by name, and a nested list is a matrix: with A = I the step is eps, value 0."""
    with pytest.raises(SolverError, match="`lp`"):
        lav_step([[1.0, 0.0]], np.ones(1), 1.0, lp="simplex")
    with pytest.raises(SolverError, match="`A` must be a 2-D matrix"):
        lav_step([1.0, 0.0], np.ones(2), 1.0)
    y, value = lav_step([[1.0, 0.0], [0.0, 1.0]], np.array([0.5, -0.25]), 1.0)
    np.testing.assert_allclose(y, [0.5, -0.25], atol=1e-9)
    np.testing.assert_allclose(value, 0.0, atol=1e-9)


def test_lav_out_of_radius_reductions_is_not_a_success():
    # from a far start with a large radius and no reduction allowed, the first poor step
    # ends the run: that point is not a LAV minimiser and must not be reported as one
    net, pf, ms, model, _ = _problem("case30", seed=1)
    N = net.n_bus
    fixed = [N + net.slack_index]
    rng = np.random.default_rng(0)
    x0 = np.r_[rng.uniform(0.3, 1.5, N), rng.uniform(-1, 1, N)]
    x0[N + net.slack_index] = 0.0
    ref = po.solve(model, x0, weights=1 / ms.sigma, method="lav", fixed=fixed)
    cut = po.solve(model, x0, weights=1 / ms.sigma, method="lav", fixed=fixed,
                   max_rejections=0, radius=10.0)
    assert ref.success
    assert cut.info["objective"] > 2 * ref.info["objective"]
    assert not cut.success and cut.status == -3
