"""SCADA down-weighted far below the PMUs (the monitor's ``scada_weight`` goes down to 1e-8).

case14 with full SCADA and PMUs at 2, 6 and 9 (sigma 0.01): the PMU rows alone leave bus 8 to
the SCADA rows, so the minimiser is well defined at every factor.  Beyond a weight ratio of
1e3 the PMU rows are precise rows; Hachtel's augmented form lost the step to rounding with
thirty redundant, inconsistent precise rows (Gauss-Newton and curvilinear ran to their
iteration limit from ``f = 3e-5``, every method failed at ``1e-7``).  The reference is an
independent Gauss-Newton whose steps are ``numpy.linalg.lstsq`` (SVD) of ``W J``.
"""

from __future__ import annotations

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.build import build_model
from pmuse_opt.solvers import FrameSolver, solve


@pytest.fixture(scope="module")
def setup():
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada+pmu:2,6,9", sigma=0.01, rng=0)
    return net, ms, build_model(net, ms)


def weights(ms, f):
    w = 1.0 / ms.sigma
    w[ms.source == "scada"] *= f
    return w


def lstsq_minimiser(model, w, x0):
    x = x0.copy()
    for _ in range(60):
        z = np.append(x, 1.0)
        y = np.linalg.lstsq(model.jacobian(z, dense=True) * w[:, None],
                            w * (model.b - model.evaluate(z)), rcond=None)[0]
        x += y
        if np.linalg.norm(y) <= 1e-14 * (1.0 + np.linalg.norm(x)):
            return x
    raise AssertionError("the reference did not converge")


@pytest.mark.parametrize("f", [3e-5, 1e-6, 1e-8])
def test_gauss_newton_finds_the_minimiser_at_any_scada_factor(setup, f):
    net, ms, model = setup
    w = weights(ms, f)
    ref = lstsq_minimiser(model, w, net.flat_state())
    r = solve(model, net.flat_state(), weights=w, method="gauss-newton")
    assert r.success, r.message
    np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("f", [3e-5, 1e-6])
@pytest.mark.parametrize("method", ["curvilinear", "lm"])
def test_damped_methods_find_it_while_the_cost_resolves_the_scada_rows(setup, f, method):
    net, ms, model = setup
    w = weights(ms, f)
    ref = lstsq_minimiser(model, w, net.flat_state())
    r = solve(model, net.flat_state(), weights=w, method=method)
    assert r.success, r.message
    np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("f", [1e-7, 1e-8])
@pytest.mark.parametrize("method", ["curvilinear", "lm", "gauss-newton"])
def test_below_the_cost_resolution_a_method_succeeds_exactly_or_says_it_failed(setup, f, method):
    """At ``(w_scada / w_pmu)^2 ~ 1e-18`` the SCADA rows' share of the cost is below its
    rounding, which a cost-based line search cannot see: success must still mean the
    minimiser."""
    net, ms, model = setup
    w = weights(ms, f)
    ref = lstsq_minimiser(model, w, net.flat_state())
    r = solve(model, net.flat_state(), weights=w, method=method)
    if r.success:
        np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-6)


def test_the_frame_solver_follows_the_minimiser_as_the_factor_falls(setup):
    net, ms, model = setup
    fs = FrameSolver(model, method="gauss-newton")
    x = net.flat_state()
    for f in (1.0, 1e-2, 1e-4, 1e-6, 1e-8):
        w = weights(ms, f)
        ref = lstsq_minimiser(model, w, net.flat_state())
        r = fs.solve(x, model.b, w)
        assert r.success, (f, r.status)
        np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-9, err_msg=f"factor {f}")
        x = r.x


def test_a_singular_correction_solve_leaves_the_direction_uncorrected(setup):
    """The geodesic correction's solve raising the internal SingularSystem must not escape
    the curvilinear step (it is outside the step's factorization guard): the direction
    stands, scored by its exact step length (compared with best_step_length directly)."""
    from pmuse_opt.linalg.normal import SingularSystem
    from pmuse_opt.solvers import Problem
    from pmuse_opt.solvers.curvilinear import _direction, best_step_length

    net, ms, model = setup
    problem = Problem(model, 1.0 / ms.sigma, net.flat_state(), np.zeros(0, dtype=np.int64))
    x = problem.z0[problem.free].copy()
    eps = problem.residual(x)
    y = problem.system(problem.jacobian(x)).factor(0.0).step(eps)

    def singular(rhs):
        raise SingularSystem("test")

    d, e1, t, pred, corrected = _direction(problem, x, eps, y, singular, alpha=0.75,
                                           t_max=2.0, correction=True)
    e1_ref, q = problem.directional(x, y)
    assert not corrected and d is y
    assert (t, pred) == best_step_length(eps, e1_ref, q, 2.0)
