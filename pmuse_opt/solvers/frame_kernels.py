r"""One warm-started weighted least-squares solve of a small quadratic model, compiled whole.

The dense path of :class:`pmuse_opt.solvers.frames.FrameSolver`: everything symbolic is
fixed once (:func:`frame_pattern`), and one call of :func:`solve_frame` runs every
iteration of a frame without returning to Python.  Notation of :mod:`~pmuse_opt.solvers._core`;
the Jacobian ``A[r, a] = 2 w_r (M_r z)_a`` is held on the fixed slots ``(r, a)``, ``a``
free, and the gain ``G = A^T A`` accumulated row by row (``sum_r nnz_r^2`` products, not
``m n^2``) into a dense array, factorized by :mod:`pmuse_opt.linalg.dense` (LAPACK's
Cholesky, compiled).

Methods (``method`` code): ``0`` curvilinear, ``1`` Gauss–Newton, with the step length,
contraction and termination test of :mod:`~pmuse_opt.solvers.step_kernels`; for statuses
2 and 3 the gradient test of :func:`pmuse_opt.solve`'s stationarity check (where the weights
span more than ``PRECISE_WEIGHT_RATIO``, :class:`~.frames.FrameSolver` adds its step test
on the result).  A singular normal matrix is
reported as in the reference (the dense backend's test, or a solution that is not finite).

Index arrays are int64, values float64, the free-column mask bool (one compiled signature).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..linalg.dense import dense_factor as _factor, dense_solve as _cho_solve
from ..model_kernels import linearize
from ..quadratic import QuadraticModel
from ._checks import WEIGHT_MAX, WEIGHT_MIN
from .step_kernels import (GO_ON, best_step, contraction, data_scale, dot, norm, safe_norm,
                           termination)

__all__ = ["solve_frame", "frame_pattern", "prepare_frame", "linearize", "curvature",
           "matvec", "rmatvec", "gram_dense", "STATUS_FALLBACK"]

#: returned when the frame leaves the compiled path (the reference raises there)
STATUS_FALLBACK = -99


def frame_pattern(n, m, rows, ia, ib, vals, free):
    """Fixed arrays of :func:`solve_frame` for a model's triplets and (ascending) free columns.

    Returns ``(b_row_ptr, b_a, bt_ptr, bt_b, bt_v, jcol, j_row_ptr, j_col, c_row_ptr, c_a,
    c_b, c_v)``:

    * the slots ``(r, a)`` of ``B(z)[r, a] = (M_r z)_a = sum_k v_k z_{b_k}`` (every ``a``,
      the homogenising column included), row ``r`` holding ``b_row_ptr[r]:b_row_ptr[r+1]``,
      slot ``s`` the terms ``bt_ptr[s]:bt_ptr[s+1]``; one pass over them gives both
      ``h_r = sum_a z_a B[r, a]`` and the Jacobian ``2 B[r, a]``, ``a`` free;
    * ``jcol[a]``: whether column ``a`` is free (its slots are the Jacobian's entries, in
      slot order); the Jacobian in CSR ``(j_row_ptr, j_col)`` over the free columns,
      ascending in each row;
    * the curvature terms: ``h_r((y; 0)) = sum c_v y_{c_a} y_{c_b}`` over the unordered
      pairs ``a <= b`` of free coordinates (``c_v = M_ab + M_ba``, or ``M_aa``), ``c_a``,
      ``c_b`` their positions among the free coordinates.

    All are read off the model's patterns (:func:`~pmuse_opt.model_kernels.model_pattern`),
    kept where the columns are free.
    """
    return _pattern_of(QuadraticModel(n=int(n), m=int(m), rows=rows, ia=ia, ib=ib,
                                      vals=vals), free)


def _pattern_of(model, free):
    """:func:`frame_pattern` of a model, from its cached patterns (built once per model)."""
    L = model._pattern
    b_row_ptr, b_a = model._slot_rows
    free = np.asarray(free, dtype=np.int64)
    pos = np.full(model.n + 1, -1, dtype=np.int64)
    pos[free] = np.arange(free.size)
    jc = pos[b_a]
    is_j = jc >= 0  # the Jacobian's slots, in slot order (CSR order)
    ca, cb = pos[L.ua], pos[L.ub]
    keep = (ca >= 0) & (cb >= 0)  # the upper entries on two free coordinates

    def row_ptr(ptr, sel):  # CSR row pointer of the selected entries of a row pointer
        rows_of = np.repeat(np.arange(model.m), np.diff(ptr))[sel]
        return np.r_[0, np.cumsum(np.bincount(rows_of, minlength=model.m))].astype(np.int64)

    return (b_row_ptr, b_a, L.slot_ptr, L.ib, L.vals, pos >= 0, row_ptr(b_row_ptr, is_j),
            jc[is_j], row_ptr(L.up_ptr, keep), ca[keep], cb[keep], L.uc[keep])


# ---------------------------------------------------------------------- pieces
@njit(cache=True)
def curvature(c_row_ptr, c_a, c_b, c_v, y, w, out):
    """``out = q(y) = W h((y; 0))`` for a step ``y`` on the free coordinates."""
    m = c_row_ptr.size - 1
    for r in range(m):
        s = 0.0
        for k in range(c_row_ptr[r], c_row_ptr[r + 1]):
            s += c_v[k] * y[c_a[k]] * y[c_b[k]]
        out[r] = w[r] * s


@njit(cache=True)
def gram_dense(j_row_ptr, j_col, Jd, G):
    """``G = A^T A`` (full symmetric, dense); returns ``max diag G`` (1 if not positive)."""
    nf = G.shape[0]
    m = j_row_ptr.size - 1
    G[:, :] = 0.0
    for r in range(m):
        s0, s1 = j_row_ptr[r], j_row_ptr[r + 1]
        for p in range(s0, s1):
            cp = j_col[p]
            vp = Jd[p]
            for q in range(p, s1):
                G[cp, j_col[q]] += vp * Jd[q]
    for i in range(nf):
        for j in range(i + 1, nf):
            G[j, i] = G[i, j]
    scale = 0.0
    for i in range(nf):
        if G[i, i] > scale:
            scale = G[i, i]
    return scale if scale > 0.0 else 1.0


@njit(cache=True)
def matvec(j_row_ptr, j_col, Jd, y, out):
    """``out = A y``."""
    m = j_row_ptr.size - 1
    for r in range(m):
        s = 0.0
        for p in range(j_row_ptr[r], j_row_ptr[r + 1]):
            s += Jd[p] * y[j_col[p]]
        out[r] = s


@njit(cache=True)
def rmatvec(j_row_ptr, j_col, Jd, r_, out):
    """``out = A^T r``."""
    m = j_row_ptr.size - 1
    out[:] = 0.0
    for r in range(m):
        v = r_[r]
        for p in range(j_row_ptr[r], j_row_ptr[r + 1]):
            out[j_col[p]] += Jd[p] * v


@njit(cache=True)
def _set_free(z, free, x):
    for j in range(free.size):
        z[free[j]] = x[j]


@njit(cache=True)
def prepare_frame(x0, b, w, z, wb):
    """Check a frame's inputs and fill ``z = (x0; 1)``, ``wb = w * b``.

    Returns ``(code, ||wb||, min w, max w)``: ``code`` 0 when ``x0`` and ``b`` are finite
    and every weight positive, finite and in ``[2^-511, 2^511]`` (``w^2`` a normal
    float64); else 1 (``x0``), 2 (``b``) or 3 (``w``) for the first argument that is not.
    """
    for i in range(x0.size):
        if not np.isfinite(x0[i]):
            return 1, 0.0, 0.0, 0.0
        z[i] = x0[i]
    z[x0.size] = 1.0
    wmin, wmax, s = np.inf, 0.0, 0.0
    for i in range(b.size):
        if not np.isfinite(b[i]):
            return 2, 0.0, 0.0, 0.0
        wi = w[i]
        if not (wi >= WEIGHT_MIN and wi <= WEIGHT_MAX):
            return 3, 0.0, 0.0, 0.0
        wmin = min(wmin, wi)
        wmax = max(wmax, wi)
        v = wi * b[i]
        wb[i] = v
        s += v * v
    return 0, math.sqrt(s), wmin, wmax


# ---------------------------------------------------------------------- the solve
@njit(cache=True)
def solve_frame(method, z, free, wb, w, b_row_ptr, b_a, bt_ptr, bt_b, bt_v, jcol, j_row_ptr,
                j_col, c_row_ptr, c_a, c_b, c_v, tol, xtol, max_iter, lam0, alpha, t_max,
                max_rejects, correction):
    """Iterate from ``z = (x0; 1)`` to termination; ``z`` holds the final point on return.

    Returns ``(status, nit, cost)`` with the status codes of
    :data:`pmuse_opt.solvers.STATUS_MESSAGES`, or ``STATUS_FALLBACK`` when a correction
    solve is not finite (where the reference raises).
    """
    m = wb.size
    nf = free.size
    nj = j_col.size
    Jd = np.empty(nj)       # Jacobian at the iterate
    Jn = np.empty(nj)       # ... at a trial point (swapped in when accepted)
    G = np.empty((nf, nf))
    gdiag = np.empty(nf)
    eps = np.empty(m)
    en = np.empty(m)
    e1 = np.empty(m)
    e1c = np.empty(m)
    qy = np.empty(m)
    e2c = np.empty(m)
    g = np.empty(nf)
    gc = np.empty(nf)
    y = np.empty(nf)
    c = np.empty(nf)
    dc = np.empty(nf)
    d = np.empty(nf)
    xn = np.empty(nf)
    x = np.empty(nf)
    roots = np.empty(3)
    for j in range(nf):
        x[j] = z[free[j]]
    linearize(b_row_ptr, b_a, bt_ptr, bt_b, bt_v, jcol, z, w, wb, eps, Jd)
    cost = norm(eps)
    xnorm = norm(x)
    st0 = st1 = st2 = st3 = 0.0
    n_steps = 0
    status = termination(cost, np.nan, xnorm, tol, xtol, 0.0)
    nit = 0
    lam_state = -1.0  # "lam" not yet in the method's state
    while status == GO_ON and nit < max_iter:
        scale = gram_dense(j_row_ptr, j_col, Jd, G)
        rmatvec(j_row_ptr, j_col, Jd, eps, g)
        accepted = False
        if method == 1:  # Gauss-Newton: the full step of the gain matrix
            L, bad = _factor(G, 0.0, gdiag)
            if bad or not _cho_solve(L, g, y):
                status = -2
                break
            for j in range(nf):
                xn[j] = x[j] + y[j]
            _set_free(z, free, xn)
            linearize(b_row_ptr, b_a, bt_ptr, bt_b, bt_v, jcol, z, w, wb, en, Jn)
            accepted = True
        else:  # curvilinear
            if lam_state < 0.0:
                lam_state = lam0 * scale
            cost2 = dot(eps, eps)
            sc = math.sqrt(cost2)
            for _ in range(max_rejects):
                lam = lam_state if lam_state >= 1e-14 * scale else 0.0
                L, bad = _factor(G, lam, gdiag)
                if bad or not _cho_solve(L, g, y):
                    lam_state = max(4 * lam_state, 1e-10 * scale)
                    continue
                curvature(c_row_ptr, c_a, c_b, c_v, y, w, qy)
                matvec(j_row_ptr, j_col, Jd, y, e1)
                t, pred = best_step(eps, e1, qy, t_max, roots)
                use_c = False
                if correction:
                    for r in range(m):
                        e2c[r] = -qy[r]
                    rmatvec(j_row_ptr, j_col, Jd, e2c, gc)
                    if not _cho_solve(L, gc, c):
                        return STATUS_FALLBACK, nit, cost
                    for j in range(nf):
                        dc[j] = y[j] + c[j]
                    matvec(j_row_ptr, j_col, Jd, dc, e1c)
                    if norm(c) <= alpha * norm(y) and dot(eps, e1c) > 0:
                        curvature(c_row_ptr, c_a, c_b, c_v, dc, w, e2c)
                        tc, pc = best_step(eps, e1c, e2c, t_max, roots)
                        if pc < pred:
                            use_c = True
                            t, pred = tc, pc
                for j in range(nf):
                    d[j] = dc[j] if use_c else y[j]
                if sc - pred <= 1e-14 * sc:
                    break  # the exact model predicts no decrease beyond rounding
                if t > 0.0 and pred < sc:
                    for j in range(nf):
                        xn[j] = x[j] + t * d[j]
                    _set_free(z, free, xn)
                    linearize(b_row_ptr, b_a, bt_ptr, bt_b, bt_v, jcol, z, w, wb, en, Jn)
                    new2 = dot(en, en)
                    if new2 < cost2:
                        # gain ratio against the exact model's prediction (curvilinear.py)
                        pred_dec = cost2 - pred * pred
                        rho = (cost2 - new2) / pred_dec if pred_dec > 0 else 0.0
                        if rho > 0.75:
                            lam_state /= 5.0
                        elif rho < 0.25:
                            lam_state = max(2 * lam_state, 1e-12 * scale)
                        accepted = True
                        break
                if norm(d) <= 1e-14 * (1.0 + norm(x)):
                    break  # rounding level: no representable step decreases ||eps||
                lam_state = max(4 * lam_state, 1e-10 * scale)
            if not accepted:
                status = 3
                break
        # an accepted step: the driver's bookkeeping and termination test
        step2 = 0.0
        for j in range(nf):
            u = xn[j] - x[j]
            step2 += u * u
            x[j] = xn[j]
        for r in range(m):
            eps[r] = en[r]
        Jd, Jn = Jn, Jd
        step_norm = math.sqrt(step2)
        cost = norm(eps)
        nit += 1
        st0, st1, st2, st3 = st1, st2, st3, step_norm
        n_steps += 1
        xnorm = norm(x)
        status = termination(cost, step_norm, xnorm, tol, xtol,
                             contraction(st0, st1, st2, st3, n_steps))
    if status == GO_ON:
        status = 0
    _set_free(z, free, x)
    if status == 2 or status == 3:
        # the stationarity check of pmuse_opt.solve at the returned point; eps and Jd
        # are those of x (a rejected trial only wrote en and Jn)
        if not cost <= 1e-8 * data_scale(wb, w):
            rmatvec(j_row_ptr, j_col, Jd, eps, g)
            if not safe_norm(g) <= 1e-6 * safe_norm(Jd) * cost:
                status = -3
    return status, nit, cost
