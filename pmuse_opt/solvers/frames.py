r"""Warm-started solves of one model over a stream of frames: :class:`FrameSolver`.

A stream (PMU frames at 30 Hz, the monitor's weight on an old SCADA scan) solves

.. math:: x_k = \arg\min_x \|W_k (b_k - \tilde A (z \otimes z))\|_2, \qquad z = (x; 1),

at every frame ``k`` with new targets ``b_k`` and weights ``W_k``, from the previous
frame's estimate.  The forms ``\tilde A`` do not change, so everything symbolic is done
once, when the solver is built.

* **Dense path** (:func:`~pmuse_opt.linalg.normal.use_dense`: up to 400 free unknowns
  and ``m n^2`` up to 4e6, e.g. IEEE 30 with its full SCADA plan, not IEEE 57): one
  compiled call per frame (:mod:`.frame_kernels`), the method's
  decisions in the same order, so the same iterates up to rounding; it confirms
  convergence with a fresh factorization (as ``chord=False``), the general path with the
  chord step of curvilinear step 6 (both stop at the same point).
* **General path**, for larger models and for frames with *precise* measurements
  (constraints, eq. K2): the method's own implementation with this solver's
  :class:`~._core.SolvePlan`.

Termination and the stationarity check of statuses 2 and 3 (else status -3) are
:func:`pmuse_opt.solve`'s; a frame that does not converge is reported with
``success=False``, its state the last iterate.  Algorithm I (``"paper"``) is not offered:
its damping ``||W \tilde A||_2`` depends on each frame's weights; use :func:`pmuse_opt.solve`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SolverError
from .frame_kernels import STATUS_FALLBACK, _pattern_of, prepare_frame, solve_frame
from ..quadratic import QuadraticModel
from ._checks import (check_finite, check_model, check_options, check_weight_range, nonneg_int,
                      nonneg_number, real_vector)
from ._core import (STATUS_MESSAGES, TOL_RTOL, Problem, SolvePlan, check_plan, data_scale,
                    verify_stationary)
from ..linalg.normal import PRECISE_WEIGHT_RATIO, precise_rows, use_dense
from .curvilinear import check_step_options, solve_curvilinear
from .gauss_newton import solve_gauss_newton

__all__ = ["FrameSolver", "FrameResult", "FRAME_METHODS"]

#: the largest count the compiled frame loop takes (``max_iter``, ``max_rejects``)
_INT64_MAX = int(np.iinfo(np.int64).max)

#: the methods a :class:`FrameSolver` runs -> (compiled method code, reference function)
FRAME_METHODS = {"curvilinear": (0, solve_curvilinear), "gauss-newton": (1, solve_gauss_newton)}


@dataclass(frozen=True, eq=False, slots=True)
class FrameResult:
    """One frame's answer.

    Attributes
    ----------
    x : ndarray
        The unknowns (length ``n``, fixed coordinates at their start values).
    success : bool
        ``status in (1, 2, 3)`` (and the stationarity check passed).
    status : int
        A code of :data:`~._core.STATUS_MESSAGES`.
    nit : int
        Accepted iterations.
    cost : float
        ``||eps||`` at ``x``.
    dense : bool
        Whether the compiled dense path solved the frame (False: the general path).
    """

    x: np.ndarray
    success: bool
    status: int
    nit: int
    cost: float
    dense: bool

    @property
    def message(self) -> str:
        return STATUS_MESSAGES[self.status]


class FrameSolver:
    """Solve one :class:`~pmuse_opt.QuadraticModel` for a stream of targets and weights.

    Parameters
    ----------
    model : QuadraticModel
        The forms; its targets ``model.b`` are not used (every frame passes its own).
    method : str
        ``"curvilinear"`` (default) or ``"gauss-newton"`` (:data:`FRAME_METHODS`).
    fixed : sequence of int
        Coordinates kept at their start values in every frame.
    xtol : float
        As in :func:`pmuse_opt.solve`.
    max_iter : int
        Iteration limit per frame (default 200, as :func:`pmuse_opt.solve`).
    plan : SolvePlan, optional
        The plan of ``model`` for the frames that take the general path (default a new
        one, held by this solver for the whole stream).
    **options
        Options of the curvilinear method (``lam0``, ``alpha``, ``t_max``,
        ``max_rejects``, ``correction``, ``chord``; ``chord`` acts on the general path).

    Attributes
    ----------
    dense : bool
        Whether frames take the compiled dense path (else, and for frames with precise
        weights, the general path).
    frames, dense_frames : int
        Frames solved, and of them by the dense path.
    """

    def __init__(self, model: QuadraticModel, *, method: str = "curvilinear", fixed=(),
                 xtol: float = 1e-12, max_iter: int = 200, plan: SolvePlan | None = None,
                 **options):
        check_model(model)
        check_plan(plan)
        if not isinstance(method, str) or method not in FRAME_METHODS:
            raise SolverError(f"`method` must be one of {sorted(FRAME_METHODS)} (Algorithm I "
                              f"and the others: pmuse_opt.solve); got {method!r}")
        self.method = method
        self._code, self._reference = FRAME_METHODS[method]
        allowed = check_options(self._reference, options, method)
        self._options = {k: type(d)(options.get(k, d)) for k, d in allowed.items()}
        # the compiled loop's arguments: curvilinear's (defaults, unused, for Gauss-Newton)
        o = {**check_options(solve_curvilinear, {}, "curvilinear"), **self._options}
        check_step_options(o["t_max"], o["max_rejects"])
        # counts beyond int64 (max_rejects=1e300: "no limit") as the largest int64, which
        # no run reaches: the compiled loop takes int64 (numba refused 1e300 with a
        # TypingError, 2**64 with an OverflowError; solve() takes them as Python ints)
        self._kernel_options = (o["lam0"], o["alpha"], o["t_max"],
                                min(o["max_rejects"], _INT64_MAX),
                                bool(o["correction"]))
        self.xtol = nonneg_number(xtol, "xtol")
        self.max_iter = min(nonneg_int(max_iter, "max_iter"), _INT64_MAX)
        self.model = model
        # validates `fixed` (and the plan) exactly as solve() does
        self.plan = SolvePlan(model) if plan is None else plan
        probe = Problem(model, None, np.zeros(model.n), fixed, plan=self.plan)
        self.fixed, self.free = probe.fixed, probe.free
        self.dense = bool(use_dense(model.m, self.free.size))
        self.frames = 0
        self.dense_frames = 0
        self._z = np.empty(model.n + 1)
        self._wb = np.empty(model.m)
        self._pattern = _pattern_of(model, self.free)
        # the model's cached patterns (the general path's), built once
        z = np.append(np.zeros(model.n), 1.0)
        model.evaluate(z)
        model.jacobian(z, None if self.fixed.size == 0 else self.free)

    def solve(self, x0, b, weights=None, *, tol: float | None = None) -> FrameResult:
        """One frame: minimise ``||W (b - h(z))||`` from ``x0``.

        Parameters
        ----------
        x0 : ndarray, shape (n,)
            Start (the previous frame's estimate).
        b : ndarray, shape (m,)
            The frame's targets, as the model's rows hold them (a correlated pair's
            second row whitened: ``pmuse_opt.model_targets(ms, values)``).
        weights : ndarray, shape (m,), optional
            ``1 / sigma`` of the frame (default ones).
        tol : float, optional
            As in :func:`pmuse_opt.solve` (default ``1e-12 ||W b||``,
            :func:`~._core.default_tol`: relative to the data's scale).

        Returns
        -------
        FrameResult
        """
        m, n = self.model.m, self.model.n
        x0 = real_vector(x0, "x0")
        b = real_vector(b, "b")
        w = np.ones(m) if weights is None else real_vector(weights, "weights")
        if x0.shape != (n,):
            raise SolverError(f"`x0` must have shape ({n},); got {x0.shape}")
        if b.shape != (m,):
            raise SolverError(f"`b` must have one entry per measurement ({m}); got {b.shape}")
        if w.shape != (m,):
            self.model.check_weights(w)  # raises, with the expected shape
        wb = self._wb
        code, wb_norm, wmin, wmax = prepare_frame(x0, b, w, self._z, wb)
        if code:
            self._refuse(code, x0, b, w)
        tol = None if tol is None else nonneg_number(tol, "tol")
        self.frames += 1
        # precise rows are constraints (K2): the general path handles them
        has_precise = wmax > PRECISE_WEIGHT_RATIO * wmin and bool(precise_rows(w).any())
        if has_precise:  # default tol: default_tol of the frame's Problem
            return self._solve_general(x0, b, w, tol)
        if tol is None:  # default_tol; wb_norm is ||W b|| unless it over- or underflowed
            tol = TOL_RTOL * (wb_norm if 0.0 < wb_norm < np.inf else data_scale(wb, w))
        if self.dense:
            out = self._solve_dense(w, wb, tol)
            if out is not None:
                self.dense_frames += 1
                if out.status in (2, 3) and wmax > PRECISE_WEIGHT_RATIO * wmin:
                    # the compiled check is the gradient test, blind to rows 1e3 times
                    # lighter than the rest: verify_stationary's step test decides
                    problem = Problem(self.model.with_target(b), w, x0, self.fixed,
                                      plan=self.plan)
                    if not verify_stationary(problem, out.x[problem.free])[0]:
                        out = FrameResult(x=out.x, success=False, status=-3, nit=out.nit,
                                          cost=out.cost, dense=True)
                return out
        return self._solve_general(x0, b, w, tol)

    def _refuse(self, code, x0, b, w):
        """Raise the error of the first invalid input (``prepare_frame``'s ``code``)."""
        if code == 1:
            check_finite(x0, "x0")
        if code == 2:
            k = int(np.flatnonzero(~np.isfinite(b))[0])
            raise SolverError(f"`b` must be finite; entry {k} ({self.model.label(k)}) is {b[k]}")
        w = self.model.check_weights(w)  # raises ModelError naming the measurement
        check_weight_range(self.model, w)  # ... or outside the representable range
        raise SolverError("invalid weights")  # not reached

    # ------------------------------------------------------------------ paths
    def _solve_dense(self, w, wb, tol):
        z = self._z  # (x0; 1), filled by prepare_frame
        status, nit, cost = solve_frame(self._code, z, self.free, wb, w, *self._pattern,
                                        float(tol), self.xtol, self.max_iter,
                                        *self._kernel_options)
        if status == STATUS_FALLBACK:
            return None
        x = z[:-1].copy()
        return FrameResult(x=x, success=status in (1, 2, 3), status=int(status),
                           nit=int(nit), cost=float(cost), dense=True)

    def _solve_general(self, x0, b, w, tol):
        problem = Problem(self.model.with_target(b), w, x0, self.fixed, plan=self.plan)
        res = self._reference(problem, tol=tol, xtol=self.xtol, max_iter=self.max_iter,
                              **self._options)
        status = res.status
        if status in (2, 3) and not verify_stationary(problem, res.x[problem.free])[0]:
            status = -3
        return FrameResult(x=res.x, success=status in (1, 2, 3), status=int(status),
                           nit=int(res.nit), cost=float(res.cost), dense=False)
