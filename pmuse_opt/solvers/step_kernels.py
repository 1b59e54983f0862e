r"""The compiled pieces of a step that every method shares: one implementation, two callers.

The Python methods (:mod:`~pmuse_opt.solvers.curvilinear`, :mod:`~pmuse_opt.solvers._core`)
and the compiled frame loop (:mod:`~pmuse_opt.solvers.frame_kernels`) call these same
functions, so the step length, the contraction and the termination test cannot drift apart.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["best_step", "cubic_roots", "real_cubic_roots", "contraction", "termination",
           "GO_ON", "dot", "norm", "safe_norm", "data_scale"]

#: :func:`termination`: no test met, iterate on
GO_ON = 99


@njit(cache=True)
def dot(a, b):
    s = 0.0
    for i in range(a.size):
        s += a[i] * b[i]
    return s


@njit(cache=True)
def _polish(a, b, c, d, t):
    """Newton steps on ``a t^3 + b t^2 + c t + d`` from ``t`` while ``|p(t)|`` decreases
    (at most 4)."""
    f = ((a * t + b) * t + c) * t + d
    for _ in range(4):
        fp = (3 * a * t + 2 * b) * t + c
        if f == 0 or fp == 0:
            break
        u = t - f / fp
        fu = ((a * u + b) * u + c) * u + d
        if not abs(fu) < abs(f):
            break
        t, f = u, fu
    return t


@njit(cache=True)
def cubic_roots(a, b, c, d, out):
    """Real roots of ``a t^3 + b t^2 + c t + d`` into ``out``; returns their count.

    The coefficients are divided by the power of 2 above their largest magnitude first
    (exact, so the degenerate tests are relative and the roots scale-free); Cardano for
    one real root, the trigonometric form for three, the quadratic's roots in the form
    without cancellation where ``a`` is negligible; each root then polished by Newton
    steps on the cubic itself (a small root beside a huge one, ``|a|`` tiny, is lost to
    cancellation in the closed forms).
    """
    top = max(max(abs(a), abs(b)), max(abs(c), abs(d)))
    if top == 0.0:
        return 0
    e = math.frexp(top)[1]
    a, b, c, d = math.ldexp(a, -e), math.ldexp(b, -e), math.ldexp(c, -e), math.ldexp(d, -e)
    if abs(a) <= 1e-300 or abs(a) < 1e-14 * max(abs(b), abs(c), abs(d)):
        if abs(b) <= 1e-300:
            if c != 0:
                out[0] = _polish(a, b, c, d, -d / c)
                return 1
            return 0
        disc = c * c - 4 * b * d
        if disc < 0:
            return 0
        q = -0.5 * (c + math.copysign(math.sqrt(disc), c))
        if q == 0:  # c = d = 0: the double root 0
            out[0] = out[1] = 0.0
            return 2
        out[0] = _polish(a, b, c, d, q / b)
        out[1] = _polish(a, b, c, d, d / q)
        return 2
    a0, b0, c0, d0 = a, b, c, d
    b, c, d = b / a, c / a, d / a
    p = c - b * b / 3.0
    # math.pow: the rounding of Python's float ** (libm pow), so branches agree
    q = 2 * math.pow(b, 3.0) / 27.0 - b * c / 3.0 + d
    shift = -b / 3.0
    disc = math.pow(q / 2, 2.0) + math.pow(p / 3, 3.0)
    if disc > 0:
        sq = math.sqrt(disc)
        out[0] = _polish(a0, b0, c0, d0, np.cbrt(-q / 2 + sq) + np.cbrt(-q / 2 - sq) + shift)
        return 1
    if p == 0:
        out[0] = _polish(a0, b0, c0, d0, shift)
        return 1
    r = 2 * math.sqrt(-p / 3)
    phi = math.acos(min(max(3 * q / (p * r), -1.0), 1.0)) / 3
    for k in range(3):
        out[k] = _polish(a0, b0, c0, d0, r * math.cos(phi - 2 * math.pi * k / 3) + shift)
    return 3


@njit(cache=True)
def best_step(e0, e1, e2, t_max, roots):
    """Global minimiser on ``[0, t_max]`` of the exact quartic ``||e0 - t e1 - t^2 e2||^2``
    and the norm there (candidates 0, ``t_max``, then the roots of the derivative in
    ``(0, t_max)``, :func:`cubic_roots`; the first smallest wins).

    The six dot products of the coefficients are summed in one pass, each in its own
    accumulator in index order (the sums of :func:`dot`, bit for bit).
    """
    s00 = s01 = s11 = s02 = s12 = s22 = 0.0
    for i in range(e0.size):
        a, b, c = e0[i], e1[i], e2[i]
        s00 += a * a
        s01 += a * b
        s11 += b * b
        s02 += a * c
        s12 += b * c
        s22 += c * c
    c0 = s00
    c1 = -2.0 * s01
    c2 = s11 - 2.0 * s02
    c3 = 2.0 * s12
    c4 = s22
    best_t = 0.0
    best_v = c0
    v = c0 + t_max * (c1 + t_max * (c2 + t_max * (c3 + t_max * c4)))
    if v < best_v:
        best_t, best_v = t_max, v
    nr = cubic_roots(4 * c4, 3 * c3, 2 * c2, c1, roots)
    for i in range(nr):
        t = roots[i]
        if 0.0 < t < t_max:
            v = c0 + t * (c1 + t * (c2 + t * (c3 + t * c4)))
            if v < best_v:
                best_t, best_v = t, v
    return best_t, math.sqrt(max(best_v, 0.0))


@njit(cache=True)
def contraction(s0, s1, s2, s3, count):
    """The contraction of the last four step norms ``s0..s3`` (``count`` steps so far):
    the median of their three ratios, clipped to ``[0, 1 - 1e-6]``."""
    if count < 4 or not (s0 > 0 and s1 > 0 and s2 > 0):
        return 0.0
    r1, r2, r3 = s1 / s0, s2 / s1, s3 / s2
    med = max(min(r1, r2), min(max(r1, r2), r3))
    return min(max(med, 0.0), 1.0 - 1e-6)


@njit(cache=True)
def norm(v):
    return math.sqrt(dot(v, v))


@njit(cache=True)
def safe_norm(v):
    """``||v||_2`` without overflow or underflow of the squares of a quantity that scales
    like ``w^2``.

    First the plain sum of squares (four interleaved accumulators); its square root is
    the answer when the sum lies in ``(1e-280, 1e280)``: then no square overflowed, and
    squares that underflowed move it by less than ``1e-30`` relative.  Otherwise (and for
    NaN) the norm is scaled by ``max |v_i|``: ``top * sqrt(sum (v_i / top)^2)``.
    """
    n = v.size
    s0 = s1 = s2 = s3 = 0.0
    i = 0
    while i + 4 <= n:
        s0 += v[i] * v[i]
        s1 += v[i + 1] * v[i + 1]
        s2 += v[i + 2] * v[i + 2]
        s3 += v[i + 3] * v[i + 3]
        i += 4
    while i < n:
        s0 += v[i] * v[i]
        i += 1
    s = (s0 + s1) + (s2 + s3)
    if 1e-280 < s < 1e280:
        return math.sqrt(s)
    top = 0.0
    for i in range(v.size):
        top = max(top, abs(v[i]))
    if top == 0.0 or not top < np.inf:
        return top
    s = 0.0
    for i in range(v.size):
        r = v[i] / top
        s += r * r
    return top * math.sqrt(s)


@njit(cache=True)
def data_scale(wb, w):
    """``||W b||``, or ``||w||`` if ``b = 0`` (both without overflow)."""
    s = safe_norm(wb)
    return s if s > 0.0 else safe_norm(w)


@njit(cache=True)
def termination(cost, step_norm, x_norm, tol, xtol, rho):
    """The termination status: ``-1`` non-finite, ``1`` if ``cost <= tol``, ``2`` if
    ``step_norm / (1 - rho) <= xtol (xtol + x_norm)``, else :data:`GO_ON` (``step_norm``
    NaN before the first step)."""
    if not (np.isfinite(cost) and np.isfinite(x_norm)):
        return -1
    if cost <= tol:
        return 1
    if step_norm / (1.0 - rho) <= xtol * (xtol + x_norm):
        return 2
    return GO_ON


def real_cubic_roots(a, b, c, d) -> list[float]:
    """:func:`cubic_roots` as a list (Python floats)."""
    out = np.empty(3)
    k = cubic_roots(float(a), float(b), float(c), float(d), out)
    return [float(t) for t in out[:k]]
