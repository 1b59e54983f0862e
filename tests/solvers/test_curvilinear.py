"""The curvilinear method: global convergence, monotone descent, quadratic tail."""

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.solvers.curvilinear import best_step_length
from tests.conftest import case_model, random_starts


@pytest.mark.parametrize("case", ["case30", "case118", "case300"])
def test_converges_from_flat_and_random_starts(case):
    net, pf, ms, model, w = case_model(case)
    gn = po.solve(model, net.flat_state(), weights=w, method="gauss-newton")
    cv = po.solve(model, net.flat_state(), weights=w, method="curvilinear")
    assert gn.success and cv.success
    assert cv.nit <= gn.nit + 3
    np.testing.assert_allclose(cv.x, pf.state, atol=1e-8)
    for x0 in random_starts(net.n_bus, 20, seed=11):
        r = po.solve(model, x0, weights=w, method="curvilinear")
        assert r.success, r.message
        np.testing.assert_allclose(r.x, pf.state, atol=1e-8)
        assert np.all(np.diff(r.history.cost) <= 0), "||eps|| increased"


@pytest.mark.parametrize("case", ["case118", "case300"])
def test_local_order_is_at_least_quadratic(case):
    """Order from the errors against the power-flow truth (not from the method's own data)."""
    net, pf, ms, model, w = case_model(case)
    errs = []
    po.solve(model, net.flat_state(), weights=w, method="curvilinear",
             callback=lambda k, x, c: errs.append(np.linalg.norm(x - pf.state)))
    e = np.array([v for v in errs if v > 1e-11])
    order = np.log(e[-1] / e[-2]) / np.log(e[-2] / e[-3])
    assert order >= 1.8


def test_best_step_length_is_the_quartic_minimiser():
    rng = np.random.default_rng(0)
    for _ in range(50):
        e0, e1, e2 = rng.standard_normal((3, 7))
        t, val = best_step_length(e0, e1, e2, t_max=2.0)
        grid = np.linspace(0, 2, 20001)
        f = np.linalg.norm(e0[None] - grid[:, None] * e1 - grid[:, None] ** 2 * e2, axis=1)
        assert val <= f.min() + 1e-9
        np.testing.assert_allclose(val, np.linalg.norm(e0 - t * e1 - t * t * e2), rtol=1e-10)


def test_exact_residual_along_a_step():
    """eps(x + t d) = eps - t A d - t^2 q(d) holds exactly (the basis of the method)."""
    from pmuse_opt.solvers._core import Problem
    net, pf, ms, model, w = case_model("case30", sigma=0.01, seed=1)
    p = Problem(model, w, net.flat_state())
    rng = np.random.default_rng(2)
    x = p.z0[:-1] + 0.1 * rng.standard_normal(model.n)
    d = rng.standard_normal(model.n)
    for t in (0.3, 1.0, 1.7):
        lhs = p.residual(x + t * d)
        rhs = p.residual(x) - t * (p.jacobian(x) @ d) - t * t * p.curvature(d)
        np.testing.assert_allclose(lhs, rhs, atol=1e-9 * np.abs(lhs).max())


@pytest.mark.parametrize("case", ["case118", "case300"])
def test_chord_check_stops_where_a_fresh_factorization_does(case):
    """Step 6: noisy data, the same final point (to rounding), iterations and status as
    the confirmation by a fresh factorization, with one factorization fewer."""
    net, pf = po.load_case(case), None
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=5)
    model = po.build_model(net, ms)
    w = 1.0 / ms.sigma
    fixed = [net.n_bus + net.slack_index]
    out = {}
    for chord in (True, False):
        plan = po.solvers.SolvePlan(model)
        normal = plan.normal(np.delete(np.arange(2 * net.n_bus), fixed))
        r = po.solve(model, net.flat_state(), weights=w, method="curvilinear", fixed=fixed,
                     chord=chord, plan=plan)
        out[chord] = (r, normal.factorizations)
    (a, fa), (b, fb) = out[True], out[False]
    assert a.success and b.success and a.status == b.status == 3 and a.nit == b.nit
    assert a.info["chord_checks"] == 1 and b.info["chord_checks"] == 0
    assert fa == fb - 1
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12 * (1 + np.abs(b.x).max()))


def test_step_length_of_a_short_step():
    """Near a solution ``q(y) ~ ||y||^2`` is tiny beside ``A y``: the cubic of the step
    length has its root near 1 beside one near ``1 / ||q||``, its leading coefficient 1e-20
    of the others, and the quadratic formula lost the small root to cancellation (t = 0 or
    ``t_max`` returned, ||eps|| up to 1e11 times the minimum).  The quartic at the step
    found is at most its value at the linear part's minimiser ``t_lin = e0.e1 / e1.e1``."""
    rng = np.random.default_rng(3)
    for delta in np.logspace(-18, -2, 33):
        e1 = rng.standard_normal(20)
        e0 = rng.uniform(0.3, 1.7) * e1 + 1e-9 * rng.standard_normal(20)
        e2 = delta * rng.standard_normal(20)
        t, _ = best_step_length(e0, e1, e2, t_max=2.0)
        t_lin = (e0 @ e1) / (e1 @ e1)
        bound = np.linalg.norm(e0 - t_lin * e1 - t_lin ** 2 * e2)
        got = np.linalg.norm(e0 - t * e1 - t * t * e2)
        assert got <= bound + 1e-13 * np.linalg.norm(e0), (delta, t, t_lin)


def test_cubic_root_beside_a_huge_one():
    """The step length's cubic of a case30 frame (SCADA down-weighted by 1e-7): roots near
    1 and 1e17; the root near 1 came out as 0.  Reference: bisection in exact rationals."""
    from fractions import Fraction
    from pmuse_opt.solvers.step_kernels import real_cubic_roots
    coef = (4 * 1.1653664702272688e-23, 3 * -7.059669383341589e-20,
            2 * 0.012505581920861465, -0.02501116384172293)
    p = lambda t: sum(Fraction(c) * t ** (3 - k) for k, c in enumerate(coef))
    lo, hi = Fraction(1, 2), Fraction(3, 2)
    assert p(lo) < 0 < p(hi)
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if p(mid) < 0 else (lo, mid)
    roots = np.array(real_cubic_roots(*coef))
    assert np.min(np.abs(roots - float(lo))) <= 4e-16
