r"""Pieces shared by every solver: residual, Jacobian, curvature, termination, result.

Notation (used by every method module)
--------------------------------------
``z = (x; 1)`` is the homogenised state, ``W = diag(w)`` the weights (``1/sigma``),
``b`` the targets.  For the free coordinates ``x_f`` of ``x``:

* residual   ``eps(x) = W b - W \tilde A (z \otimes z)``   (paper, below eq. 5);
* Jacobian   ``A = 2 W \tilde A [I \otimes z][I; 0]`` restricted to free columns, so that
  ``eps(x + y) = eps - A y - W \tilde A (y \otimes y)`` **exactly** (every residual is
  quadratic; ``y`` is zero on fixed coordinates);
* curvature  ``q(y) = W \tilde A (y \otimes y)`` = ``w * model.evaluate((y; 0))``.

Termination (one test for all methods, :func:`check_termination`).  Every test is
relative to the data's scale, so that a uniform scaling of the weights (every sigma times
``c``) changes none of them:

* status 1 — ``||eps|| <= tol`` (Algorithm I, step 1), default :func:`default_tol`;
* status 2 — ``||y|| / (1 - rho) <= xtol (xtol + ||x||)``: the estimated remaining error
  is below ``xtol`` relative, ``rho`` the observed contraction of the last steps
  (:func:`contraction`).  For a linearly convergent method such as Algorithm I
  ``||x_k - x*|| ~ ||y_k|| / (1 - rho)``; for a quadratically convergent one ``rho ~ 0``
  and the test is the usual step test;
* status 3 — no step decreases ``||eps||`` any more (rounding level) — success.
  ``success`` means a stationary point of ``||eps||``, not a zero residual: check
  ``cost`` (a lifted polynomial system can stall at a stationary point that is not a root);
* status 0 — ``max_iter`` reached;  status -1 — non-finite iterate;
  status -2 — a linear system of the step is singular;
  status -3 — :func:`pmuse_opt.solve` found that a point reported with status 2 or 3 is
  not stationary (:func:`verify_stationary`), e.g. a fixed point of ALS;
  status -4 — :meth:`pmuse_opt.Estimator.estimate` found that a converged point is the
  trivial stationary point near ``V = 0`` (every measurement is quadratic in ``V``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from ..quadratic import QuadraticModel
import pmuse_opt.solvers.step_kernels as _sk
from ._checks import check_model, check_weight_range, fixed_indices, safe_norm
from ..linalg.normal import (PRECISE_WEIGHT_RATIO, DampedSystem, NormalSolver, SingularSystem,
                             free_partners, precise_rows, use_dense)

__all__ = ["SolvePlan", "Problem", "History", "SolveResult", "Step", "run_iterations", "STATUS_MESSAGES",
           "convergence_order", "contraction", "check_termination", "gain_ratio",
           "make_result", "verify_stationary", "STATIONARY_RTOL", "data_scale", "default_tol",
           "TOL_RTOL", "ROOT_RTOL"]

STATUS_MESSAGES = {
    1: "||eps|| <= tol",
    2: "estimated remaining error ||y|| / (1 - rho) below xtol * (xtol + ||x||)",
    3: "no step decreases ||eps|| any more (rounding level)",
    0: "maximum number of iterations reached",
    -1: "non-finite iterate",
    -2: "singular linear system in the step",
    -3: "the steps vanished at a point that is not stationary (||A^T eps|| or the Gauss-Newton "
        "step from it is not small)",
    -4: "converged to the trivial stationary point near V = 0 (median |V| below 0.1 p.u.)",
    -5: "not observable: without the snapshot's missing readings (NaN values) the meters do "
        "not determine the state; no estimate",
}


@dataclass(frozen=True)
class History:
    """Per-iteration record; entry 0 is the starting point (step and damping NaN).

    Attributes
    ----------
    cost : ndarray      ``||eps_k||``
    step : ndarray      ``||x_k - x_{k-1}||``
    damping : ndarray   the method's damping (``mu`` for Algorithm I, ``lambda`` for LM)
    seconds : ndarray   wall time of the iteration
    """

    cost: np.ndarray
    step: np.ndarray
    damping: np.ndarray
    seconds: np.ndarray

    def __len__(self) -> int:
        return int(self.cost.size)


@dataclass(frozen=True)
class SolveResult:
    """Result of :func:`pmuse_opt.solve` (one type for every method).

    Attributes
    ----------
    x : ndarray
        The unknowns (length ``n``, fixed coordinates included), without the homogenising 1.
    success : bool
    status : int
        See :data:`STATUS_MESSAGES`.
    message : str
    nit : int
        Number of iterations (accepted steps).
    cost : float
        ``||eps||`` at ``x``.
    history : History
    info : dict
        Method-specific: ``method``, ``order`` and ``rate`` (measured on the tail of the
        step norms), ``mu`` for Algorithm I, ...
    """

    x: np.ndarray
    success: bool
    status: int
    message: str
    nit: int
    cost: float
    history: History = field(repr=False)
    info: Mapping[str, Any] = field(default_factory=dict, repr=False)

    @property
    def z(self) -> np.ndarray:
        """The homogenised point ``(x; 1)``."""
        return np.append(self.x, 1.0)


class SolvePlan:
    r"""What repeated solves on one model's pattern share; held by the caller.

    The pattern of the weighted Jacobian ``A`` depends on the forms and the free columns
    only.  Per set of free columns a plan keeps the :class:`~pmuse_opt.linalg.NormalSolver`
    (products planned, symbolic analysis done), so that a next solve (a snapshot, a frame,
    a bad-data round) does only numeric work.  It also carries, each taken once and keyed
    by ``z``, ``free`` and ``w`` (not the targets), a handed-over Jacobian
    (:meth:`hand_over`) and factor (:meth:`hand_over_factor`).  :func:`pmuse_opt.solve`
    without a plan makes a private one.

    Parameters
    ----------
    model : QuadraticModel
        The plan serves this model and its :meth:`~pmuse_opt.QuadraticModel.with_target`
        copies (the same forms: the same ``rows`` array); any other model is refused.
    """

    def __init__(self, model: QuadraticModel):
        check_model(model)
        self._rows, self._pairs = model.rows, model.pairs
        self._shape = (model.m, model.n)
        self._normals: dict = {}
        self._handed = None
        self._factor = None

    def serves(self, model) -> bool:
        """Whether ``model`` is the plan's model or a ``with_target`` copy (the same arrays)."""
        return (isinstance(model, QuadraticModel) and model.rows is self._rows
                and (model.m, model.n) == self._shape)

    def check(self, model) -> None:
        """:class:`SolverError` unless the plan :meth:`serves` ``model``."""
        if not self.serves(model):
            raise SolverError("`plan` was made for another model (a SolvePlan serves the model "
                              "it was made for and its with_target copies)")

    def normal(self, free=None) -> NormalSolver:
        """The :class:`NormalSolver` of the Jacobian on the columns ``free`` (sorted
        int64; ``None``: all), made on first use."""
        key = b"" if free is None else np.asarray(free, dtype=np.int64).tobytes()
        ns = self._normals.get(key)
        if ns is None:
            ns = self._normals[key] = NormalSolver()
            ns.partners = free_partners(self._pairs, free)
        return ns

    def hand_over(self, z, free, w, J) -> None:
        """Keep ``J = W J(z)[:, free]`` (sparse, made read-only) for the next :meth:`take`
        at the same ``z``, ``free`` and ``w``: the observability test's, or a solve's last."""
        J.data.flags.writeable = False
        self._handed = _keyed(z, free, w, J)

    def take(self, z, free, w):
        """The handed-over Jacobian if keyed by ``z``, ``free``, ``w`` (once), else None."""
        h, self._handed = self._handed, None
        return _unkeyed(h, z, free, w)

    def hand_over_factor(self, z, free, w, factor) -> None:
        """Keep the factor that confirmed convergence at ``z`` (steps 6-7 of
        :mod:`pmuse_opt.solvers.curvilinear`) for the next :meth:`take_factor`."""
        self._factor = _keyed(z, free, w, factor)

    def take_factor(self, z, free, w):
        """The handed-over factor if keyed by ``z``, ``free``, ``w`` (once), else None."""
        h, self._factor = self._factor, None
        return _unkeyed(h, z, free, w)


