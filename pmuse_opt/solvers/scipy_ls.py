"""Adapters to :func:`scipy.optimize.least_squares` (``"scipy-lm"``, ``"scipy-trf"``).

References for cross-validation: ``"scipy-lm"`` is MINPACK's Levenberg–Marquardt
(dense Jacobian, ``m >= n``), ``"scipy-trf"`` the trust-region reflective method with
the exact trust-region subproblem (dense, up to 2000 unknowns) or LSMR on the sparse
Jacobian (larger).  The residual and Jacobian are this package's (``-eps`` and ``A``).
scipy evaluates the Jacobian once per iteration, so each Jacobian evaluation is taken
as an iterate: ``history`` holds the start, each such iterate and the end; ``nit`` is
the number of Jacobian evaluations after the first; ``callback`` is called at each of
them; ``max_iter`` caps scipy's ``max_nfev``.  The status follows the package's codes
(:data:`~._core.STATUS_MESSAGES`), scipy's own in ``info["scipy_status"]``.

Scale: scipy is handed ``-eps / s`` and ``A / s`` with ``s = 2^round(log2 ||W b||)``
(:func:`~._core.data_scale`; a power of 2, so the division is exact).  The minimiser
is the same; scipy's ``gtol`` test of ``trf``, ``||A^T eps||_inf / s^2 <= gtol``, is then
relative to the data's scale instead of absolute (MINPACK's ``gtol`` is a cosine and
``ftol``, ``xtol`` are relative already), so a uniform scaling of the sigmas changes no
test of scipy's.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares

from ._core import History, Problem, data_scale, default_tol, make_result

_EPS = float(np.finfo(float).eps)


def solve_scipy(problem: Problem, *, tol, xtol, max_iter, callback=None, variant="lm",
                ftol=1e-15, gtol=1e-15):
    x0 = problem.z0[problem.free].copy()
    if tol is None:
        tol = default_tol(problem)
    inv_s = 2.0 ** -round(float(np.log2(data_scale(problem.wb, problem.w))))
    dense = variant == "lm" or problem.n_free <= 2000
    points = [x0]
    times = [time.perf_counter()]

    def fun(x):
        return problem.residual(x) * -inv_s

    def jac(x):
        if len(points) > 1 or not np.array_equal(x, points[0]):
            points.append(np.array(x, copy=True))
            times.append(time.perf_counter())
            if callback is not None:
                callback(len(points) - 1, problem.full(x),
                         float(np.linalg.norm(problem.residual(x))))
        A = problem.jacobian(x)  # the cached object: scaled into a new one (if s != 1)
        A = (A.toarray() if sp.issparse(A) else A) if dense else sp.csr_matrix(A)
        return A if inv_s == 1.0 else A * inv_s

    info = {"nfev": 0, "scipy_status": None}
    if max_iter == 0:
        xs, status = x0, None
    else:
        # max_nfev caps the residual evaluations, about one per iteration for both variants
        if variant == "lm":  # MINPACK: scipy raises ValueError for a tolerance below eps
            # (ftol=0, gtol=0 accepted as ">= 0"); at eps the test is off in effect, as asked
            ftol, gtol = max(ftol, _EPS), max(gtol, _EPS)
        kw = dict(method=variant, xtol=max(xtol, 1e-15), ftol=ftol, gtol=gtol,
                  max_nfev=max_iter)
        if variant == "trf":
            kw["tr_solver"] = "exact" if dense else "lsmr"
        sol = least_squares(fun, x0, jac=jac, **kw)
        xs = sol.x
        info.update(nfev=int(sol.nfev), scipy_status=int(sol.status),
                    scipy_message=str(sol.message))
        status = 2 if sol.success and sol.status != 0 else 0
    if not np.array_equal(points[-1], xs):
        points.append(np.array(xs, copy=True))
        times.append(time.perf_counter())
    costs = np.array([float(np.linalg.norm(problem.residual(p))) for p in points])
    steps = np.r_[np.nan, [np.linalg.norm(b - a) for a, b in zip(points[:-1], points[1:])]]
    hist = History(cost=costs, step=steps, damping=np.full(costs.size, np.nan),
                   seconds=np.r_[0.0, np.diff(times)])
    cost = float(costs[-1])
    if cost <= tol:
        status = 1
    elif status is None:
        status = 0
    return make_result(problem, xs, status=status, nit=len(points) - 1, cost=cost,
                       history=hist, method=f"scipy-{variant}", info=info)
