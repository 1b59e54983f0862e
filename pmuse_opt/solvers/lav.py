r"""Least absolute value estimator (``criterion="lav"``) by successive linear programs.

Minimises ``f(x) = ||eps(x)||_1`` with ``eps = W b - W h(z)`` (units of sigma; Irving,
Owen and Sterling, *Power system state estimation using linear programming*, 1978;
Abur and Çelik, *A fast algorithm for the weighted least absolute value state
estimation*, 1991).  At the iterate ``x_k`` with Jacobian ``A`` the step solves the LP

.. math::  \min_{y, u, v}\ 1^T u + 1^T v \quad \text{s.t.}\quad A y + u - v = \varepsilon,
           \qquad u, v \ge 0, \qquad \|y\|_\infty \le \Delta_k ,

i.e. ``min ||eps - A y||_1`` in an infinity-norm trust region, in its dual form

.. math::  \max_{\lambda, s^\pm}\ \varepsilon^T \lambda - \Delta_k 1^T (s^+ + s^-)
           \quad \text{s.t.}\quad A^T \lambda - s^+ + s^- = 0, \qquad
           -1 \le \lambda \le 1, \qquad s^\pm \ge 0

(equal optimal values), whose basis has ``n`` rows instead of ``m``; ``y`` is minus the
multiplier of its ``n`` equality rows.  One HiGHS instance (:class:`LavStepLP`) holds it
for the whole run, warm-started (docs/bad_data.md, "What is computed"): near the solution
the basic ``lambda`` (the LAV vertex) no longer changes and a re-solve takes no pivot; a
new trust radius only changes the costs of ``s^+-``.  The interior-point method is also
the fallback if the simplex method breaks down.  ``lp="linprog"``: :class:`LinprogStepLP`.

The step is accepted when the gain ratio ``(f(x) - f(x + y)) / (f(x) - ||eps - A y||_1)``
exceeds 0.1, with ``f(x + y)`` from the exact residual; the radius doubles after a
very good step that reached the boundary (ratio > 0.75) and is quartered after a poor
one (ratio < 0.25) or a rejection.  It stops when the LP predicts no decrease
(status 3: at the LAV solution ``n`` residuals are zero and the LP step is zero).  A run
from a first ``radius`` below the default 0.1 (1e-15: the LP cannot show a decrease within
it, or the step pass the ``xtol`` test) confirms the first such stop, or step, at a radius
below 0.1 by the LP at 0.1.
If ``max_rejections`` reductions of the radius in one iteration find no accepted step
while the LP still predicts a decrease, the run stops there with ``success=False``
(status -3): that point is not a minimiser.

Precise measurements (zero injections, :func:`~pmuse_opt.linalg.normal.precise_rows`)
are constraints, as in WLS and Huber: their rows are the equalities ``A_i y = eps_i`` of
the LP (their ``lambda_i`` free), scaled to the median weight, and out of the sum; the
gain ratio and the stopping test use the sum of the other rows plus ``mu`` times the
precise rows' violation at that scale (an exact penalty, ``mu`` twice their largest
multiplier so far; the model's value counts the step's linearised violation too).  An LP
whose linearised constraints have no solution in the trust region (a start far from
them) is solved once more with them as terms of weight ``10 mu`` (:meth:`_StepLP.penalise`),
and ``mu`` keeps that value.  In the sum at their weights (1e10) their rounding exceeded
every decrease left.

The result's ``cost`` is ``||eps||_2`` as for every method; ``info``: ``objective``
(``||eps||_1`` of the rows that are not precise), ``rejected`` (the rows with
``|eps_i| > threshold``, precise rows never), ``radius`` (the
final trust radius), ``lp_solves``, ``simplex_iterations`` and ``ipm_solves``.

Scale: HiGHS's tolerances are absolute (feasibility 1e-7, costs beyond 1e20 infinite),
while ``eps`` and ``A`` scale like the weights.  The LP is therefore posed with ``A / s``
and ``eps / s`` (the same minimiser ``y``), ``s = 2^round(log2(0.01 median w))`` — a power
of 2, so exact, and 1 at the default sigma 0.01 p.u.: every sigma times ``c`` poses the
same LP up to a power of 2 (instead of costs below HiGHS's tolerances, ``c = 1e20``, or
beyond its infinity, ``c = 1e-60``).  The stopping test ``pred <= 1e-12 f(x)`` is relative.
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from ._checks import check_positive
from ._core import Problem, Step, run_iterations

__all__ = ["solve_lav", "lav_step", "LavStepLP", "LinprogStepLP", "STEP_LPS"]

_BANNER_SILENCED = False


def _new_highs():
    """A silent ``highspy.Highs``.  Older HiGHS releases (not 1.16) write a banner on the
    C-level stdout when a process makes its first instance, before any option can be set:
    that construction runs with file descriptor 1 pointed at ``os.devnull``."""
    global _BANNER_SILENCED
    import highspy

    saved = None
    if not _BANNER_SILENCED:
        _BANNER_SILENCED = True
        try:
            saved = os.dup(1)
        except OSError:  # no file descriptor 1 to redirect: nothing to silence
            pass
    if saved is None:
        h = highspy.Highs()
    else:
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 1)
                h = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
    h.setOptionValue("output_flag", False)
    h.setOptionValue("solver", "simplex")
    return h


def _checked_point(A, eps, m: int, n: int):
    """``A`` as CSR and ``eps`` as floats, checked against the LP's shape ``(m, n)``."""
    A = sp.csr_matrix(A, dtype=float)
    eps = np.asarray(eps, dtype=float)
    if A.shape != (m, n) or eps.shape != (m,):
        raise SolverError(f"the LAV step LP was built for A of shape ({m}, {n}) "
                          f"and eps of length {m}; got {A.shape} and {eps.shape}")
    return A, eps


