"""Adapters to :func:`scipy.optimize.least_squares` (``"scipy-lm"``, ``"scipy-trf"``).

References for cross-validation: ``"scipy-lm"`` is MINPACK's Levenberg–Marquardt
(dense Jacobian, ``m >= n``), ``"scipy-trf"`` the trust-region reflective method with
the exact trust-region subproblem (dense, up to 2000 unknowns) or LSMR on the sparse
Jacobian (larger).  The residual and Jacobian are this package's
(``-eps`` and ``A``).  ``history`` holds the start and the end only (scipy reports
no iterates); ``nit`` is scipy's number of Jacobian evaluations; ``callback`` is called
at every Jacobian evaluation after the first (one per iteration); ``max_iter`` caps
scipy's ``max_nfev``.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares

from ._core import History, Problem, SolveResult, convergence_order


def solve_scipy(problem: Problem, *, tol, xtol, max_iter, callback=None, variant="lm",
                ftol=1e-15, gtol=1e-15):
    x0 = problem.z0[problem.free].copy()
    # MINPACK needs a dense Jacobian; TRF uses the exact trust-region solver on small
    # problems (dense) and LSMR on the sparse Jacobian beyond 2000 unknowns.
    dense = variant == "lm" or problem.n_free <= 2000

    def fun(x):
        return -problem.residual(x)

    njac = [0]

    def jac(x):
        njac[0] += 1
        if callback is not None and njac[0] > 1:  # scipy evaluates J once per iteration
            callback(njac[0] - 1, problem.full(x), float(np.linalg.norm(problem.residual(x))))
        A = problem.jacobian(x)
        if dense:
            return A.toarray() if sp.issparse(A) else A
        return sp.csr_matrix(A)

    eps0 = problem.residual(x0)
    if max_iter == 0:
        c0 = float(np.linalg.norm(eps0))
        return SolveResult(x=problem.full(x0), success=c0 <= tol, status=1 if c0 <= tol else 0,
                           message="max_iter = 0: the start is returned", nit=0, cost=c0,
                           history=History(cost=np.array([c0]), step=np.array([np.nan]),
                                           damping=np.array([np.nan]), seconds=np.zeros(1)),
                           info={"method": f"scipy-{variant}", "order": np.nan,
                                 "rate": np.nan, "n_free": problem.n_free,
                                 "fixed": problem.fixed.copy()})
    t0 = time.perf_counter()
    # max_nfev caps the residual evaluations, about one per iteration for both variants
    kw = dict(method=variant, xtol=max(xtol, 1e-15), ftol=ftol, gtol=gtol, max_nfev=max_iter)
    if variant == "trf":
        kw["tr_solver"] = "exact" if dense else "lsmr"
    sol = least_squares(fun, x0, jac=jac, **kw)
    secs = time.perf_counter() - t0
    cost = float(np.linalg.norm(sol.fun))
    hist = History(cost=np.array([np.linalg.norm(eps0), cost]),
                   step=np.array([np.nan, np.linalg.norm(sol.x - x0)]),
                   damping=np.array([np.nan, np.nan]), seconds=np.array([0.0, secs]))
    status = 1 if cost <= tol else (2 if sol.success and sol.status != 0 else 0)
    order, rate = convergence_order(np.array([]))
    return SolveResult(x=problem.full(sol.x), success=bool(sol.success or cost <= tol),
                       status=status, message=f"scipy: {sol.message}",
                       nit=int(sol.njev or 0), cost=cost, history=hist,
                       info={"method": f"scipy-{variant}", "nfev": int(sol.nfev),
                             "scipy_status": int(sol.status), "order": order, "rate": rate,
                             "n_free": problem.n_free, "fixed": problem.fixed.copy()})
