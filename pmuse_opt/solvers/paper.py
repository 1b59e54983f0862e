r"""Algorithm I of the paper, exactly as published (``method="paper"``).

At iterate ``v_k`` (free coordinates), with ``eps_k``, ``A_k`` as in :mod:`._core` and
the constant damping ``mu = ||W \tilde A||_2`` (spectral norm of the whole model):

(1) stop if ``||eps_k|| <= tol``;
(2) ``y = sum_j s_j (u_j^T eps_k) / (s_j^2 + mu) v_j``  (eq. 8, ``A_k = U S V^T``),
    i.e. ``(A_k^T A_k + mu I) y = A_k^T eps_k``;
(3) ``v_{k+1} = v_k + y``.

``step="svd"`` computes (8) from a dense SVD (small models); ``step="sparse"`` solves
the identical normal equations with a sparse factorization (any size).

Measured (docs/claims.md, "Algorithm I"): with ``mu`` fixed the local rate is linear,
``mu / (s_min^2 + mu)``, and (8), the *squared* Tikhonov problem, can increase ``||eps||``.
The departure from the paper: besides step 1 we also stop when the step is below ``xtol``
(with noisy data ``||eps||`` never reaches any small ``tol``).
"""

from __future__ import annotations

import numpy as np

from ..errors import SolverError
from ._checks import check_positive
from ..network import _is_number
from ._core import Problem
from .gauss_newton import run_full_steps


def step_svd(A, eps, mu):
    """Eq. (8): the closed-form step from the SVD of ``A`` (dense)."""
    U, s, Vt = np.linalg.svd(A.toarray() if hasattr(A, "toarray") else A, full_matrices=False)
    return Vt.T @ (s * (U.T @ eps) / (s**2 + mu)), s


def check_damping_options(step: str, mu, method: str):
    """Refuse a ``step`` other than ``"svd"``/``"sparse"`` and a ``mu`` that is not None or
    positive and finite (also when an Estimator is built); ``mu`` as a float or None."""
    if step not in ("svd", "sparse"):
        raise SolverError(f"`step` must be 'svd' or 'sparse' for method {method!r}; got {step!r}")
    if mu is not None:
        if not _is_number(mu):   # a string '1.0' or True was read by float()
            raise SolverError(f"`mu` must be a positive number for method {method!r}; "
                              f"got {mu!r}")
        try:
            mu = float(mu)
        except OverflowError:    # an int beyond float64
            raise SolverError(f"`mu` must be a positive number for method {method!r}; "
                              f"got {mu!r:.30}") from None
        check_positive(mu, "mu", f" for method {method!r}")
    return mu


def constant_damping(problem: Problem, step: str, mu, method: str) -> tuple[float, dict]:
    """Validate ``step`` and ``mu`` and return ``mu`` (default ``||W Atil||_2``) and the state."""
    mu = check_damping_options(step, mu, method)
    mu = problem.mu if mu is None else mu
    return mu, {"info": {"mu": mu, "step": step}}


def solve_paper(problem: Problem, *, tol, xtol, max_iter, callback=None, step="sparse",
                mu=None):
    mu, state = constant_damping(problem, step, mu, "paper")

    def paper_step(A, eps):
        if step == "sparse":
            return problem.damped_step(A, eps, mu), mu, {}
        y, s = step_svd(A, eps, mu)
        return y, mu, {"s_min": float(s.min())}

    return run_full_steps(problem, paper_step, method="paper", state=state, tol=tol,
                          xtol=xtol, max_iter=max_iter, callback=callback)
