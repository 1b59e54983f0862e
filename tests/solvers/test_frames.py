"""FrameSolver: the warm-started frame solves equal pmuse_opt.solve frame by frame.

The reference is :func:`pmuse_opt.solve` itself (the methods' own modules), called from the
same start with the same targets and weights; the compiled pieces are compared with the
functions of :mod:`pmuse_opt.solvers._core` and :mod:`pmuse_opt.solvers.curvilinear`.

The compiled frame loop and the Python methods round differently (numba compiles for the
host CPU: FMA contraction, vector width), so the comparisons are of what is well
conditioned: the end state and cost to a stated tolerance, the verdict (success), the
iteration count within one (a stopping test decided a rounding apart can take one more
step), the best step length by the quartic's value, the cubic's roots to their condition.
"""

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.errors import ModelError, SolverError
from pmuse_opt.solvers import frame_kernels as kf
from pmuse_opt.solvers._core import contraction
from pmuse_opt.solvers import step_kernels as sk
from pmuse_opt.solvers.curvilinear import best_step_length
from pmuse_opt.solvers.frames import FrameSolver
from tests.conftest import case_model, case_truth


def _stream(model, b0, w0, n_frames, seed, scada_rows=None):
    """Frames: targets drifting around ``b0``, the weights of ``scada_rows`` decaying."""
    rng = np.random.default_rng(seed)
    drift = np.zeros(model.m)
    out = []
    for k in range(n_frames):
        drift += 0.002 * rng.standard_normal(model.m)
        w = w0.copy()
        if scada_rows is not None:
            w[scada_rows] *= np.exp(-0.1 * (k % 7) / 3)
        out.append((b0 + drift, w))
    return out


def _compare(fs, model, x0, frames, method, max_iter=300, fixed=(), atol=1e-10,
             expect_dense=True):
    """Chain the frame solver; solve every frame by pmuse_opt.solve from the same start."""
    x = x0
    for b, w in frames:
        ref = po.solve(model.with_target(b), x, weights=w, method=method, max_iter=max_iter,
                       fixed=fixed)
        got = fs.solve(x, b, w)
        assert got.dense is expect_dense
        assert got.success == ref.success and abs(got.nit - ref.nit) <= 1
        np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=atol)
        np.testing.assert_allclose(got.cost, ref.cost, rtol=1e-12)
        x = got.x
    return x


@pytest.mark.parametrize("method", ["curvilinear", "gauss-newton"])
def test_dense_frames_equal_solve(method):
    net, pf, ms, model, w = case_model("case30", sigma=0.01, seed=3)
    x0 = po.solve(model, net.flat_state(), weights=w).x
    scada = np.flatnonzero(ms.source == "scada")
    fs = FrameSolver(model, method=method, max_iter=300)
    assert fs.dense
    _compare(fs, model, x0, _stream(model, ms.value, w, 25, seed=4, scada_rows=scada),
             method)
    assert fs.dense_frames == fs.frames == 25


def test_fixed_coordinates_and_options():
    net, pf, ms, model, w = case_model("case30", sigma=0.01, seed=5)
    x0 = po.solve(model, net.flat_state(), weights=w).x
    fixed = (net.n_bus,)  # the imaginary part of the first bus
    fs = FrameSolver(model, fixed=fixed, max_iter=300)
    _compare(fs, model, x0, _stream(model, ms.value, w, 8, seed=6), "curvilinear",
             fixed=fixed)
    # curvilinear options reach the method: no correction
    fs = FrameSolver(model, correction=False)
    b = ms.value + 0.01
    ref = po.solve(model.with_target(b), x0, weights=w, correction=False)
    got = fs.solve(x0, b, w)
    assert got.success and ref.success and abs(got.nit - ref.nit) <= 1
    np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-10)


