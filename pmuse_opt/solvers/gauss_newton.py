r"""Gauss–Newton (``method="gauss-newton"``), the Newton–Raphson estimator of classical
weighted-least-squares state estimation.

``y = argmin ||eps_k - A_k y||``, via the gain matrix ``(A^T A) y = A^T eps``; full step,
no damping, no line search.  Quadratic local convergence for exact data; from poor
starts it can fail (``tests/solvers/test_curvilinear.py`` measures it against curvilinear
from random starts on case300).
"""

from __future__ import annotations

from ._core import Problem, Step, run_iterations
from ..linalg.normal import SingularSystem


def run_full_steps(problem: Problem, step, *, method: str, state=None, **driver):
    """:func:`~._core.run_iterations` of the full steps ``x_{k+1} = x_k + y`` with
    ``(y, damping, record) = step(A_k, eps_k)``; a singular system ends with status -2."""
    def one(x, eps, st):
        try:
            y, damping, record = step(problem.jacobian(x), eps)
        except SingularSystem:
            return Step(x, eps, singular=True)
        xn = x + y
        return Step(xn, problem.residual(xn), damping=damping, record=record)

    return run_iterations(problem, one, method=method, state=state, **driver)


def solve_gauss_newton(problem: Problem, *, tol, xtol, max_iter, callback=None):
    return run_full_steps(problem, lambda A, eps: (problem.damped_step(A, eps, 0.0), 0.0, {}),
                          method="gauss-newton", tol=tol, xtol=xtol, max_iter=max_iter,
                          callback=callback)