def check_plan(plan) -> None:
    """Refuse a ``plan`` that is neither None nor a :class:`SolvePlan`."""
    if plan is not None and not isinstance(plan, SolvePlan):
        raise SolverError(f"`plan` must be a pmuse_opt.solvers.SolvePlan; got "
                          f"{type(plan).__name__}")


def _keyed(z, free, w, value):
    """``(z, free, w, value)`` with copies of the keys."""
    return (np.array(z, dtype=float), None if free is None else np.array(free, dtype=np.int64),
            np.array(w, dtype=float), value)


def _unkeyed(h, z, free, w):
    """The value of the record ``h`` of :func:`_keyed` if its keys equal ``z``, ``free``,
    ``w`` (bit for bit), else None."""
    if h is None or not np.array_equal(h[0], z) or not np.array_equal(h[2], w):
        return None
    if (h[1] is None) != (free is None) or (free is not None and not np.array_equal(h[1], free)):
        return None
    return h[3]


class Problem:
    """A weighted quadratic least-squares problem with some coordinates fixed.

    Residual, Jacobian, curvature, and the one step kernel :meth:`system` (eq. K1 of
    :mod:`pmuse_opt.linalg.normal`, precise measurements as constraints by K2).

    Parameters
    ----------
    model : QuadraticModel
    weights : ndarray, shape (m,)
        Positive, finite, within :data:`~._checks.WEIGHT_MIN` .. ``WEIGHT_MAX`` (``w^2`` a
        normal float64; else :class:`~pmuse_opt.errors.ModelError` naming the measurement).
    x0 : ndarray, shape (n,)
    fixed : array of int
        Coordinates of ``x`` kept at their ``x0`` values.
    plan : SolvePlan, optional
        The caller's :class:`SolvePlan` for ``model`` (the symbolic work of earlier solves on
        its pattern); default a new one, private to this problem.
    """

    def __init__(self, model: QuadraticModel, weights, x0, fixed=(), plan: SolvePlan | None = None):
        self.model = model
        self.w = model.check_weights(weights)
        check_weight_range(model, self.w)
        self.wb = self.w * model.b
        n = model.n
        fixed = np.unique(fixed_indices(fixed, n))
        mask = np.ones(n, dtype=bool)
        mask[fixed] = False
        if not mask.any():
            raise SolverError("`fixed` pins every coordinate: nothing left to solve for")
        self.fixed = fixed
        self.free = np.flatnonzero(mask)
        self._cols = None if fixed.size == 0 else self.free  # the Jacobian's columns
        self.z0 = np.append(np.asarray(x0, dtype=float), 1.0)
        self._mu = None
        self.dense = use_dense(model.m, self.free.size)
        self.plan = SolvePlan(model) if plan is None else plan
        self.plan.check(model)
        self.normal = NormalSolver() if self.dense else self.plan.normal(self._cols)
        self.precise = precise_rows(self.w)
        self._last_jacobian = None
        self._trial_jacobian = None
        self._last_residual = None
        self._data_scale = None

    @property
    def n_free(self) -> int:
        return int(self.free.size)

    @property
    def data_scale(self) -> float:
        """:func:`data_scale` of this problem (computed once: the default ``tol`` and the
        stationarity check use it)."""
        if self._data_scale is None:
            self._data_scale = data_scale(self.wb, self.w, self.precise)
        return self._data_scale

    def hand_over_jacobian(self, xf: np.ndarray) -> None:
        """Hand the last sparse Jacobian to the plan (:meth:`SolvePlan.hand_over`) if it
        was computed at ``xf`` (the solve's final point)."""
        last = self._last_jacobian
        if self.dense or last is None or not np.array_equal(last[0], xf):
            return
        self.plan.hand_over(self.z_of(xf), self._cols, self.w, last[1])

    def z_of(self, xf: np.ndarray) -> np.ndarray:
        z = self.z0.copy()
        z[self.free] = xf
        return z

    def residual(self, xf: np.ndarray) -> np.ndarray:
        """``eps = W b - W h(z)``.  The last one is kept: asked again at the same point
        (the final stationarity check), a copy of it is returned."""
        last = self._last_residual
        if last is not None and np.array_equal(last[0], xf):
            return last[1].copy()
        eps = self.model._evaluate_weighted(self.z_of(xf), self.w, self.wb)
        self._last_residual = (np.array(xf, dtype=float, copy=True), eps.copy())
        return eps

    def trial_residual(self, xf: np.ndarray) -> np.ndarray:
        """:meth:`residual` at a trial point; on the sparse path the Jacobian there comes
        from the same pass over the forms (Euler's identity ``h_i = sum_a z_a (M_i z)_a``)
        and is kept for :meth:`jacobian` at that point, once it is accepted."""
        if self.dense:
            return self.residual(xf)
        eps, J = self.model._residual_jacobian(self.z_of(xf), self._cols, self.w, self.wb)
        key = np.array(xf, dtype=float, copy=True)
        self._last_residual = (key, eps.copy())
        self._trial_jacobian = (key, J)
        return eps

    def jacobian(self, xf: np.ndarray):
        """``A = 2 W \\tilde A [I (x) z][I; 0]`` on the free columns.

        Dense (ndarray) when ``self.dense`` (:func:`~pmuse_opt.linalg.normal.use_dense`),
        else sparse CSR with the model's fixed pattern.  Asked again at the same point,
        the same object is returned (treat it as read-only).
        """
        last = self._last_jacobian
        if last is not None and np.array_equal(last[0], xf):
            return last[1]  # the same point again (the methods' last step, the final check)
        trial = self._trial_jacobian
        if trial is not None and np.array_equal(trial[0], xf):
            self._last_jacobian, self._trial_jacobian = trial, None
            return trial[1]  # computed with the residual at this (accepted) trial point
        if self.dense:
            J = self.w[:, None] * self.model.jacobian(self.z_of(xf), self._cols, dense=True)
        else:  # W J in one pass, on the model's cached (read-only) index arrays
            z = self.z_of(xf)
            J = self.plan.take(z, self._cols, self.w)
            if J is None:
                J = self.model._jacobian_shared(z, self._cols, self.w)
        self._last_jacobian = (np.array(xf, dtype=float, copy=True), J)
        return J

    def system(self, A) -> DampedSystem:
        """The damped least-squares system (K1) at the Jacobian ``A`` of an iterate (the
        first sparse call plans the products, :meth:`NormalSolver.prepare`)."""
        if not self.dense and self.normal.plan is None:
            self.normal.prepare(A)
        return DampedSystem(A, self.w, self.normal, self.precise)

    def damped_step(self, A, eps, lam: float = 0.0) -> np.ndarray:
        """``y = argmin ||eps - A y||^2 + lam ||y||^2`` (raises ``SingularSystem``)."""
        return self.system(A).factor(lam).step(eps)

    def curvature(self, yf: np.ndarray) -> np.ndarray:
        """``q(y) = W \\tilde A (y (x) y)`` for a step on the free coordinates."""
        y = np.zeros(self.model.n + 1)
        y[self.free] = yf
        return self.model._evaluate_weighted(y, self.w)

    def directional(self, xf: np.ndarray, yf: np.ndarray):
        """``(A y, q(y))`` at the free coordinates ``xf`` for a step ``yf``, in one pass
        over the forms (``A y = 2 W z^T M_i y`` without forming ``A``), so that
        ``eps(x + t y) = eps - t A y - t^2 q(y)`` (eq. C1 of the curvilinear method)."""
        y = np.zeros(self.model.n + 1)
        y[self.free] = yf
        return self.model._directional_weighted(self.z_of(xf), y, self.w)

    @property
    def mu(self) -> float:
        """``||W \\tilde A||_2`` of the whole model (the paper's damping)."""
        if self._mu is None:
            self._mu = self.model.spectral_norm(self.w)
        return self._mu

    def full(self, xf: np.ndarray) -> np.ndarray:
        return self.z_of(xf)[:-1]