class _StepLP:
    """What both step LPs hold: the shape ``(m, n)``, the posed point and the counters."""

    def __init__(self, m: int, n: int, precise=None):
        self.m, self.n = int(m), int(n)
        # rows posed as the constraints A_i y = eps_i (precise measurements), not in the sum
        self.precise = (np.zeros(self.m, dtype=bool) if precise is None
                        else np.asarray(precise, dtype=bool))
        if self.precise.shape != (self.m,):
            raise SolverError(f"`precise` must be a mask of the LP's {self.m} rows; got "
                              f"shape {self.precise.shape}")
        self._A = self._eps = None
        self.multipliers = np.zeros(0)   # |lambda| of the precise rows at the last step
        self.penalty = None              # a number: the precise rows in the sum at that weight
        self.solves = self.pivots = self.ipm_solves = 0

    def penalise(self, penalty=None) -> None:
        """Pose the precise rows as terms ``penalty |eps_i - A_i y|`` of the sum (their
        ``|lambda_i| <= penalty``: always feasible), or as constraints again (None)."""
        self.penalty = None if penalty is None else float(penalty)

    def value(self, y, penalty=None) -> float:
        """``||eps - A y||_1`` of the rows in the sum, the precise rows' at ``penalty``
        (default the posed :attr:`penalty`; None: left out)."""
        penalty = self.penalty if penalty is None else penalty
        r = np.abs(self._eps - self._A @ y)
        p = self.precise
        return float(np.sum(r[~p]) + (0.0 if penalty is None else penalty * np.sum(r[p])))

    def _check_posed(self, radius) -> None:
        if self._A is None:
            raise SolverError("the LAV step LP has no point: call linearise(A, eps) first")
        if not (np.isfinite(radius) and radius > 0):
            raise SolverError(f"the trust radius must be positive and finite; got {radius}")


