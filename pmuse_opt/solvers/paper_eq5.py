r"""The step of problem (5) exactly as printed (``method="paper-eq5"``).

.. math:: y^* = \arg\min_y \|\varepsilon_k - A_k y\|_2 + \mu \|y\|_2^2,
          \qquad \mu = \|W\tilde A\|_2 .

The first term is *not* squared (unlike the closed form (8)).  Where
``r = ||eps - A y^*|| > 0`` the optimality condition is
``(A^T A + 2 mu r I) y = A^T eps``, so ``y^* = y(lam)`` with ``lam`` the root of the
secular equation

.. math:: \phi(\lambda) = \lambda - 2\mu\, \|\varepsilon - A\, y(\lambda)\|_2 = 0,
          \qquad y(\lambda) = (A^T A + \lambda I)^{-1} A^T \varepsilon ,

which has exactly one root in ``[0, 2 mu ||eps||]`` (the problem is strictly convex;
``phi(0) <= 0 <= phi(2 mu ||eps||)``).  With ``step="svd"`` each evaluation of ``phi``
costs O(n) from one SVD; with ``step="sparse"`` each costs a sparse factorization.
This is the one variant for which the paper's descent proof holds:
``||eps_{k+1}|| <= ||eps - A y|| + mu ||y||^2 <= ||eps||`` (the middle term is the
objective of (5), and ``y = 0`` is feasible).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from ._core import Problem
from .gauss_newton import run_full_steps
from .paper import constant_damping


def eq5_step_svd(A, eps, mu):
    """The minimiser of (5) and its multiplier ``lam`` from one SVD of ``A``."""
    U, s, Vt = np.linalg.svd(A.toarray() if hasattr(A, "toarray") else A, full_matrices=False)
    c = U.T @ eps
    perp = eps - U @ c       # not ||eps||^2 - ||c||^2: it cancels where A fits most of eps
    perp2 = float(perp @ perp)

    def r(lam):
        return np.sqrt(perp2 + np.sum((lam / (s**2 + lam) * c) ** 2)) if lam > 0 else np.sqrt(perp2)

    lam = _secular_root(r, mu, float(np.linalg.norm(eps)))
    return Vt.T @ (s * c / (s**2 + lam)), lam


def eq5_step_sparse(problem: Problem, A, eps, mu):
    """The minimiser of (5) with the step kernel's factorizations inside the root finder."""
    system = problem.system(A)

    def y_of(lam):
        return system.factor(lam).step(eps)

    def r(lam):
        return float(np.linalg.norm(eps - A @ y_of(lam)))

    lam = _secular_root(r, mu, float(np.linalg.norm(eps)))
    return y_of(lam), lam


def _secular_root(r, mu, eps_norm):
    hi = 2.0 * mu * eps_norm
    if hi == 0.0:
        return 0.0
    lo = 0.0
    if r(0.0) <= 1e-300 * eps_norm:
        # The linear model fits exactly (r(0) = 0, relative to ||eps||: no absolute
        # threshold, the residuals scale with the weights).  (5) is nonsmooth there: the
        # Gauss-Newton step is its minimiser only if 2 mu ||A^{+T} y_GN|| <= 1, i.e. if
        # phi stays >= 0 just above 0; otherwise the root lies in (0, hi].
        lo = 1e-12 * hi
        if lo - 2.0 * mu * r(lo) >= 0.0:
            return 0.0
    if hi - 2.0 * mu * r(hi) <= 0.0:
        # r(hi) >= ||eps|| in rounding: A^T eps is zero to rounding (a stationary point,
        # noisy data), so r(0) = r(hi) = ||eps|| to rounding and the root [2 mu r(0), hi]
        # is hi to rounding (brentq would refuse the bracket: phi(hi) < 0 by rounding)
        return hi
    return brentq(lambda lam: lam - 2.0 * mu * r(lam), lo, hi, xtol=1e-14 * hi,
                  rtol=4 * np.finfo(float).eps, maxiter=200)


def solve_paper_eq5(problem: Problem, *, tol, xtol, max_iter, callback=None, step="svd",
                    mu=None):
    mu, state = constant_damping(problem, step, mu, "paper-eq5")

    def eq5_step(A, eps):
        if step == "svd":
            return (*eq5_step_svd(A, eps, mu), {})
        return (*eq5_step_sparse(problem, A, eps, mu), {})

    return run_full_steps(problem, eq5_step, method="paper-eq5", state=state, tol=tol,
                          xtol=xtol, max_iter=max_iter, callback=callback)