#: default ``tol`` relative to the data: ``||eps|| <= TOL_RTOL * data_scale``
TOL_RTOL = 1e-12
#: a residual at rounding level (a root) for the stationarity check
ROOT_RTOL = 1e-8


def data_scale(wb, w, precise=None) -> float:
    """The scale of the weighted data: ``||W b||`` over the rows that are not precise
    (the mask ``precise``, :func:`~pmuse_opt.linalg.normal.precise_rows`), or ``||w||`` of
    those rows when their targets are all 0, without overflow
    (:func:`~pmuse_opt.solvers.step_kernels.data_scale`).

    Scales like the weights, so tests against it are invariant under a uniform scaling
    of the sigmas.  The precise rows are left out: a meter of sigma 1e-20 and value 0.5
    would make ``||W b||`` 5e19 and the default ``tol`` 5e7.
    """
    wb, w = np.asarray(wb, dtype=float), np.asarray(w, dtype=float)
    if precise is not None and precise.any() and not precise.all():
        wb, w = wb[~precise], w[~precise]
    return float(_sk.data_scale(np.ascontiguousarray(wb), np.ascontiguousarray(w)))


def default_tol(problem: "Problem") -> float:
    """The default ``tol`` of status 1, ``TOL_RTOL * data_scale``, with no absolute floor
    (a floor would make the test depend on the scale of the sigmas)."""
    return TOL_RTOL * problem.data_scale


