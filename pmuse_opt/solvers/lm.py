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

from ..errors import SolverError
from ._core import Problem, Step, gain_ratio, run_iterations
from ..linalg.normal import SingularSystem


def solve_lm(problem: Problem, *, tol, xtol, max_iter, callback=None, tau=1e-3,
             max_rejects=40):
    if not tau > 0 or max_rejects < 1:
        raise SolverError(f"lm needs tau > 0 and max_rejects >= 1; got tau={tau}, "
                          f"max_rejects={max_rejects}")

    def one(x, eps, st):
        A = problem.jacobian(x)
        system = problem.system(A)
        if "lam" not in st:
            st["lam"], st["nu"] = tau * system.scale, 2.0
        c2 = float(eps @ eps)
        rejects = 0
        for _ in range(max_rejects):
            try:
                y = system.factor(st["lam"]).step(eps)
            except SingularSystem:
                st["lam"] = max(st["lam"] * st["nu"], 1e-12 * system.scale)
                st["nu"] *= 2
                rejects += 1
                continue
            xn = x + y
            en = problem.residual(xn)
            new2 = float(en @ en)
            rho = gain_ratio(c2, new2, float(np.sum((eps - A @ y) ** 2)))
            if new2 < c2 and rho > 0:
                lam_used = st["lam"]
                st["lam"] *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
                st["nu"] = 2.0
                return Step(xn, en, damping=lam_used, counts={"rejections": rejects})
            st["lam"] *= st["nu"]
            st["nu"] *= 2
            rejects += 1
        return Step(x, eps, stalled=True, counts={"rejections": rejects})

    return run_iterations(problem, one, tol=tol, xtol=xtol, max_iter=max_iter,
                          callback=callback, method="lm")