def test_unconverged_and_singular_frames_are_reported():
    net, pf, ms, model, w = case_model("case30", sigma=0.01, seed=7)
    b = ms.value
    for method in ("curvilinear", "gauss-newton"):
        fs = FrameSolver(model, method=method, max_iter=1)
        ref = po.solve(model.with_target(b), net.flat_state(), weights=w, method=method,
                       max_iter=1)
        got = fs.solve(net.flat_state(), b, w)
        assert not got.success and got.status == ref.status == 0
        np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-12)
    # an unobservable set (three PMU phasors for 30 buses): Gauss-Newton's gain is singular
    pmu = po.synthesize(net, pf.V, po.Plan(scada=False, pmu=(1,)), sigma=0.0)
    small = po.build_model(net, pmu)
    ref = po.solve(small, net.flat_state(), weights=1.0 / pmu.sigma, method="gauss-newton")
    got = FrameSolver(small, method="gauss-newton").solve(net.flat_state(), pmu.value,
                                                          1.0 / pmu.sigma)
    assert ref.status == -2 and (got.status, got.success) == (-2, False)


def test_precise_rows_take_the_general_path():
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", pmu=(1, 10), sigma=0.01, rng=2,
                       zero_injection=True)
    model = po.build_model(net, ms)
    w = 1.0 / ms.sigma
    assert po.linalg.precise_rows(w).any()
    x0 = po.solve(model, net.flat_state(), weights=w).x
    fs = FrameSolver(model, max_iter=300)
    _compare(fs, model, x0, _stream(model, ms.value, w, 4, seed=8), "curvilinear",
             expect_dense=False)
    assert fs.dense_frames == 0


@pytest.mark.parametrize("method", ["curvilinear", "gauss-newton"])
def test_sparse_path_keeps_one_analysis_and_equals_solve(method):
    net, pf, ms, model, w = case_model("case300", sigma=0.01, seed=9)
    x0 = po.solve(model, net.flat_state(), weights=w).x
    fs = FrameSolver(model, method=method, max_iter=300)
    assert not fs.dense
    _compare(fs, model, x0, _stream(model, ms.value, w, 3, seed=10), method,
             expect_dense=False)
    assert fs.plan.normal(fs.free if fs.fixed.size else None).analyses == 1 and \
        fs.plan.normal(fs.free if fs.fixed.size else None).factorizations >= 3


def test_inputs_are_validated():
    net, pf, ms, model, w = case_model("case30")
    x0 = net.flat_state()
    with pytest.raises(SolverError, match="method"):
        FrameSolver(model, method="paper")
    with pytest.raises(SolverError, match="option"):
        FrameSolver(model, method="gauss-newton", correction=False)
    with pytest.raises(SolverError, match="QuadraticModel"):
        FrameSolver("model")
    fs = FrameSolver(model)
    with pytest.raises(SolverError, match="x0"):
        fs.solve(x0[:-1], ms.value, w)
    with pytest.raises(SolverError, match="finite"):
        fs.solve(np.where(np.arange(x0.size) == 3, np.nan, x0), ms.value, w)
    with pytest.raises(SolverError, match="`b`"):
        fs.solve(x0, np.append(ms.value, 1.0), w)
    bad = ms.value.copy()
    bad[5] = np.inf
    with pytest.raises(SolverError, match="entry 5"):
        fs.solve(x0, bad, w)
    wbad = w.copy()
    wbad[2] = 0.0
    with pytest.raises(ModelError, match="measurement 2"):
        fs.solve(x0, ms.value, wbad)
    with pytest.raises(SolverError, match="real"):
        fs.solve(x0 + 0j, ms.value, w)
    with pytest.raises(SolverError, match="tol"):
        fs.solve(x0, ms.value, w, tol=-1.0)


def _quartic(e0, e1, e2, t):
    """``||e0 - t e1 - t^2 e2||^2`` and the rounding bound of any evaluation of it from the
    dot products (``4 n eps`` times the same polynomial in the norms)."""
    r = e0 - t * e1 - t * t * e2
    n0, n1, n2 = (np.linalg.norm(e) for e in (e0, e1, e2))
    scale = (n0 + t * n1 + t * t * n2) ** 2
    return float(r @ r), 4 * e0.size * np.finfo(float).eps * scale