def gain_ratio(cost2: float, new_cost2: float, linear_cost2: float) -> float:
    """Actual over predicted decrease, ``(||eps||^2 - ||eps_new||^2) / (||eps||^2 - ||eps - A y||^2)``.

    0 when the linear model predicts no decrease (``linear_cost2 >= cost2``).
    """
    pred = cost2 - linear_cost2
    return (cost2 - new_cost2) / pred if pred > 0 else 0.0


@dataclass
class Step:
    """What a method's step function returns to the driver.

    ``record``: per-step numbers (``{"step_length": t}``), collected into arrays in ``info``
    (one entry per accepted step); ``counts`` are added up into ``info``.
    """

    x: np.ndarray            # new free coordinates
    eps: np.ndarray          # residual at the new point
    damping: float = np.nan
    stalled: bool = False    # True: no decrease possible; x, eps are the old ones
    singular: bool = False   # True: the step's linear system was singular
    record: Mapping[str, float] = field(default_factory=dict)
    counts: Mapping[str, int] = field(default_factory=dict)


def contraction(steps) -> float:
    """Observed contraction ``rho`` of the last four step norms; 0 until four steps exist
    (the compiled :func:`~pmuse_opt.solvers.step_kernels.contraction` of the frame loop)."""
    s = np.asarray(steps[-4:], dtype=float)
    if s.size < 4:
        return 0.0
    return float(_sk.contraction(s[0], s[1], s[2], s[3], 4))


