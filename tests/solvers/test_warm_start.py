"""Solves that start where the last one ended (a warm-started series) and the fused passes
over the forms.  References: the model's public evaluation and Jacobian, the exactness of
(C1) at a shifted point, central differences of a quadratic (exact up to rounding), a
solve on a fresh plan from the same start, numpy's norms."""

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.estimator import Estimator
from pmuse_opt.quadratic import QuadraticModel
from pmuse_opt.solvers import Problem, SolvePlan
from pmuse_opt.solvers.step_kernels import safe_norm


@pytest.fixture(scope="module")
def c118():
    net = po.load_case("case118")
    pf = po.solve_power_flow(net)
    sets = [po.synthesize(net, pf.V, "scada", sigma=0.01, rng=40 + t) for t in range(4)]
    return net, pf, sets


def _problem(net, ms, x):
    model = po.build_model(net, ms)
    fixed = [net.n_bus + net.slack_index]
    return Problem(model, 1.0 / ms.sigma, x, fixed), fixed


def test_directional_is_the_jacobian_step_and_the_curvature(c118):
    """(A y, q(y)) from one pass: A y against the sparse Jacobian's product, and
    eps(x + t y) = eps - t A y - t^2 q(y) against the residual evaluated at x + t y."""
    net, pf, sets = c118
    rng = np.random.default_rng(3)
    x = pf.state + 0.01 * rng.standard_normal(pf.state.size)
    P, _ = _problem(net, sets[0], x)
    assert not P.dense
    xf = x[P.free]
    y = 0.05 * rng.standard_normal(xf.size)
    e1, e2 = P.directional(xf, y)
    A = P.jacobian(xf)
    scale = np.abs(P.wb).max()
    np.testing.assert_allclose(e1, A @ y, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(e2, P.curvature(y), rtol=0, atol=1e-12 * scale)
    eps = P.residual(xf)
    for t in (0.3, 1.0, 1.7):
        fresh, _ = _problem(net, sets[0], x)
        np.testing.assert_allclose(fresh.residual(xf + t * y), eps - t * e1 - t * t * e2,
                                   rtol=0, atol=1e-11 * scale)


def test_trial_residual_brings_the_jacobian_of_its_point(c118):
    net, pf, sets = c118
    rng = np.random.default_rng(4)
    x = pf.state + 0.02 * rng.standard_normal(pf.state.size)
    P, _ = _problem(net, sets[1], x)
    xf = x[P.free]
    eps = P.trial_residual(xf)
    fresh, _ = _problem(net, sets[1], x)
    scale = np.abs(P.wb).max()
    np.testing.assert_allclose(eps, fresh.residual(xf), rtol=0, atol=1e-12 * scale)
    A = P.jacobian(xf)
    assert P.jacobian(xf) is A  # kept: asked again, not computed again
    # central differences of a quadratic are exact up to rounding
    model, w, z = P.model, P.w, P.z_of(xf)
    for col in rng.choice(P.free.size, 6, replace=False):
        e = np.zeros(z.size)
        e[P.free[col]] = 1e-3
        fd = w * (model.evaluate(z + e) - model.evaluate(z - e)) / 2e-3
        np.testing.assert_allclose(A[:, col].toarray().ravel(), fd, rtol=0,
                                   atol=1e-8 * np.abs(fd).max())


def test_handed_over_factor_is_taken_once_at_its_point_and_weights(c118):
    net, pf, sets = c118
    model = po.build_model(net, sets[0])
    plan = SolvePlan(model)
    z, w, free = np.arange(5.0), np.ones(3), np.array([0, 2])
    token = object()
    for other in ((z + 1, free, w), (z, free, 2 * w), (z, None, w), (z, np.array([0, 1]), w)):
        plan.hand_over_factor(z, free, w, token)
        assert plan.take_factor(*other) is None
        assert plan.take_factor(z, free, w) is None  # a miss discards it too
    plan.hand_over_factor(z, free, w, token)
    assert plan.take_factor(z.copy(), free.copy(), w.copy()) is token
    assert plan.take_factor(z, free, w) is None


@pytest.mark.parametrize("case", ["case118", "case1354pegase"])
def test_a_solve_from_the_last_end_takes_its_factor_and_jacobian(case, monkeypatch):
    """Step 7: an undamped solve on the plan, from the point where the last one ended
    (new targets: the next snapshot), starts with the factor and the Jacobian that ended
    it: one factorization and one Jacobian pass fewer than the same solve on a fresh
    plan, the same iterations (within one) and the same point."""
    net = po.load_case(case)
    pf = po.solve_power_flow(net)
    sets = [po.synthesize(net, pf.V, "scada", sigma=0.01, rng=40 + t) for t in range(4)]
    model = po.build_model(net, sets[0])
    w = 1.0 / sets[0].sigma
    fixed = [net.n_bus + net.slack_index]
    free = np.delete(np.arange(2 * net.n_bus), fixed)
    calls = {"jacobian": 0}
    plain = QuadraticModel._jacobian_shared

    def counted(self, *a, **k):
        calls["jacobian"] += 1
        return plain(self, *a, **k)

    monkeypatch.setattr(QuadraticModel, "_jacobian_shared", counted)
    plan = SolvePlan(model)
    r = po.solve(model, net.flat_state(), weights=w, fixed=fixed, plan=plan)
    assert r.success and r.info["chord_checks"] == 1
    saved = 0
    for ms in sets[1:]:
        m_t = model.with_target(ms.value)
        got = {}
        for name, p in (("warm", plan), ("fresh", SolvePlan(m_t))):
            normal = p.normal(free)
            f0, calls["jacobian"] = normal.factorizations, 0
            res = po.solve(m_t, r.x, weights=w, fixed=fixed, plan=p, lam0=0.0)
            got[name] = (res, normal.factorizations - f0, calls["jacobian"])
        (a, fa, ja), (b, fb, jb) = got["warm"], got["fresh"]
        assert a.success and b.success
        assert a.info["start_chords"] == 1 and b.info["start_chords"] == 0
        # the handed factor and Jacobian replace one of each when both paths take the same
        # decisions; a trial step rejected near the optimum (the gain ratio is rounding
        # there: it happens on one of these snapshots with one AMD ordering and not with
        # another) changes the path, and then only the answer is compared
        if a.info["rejections"] == b.info["rejections"] == 0:
            assert fa == fb - 1 and ja == jb - 1
            saved += 1
        assert abs(a.nit - b.nit) <= 1
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-8)
        r = a
    assert saved >= 1


