r"""Adaptive Levenberg–Marquardt (``method="lm"``).

``(A^T A + lam I) y = A^T eps``; the step is accepted when it lowers ``||eps||`` and
``lam`` follows Nielsen's update from the gain ratio
``rho = (||eps||^2 - ||eps(x + y)||^2) / (||eps||^2 - ||eps - A y||^2)``:
accepted: ``lam *= max(1/3, 1 - (2 rho - 1)^3)``, ``nu = 2``; rejected:
``lam *= nu``, ``nu *= 2``.  ``lam_0 = tau * max diag(A^T A)`` with ``tau = 1e-3``.
A step whose predicted decrease is below what the computed cost resolves
(:data:`PRED_RTOL`) is accepted when the gradient ``A^T eps`` shrinks (:func:`_rounding_tie`).
With precise rows (constraints) a rejected step is tried once more moved back onto them by
second-order corrections (eq. SOC of :mod:`.huber`, the same factor), against the plain
step's predicted decrease: their second-order violation, times their weights (1e10), made
every full step worse (case30 with zero injections, bus 6's removed: the damping rose to
7e7, the steps shrank to 4e-5 p.u., 1 000 iterations ended 21 % above the minimum; now 12).
Algorithm I is this method with ``lam`` frozen at ``mu = ||W \tilde A||_2``.
"""

from __future__ import annotations

import numpy as np

from ..errors import SolverError
from ._core import Problem, Step, gain_ratio, restore_precise, run_iterations
from ..linalg.normal import SingularSystem


#: a predicted decrease below this share of ``||eps||^2`` is below what the cost resolves
PRED_RTOL = 1e-10


def _rounding_tie(A, eps, en, y, c2) -> bool:
    """A step the cost cannot judge, taken: the linear model predicts a decrease
    ``||eps||^2 - ||eps - A y||^2 = 2 eps^T A y - ||A y||^2`` (the second form: the first
    cancels to rounding there) in ``(0, PRED_RTOL ||eps||^2]``, below the rounding of the
    computed cost (each residual sums model terms of size ``|V|^2 |Y| / sigma``, so
    ``||eps(x + y)||^2`` is off by hundreds of ulps), and the gradient ``A^T eps`` shrinks.
    Without it LM could stop (status 3) where the cost stops resolving the state, about
    1e-9 from the minimiser (CHANGELOG.md); with it the iteration goes on to the step test."""
    Ay = A @ y
    pred = 2.0 * float(eps @ Ay) - float(Ay @ Ay)   # = c2 - ||eps - A y||^2, no cancellation
    if not 0.0 < pred <= PRED_RTOL * c2:
        return False
    g0, g1 = A.T @ eps, A.T @ en
    scale = max(float(np.max(np.abs(g0), initial=0.0)), float(np.max(np.abs(g1), initial=0.0)))
    if not 0.0 < scale < np.inf:
        return False
    g0, g1 = g0 / scale, g1 / scale     # squares of sigma-scaled gradients overflow
    return bool(g1 @ g1 < g0 @ g0)


def check_lm_options(tau, max_rejects) -> None:
    """Refuse ``tau <= 0`` or ``max_rejects < 1`` (also when an Estimator is built)."""
    if not tau > 0 or max_rejects < 1:
        raise SolverError(f"lm needs tau > 0 and max_rejects >= 1; got tau={tau}, "
                          f"max_rejects={max_rejects}")


def solve_lm(problem: Problem, *, tol, xtol, max_iter, callback=None, tau=1e-3,
             max_rejects=40):
    check_lm_options(tau, max_rejects)
    precise = problem.precise

    def one(x, eps, st):
        A = problem.jacobian(x)
        system = problem.system(A)
        if "lam" not in st:
            st["lam"], st["nu"] = tau * system.scale, 2.0
        c2 = float(eps @ eps)
        rejects = corrections = 0
        for _ in range(max_rejects):
            try:
                F = system.factor(st["lam"])
                y = F.step(eps)
            except SingularSystem:
                st["lam"] = max(st["lam"] * st["nu"], 1e-12 * system.scale)
                st["nu"] *= 2
                rejects += 1
                continue
            pred = float(np.sum((eps - A @ y) ** 2))
            xn = x + y
            en = problem.residual(xn)
            new2 = float(en @ en)
            rho = gain_ratio(c2, new2, pred)
            accepted = (new2 < c2 and rho > 0) or _rounding_tie(A, eps, en, y, c2)
            if not accepted and precise.any():
                # rejected: the step moved back onto the precise rows (eq. SOC of
                # solvers.huber), judged by the model's decrease of the step itself
                s_c, _, k = restore_precise(F, A, eps, y, eps - A @ y - problem.curvature(y),
                                            precise, problem.curvature)
                if k:
                    corrections += k
                    xn = x + s_c
                    en = problem.residual(xn)
                    new2 = float(en @ en)
                    rho = gain_ratio(c2, new2, pred)
                    accepted = new2 < c2 and rho > 0
            if accepted:
                lam_used = st["lam"]
                st["lam"] *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
                st["nu"] = 2.0
                counts = {"rejections": rejects}
                if precise.any():
                    counts["corrections"] = corrections
                return Step(xn, en, damping=lam_used, counts=counts)
            st["lam"] *= st["nu"]
            st["nu"] *= 2
            rejects += 1
        return Step(x, eps, stalled=True, counts={"rejections": rejects})

    return run_iterations(problem, one, tol=tol, xtol=xtol, max_iter=max_iter,
                          callback=callback, method="lm")