def check_termination(cost, step_norm, x_norm, *, tol, xtol, rho=0.0) -> int | None:
    """The status (-1, 1 or 2) of the module docstring's test, else None: the compiled
    :func:`~pmuse_opt.solvers.step_kernels.termination` of the frame loop."""
    status = _sk.termination(float(cost), np.nan if step_norm is None else float(step_norm),
                             float(x_norm), float(tol), float(xtol), float(rho))
    return None if status == _sk.GO_ON else int(status)


def convergence_order(steps: np.ndarray, floor: float = 0.0) -> tuple[float, float]:
    """Measured local order and rate from the tail of the step norms.

    With ``s_k = ||x_k - x_{k-1}||`` (a proxy for the error), the order is the median
    of ``log(s_{k+1}/s_k) / log(s_k/s_{k-1})`` over the last three usable triples and
    the rate the median of ``s_{k+1}/s_k`` over the last five usable pairs; steps at
    or below ``floor`` (the rounding level, ``1e-11 (1 + ||x||)`` in the driver) are
    not used.  NaN when too short.
    """
    s = np.asarray(steps, dtype=float)
    s = s[np.isfinite(s) & (s > floor)]
    rate = float(np.median((s[1:] / s[:-1])[-5:])) if s.size >= 2 else float("nan")
    num, den = np.log(s[2:] / s[1:-1]), np.log(s[1:-1] / s[:-2])
    usable = den < -1e-3  # a decreasing step, not by rounding only
    orders = num[usable] / den[usable]
    order = float(np.median(orders[-3:])) if orders.size else float("nan")
    return order, rate


