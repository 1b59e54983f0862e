r"""Huber M-estimator (``criterion="huber"``) by iteratively reweighted least squares.

With the weighted residuals ``eps = W b - W h(z)`` (units of sigma) the objective is

.. math::  \rho_c(\varepsilon) = \sum_i h_c(\varepsilon_i), \qquad
           h_c(e) = \begin{cases} e^2/2 & |e| \le c \\ c|e| - c^2/2 & |e| > c \end{cases}

(Huber, *Robust Statistics*, 1981; ``c = huber_c``, default 1.5: 95 % efficiency at the
Gaussian).  Precise measurements (zero injections, :func:`~pmuse_opt.linalg.normal.precise_rows`)
are constraints: they keep ``h(e) = e^2 / 2`` and weight 1.  Each iteration takes the
Gauss–Newton step of ``rho_c`` (Dutter's algorithm: the Hessian of ``h_c`` is 1 inside
the corner and 0 outside),

.. math::  (A^T D A)\, y = A^T \psi_c(\varepsilon), \qquad
           D = \operatorname{diag}(|\varepsilon_i| \le c), \quad
           \psi_c(e) = \max(-c, \min(c, e)),

or — with too few inliers to determine the state, an inlier set not the previous
iterate's (the first one included), or ``step="irls"`` — the step of iteratively
reweighted least squares with the weights ``omega_i = min(1, c / |eps_i|)`` (1 on
precise rows),

.. math::  (A^T \Omega A)\, y = A^T \Omega\, \varepsilon ,

on the step kernel of every method (:class:`~pmuse_opt.linalg.normal.DampedSystem`, eq.
K2 with precise rows).  With precise rows the Newton step is taken on that kernel too,
the precise rows in ``D`` and the rows outside ``[-c, c]`` at row scale ``s = 1e-6``
(``OUTLIER_SCALE``) with right-hand side ``psi_c(eps_i) / s``: the matrix is
``A_D^T A_D + s^2 A_O^T A_O``, the right-hand side exactly ``A^T psi_c`` (a step the
line search cannot take is replaced by the IRLS step: that scale hides a rank-deficient
``A_D``).  Both
right-hand sides are ``A^T psi_c(eps)``, minus the gradient, and both matrices are
positive definite, so ``y`` is a descent direction; a backtracking line search on
``rho_c`` along the exact quadratic residual ``eps(x + t y) = eps - t A y - t^2 q(y)``
(one evaluation of ``q(y)`` per iteration) keeps the objective decreasing.  IRLS
converges linearly; the Newton step in a few iterations once the set of inliers stops
changing.

With precise rows each trial step ``s = t y`` is first moved back onto them by
second-order corrections with the iteration's factor ``F`` (Fletcher's second-order
correction, repeated: chord Gauss–Newton steps on the precise rows),

.. math::  s \leftarrow s + F^{-1}\big(P\, \varepsilon(x + s)\big), \qquad
           \varepsilon(x + s) = \varepsilon - A s - q(s)                        (SOC)

(``P`` keeps the precise rows' entries and zeroes the others: the correction satisfies the
linearised precise rows and changes the others least), each one kept while it halves the
precise rows' largest residual (at most :data:`._core.MAX_CORRECTIONS`).  Without it the precise
rows' second-order violation ``t^2 q(y)``, times their weights (1e10), cut every step to
``t ~ 2^-11`` (the Maratos effect): a wrong zero injection (0.3 p.u. at bus 7 of case14)
ended at the iteration limit 13 above the constrained minimum.  Without precise rows
neither of the two applies.

``info``: ``objective`` (``rho_c`` at the result), ``huber_c``, ``rejected`` (rows with
``|eps_i| > threshold``: the measurements the robust fit treats as gross errors),
``downweighted`` (rows with ``|eps_i| > c``; precise rows are never in either),
``line_search_halvings`` and, with precise rows, ``corrections`` (eq. SOC).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import SolverError
from ._checks import check_positive
from ._core import Problem, Step, restore_precise, run_iterations
from ..linalg.normal import DampedSystem, NormalFactor, SingularSystem, gram

__all__ = ["solve_huber", "huber_objective", "huber_weights", "huber_step"]


def huber_objective(eps: np.ndarray, c: float) -> float:
    """``rho_c(eps) = sum h_c(eps_i)``."""
    a = np.abs(eps)
    return float(np.sum(np.where(a <= c, 0.5 * a * a, c * a - 0.5 * c * c)))


def huber_weights(eps: np.ndarray, c: float) -> np.ndarray:
    """IRLS weights ``omega_i = min(1, c / |eps_i|)`` (``psi(e) / e`` of the Huber function)."""
    a = np.abs(eps)
    return np.where(a <= c, 1.0, c / np.maximum(a, c))


def huber_step(A, eps: np.ndarray, c: float, *, max_iter: int = 200) -> tuple[np.ndarray, int]:
    r"""``argmin_y rho_c(eps - A y)``, the step of the linearised Huber problem.

    ``rho_c(eps - A y)`` is convex, piecewise quadratic and continuously differentiable.
    Newton's method with the active set ``D = {i : |r_i| <= c}``, ``(A^T D A) d =
    A^T psi(r)`` (``psi`` the clipped residual; a ridge of ``1e-10`` times the mean
    diagonal of ``A^T A`` when too few rows are inside), each step followed by the exact
    minimisation of the one-dimensional piecewise quadratic along ``d``
    (:func:`_exact_line`), reaches the minimiser in finitely many steps when the inlier
    rows have full rank there (Madsen and Nielsen, 1990).  It stops when the gradient
    ``A^T psi(r)`` is below ``1e-12`` of its value at ``y = 0`` (entrywise maximum) or below
    its rounding level ``8 eps max_j (|A|^T |psi(r)|)_j``.
    Returns ``(y, iterations)``; the twin of the ``"huber-step"`` formulation.

    Raises
    ------
    SolverError
        The gradient test is not met after ``max_iter`` steps (a nearly degenerate
        problem, such as zero-injection rows with weights 1e10 outside ``[-c, c]``): the
        point is not a minimiser and is not returned.
    """
    n = A.shape[1]
    y = np.zeros(n)
    r = np.asarray(eps, dtype=float).copy()
    g_start = float(np.abs(A.T @ np.clip(r, -c, c)).max()) or 1.0
    # 1e-10 of the mean diagonal of A^T A, ||A||_F^2 / n (the gain itself is not needed)
    sq = A.multiply(A).sum() if hasattr(A, "multiply") else np.sum(np.square(A))
    ridge = 1e-10 * float(sq) / max(n, 1)
    abs_A = abs(A)
    g_max = np.inf
    for it in range(max_iter + 1):
        psi = np.clip(r, -c, c)
        g = A.T @ psi                         # minus the gradient
        g_max = float(np.abs(g).max())
        # the rounding level of A^T psi: at a start that is already (nearly) the minimiser
        # (g_start itself at rounding level, e.g. at a converged WLS iterate with every
        # residual inside [-c, c]) the relative test alone cannot be met
        floor = 8.0 * np.finfo(float).eps * float(np.max(abs_A.T @ np.abs(psi), initial=0.0))
        if g_max <= max(1e-12 * g_start, floor):
            return y, it
        if it == max_iter:
            break
        G = gram(_scale_rows(A, (np.abs(r) <= c).astype(float)))
        try:
            d = NormalFactor(G, 0.0).solve(g)
        except SingularSystem:  # too few residuals inside [-c, c]
            d = NormalFactor(G, ridge).solve(g)
        Ad = A @ d
        t = _exact_line(r, Ad, c)
        y, r = y + t * d, r - t * Ad
    raise SolverError(f"huber_step: no minimiser after {max_iter} Newton steps (gradient "
                      f"{g_max:.3g}, {g_max / g_start:.3g} of the start's)")


def _exact_line(r, a, c) -> float:
    """``argmin_{t >= 0} sum_i h_c(r_i - t a_i)`` for a descent direction (``phi'(0) < 0``).

    ``phi'(t) = -sum_i a_i psi_c(r_i - t a_i)`` is nondecreasing and piecewise linear with
    breaks where ``r_i - t a_i = +-c``: a bisection over the sorted breaks finds the piece
    holding its zero, on which ``phi'`` is linear with slope ``sum_{inside} a_i^2``."""
    keep = a != 0
    r, a = r[keep], a[keep]

    def slope(t):
        return -float(a @ np.clip(r - t * a, -c, c))

    def root_on(t_lo, t_mid):
        inside = np.abs(r - t_mid * a) <= c
        q = float(a[inside] @ a[inside])
        return t_lo - slope(t_lo) / q if q > 0 else np.inf

    if not r.size or slope(0.0) >= 0:
        return 0.0
    breaks = np.concatenate([(r - c) / a, (r + c) / a])
    breaks = np.unique(breaks[breaks > 0])
    if not breaks.size or slope(breaks[-1]) < 0:
        t0 = breaks[-1] if breaks.size else 0.0
        t = root_on(t0, t0 + 1.0)
        if not np.isfinite(t):
            raise SolverError("huber_step: the objective decreases without bound along "
                              "the step (no row inside [-c, c] along it)")
        return t
    lo, hi = 0, breaks.size - 1          # the first break with slope >= 0
    while lo < hi:
        mid = (lo + hi) // 2
        if slope(breaks[mid]) >= 0:
            hi = mid
        else:
            lo = mid + 1
    t_hi = breaks[lo]
    t_lo = breaks[lo - 1] if lo > 0 else 0.0
    return min(max(root_on(t_lo, 0.5 * (t_lo + t_hi)), t_lo), t_hi)


#: the row scale of the rows outside ``[-c, c]`` in the Newton step with precise rows
#: (their weight 1e-12 in the matrix, 0 in Dutter's step; module docstring)
OUTLIER_SCALE = 1e-6

def _scale_rows(A, s):
    if isinstance(A, np.ndarray):
        return A * s[:, None]
    A = A.copy()
    A.data *= np.repeat(s, np.diff(A.indptr))
    return A


def check_huber_options(huber_c, threshold, step) -> None:
    """Refuse a ``step`` other than ``"newton"``/``"irls"`` and a ``huber_c`` or
    ``threshold`` that is not positive and finite (also when an Estimator is built)."""
    if step not in ("newton", "irls"):
        raise SolverError(f"option `step` of method 'huber' must be 'newton' or 'irls'; "
                          f"got {step!r}")
    check_positive(huber_c, "huber_c", " (units of sigma)")
    check_positive(threshold, "threshold")


def solve_huber(problem: Problem, *, tol, xtol, max_iter, callback=None,
                huber_c: float = 1.5, threshold: float = 3.0, step: str = "newton"):
    """Huber M-estimate with a line search (module docstring): ``step="newton"`` (default;
    IRLS in the cases the module docstring lists) or ``step="irls"`` throughout."""
    check_huber_options(huber_c, threshold, step)
    c = float(huber_c)
    state = {"info": {}}
    precise = problem.precise

    def objective(eps):
        if not precise.any():
            return huber_objective(eps, c)
        return huber_objective(eps[~precise], c) + 0.5 * float(eps[precise] @ eps[precise])

    def newton_step(A, eps, st):
        """``(A_D^T A_D) y = A^T psi(eps)``, ``D`` the rows with ``|eps_i| <= c`` and the
        precise ones; ``(y, factor)``, the factor ``None`` without precise rows, or
        ``(None, None)`` unless the inlier set is the one of the previous iterate."""
        inlier = (np.abs(eps) <= c) | precise
        previous, st["inlier"] = st.get("inlier"), inlier
        if (previous is None or not np.array_equal(previous, inlier)
                or inlier.sum() < problem.n_free):
            return None, None
        if precise.any():  # eq. (K2), the other rows at OUTLIER_SCALE (module docstring)
            s = np.where(inlier, 1.0, OUTLIER_SCALE)
            try:
                F = DampedSystem(_scale_rows(A, s), problem.w * s, problem.normal,
                                 precise).factor(0.0)
                return F.step(np.where(inlier, eps, np.clip(eps, -c, c) / OUTLIER_SCALE)), F
            except SingularSystem:
                return None, None
        g = A.T @ np.clip(eps, -c, c)
        try:
            if not problem.dense and problem.normal.plan is None:
                problem.normal.prepare(A)
            return problem.normal.factor_rows(A, inlier.astype(float)).solve(g), None
        except SingularSystem:
            return None, None

    def search(x, eps, A, y, F, st):
        """The line search along ``y`` (module docstring): the Step, or None."""
        f0 = objective(eps)
        Ay = A @ y
        q = problem.curvature(y)
        psi = np.where(precise, eps, np.clip(eps, -c, c))
        slope = -float(psi @ Ay)  # d rho / dt at t = 0
        t, halvings, corrections = 1.0, 0, 0
        while halvings <= 40:
            s_t, e_t = t * y, eps - t * Ay - t * t * q
            if precise.any():  # back onto the precise rows (module docstring, eq. SOC)
                s_t, e_t, k = restore_precise(F, A, eps, s_t, e_t, precise, problem.curvature)
                corrections += k
            f_t = objective(e_t)
            if f_t <= f0 + 1e-4 * t * slope:
                st["info"] = {"objective": f_t, "huber_c": c}
                counts = {"line_search_halvings": halvings}
                if precise.any():
                    counts["corrections"] = corrections
                return Step(x + s_t, e_t, damping=t, record={"step_length": t},
                            counts=counts)
            t *= 0.5
            halvings += 1
        return None

    def one(x, eps, st):
        A = problem.jacobian(x)
        y, F = newton_step(A, eps, st) if step == "newton" else (None, None)
        taken = None if y is None else search(x, eps, A, y, F, st)
        if taken is None and (y is None or precise.any()):
            # IRLS, weight 1 on precise rows (also after a Newton step with precise rows
            # that the line search could not take: OUTLIER_SCALE hides a rank-deficient D)
            s = np.sqrt(np.where(precise, 1.0, huber_weights(eps, c)))
            try:
                F = DampedSystem(_scale_rows(A, s), problem.w * s, problem.normal,
                                 precise).factor(0.0)
                y = F.step(s * eps)
            except SingularSystem:
                return Step(x, eps, singular=True)
            taken = search(x, eps, A, y, F, st)
        return Step(x, eps, stalled=True) if taken is None else taken

    res = run_iterations(problem, one, tol=tol, xtol=xtol, max_iter=max_iter,
                         callback=callback, method="huber", state=state)
    eps = problem.residual(res.x[problem.free])
    info = dict(res.info)
    info.update(objective=objective(eps), huber_c=c, threshold=float(threshold),
                rejected=np.flatnonzero((np.abs(eps) > threshold) & ~precise),
                downweighted=np.flatnonzero((np.abs(eps) > c) & ~precise))
    return replace(res, info=info)
