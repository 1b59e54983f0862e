r"""One front door, :func:`solve`, for every least-squares method over a QuadraticModel.

``solve`` validates its arguments, builds the shared :class:`~._core.Problem`
(residual, Jacobian, curvature) and dispatches through :data:`METHODS`; each method
lives in its own module and uses only the shared pieces.  The linear algebra of the
steps is :mod:`pmuse_opt.linalg`; a :class:`SolvePlan` held by the caller carries its symbolic
work from one solve to the next.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Callable

from ..errors import SolverError
from ..quadratic import QuadraticModel
from ._checks import (check_finite, check_model, check_options, fixed_indices, nonneg_int,
                      nonneg_number, real_vector)
from ._core import (STATIONARY_RTOL, STATUS_MESSAGES, History, SolvePlan, Problem, SolveResult,
                    check_plan, convergence_order, verify_stationary)
from .als import solve_als
from .curvilinear import check_step_options, solve_curvilinear
from .gauss_newton import solve_gauss_newton
from .huber import check_huber_options, solve_huber
from .lav import check_lav_options, solve_lav
from .lm import check_lm_options, solve_lm
from .paper import check_damping_options, solve_paper, step_svd
from .paper_eq5 import eq5_step_svd, solve_paper_eq5
from .scipy_ls import solve_scipy
from .frames import FRAME_METHODS, FrameResult, FrameSolver

__all__ = ["solve", "METHODS", "CRITERIA", "SolveResult", "History", "Problem", "STATUS_MESSAGES",
           "convergence_order", "DEFAULT_MAX_ITER", "step_svd", "eq5_step_svd",
           "SolvePlan", "FrameSolver", "FrameResult", "FRAME_METHODS",
           "verify_stationary", "STATIONARY_RTOL", "check_solve_arguments"]

#: name -> function(problem, *, tol, xtol, max_iter, callback, **options)
METHODS: dict[str, Callable[..., SolveResult]] = {
    "paper": solve_paper,
    "paper-eq5": solve_paper_eq5,
    "gauss-newton": solve_gauss_newton,
    "als": partial(solve_als, modified=False),
    "modified-als": partial(solve_als, modified=True),
    "lm": solve_lm,
    "curvilinear": solve_curvilinear,
    "scipy-lm": partial(solve_scipy, variant="lm"),
    "scipy-trf": partial(solve_scipy, variant="trf"),
    "lav": solve_lav,
    "huber": solve_huber,
}

#: criterion -> the methods that minimise it: ``"wls"`` (``||eps||_2``) by all but
#: ``"lav"`` (``||eps||_1``) and ``"huber"`` (Huber's function), which have their own.
CRITERIA: dict[str, tuple[str, ...]] = {
    "wls": tuple(m for m in METHODS if m not in ("lav", "huber")),
    "lav": ("lav",),
    "huber": ("huber",),
}

#: name -> the checks of its option values the method makes when it starts, run by
#: :func:`check_solve_arguments` (so an Estimator refuses them when it is built)
VALUE_CHECKS: dict[str, Callable[..., None]] = {
    "paper": lambda step, mu: check_damping_options(step, mu, "paper"),
    "paper-eq5": lambda step, mu: check_damping_options(step, mu, "paper-eq5"),
    "lm": check_lm_options,
    "curvilinear": lambda t_max, max_rejects, **_: check_step_options(t_max, max_rejects),
    "lav": lambda radius, threshold, lp, **_: check_lav_options(radius, threshold, lp),
    "huber": check_huber_options,
}

#: Algorithm I converges linearly (``docs/claims.md``), so it gets a larger budget.
DEFAULT_MAX_ITER = {"paper": 5000, "paper-eq5": 5000, "als": 500, "modified-als": 500}


def solve(model: QuadraticModel, x0, *, weights=None, method: str = "curvilinear",
          fixed=(), tol: float | None = None, xtol: float = 1e-12,
          max_iter: int | None = None, callback=None, b=None, plan: SolvePlan | None = None,
          **options) -> SolveResult:
    r"""Minimise ``||W (b - \tilde A (z \otimes z))||_2`` over ``z = (x; 1)``.

    Parameters
    ----------
    model : QuadraticModel
        Forms ``M_i`` and targets ``model.b``.
    x0 : array_like, shape (n,)
        Starting point (without the homogenising 1, which is never updated).
    weights : array_like, shape (m,), optional
        Diagonal of ``W`` (``1/sigma``); default ones.
    method : str
        One of :data:`METHODS`: ``"paper"`` (Algorithm I, options ``step="svd"|"sparse"``,
        ``mu``), ``"paper-eq5"`` (problem (5) as printed), ``"gauss-newton"``, ``"als"``,
        ``"modified-als"``, ``"lm"``, ``"curvilinear"`` (default),
        ``"scipy-lm"``, ``"scipy-trf"`` minimise ``||eps||_2``; ``"lav"`` minimises
        ``||eps||_1`` and ``"huber"`` Huber's function (option ``huber_c``), see
        :data:`CRITERIA`.
    fixed : sequence of int
        Coordinates of ``x`` kept at their ``x0`` values (e.g. a reference angle); integer
        indices, not a boolean mask (pass ``np.flatnonzero(mask)``).
    tol : float, optional
        Stop when ``||eps|| <= tol`` (Algorithm I, step 1); default ``1e-12 ||W b||``
        (:func:`~._core.default_tol`).
    xtol : float
        Stop when the estimated remaining error is small,
        ``||x_{k+1} - x_k|| / (1 - rho) <= xtol (xtol + ||x_{k+1}||)``, ``rho`` the
        observed contraction (the termination tests: :mod:`pmuse_opt.solvers._core`).
    max_iter : int, optional
        Default 200 (5000 for ``"paper"``/``"paper-eq5"``, 500 for the ALS methods).
    callback : callable, optional
        ``callback(k, x, cost)`` after every iteration.
    b : array_like, optional
        Targets replacing ``model.b``.
    plan : SolvePlan, optional
        A :class:`SolvePlan` of ``model`` held by the caller: its symbolic work (and a
        Jacobian handed over at ``x0``) is reused, and it is handed the Jacobian at the
        final point for a next solve that starts there.
        Default: a new plan for this call (repeated solves: hold one, or use
        :class:`pmuse_opt.Estimator`).
    **options
        Options of the method (e.g. ``step``, ``mu`` for ``"paper"``); an unknown one is
        refused with the list of those the method takes.

    Returns
    -------
    SolveResult
    """
    check_model(model)
    _check_method(method)
    if b is not None:
        model = model.with_target(b)
    x0 = real_vector(x0, "x0")
    if x0.shape != (model.n,):
        raise SolverError(f"`x0` must have shape ({model.n},) (the unknowns without the "
                          f"homogenising 1); got {x0.shape}")
    check_finite(x0, "x0")
    tol, xtol, max_iter, fixed = check_solve_arguments(
        method, model.n, tol=tol, xtol=xtol, max_iter=max_iter, callback=callback, fixed=fixed,
        **options)
    check_plan(plan)
    options = _typed_options(method, options)
    problem = Problem(model, weights, x0, fixed, plan=plan)
    res = METHODS[method](problem, tol=tol, xtol=xtol, max_iter=max_iter,
                          callback=callback, **options)
    if method in CRITERIA["wls"] and res.status in (2, 3):
        res = _check_stationary(problem, res, xtol)
    if plan is not None:  # the caller's plan: the next solve may start where this one ended
        problem.hand_over_jacobian(res.x[problem.free])
    return res


def check_solve_arguments(method: str, n: int, *, tol=None, xtol=1e-12, max_iter=None,
                          callback=None, fixed=(), **options):
    """The checks :func:`solve` makes of the other arguments than the model, ``x0``,
    ``weights``, ``b`` and ``plan``, for callers that solve later (an
    :class:`~pmuse_opt.Estimator` runs them when it is built).

    ``method`` a key of :data:`METHODS`; ``tol`` None or a finite number >= 0, ``xtol`` a
    finite number >= 0, ``max_iter`` None or an integer >= 0, ``callback`` None or
    callable, ``fixed`` as :func:`~._checks.fixed_indices`, ``options`` as
    :func:`~._checks.check_options` and their values as the method checks them when it
    starts (:data:`VALUE_CHECKS`).

    Returns
    -------
    tol : float or None
    xtol : float
    max_iter : int
        The method's default (:data:`DEFAULT_MAX_ITER`, else 200) for None.
    fixed : ndarray of int64

    Raises
    ------
    SolverError
        Naming the argument, what was expected and what arrived.
    """
    _check_method(method)
    if callback is not None and not callable(callback):
        raise SolverError(f"`callback` must be callable; got {type(callback).__name__}")
    tol = None if tol is None else nonneg_number(tol, "tol")
    xtol = nonneg_number(xtol, "xtol")
    if max_iter is None:
        max_iter = DEFAULT_MAX_ITER.get(method, 200)
    max_iter = nonneg_int(max_iter, "max_iter")
    fixed = fixed_indices(fixed, n)
    accepted = check_options(METHODS[method], options, method)
    if method in VALUE_CHECKS:  # the values the method refuses when it starts, now
        VALUE_CHECKS[method](**{k: options.get(k, d) for k, d in accepted.items()})
    return tol, xtol, max_iter, fixed


def _typed_options(method: str, options: dict) -> dict:
    """The (checked) ``options`` as the types of the method's defaults, as
    :class:`~.frames.FrameSolver` takes them: an integral float accepted for an integer
    option (``max_rejects=3.0``) reached ``range()`` as a float (TypeError), and a
    ``numpy.float32`` damping kept float32 arithmetic (NEP 50)."""
    if not options:
        return options
    defaults = OPTION_DEFAULTS[method]
    return {k: type(defaults[k])(v) if isinstance(defaults[k], (bool, int, float, str)) else v
            for k, v in options.items()}


#: name -> its options and their defaults (read once from the method's signature: a call's
#: inspect.signature cost 30 us, a tenth of a 30 Hz frame of IEEE 30)
OPTION_DEFAULTS: dict[str, dict] = {name: check_options(fn, {}, name)
                                    for name, fn in METHODS.items()}


def _check_method(method) -> None:
    if not isinstance(method, str) or method not in METHODS:
        raise SolverError(f"`method` must be one of {sorted(METHODS)}; got {method!r}")


def _check_stationary(problem: Problem, res: SolveResult, xtol: float) -> SolveResult:
    """Status 2/3 claim a stationary point of ``||eps||``: verify it
    (:func:`~._core.verify_stationary`); if not, status -3 and ``success=False`` (the
    message says when a step test looser than the stationarity test ended the run)."""
    ok, extra = verify_stationary(problem, res.x[problem.free])
    info = dict(res.info)
    info.update(extra)
    if ok:
        return dataclasses.replace(res, info=info) if extra else res
    message = STATUS_MESSAGES[-3]
    if res.status == 2 and xtol > STATIONARY_RTOL:
        message += (f"; the run stopped on the step test with xtol = {xtol:g}, looser than "
                    f"the stationarity test ({STATIONARY_RTOL:g}): such a step is not yet "
                    f"at the minimiser; lower xtol (default 1e-12)")
    return dataclasses.replace(res, success=False, status=-3, message=message, info=info)
