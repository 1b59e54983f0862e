r"""Alternating least squares, as the paper describes it (``"als"``, ``"modified-als"``).

Each measurement is the bilinear form ``h_i = z_L^T M_i z_R`` evaluated at
``z_L = z_R = z``.  With ``z_R`` fixed, ``h = B(z_R) z_L`` is linear in ``z_L``
(``B`` from :meth:`QuadraticModel.bilinear`), so

* left solve:  ``x_L = argmin ||W (b - B(z_k) (x_L; 1))||``  with ``z_R = z_k``;
* right solve: ``x_R = argmin ||W (b - B(z_L) (x_R; 1))||`` with ``z_L = (x_L; 1)``;
* ``"als"`` takes ``x_{k+1} = x_R``; ``"modified-als"`` (the paper's modification)
  takes the average of the left and right solutions, ``(x_L + x_R) / 2``.

With symmetric ``M_i`` the left solve is exactly ``x_k + 2 y_GN`` (``B(z) = J/2``), so near
a solution the error maps to about ``-1`` times itself and ALS does not converge
(docs/claims.md, "Algorithm I").  (Averaging the *new* solution with the *current
iterate*, ``(x_k + x_L)/2 = x_k + y_GN``, would be Gauss–Newton.)
"""

from __future__ import annotations

import numpy as np

from ._core import Problem, Step, run_iterations
from ..linalg.normal import SingularSystem


def _half_solve(problem: Problem, z_other: np.ndarray) -> np.ndarray:
    """argmin over free coords of ||W (b - B(z_other) z)|| with fixed coords of z pinned."""
    B = problem.model.bilinear(z_other)
    w = problem.w
    z_fixed = problem.z0.copy()
    z_fixed[problem.free] = 0.0
    rhs = problem.wb - w * (B @ z_fixed)
    Bf = (B[:, problem.free]).multiply(w[:, None]).tocsr()
    return problem.damped_step(Bf, rhs, 0.0)


def solve_als(problem: Problem, *, tol, xtol, max_iter, callback=None, modified=False):
    def one(x, eps, st):
        try:
            xl = _half_solve(problem, problem.z_of(x))
            xr = _half_solve(problem, problem.z_of(xl))
        except SingularSystem:
            return Step(x, eps, singular=True)
        xn = 0.5 * (xl + xr) if modified else xr
        return Step(xn, problem.residual(xn))

    return run_iterations(problem, one, tol=tol, xtol=xtol, max_iter=max_iter,
                          callback=callback, method="modified-als" if modified else "als")
