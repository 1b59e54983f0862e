r"""The curvilinear method (``method="curvilinear"``): this project's own solver.

Derivation
----------
Every residual is exactly quadratic in the state, so for any direction ``d``

.. math:: \varepsilon(x + t d) = \varepsilon - t\, A d - t^2\, q(d),
          \qquad q(d) = W \tilde A (d \otimes d),                         (C1)

with **no** remainder (the paper's "the third or higher order terms are zeros").  One
iteration at ``x`` (``eps``, ``A`` at ``x``, damping ``lam >= 0``):

1. *Damped Gauss–Newton direction.*  ``(A^T A + lam I) y = A^T eps``.
2. *Second-order (geodesic) correction.*  Along the curve ``x + t y + t^2 c`` the
   ``t^2`` term of the residual is ``-(A c + q(y))``; the ``c`` that cancels it in the
   least-squares sense, with the same factor, is
   ``(A^T A + lam I) c = -A^T q(y)``.  ``d = y + c`` is a candidate when
   ``||c|| <= 0.75 ||y||`` (Transtrum & Sethna's acceptance rule for geodesic
   acceleration) and it is a descent direction (``eps^T A d > 0``).
3. *Exact step length.*  By (C1), ``f(t) = ||eps - t e_1 - t^2 e_2||^2`` with
   ``e_1 = A d``, ``e_2 = q(d)`` is an exact quartic,
   ``f(t) = c_0 - 2 (e_0.e_1) t + (e_1.e_1 - 2 e_0.e_2) t^2 + 2 (e_1.e_2) t^3 + (e_2.e_2) t^4``;
   its global minimiser ``t*`` on ``[0, t_max]`` comes from the real roots of the cubic
   ``f'(t)``.  This costs one extra model evaluation (``q(d)``), not a line search.
   Both candidates ``y`` and ``y + c`` are scored this way and the one with the lower
   exact cost ``f(t*)`` is taken (the correction alone can steer into a region where
   ``t*`` stays tiny).
4. *Acceptance and damping.*  The new point is accepted only if the true
   ``||eps(x + t* d)||`` is below ``||eps||`` — so ``||eps||`` never increases.
   ``lam`` follows the gain ratio ``rho`` of the actual decrease to the decrease that
   the exact model (C1) predicts at ``t*`` (``rho > 0.75``: ``lam /= 5``,
   ``rho < 0.25``: ``lam *= 2``, rejection: ``lam *= 4``); ``lam`` starts at
   ``1e-12 max diag(A^T A)`` and is set to 0 below ``1e-14 max diag``.  Since (C1) is
   exact along the line, ``rho`` is 1 up to rounding: the damping decays by 5x per
   accepted step and only rejections and rounding raise it.

   Since ``rho`` cannot see it, a short step raises the damping instead: when the exact
   step length is ``t* < 0.1`` (:data:`SHORT_STEP`), the Gauss–Newton model holds over a
   fraction ``t*`` of the step only, and ``lam`` is raised to the value that shortens the
   step by about ``t*`` along its own Rayleigh quotient ``s^2 = d^T G d / d^T d`` of the
   damped matrix ``G`` (``A^T A``; with precise rows the ``G`` of eq. K2 of :mod:`pmuse_opt.linalg.normal`)
   (``||y(lam)|| ~ ||y(0)|| s^2 / (s^2 + lam)``, a trust-region radius ``t* ||d||``):

   .. math:: \lambda \leftarrow \max\bigl(\lambda,\ (1/t^* - 1)\, d^T G d / d^T d\bigr).  (C2)

   Without it the damping can decay to 0 while ``t*`` stays at ``1e-3``
   (``tests/test_mv_oberrhein.py``: pandapower's ``mv_oberrhein`` from flat).

5. *Precise meters.*  When no step decreases ``||eps||`` any more but some measurements
   are precise (constraints, see :mod:`pmuse_opt.linalg.normal`), the cost cannot resolve the last digits
   of the constrained minimiser; a small (``<= 1e-6 (1 + ||x||)``) exact Gauss–Newton step
   of the augmented system finishes the solve.

6. *Converged, checked without a new factorization.*  After an undamped step
   (``lam = 0``) shorter than ``1e-6 (1 + ||x||)``, the next iteration first takes the
   chord step ``y~ = (A_0^T A_0)^{-1} A^T eps`` with the previous factor (``A_0`` the
   previous Jacobian, so ``y~`` is the Gauss–Newton step to ``O(||A - A_0||)``
   relative): when the exact model predicts no decrease along it beyond rounding, the
   method stops (status 3); otherwise the iteration goes on as usual
   (``info["chord_checks"]`` counts the stops decided this way).

7. *A solve that starts where the last one ended.*  When step 6 ended a solve, its factor
   is handed to the caller's :class:`~pmuse_opt.solvers.SolvePlan`.  A later solve that
   starts undamped (``lam0=0``: the warm start of :class:`pmuse_opt.Estimator`) exactly
   there, with the same weights and free coordinates (new targets), takes its first step
   (steps 1-3) with that factor, accepted only if its true ``||eps||`` is lower and
   ``t* >= 0.1``; else the regular iteration follows.  Termination, step 6 and the
   stationarity check use the Jacobian of the point reached, so the result is tested as
   for any start (``info["start_chords"]`` counts these steps).

Near a solution with exact data, ``lam -> 0``, ``t* -> 1`` and ``c = O(||y||^2)``, so the
iteration is Gauss–Newton plus a higher-order correction: quadratic convergence.  Far
from it, the exact step length globalises the method (monotone descent) and the damping
handles a rank-deficient ``A``.  Per iteration: one sparse factorization, two solves, two
O(nnz) passes for ``A d`` and ``q(d)`` of the candidates and one for the residual and
Jacobian at the trial point (:meth:`~pmuse_opt.solvers.Problem.trial_residual`).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import SolverError
from ._core import Problem, Step, gain_ratio, run_iterations
from ._checks import safe_norm
from ..linalg.normal import SingularSystem
from .step_kernels import best_step

#: an accepted step length ``t*`` below this raises the damping by (C2) (step 4)
SHORT_STEP = 0.1


def _rayleigh(system, w, e1) -> float:
    """``sqrt(d^T G d)`` from ``e1 = A d``, with ``G`` the matrix the damping is added to:
    ``A^T A``, or with precise rows ``A_n^T A_n + gamma J_e^T J_e`` (their rows of ``e1``
    times ``sqrt(gamma) / w_e``; eq. K2 of :mod:`pmuse_opt.linalg.normal`).  Without overflow."""
    if system.augmented:
        e1 = e1.copy()
        e1[system.precise] *= np.sqrt(system.gamma) / w[system.precise]
    return safe_norm(e1)


def best_step_length(e0, e1, e2, t_max: float = 2.0) -> tuple[float, float]:
    """Global minimiser on ``[0, t_max]`` of ``||e0 - t e1 - t^2 e2||`` and its value
    (the compiled :func:`~pmuse_opt.solvers.step_kernels.best_step`)."""
    e0, e1, e2 = (np.ascontiguousarray(v, dtype=np.float64) for v in (e0, e1, e2))
    t, v = best_step(e0, e1, e2, float(t_max), np.empty(3))
    return float(t), float(v)


def check_step_options(t_max, max_rejects) -> None:
    """Refuse ``t_max <= 0`` or ``max_rejects < 1`` (also for :class:`~.frames.FrameSolver`)."""
    if not t_max > 0 or max_rejects < 1:
        raise SolverError(f"curvilinear needs t_max > 0 and max_rejects >= 1; got "
                          f"t_max={t_max}, max_rejects={max_rejects}")


def _direction(problem: Problem, x, eps, y, solve, *, alpha, t_max, correction):
    """Steps 2-3 from the direction ``y``: the geodesic correction ``c = solve(-q(y))``
    with the same factor, both candidates scored by their exact step length.  Returns
    ``(d, e1, t, pred_cost, corrected)`` with ``e1 = A d`` and ``pred_cost`` the exact
    ``||eps(x + t d)||`` by (C1)."""
    e1, qy = problem.directional(x, y)   # A y and q(y), one pass over the forms
    t, pred_cost = best_step_length(eps, e1, qy, t_max)
    d, corrected = y, False
    if correction:
        try:
            c = solve(-qy)
        except SingularSystem:  # the direction stands without its correction
            c = None
        if c is not None and np.linalg.norm(c) <= alpha * np.linalg.norm(y):
            dc = y + c
            e1c, e2c = problem.directional(x, dc)
            if eps @ e1c > 0:
                tc, pc = best_step_length(eps, e1c, e2c, t_max)
                if pc < pred_cost:
                    d, e1, t, pred_cost, corrected = dc, e1c, tc, pc, True
    return d, e1, t, pred_cost, corrected


def solve_curvilinear(problem: Problem, *, tol, xtol, max_iter, callback=None,
                      lam0=1e-12, alpha=0.75, t_max=2.0, max_rejects=40,
                      correction=True, chord=True):
    """The curvilinear method (module docstring); ``chord=False`` confirms convergence
    with a fresh factorization instead of the chord step of step 6, and takes no first
    step with a handed-over factor (step 7)."""
    check_step_options(t_max, max_rejects)

    def one(x, eps, st):
        A = problem.jacobian(x)
        cost2 = float(eps @ eps)
        prev = st.pop("chord", None)
        if prev is not None:  # step 6: converged? the previous factor answers
            try:
                y = prev.step_at(A, eps)
            except SingularSystem:
                y = None
            if y is not None:
                _, pred = best_step_length(eps, *problem.directional(x, y), t_max)
                if np.sqrt(cost2) - pred <= 1e-14 * np.sqrt(cost2):
                    st["end_factor"] = prev   # for a next solve from here (step 7)
                    return Step(x, eps, stalled=True, counts={"chord_checks": 1})
        start = st.pop("start_factor", None)
        if start is not None:  # step 7: the first step with the factor that ended the last solve
            try:
                d, e1, t, pred_cost, corrected = _direction(
                    problem, x, eps, start.step_at(A, eps), lambda r: start.step_at(A, r),
                    alpha=alpha, t_max=t_max, correction=correction)
            except SingularSystem:
                t = 0.0
            if t >= SHORT_STEP and pred_cost < np.sqrt(cost2):
                xn = x + t * d
                en = problem.trial_residual(xn)
                if float(en @ en) < cost2:
                    if t * np.linalg.norm(d) <= 1e-6 * (1.0 + np.linalg.norm(xn)):
                        st["chord"] = start
                    return Step(xn, en, damping=0.0, record={"step_lengths": t},
                                counts={"corrections_used": int(corrected), "start_chords": 1})
            # not a good step: the regular iteration from the same point
        system = problem.system(A)
        scale = system.scale
        if "lam" not in st:
            st["lam"] = lam0 * scale
        rejects = 0
        for _ in range(max_rejects):
            lam = st["lam"] if st["lam"] >= 1e-14 * scale else 0.0
            try:
                F = system.factor(lam)
                y = F.step(eps)
            except SingularSystem:
                st["lam"] = max(4 * st["lam"], 1e-10 * scale)
                rejects += 1
                continue
            d, e1, t, pred_cost, corrected = _direction(problem, x, eps, y, F.step, alpha=alpha,
                                                        t_max=t_max, correction=correction)
            if np.sqrt(cost2) - pred_cost <= 1e-14 * np.sqrt(cost2):
                break  # the exact model predicts no decrease beyond rounding: converged
            if t > 0.0 and pred_cost < np.sqrt(cost2):
                xn = x + t * d
                en = problem.trial_residual(xn)   # and the Jacobian at xn, same pass
                new2 = float(en @ en)
                if new2 < cost2:
                    rho = gain_ratio(cost2, new2, pred_cost ** 2)
                    if t < SHORT_STEP:  # step 4, eq. C2
                        s = _rayleigh(system, problem.w, e1) / float(np.linalg.norm(d))
                        lam_t = (1.0 / float(t) - 1.0) * s * s  # Python floats: inf, no warning
                        if lam_t < math.inf:
                            st["lam"] = max(st["lam"], lam_t)
                    elif rho > 0.75:
                        st["lam"] /= 5.0
                    elif rho < 0.25:
                        st["lam"] = max(2 * st["lam"], 1e-12 * scale)
                    if (chord and lam == 0.0 and not problem.precise.any()
                            and t * np.linalg.norm(d) <= 1e-6 * (1.0 + np.linalg.norm(xn))):
                        st["chord"] = F
                    return Step(xn, en, damping=lam,
                                record={"step_lengths": t},
                                counts={"corrections_used": int(corrected),
                                        "rejections": rejects})
            rejects += 1
            if np.linalg.norm(d) <= 1e-14 * (1.0 + np.linalg.norm(x)):
                break  # rounding level: no representable step decreases ||eps||
            st["lam"] = max(4 * st["lam"], 1e-10 * scale)
        if problem.precise.any():  # step 5: a small exact Gauss-Newton step finishes
            try:
                y = system.factor(0.0).step(eps)
            except SingularSystem:
                y = None
            ny, nx = (np.inf if y is None else float(np.linalg.norm(y))), float(np.linalg.norm(x))
            if 1e-14 * (1.0 + nx) < ny <= 1e-6 * (1.0 + nx):
                xn = x + y
                return Step(xn, problem.residual(xn), damping=0.0,
                            record={"step_lengths": 1.0},
                            counts={"rejections": rejects, "polish": 1})
        return Step(x, eps, stalled=True, counts={"rejections": rejects})

    state = {"info": {"corrections_used": 0, "rejections": 0, "chord_checks": 0,
                      "start_chords": 0, "step_lengths": np.zeros(0)}}
    free = None if problem.fixed.size == 0 else problem.free
    if chord and lam0 == 0.0 and not problem.precise.any():
        start = problem.plan.take_factor(problem.z0, free, problem.w)  # step 7
        if start is not None:
            state["start_factor"] = start
    res = run_iterations(problem, one, tol=tol, xtol=xtol, max_iter=max_iter,
                         callback=callback, method="curvilinear", state=state)
    end = state.get("end_factor")
    if end is not None and res.status == 3:
        problem.plan.hand_over_factor(problem.z_of(res.x[problem.free]), free, problem.w, end)
    return res