class LavStepLP(_StepLP):
    r"""The LAV step LP of one run in its dual form (module docstring), re-solved from
    its last optimal basis.

    Parameters
    ----------
    m, n : int
        Rows and columns of ``A``.
    precise : array of bool, shape (m,), optional
        Rows that are constraints ``A_i y = eps_i`` (their ``lambda_i`` free) instead of
        terms of the sum; their multipliers ``|lambda_i|`` are :attr:`multipliers`.

    Examples
    --------
    ``lp = LavStepLP(m, n); lp.linearise(A, eps); y, f = lp.step(0.1)`` — then
    ``lp.step(0.025)`` after a rejection, ``lp.linearise(A1, eps1)`` at the next iterate.
    """

    def __init__(self, m: int, n: int, precise=None):
        import highspy

        super().__init__(m, n, precise)
        self._hs = highspy
        self._h = _new_highs()
        self._basis = None
        self._radius = None

    def linearise(self, A, eps: np.ndarray) -> None:
        """Pose the LP at a new point: the values of ``A`` (sparse or dense) and ``eps``."""
        A, eps = _checked_point(A, eps, self.m, self.n)
        hs, m, n = self._hs, self.m, self.n
        eye = sp.identity(n, format="csc")
        # columns: lambda (m), s+ (n), s- (n); rows: A^T lambda - s+ + s- = 0.  A^T in CSC
        # is A in CSR: no transpose is formed.
        At = sp.csc_matrix((A.data, A.indices, A.indptr), shape=(n, m))
        M = sp.hstack([At, -eye, eye], format="csc")
        r = 1.0 if self._radius is None else self._radius
        lp = hs.HighsLp()
        lp.num_col_, lp.num_row_ = m + 2 * n, n
        lp.col_cost_ = np.concatenate([-eps, np.full(2 * n, r)])
        bound = np.where(self.precise, hs.kHighsInf, 1.0)  # a constraint's lambda is free
        lp.col_lower_ = np.concatenate([-bound, np.zeros(2 * n)])
        lp.col_upper_ = np.concatenate([bound, np.full(2 * n, hs.kHighsInf)])
        lp.row_lower_ = np.zeros(n)
        lp.row_upper_ = np.zeros(n)
        lp.a_matrix_.format_ = hs.MatrixFormat.kColwise
        lp.a_matrix_.start_ = M.indptr
        lp.a_matrix_.index_ = M.indices
        lp.a_matrix_.value_ = M.data
        self._h.passModel(lp)
        if self._basis is not None:
            self._h.setBasis(self._basis)
        self._A, self._eps = A, eps

    def _run(self, solver: str) -> bool:
        self._h.setOptionValue("solver", solver)
        try:
            self._h.run()
        finally:
            self._h.setOptionValue("solver", "simplex")
        return self._h.getModelStatus() == self._hs.HighsModelStatus.kOptimal

    def step(self, radius: float) -> tuple[np.ndarray, float]:
        """``(y, ||eps - A y||_1)`` of the posed LP with trust radius ``radius``."""
        self._check_posed(radius)
        m, n = self.m, self.n
        if radius != self._radius:
            self._h.changeColsCost(2 * n, np.arange(m, m + 2 * n, dtype=np.int32),
                                   np.full(2 * n, float(radius)))
            self._radius = float(radius)
        if self.precise.any():
            cols = np.flatnonzero(self.precise).astype(np.int32)
            bound = self._hs.kHighsInf if self.penalty is None else self.penalty
            self._h.changeColsBounds(cols.size, cols, np.full(cols.size, -bound),
                                     np.full(cols.size, bound))
        pivots = 0
        ok = False
        if self._basis is not None:
            ok = self._run("simplex")
            pivots = max(0, int(self._h.getInfo().simplex_iteration_count))
        if not ok:  # the first LP, or a simplex breakdown: IPM with crossover to a basis
            self._h.setBasis()
            ok = self._run("ipm")
            self.ipm_solves += 1
            if not ok:
                status = self._h.getModelStatus()
                raise SolverError("the LAV step LP failed: HiGHS model status "
                                  f"{self._h.modelStatusToString(status)}")
        self.solves += 1
        self.pivots += pivots
        self._basis = self._h.getBasis()
        sol = self._h.getSolution()
        y = -np.asarray(sol.row_dual, dtype=float)
        self.multipliers = np.abs(np.asarray(sol.col_value, dtype=float)[:m][self.precise])
        return y, self.value(y)