StepFn = Callable[[np.ndarray, np.ndarray, dict], Step]


def make_result(problem: Problem, xf: np.ndarray, *, status: int, nit: int, cost: float,
                history: History, method: str,
                info: Mapping[str, Any] | None = None) -> SolveResult:
    """The one constructor of :class:`SolveResult` (every method, adapters included).

    Adds ``method``, the measured ``order`` and ``rate`` (:func:`convergence_order` on
    the step norms of ``history``, rounding-level steps excluded), ``n_free``, ``fixed``
    and ``precise`` (measurements handled as constraints) to ``info``.
    """
    x = problem.full(xf)
    order, rate = convergence_order(history.step[1:],
                                    floor=1e-11 * (1.0 + float(np.linalg.norm(x))))
    out = {"method": method, "order": order, "rate": rate, "n_free": problem.n_free,
           "fixed": problem.fixed.copy(), "precise": np.flatnonzero(problem.precise)}
    out.update(info or {})
    return SolveResult(x=x, success=status in (1, 2, 3), status=status,
                       message=STATUS_MESSAGES[status], nit=nit, cost=cost,
                       history=history, info=out)


def run_iterations(problem: Problem, step_fn: StepFn, *, tol: float | None, xtol: float,
                   max_iter: int, callback=None, method: str = "",
                   state: dict | None = None) -> SolveResult:
    """Drive a method: history, callback, termination, and the result object.

    ``step_fn(x, eps, state)`` performs one iteration from the free coordinates ``x``
    with residual ``eps`` and returns a :class:`Step`; ``state`` is a dict the method
    may use to carry damping between iterations (``state["info"]``, if present, is
    copied into the result's ``info``).  ``tol=None`` is :func:`default_tol`.
    """
    state = {} if state is None else state
    if tol is None:
        tol = default_tol(problem)
    x = problem.z0[problem.free].copy()
    eps = problem.residual(x)
    cost = float(np.linalg.norm(eps))
    costs, steps, damps, secs = [cost], [np.nan], [np.nan], [0.0]
    records: dict[str, list] = {}
    counts: dict[str, int] = {}
    status = check_termination(cost, None, float(np.linalg.norm(x)), tol=tol, xtol=xtol)
    nit = 0
    while status is None and nit < max_iter:
        t0 = time.perf_counter()
        st = step_fn(x, eps, state)
        for k, v in st.counts.items():
            counts[k] = counts.get(k, 0) + int(v)
        if st.singular:
            status = -2
            break
        if st.stalled:
            status = 3
            break
        step_norm = float(np.linalg.norm(st.x - x))
        x, eps = st.x, st.eps
        cost = float(np.linalg.norm(eps))
        nit += 1
        costs.append(cost)
        steps.append(step_norm)
        damps.append(float(st.damping))
        secs.append(time.perf_counter() - t0)
        for k, v in st.record.items():
            records.setdefault(k, []).append(v)
        if callback is not None:
            callback(nit, problem.full(x), cost)
        status = check_termination(cost, step_norm, float(np.linalg.norm(x)),
                                   tol=tol, xtol=xtol, rho=contraction(steps[1:]))
    if status is None:
        status = 0
    history = History(cost=np.array(costs), step=np.array(steps), damping=np.array(damps),
                      seconds=np.array(secs))
    info = dict(state.get("info", {}))
    info.update(counts)
    info.update({k: np.asarray(v) for k, v in records.items()})
    return make_result(problem, x, status=status, nit=nit, cost=cost, history=history,
                       method=method, info=info)


#: a WLS point is stationary when ||A^T eps|| <= STATIONARY_RTOL ||A||_F ||eps||
STATIONARY_RTOL = 1e-6


