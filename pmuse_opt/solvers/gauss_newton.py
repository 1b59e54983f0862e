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


def solve_gauss_newton(problem: Problem, *, tol, xtol, max_iter, callback=None):
    def one(x, eps, st):
        A = problem.jacobian(x)
        try:
            y = problem.damped_step(A, eps, 0.0)
        except SingularSystem:
            return Step(x, eps, singular=True)
        xn = x + y
        return Step(xn, problem.residual(xn), damping=0.0)

    return run_iterations(problem, one, tol=tol, xtol=xtol, max_iter=max_iter,
                          callback=callback, method="gauss-newton")