class LinprogStepLP(_StepLP):
    r"""The same step LP rebuilt from scratch at every call by
    :func:`scipy.optimize.linprog` (HiGHS as bundled with scipy), in the inequality form
    ``min 1^T t s.t. -t <= eps - A y <= t, ||y||_inf <= Delta`` (``2m`` rows): the
    cold-start reference (``lp="linprog"``).  Same interface as :class:`LavStepLP`."""

    def linearise(self, A, eps: np.ndarray) -> None:
        self._A, self._eps = _checked_point(A, eps, self.m, self.n)

    def step(self, radius: float) -> tuple[np.ndarray, float]:
        from scipy.optimize import linprog

        self._check_posed(radius)
        A, eps, (m, n) = self._A, self._eps, self._A.shape
        p = self.precise if self.penalty is None else np.zeros(m, dtype=bool)
        An, en, k = A[~p], eps[~p], int(m - p.sum())
        cost = np.ones(k) if self.penalty is None else np.where(self.precise, self.penalty, 1.0)
        eye = sp.identity(k, format="csr")
        A_ub = sp.vstack([sp.hstack([An, -eye]), sp.hstack([-An, -eye])], format="csc")
        bounds = np.concatenate([np.tile([-radius, radius], (n, 1)),
                                 np.tile([0.0, np.inf], (k, 1))])
        eq = {} if not p.any() else dict(
            A_eq=sp.hstack([A[p], sp.csr_matrix((int(p.sum()), k))], format="csc"), b_eq=eps[p])
        out = linprog(np.concatenate([np.zeros(n), cost]), A_ub=A_ub,
                      b_ub=np.concatenate([en, -en]), bounds=bounds, method="highs", **eq)
        if out.status != 0:
            raise SolverError(f"the LAV step LP failed: {out.message}")
        self.solves += 1
        self.pivots += int(getattr(out, "nit", 0))
        y = out.x[:n]
        self.multipliers = (np.abs(np.asarray(out.eqlin.marginals, dtype=float)) if p.any()
                            else np.zeros(0))
        return y, self.value(y)


#: ``lp`` option of :func:`solve_lav` -> the class holding the step LP.
STEP_LPS = {"highspy": LavStepLP, "linprog": LinprogStepLP}


def _step_lp(lp: str, m: int | None = None, n: int | None = None, precise=None):
    """The step LP class ``STEP_LPS[lp]``, or its instance for an ``m x n`` LP."""
    if not isinstance(lp, str) or lp not in STEP_LPS:
        raise SolverError(f"`lp` (the LAV step LP) must be one of {sorted(STEP_LPS)}; "
                          f"got {lp!r}")
    return STEP_LPS[lp] if m is None else STEP_LPS[lp](m, n, precise)


def lav_step(A, eps: np.ndarray, radius: float, *, lp: str = "highspy") -> tuple[np.ndarray, float]:
    """``argmin_{||y||_inf <= radius} ||eps - A y||_1`` and its optimal value (one LP)."""
    cls = _step_lp(lp)  # before A is looked at
    try:
        shape = np.shape(A)
    except ValueError:  # ragged nested lists
        shape = None
    if shape is None or len(shape) != 2:
        raise SolverError(f"`A` must be a 2-D matrix (m x n); got {type(A).__name__} "
                          f"of shape {shape}")
    solver = cls(*shape)
    solver.linearise(A, eps)
    return solver.step(float(radius))


#: the default first trust radius of :func:`solve_lav` (p.u., infinity norm)
DEFAULT_RADIUS = 0.1


def check_lav_options(radius, threshold, lp) -> None:
    """Refuse a ``radius`` or ``threshold`` that is not positive and finite, and an ``lp``
    not in :data:`STEP_LPS` (also when an Estimator is built)."""
    check_positive(radius, "radius", " (p.u. of the state)")
    check_positive(threshold, "threshold")
    _step_lp(lp)