def verify_stationary(problem: Problem, xf: np.ndarray) -> tuple[bool, dict]:
    """Whether the free coordinates ``xf`` are a stationary point of ``||eps||``.

    ``||A^T eps|| <= STATIONARY_RTOL ||A||_F ||eps||``, or a residual at rounding level
    (``||eps|| <= ROOT_RTOL * data_scale``, ``1e-8 ||W b||``: a root).  Both tests are
    invariant under a uniform scaling of the weights; the norms are taken without
    overflow (``A^T eps`` scales like ``w^2``).  With precise measurements (constraints,
    whose weighted residuals are rounding amplified by their weights) the test is that
    the Gauss–Newton step from the point is negligible, ``||y|| <= 1e-6 (1 + ||x||)``.  So
    is it when the heavy rows are the majority (none above ``PRECISE_WEIGHT_RATIO`` times
    the median, some above that multiple of the smallest weight: PMUs at most buses beside
    down-weighted SCADA), the step undamped, by (K1) or, where that is singular, with the
    heavy rows as its constraints: the gradient test cannot see the light rows there, and
    a bus that only they determine was accepted 0.6 p.u. from the minimiser (case118,
    SCADA weights times 1e-7).
    Returns ``(ok, info)`` with ``gradient_norm`` or ``gauss_newton_step`` in ``info``.
    """
    eps = problem.residual(xf)
    cost = safe_norm(eps)
    if cost <= ROOT_RTOL * problem.data_scale:
        return True, {}
    A = problem.jacobian(xf)
    if problem.precise.any():
        try:
            system = problem.system(A)
            try:
                y = system.factor(0.0).step(eps)
            except SingularSystem:  # rank deficient at the point: a tiny damping
                y = system.factor(1e-10 * system.scale).step(eps)
        except SingularSystem:
            y = np.full(xf.shape, np.inf)   # no step can be computed: not verified
    elif problem.w.max() > PRECISE_WEIGHT_RATIO * problem.w.min():
        # (K1), else the heavy rows as constraints (QR when dense, (K2)); undamped: a
        # damping would hide the directions that only the light rows see
        if not problem.dense and problem.normal.plan is None:
            problem.normal.prepare(A)
        heavy = problem.w > PRECISE_WEIGHT_RATIO * problem.w.min()
        y = np.full(xf.shape, np.inf)   # no step can be computed: not verified
        for rows in (np.zeros_like(heavy), heavy):
            try:
                y = DampedSystem(A, problem.w, problem.normal, rows).factor(0.0).step(eps)
                break
            except SingularSystem:
                pass
    else:
        g = safe_norm(A.T @ eps)
        a_norm = safe_norm(A.data if sp.issparse(A) else A)
        return g <= STATIONARY_RTOL * a_norm * cost, {"gradient_norm": g}
    measure = float(np.linalg.norm(y))
    return measure <= 1e-6 * (1.0 + float(np.linalg.norm(xf))), {"gauss_newton_step": measure}


#: the most second-order corrections of one trial point (each at least halves the
#: precise rows' largest residual)
MAX_CORRECTIONS = 8


def restore_precise(F, A, eps, s, e, precise, curvature):
    """The trial step ``s`` (residual ``e = eps - A s - q(s)``) moved back onto the precise
    rows by chord Gauss–Newton steps ``s <- s + F.step(e on the precise rows, 0 elsewhere)``
    with the iteration's factor ``F`` (eq. SOC of :mod:`.huber`; Fletcher's second-order
    correction, repeated); each one kept only while
    it halves ``max |e_i|`` over the precise rows.  Returns ``(s, e, corrections)``."""
    v = float(np.abs(e[precise]).max())
    for k in range(MAX_CORRECTIONS):
        try:
            s_k = s + F.step(np.where(precise, e, 0.0))
        except SingularSystem:
            return s, e, k
        e_k = eps - A @ s_k - curvature(s_k)
        v_k = float(np.abs(e_k[precise]).max())
        if not v_k <= 0.5 * v:
            return s, e, k
        s, e, v = s_k, e_k, v_k
    return s, e, MAX_CORRECTIONS
