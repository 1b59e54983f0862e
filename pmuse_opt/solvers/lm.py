r"""Adaptive Levenberg–Marquardt (``method="lm"``).

``(A^T A + lam I) y = A^T eps``; the step is accepted when it lowers ``||eps||`` and
``lam`` follows Nielsen's update from the gain ratio
``rho = (||eps||^2 - ||eps(x + y)||^2) / (||eps||^2 - ||eps - A y||^2)``:
accepted: ``lam *= max(1/3, 1 - (2 rho - 1)^3)``, ``nu = 2``; rejected:
``lam *= nu``, ``nu *= 2``.  ``lam_0 = tau * max diag(A^T A)`` with ``tau = 1e-3``.
Algorithm I is this method with ``lam`` frozen at ``mu = ||W \tilde A||_2``.
"""

from __future__ import annotations

import numpy as np

from ._core import Problem, Step, run_iterations
from ._linalg import SingularSystem, gram


def solve_lm(problem: Problem, *, tol, xtol, max_iter, callback=None, tau=1e-3,
             max_rejects=40):
    def one(x, eps, st):
        A = problem.jacobian(x)
        G, g = gram(A), A.T @ eps
        if "lam" not in st:
            st["lam"], st["nu"] = tau * float(G.diagonal().max()), 2.0
        c2 = float(eps @ eps)
        for _ in range(max_rejects):
            try:
                y = problem.normal.factor(G, st["lam"]).solve(g)
            except SingularSystem:
                st["lam"] = max(st["lam"] * st["nu"], 1e-12 * float(G.diagonal().max()))
                st["nu"] *= 2
                continue
            xn = x + y
            en = problem.residual(xn)
            pred = c2 - float(np.sum((eps - A @ y) ** 2))
            act = c2 - float(en @ en)
            if act > 0 and pred > 0:
                rho = act / pred
                lam_used = st["lam"]
                st["lam"] *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
                st["nu"] = 2.0
                return Step(xn, en, damping=lam_used)
            st["lam"] *= st["nu"]
            st["nu"] *= 2
        return Step(x, eps, stalled=True)

    return run_iterations(problem, one, tol=tol, xtol=xtol, max_iter=max_iter,
                          callback=callback, method="lm")