def solve_lav(problem: Problem, *, tol, xtol, max_iter, callback=None,
              radius: float = DEFAULT_RADIUS, threshold: float = 3.0,
              max_rejections: int = 30, lp: str = "highspy"):
    """LAV estimate by trust-region successive linear programming (module docstring).

    ``radius`` is the first trust radius (p.u., infinity norm), ``threshold`` the
    ``|eps_i|`` beyond which a row is reported in ``info["rejected"]``, ``max_rejections``
    the most radius reductions in one iteration, and ``lp`` the step LP's backend:
    ``"highspy"`` (:class:`LavStepLP`, warm-started) or ``"linprog"``
    (:class:`LinprogStepLP`, rebuilt every time).
    """
    check_lav_options(radius, threshold, lp)
    precise = problem.precise
    lp = _step_lp(lp, problem.model.m, problem.n_free, precise if precise.any() else None)
    state = {"radius": float(radius), "info": {}, "mu": 1.0,
             "confirm": float(radius) < DEFAULT_RADIUS}
    # the LP's scale (module docstring): 1 at sigma 0.01, a power of 2 otherwise
    s = 2.0 ** round(float(np.log2(0.01 * np.median(problem.w))))
    # precise rows (constraints) posed at the others' scale: their weights (1e10 at sigma
    # 1e-10) would make them the LP's largest coefficients and their rounding, 1e-16 of a
    # residual times 1e10, larger than the decreases the sum can still make
    row = np.where(precise, np.median(problem.w) / problem.w, 1.0) if precise.any() else None

    def merit(eps, mu):
        """``||eps||_1`` of the rows that are not precise, plus ``mu`` times the precise
        rows' violation at the others' scale (an exact penalty once ``mu`` exceeds their
        multipliers)."""
        if row is None:
            return float(np.sum(np.abs(eps)))
        return (float(np.sum(np.abs(eps[~precise])))
                + mu * float(np.sum(np.abs(eps[precise] * row[precise]))))

    def one(x, eps, st):
        A = problem.jacobian(x)
        if row is not None:
            A = sp.diags(row / s) @ sp.csr_matrix(A)
            lp.linearise(A, eps * (row / s))
        elif s == 1.0:
            lp.linearise(A, eps)
        else:
            lp.linearise(A * (1.0 / s), eps * (1.0 / s))
        rejections = 0
        while rejections <= max_rejections:
            try:
                y, f_lin = lp.step(st["radius"])
                if lp.multipliers.size:  # the penalty above the precise rows' multipliers
                    st["mu"] = max(st["mu"], 2.0 * float(np.max(lp.multipliers)))
            except SolverError:
                if row is None:
                    raise
                # the linearised constraints have no solution in the trust region (a
                # start far from them): this LP takes them as terms of weight 10 mu
                st["mu"] *= 10.0
                lp.penalise(st["mu"])
                try:
                    y, f_lin = lp.step(st["radius"])
                finally:
                    lp.penalise(None)
            if row is not None:  # the merit's model: the linearised violation counts too
                f_lin = lp.value(y, st["mu"])
            f_lin *= s
            f0 = merit(eps, st["mu"])
            pred = f0 - f_lin
            ynorm = float(np.max(np.abs(y)))
            stop = pred <= 1e-12 * f0  # relative to ||eps||_1: scales with the weights
            if st["confirm"] and st["radius"] < DEFAULT_RADIUS and (
                    stop or np.linalg.norm(y) <= xtol * (xtol + np.linalg.norm(x))):
                # a first radius below the default may be too small for the LP to show
                # a decrease, or for a step to pass the xtol test (1e-15): no evidence of
                # a minimiser until the LP at the default radius says so too (once)
                st["confirm"] = False
                st["radius"] = DEFAULT_RADIUS
                continue
            if stop:
                return Step(x, eps, stalled=True, counts={"rejections": rejections})
            xn = x + y
            en = problem.residual(xn)
            ratio = (f0 - merit(en, st["mu"])) / pred
            if ratio > 0.1:
                if ratio > 0.75 and ynorm >= 0.99 * st["radius"]:
                    st["radius"] *= 2.0
                elif ratio < 0.25:
                    st["radius"] = 0.25 * ynorm
                return Step(xn, en, damping=st["radius"], record={"gain_ratio": ratio},
                            counts={"rejections": rejections})
            st["radius"] = 0.25 * ynorm
            rejections += 1
        # the LP still predicts a decrease: not a minimiser (reported after the run)
        st["exhausted"] = True
        return Step(x, eps, stalled=True, counts={"rejections": rejections})

    res = run_iterations(problem, one, tol=tol, xtol=xtol, max_iter=max_iter,
                         callback=callback, method="lav", state=state)
    eps = problem.residual(res.x[problem.free])
    info = dict(res.info)
    info.update(objective=float(np.sum(np.abs(eps[~precise]))), threshold=float(threshold),
                rejected=np.flatnonzero((np.abs(eps) > threshold) & ~precise),
                radius=state["radius"],
                lp_solves=lp.solves, simplex_iterations=lp.pivots,
                ipm_solves=lp.ipm_solves)
    if state.get("exhausted"):
        return replace(res, info=info, success=False, status=-3,
                       message=f"every step of the last iteration was rejected "
                               f"({max_rejections + 1} tries, max_rejections = "
                               f"{max_rejections}) while the LP still predicts a decrease: "
                               "not a LAV minimiser (raise max_rejections)")
    return replace(res, info=info)