def test_warm_estimates_equal_one_shot_estimates_from_the_same_start(c118):
    net, pf, sets = c118
    est = Estimator(net, sets[0])
    est.estimate()
    for ms in sets[1:]:
        prev = est.last
        r = est.estimate(ms.value, x0="warm")
        assert r.success and r.info["start_chords"] == 1
        ref = po.estimate(net, sets[0].replace(value=ms.value), x0=prev.V)
        assert ref.info["start_chords"] == 0
        np.testing.assert_allclose(r.V, ref.V, rtol=0, atol=1e-8)
        assert abs(r.nit - ref.nit) <= 1
        np.testing.assert_allclose(r.cost, ref.cost, rtol=1e-10)


def test_a_start_elsewhere_takes_no_factor(c118):
    net, pf, sets = c118
    est = Estimator(net, sets[0])
    est.estimate()
    r = est.estimate(sets[1].value, x0=est.last.V * 1.001)  # not the end point
    assert r.success and r.info["start_chords"] == 0


def test_safe_norm_is_the_euclidean_norm_without_overflow_or_underflow():
    rng = np.random.default_rng(7)
    for n in (0, 1, 3, 4, 5, 1001):
        v = rng.standard_normal(n)
        ref = float(np.linalg.norm(v))
        for s in (1.0, 1e200, 1e-200, 1e-310):
            got = safe_norm(v * s)
            want = ref * s if s >= 1e-300 else float(np.linalg.norm((v * s) / 1e-310)) * 1e-310
            np.testing.assert_allclose(got, want, rtol=1e-13 if s >= 1e-300 else 1e-10)
    v = np.array([1e300, 1e300, 1.0])
    np.testing.assert_allclose(safe_norm(v), np.sqrt(2.0) * 1e300, rtol=1e-15)
    v = np.array([1e-170, 1e-160, 0.0])
    np.testing.assert_allclose(safe_norm(v), np.hypot(1e-170, 1e-160), rtol=1e-15)
    assert np.isnan(safe_norm(np.array([1.0, np.nan])))
    assert safe_norm(np.array([1.0, np.inf])) == np.inf