def test_shared_step_pieces_against_closed_forms():
    """The compiled step pieces that solve() and the frame loop share
    (solvers.step_kernels), against independent references: the contraction against
    the median of the three ratios; the step length against a dense grid of the
    quartic; the cubic's roots against numpy.roots."""
    rng = np.random.default_rng(0)
    eps = np.finfo(float).eps
    for _ in range(300):
        k = int(rng.integers(1, 7))
        s = np.abs(rng.standard_normal(k)) * 10.0 ** rng.integers(-6, 1, k)
        if rng.random() < 0.2:
            s[rng.integers(0, k)] = 0.0
        last = s[-4:]
        ref = (float(np.clip(np.median(last[1:] / last[:-1]), 0.0, 1.0 - 1e-6))
               if s.size >= 4 and np.all(last[:-1] > 0) else 0.0)
        np.testing.assert_allclose(contraction(s), ref, rtol=16 * eps, atol=0)
    # the exact step length: no point of a fine grid on [0, 2] is lower than the minimum
    # found (beyond the quartic's rounding), and the reported value is the quartic's
    grid = np.linspace(0.0, 2.0, 2001)
    for _ in range(200):
        e0, e1, e2 = rng.standard_normal((3, 9)) * rng.choice([1e-8, 1.0, 1e3], 3)[:, None]
        t, v = best_step_length(e0, e1, e2, 2.0)
        assert 0.0 <= t <= 2.0
        f, df = _quartic(e0, e1, e2, t)
        assert abs(v * v - f) <= df
        g = min(_quartic(e0, e1, e2, u)[0] for u in grid)
        assert f <= g + df + _quartic(e0, e1, e2, 2.0)[1]
    # the cubic's real roots: each within its condition number times the rounding of
    # the polynomial (|p(r)| <= k eps sum |c_j r^j|, divided by |p'(r)|) of a real root
    # of numpy.roots (companion-matrix eigenvalues), and none missing where the roots
    # are well separated
    roots = np.empty(3)
    for _ in range(200):
        r_true = np.sort(rng.uniform(-3, 3, int(rng.integers(1, 4))))
        if r_true.size > 1 and np.min(np.diff(r_true)) < 0.05:
            continue
        coef = np.poly(r_true) * rng.uniform(0.5, 2.0)
        coef = np.r_[np.zeros(4 - coef.size), coef]
        n_r = sk.cubic_roots(*coef, roots)
        ref = np.sort(np.roots(np.trim_zeros(coef, "f")).real)
        assert n_r == r_true.size, (coef, roots[:n_r])
        got = np.sort(roots[:n_r])
        a, b, c, d = coef
        for g, r in zip(got, ref):
            size = abs(a) * abs(r) ** 3 + abs(b) * r * r + abs(c) * abs(r) + abs(d)
            slope = abs(3 * a * r * r + 2 * b * r + c)
            assert abs(g - r) <= 1e-9 + 64 * eps * (size / slope + abs(r)), (coef, got, ref)


def test_pattern_reproduces_the_model():
    """The fixed arrays give h(z), the Jacobian and the curvature of QuadraticModel."""
    net, pf, ms, model, w = case_model("case30")
    free = np.arange(model.n)
    pat = kf.frame_pattern(model.n, model.m, model.rows, model.ia, model.ib, model.vals, free)
    (b_row_ptr, b_a, bt_ptr, bt_b, bt_v, jcol, j_row_ptr, j_col, c_row_ptr, c_a, c_b,
     c_v) = pat
    rng = np.random.default_rng(1)
    z = np.append(pf.state + 0.1 * rng.standard_normal(model.n), 1.0)
    eps, Jd = np.empty(model.m), np.empty(j_col.size)
    kf.linearize(b_row_ptr, b_a, bt_ptr, bt_b, bt_v, jcol, z, w, w * ms.value, eps, Jd)
    np.testing.assert_allclose(eps, w * (ms.value - model.evaluate(z)), rtol=1e-12,
                               atol=1e-9)
    J = np.zeros((model.m, model.n))
    rows = np.repeat(np.arange(model.m), np.diff(j_row_ptr))
    J[rows, j_col] = Jd
    np.testing.assert_allclose(J, w[:, None] * model.jacobian(z).toarray(), rtol=1e-12,
                               atol=1e-9)
    y = rng.standard_normal(model.n)
    q = np.empty(model.m)
    kf.curvature(c_row_ptr, c_a, c_b, c_v, y, w, q)
    np.testing.assert_allclose(q, w * model.evaluate(np.append(y, 0.0)), rtol=1e-12,
                               atol=1e-9)
    G = np.empty((model.n, model.n))
    kf.gram_dense(j_row_ptr, j_col, Jd, G)
    np.testing.assert_allclose(G, J.T @ J, rtol=1e-12, atol=1e-6)
