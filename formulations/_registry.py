r"""The formulation protocol, the registry and the one place where cvxpy is called.

Protocol (PowerModels-style: the *problem* is written once, each *formulation* poses it):

* a formulation is a class registered under a name with :func:`register`;
* it is built **once** with ``cp.Parameter`` s for everything that changes between
  solves, and every ``cp.Problem`` it builds is asserted DPP (:func:`assert_dpp`);
* ``solve(state, solver=...)`` sets the parameters from ``state`` and re-solves;
* ``twin(state)`` is its closed-form twin or reference solver (an independent
  computation of the same quantity), returned as a :class:`TwinResult` by every
  formulation; :func:`register` refuses a class without one;
* solver settings live in one table, :data:`SOLVER_OPTIONS` (per solver, per class of
  problem); its ``"step"`` entries are :data:`TIGHT_OPTIONS`, used by every
  ``solve(..., tight=True)``;
* which solvers *accept* a formulation (:data:`SOLVER_CONES`, :meth:`Formulation.solvers`)
  and which *serve* it, i.e. reach the tight tolerances in a fraction of a second on the
  cases of the cross-check (:data:`SOLVER_SERVES`, :meth:`Formulation.default_solvers`,
  the default set of :func:`formulations.crosscheck`): OSQP and SCS accept the LP
  ``lav-step`` but do not serve it (``docs/formulations.md``,
  ``benchmarks/crosscheck_solvers.py``); :data:`TIME_LIMIT_OPTION` names each solver's
  time cap.

Solver statuses other than ``optimal`` raise :class:`FormulationError` with cvxpy's
status and the solver name; with ``accept_inaccurate=True`` an ``optimal_inaccurate``
result is returned *with that status* in the result (reported, never silently accepted).
"""

from __future__ import annotations

import abc
import functools
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Mapping

import cvxpy as cp
import numpy as np

from .errors import FormulationError

__all__ = ["Formulation", "TwinResult", "register", "names", "get", "SOLVER_CONES", "TIGHT_OPTIONS",
           "compatible_solvers", "serving_solvers", "assert_dpp", "run_solver", "SOLVER_OPTIONS",
           "solver_options", "SOLVER_SERVES", "TIME_LIMIT_OPTION", "SOLVERS", "CONES"]

#: the classes of problem a formulation declares (its ``cone``): a linear programme, a
#: quadratic programme, a second-order cone or a semidefinite programme.
CONES: tuple[str, ...] = ("LP", "QP", "SOCP", "SDP")

#: the solvers the registry knows, in the order of every solver list it returns.
SOLVERS: tuple[str, ...] = ("CLARABEL", "HIGHS", "OSQP", "SCS")

#: classes of problem each solver accepts (OSQP: linear and quadratic programmes; HiGHS is
#: posed linear programmes only).  A solver listed here can be asked for explicitly.
SOLVER_CONES: dict[str, frozenset] = {
    "CLARABEL": frozenset({"LP", "QP", "SOCP", "SDP"}),
    "HIGHS": frozenset({"LP"}),
    "OSQP": frozenset({"LP", "QP"}),
    "SCS": frozenset({"LP", "QP", "SOCP", "SDP"}),
}

#: classes of problem each solver *serves*: it ends ``optimal`` at the tight settings of
#: :data:`TIGHT_OPTIONS` within a second per solve on the cross-check of case30 (measured
#: by ``benchmarks/crosscheck_solvers.py``, table in ``docs/formulations.md``).  The first-
#: order solvers do not serve the LP ``lav-step``: without a quadratic term ADMM converges
#: slowly (OSQP ends ``user_limit`` at its 200 000 iterations, ~8 s per solve; SCS needs
#: up to ~30 s per solve).  This is the default solver set of every formulation
#: (:meth:`Formulation.default_solvers`).
SOLVER_SERVES: dict[str, frozenset] = {
    "CLARABEL": frozenset({"LP", "QP", "SOCP", "SDP"}),
    "HIGHS": frozenset({"LP"}),
    "OSQP": frozenset({"QP"}),
    "SCS": frozenset({"QP", "SOCP", "SDP"}),
}

#: the name of each solver's wall-time cap in seconds, as cvxpy passes it on (Clarabel
#: ``time_limit``, HiGHS ``time_limit``, OSQP ``time_limit``, SCS ``time_limit_secs``); a
#: solve stopped by it ends with cvxpy's status ``user_limit``.
TIME_LIMIT_OPTION: dict[str, str] = {
    "CLARABEL": "time_limit",
    "HIGHS": "time_limit",
    "OSQP": "time_limit",
    "SCS": "time_limit_secs",
}

#: tightened solver settings (``tight=True``, the default of every ``solve``): the one
#: place where solver settings live.  Clarabel: a duality-gap tolerance of 3e-14 absolute
#: (the objectives are O(1) after the scaling of :mod:`formulations.steps`), feasibility
#: 1e-10 and ``max_step_fraction=0.8`` (iterates nearer the central path: more accurate
#: steps at the same gap).  Every setting tried on the steps of Algorithm I and what each
#: gave: ``docs/formulations.md`` (``benchmarks/clarabel_accuracy.py``).
TIGHT_OPTIONS: dict[str, dict] = {
    "CLARABEL": dict(tol_gap_abs=3e-14, tol_gap_rel=1e-14, tol_feas=1e-10,
                     max_step_fraction=0.8, max_iter=500),
    "OSQP": dict(eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=200_000),
    "SCS": dict(eps_abs=1e-12, eps_rel=1e-12, max_iters=200_000),
    # HiGHS (simplex by default) ends at a vertex: feasibility tolerances 1e-7 -> 1e-10.
    "HIGHS": dict(primal_feasibility_tolerance=1e-10, dual_feasibility_tolerance=1e-10),
}

#: the one table of solver settings: per solver, the settings of each class of problem.
#: ``"step"`` (the steps of Algorithm I, :data:`TIGHT_OPTIONS`); ``"sdp"`` (the dense
#: Shor SDP: 1e-12 makes Clarabel stall there); ``"relaxation"`` (chordal SDP, SOCP and
#: penalised estimators: at 1e-9 Clarabel stalls at a feasibility residual near 2e-9 on
#: case57-case300 and ends ``optimal_inaccurate``; at 1e-8 it ends ``optimal`` with the
#: bound within 1e-6 relative of the dense one, ``benchmarks/relaxations.py``).
SOLVER_OPTIONS: dict[str, dict[str, dict]] = {
    "CLARABEL": {"step": TIGHT_OPTIONS["CLARABEL"],
                 "sdp": dict(tol_gap_abs=1e-9, tol_gap_rel=1e-9, tol_feas=1e-9),
                 "relaxation": dict(tol_gap_abs=1e-8, tol_gap_rel=1e-8, tol_feas=1e-8)},
    "OSQP": {"step": TIGHT_OPTIONS["OSQP"]},
    "HIGHS": {"step": TIGHT_OPTIONS["HIGHS"]},
    "SCS": {"step": TIGHT_OPTIONS["SCS"],
            "sdp": dict(eps_abs=1e-9, eps_rel=1e-9, max_iters=100_000),
            "relaxation": dict(eps_abs=1e-8, eps_rel=1e-8, max_iters=100_000)},
}


def solver_options(solver: str, kind: str = "step") -> dict:
    """A copy of the tightened settings of ``solver`` for a class of problem (see
    :data:`SOLVER_OPTIONS`); empty when the table has none for that class."""
    return dict(SOLVER_OPTIONS.get(str(solver).upper(), {}).get(kind, {}))


_REGISTRY: dict[str, type] = {}


@dataclass(frozen=True)
class TwinResult:
    """What :meth:`Formulation.twin` returns, for every formulation.

    Attributes
    ----------
    value : ndarray
        The quantity the formulation computes, by the independent route: the step ``y``
        of a step formulation; the (local-optimum) point ``x`` of a relaxation.
    objective : float
        The formulation's own objective at ``value`` (same units as its ``solve``).
    source : str
        What computed it (e.g. ``"step (8): pmuse_opt.solvers.step_svd"``).
    info : mapping
        Anything else (e.g. the full ``SolveResult`` of a reference solver).
    """

    value: Any
    objective: float
    source: str
    info: Mapping[str, Any] = field(default_factory=dict, repr=False)


class Formulation(abc.ABC):
    """Base class: metadata, per-solver problems sharing one set of parameters.

    Subclasses set the class attributes, create their ``cp.Parameter`` s in ``__init__``,
    implement ``_objective_constraints()`` (the cvxpy objective and constraints over those
    parameters), a ``solve(state, solver, ...)`` that sets the parameters and calls
    :meth:`_run`, and ``twin(state)`` returning a :class:`TwinResult`.

    Class attributes
    ----------------
    name : str          registry name
    kind : str          ``"step"`` (one iteration of Algorithm I) or ``"problem"``
    cone : str          ``"LP"``, ``"QP"``, ``"SOCP"`` or ``"SDP"`` (decides the solvers
                        that accept it and the default set that serves it)
    equation : str      the paper's equation posed
    twin_name : str     what :meth:`twin` computes
    unique : bool       the minimiser is unique (compare the solution with the twin's);
                        False for a linear programme whose optimum may be a whole face
                        (compare the optimal values)
    """

    name: ClassVar[str] = ""
    kind: ClassVar[str] = ""
    cone: ClassVar[str] = ""
    equation: ClassVar[str] = ""
    twin_name: ClassVar[str] = ""
    unique: ClassVar[bool] = True

    def __init__(self):
        self._problems: dict[str, cp.Problem] = {}
        self._nsolves: dict[str, int] = {}

    # -------------------------------------------------------------- subclass hooks
    @abc.abstractmethod
    def _objective_constraints(self):
        """The cvxpy objective and constraints, written once over the Parameters."""

    @abc.abstractmethod
    def twin(self, state) -> TwinResult:
        """The closed-form (or reference-solver) answer for ``state``, as a TwinResult."""

    # -------------------------------------------------------------- shared machinery
    @classmethod
    def solvers(cls) -> tuple[str, ...]:
        """Installed solvers that accept this formulation's cone (:data:`SOLVER_CONES`):
        every solver it may be asked to use."""
        return compatible_solvers(cls.cone)

    @classmethod
    def default_solvers(cls) -> tuple[str, ...]:
        """Installed solvers that serve this formulation's cone (:data:`SOLVER_SERVES`): the
        default set of :func:`formulations.crosscheck`, a subset of :meth:`solvers`."""
        return serving_solvers(cls.cone)

    def problem(self, solver: str = "CLARABEL") -> cp.Problem:
        """The cvxpy problem used with ``solver`` (one per solver: cvxpy caches the
        compiled problem per solving chain, so alternating solvers on one problem would
        recompile every time)."""
        solver = _check_solver(solver, self)
        if solver not in self._problems:
            obj, cons = self._objective_constraints()
            prob = cp.Problem(obj, cons)
            assert_dpp(prob, self.name)
            self._problems[solver] = prob
        return self._problems[solver]

    def _run(self, solver, *, tight, accept_inaccurate, options):
        solver = _check_solver(solver, self)
        prob = self.problem(solver)
        opts = dict(TIGHT_OPTIONS[solver]) if tight else {}
        opts.update(options)
        k = self._nsolves.get(solver, 0)
        self._nsolves[solver] = k + 1      # a failed solve compiled the problem too
        try:
            out = run_solver(prob, solver, opts, accept_inaccurate=accept_inaccurate,
                             what=f"formulation {self.name!r}")
        except FormulationError as exc:
            exc.first_solve = k == 0
            raise
        out["first_solve"] = k == 0
        return out


def _check_solver(solver, form) -> str:
    if not isinstance(solver, str):
        raise FormulationError(f"`solver` must be a solver name string; got {solver!r}")
    s = solver.upper()
    if s not in SOLVER_CONES:
        raise FormulationError(f"`solver` must be one of {sorted(SOLVER_CONES)}; got {solver!r}",
                               solver=solver)
    if form.cone not in SOLVER_CONES[s]:
        raise FormulationError(f"solver {s} does not support the {form.cone} cone of formulation "
                               f"{form.name!r}; compatible: {list(compatible_solvers(form.cone))}",
                               solver=s)
    if s not in installed_solvers():
        raise FormulationError(f"solver {s} is not installed (cvxpy has {installed_solvers()})",
                               solver=s)
    return s


@functools.lru_cache(maxsize=1)
def installed_solvers() -> tuple[str, ...]:
    """``cp.installed_solvers()``, asked once per process: cvxpy tries to import every solver
    it knows on each call (290 calls, 3.7 s of a profiled 21 s case30 cross-check)."""
    return tuple(cp.installed_solvers())


def compatible_solvers(cone: str) -> tuple[str, ...]:
    """Installed solvers (in the order of :data:`SOLVERS`) that accept ``cone``."""
    inst = set(installed_solvers())
    return tuple(s for s in SOLVERS if s in inst and cone in SOLVER_CONES[s])


def serving_solvers(cone: str) -> tuple[str, ...]:
    """Installed solvers (in the order of :data:`SOLVERS`) that serve ``cone``
    (:data:`SOLVER_SERVES`); a subset of :func:`compatible_solvers`."""
    inst = set(installed_solvers())
    return tuple(s for s in SOLVERS if s in inst and cone in SOLVER_SERVES[s]
                 and cone in SOLVER_CONES[s])


def assert_dpp(prob: cp.Problem, name: str) -> None:
    """Raise :class:`FormulationError` unless ``prob`` is DPP (re-solves skip compilation)."""
    if not prob.is_dpp():
        raise FormulationError(f"formulation {name!r} is not DPP: re-solving would recompile")


def run_solver(prob: cp.Problem, solver: str, options: dict, *, accept_inaccurate: bool,
               what: str) -> dict:
    """Solve ``prob``; map statuses to :class:`FormulationError`; return timings.

    The timings are measured whatever the outcome: ``wall_time`` (seconds in
    ``cp.Problem.solve``, compilation included), ``solve_time`` (the solver's own figure,
    the wall time when it reports none) and ``compile_time`` (cvxpy's); a failed solve
    (a status other than ``optimal``, e.g. ``user_limit`` at a time cap) raises a
    :class:`FormulationError` carrying them (``exc.wall_time``, ``exc.solve_time``,
    ``exc.compile_time``) with its ``status``.
    """
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # cvxpy warns on optimal_inaccurate; we report that status ourselves.
            warnings.simplefilter("ignore", UserWarning)
            # Clarabel: a fresh solver object per solve (the compiled DPP problem is still
            # re-used).  cvxpy's warm start updates Clarabel's data in place and keeps the
            # equilibration of the first data, so a result depended on the solves before it.
            prob.solve(solver=solver, warm_start=solver != "CLARABEL", **options)
    except TypeError as exc:   # a setting the solver's interface does not take
        raise FormulationError(f"{what}: solver {solver} refused the settings "
                               f"{sorted(options)} ({exc})", solver=solver) from None
    except cp.error.SolverError as exc:
        wall = time.perf_counter() - t0
        raise FormulationError(f"{what}: solver {solver} failed ({exc}) after {wall:.3g} s",
                               status="solver_error", solver=solver,
                               timings=_timings(prob, wall, stats=False)) from None
    wall = time.perf_counter() - t0
    timings = _timings(prob, wall)
    status = prob.status
    ok = status == cp.OPTIMAL or (accept_inaccurate and status == cp.OPTIMAL_INACCURATE)
    if not ok:
        hint = (" (pass accept_inaccurate=True to receive it with that status)"
                if status == cp.OPTIMAL_INACCURATE else "")
        raise FormulationError(f"{what}: solver {solver} returned status {status!r} after "
                               f"{wall:.3g} s, expected 'optimal'{hint}", status=status,
                               solver=solver, timings=timings)
    return {"status": status, **timings, "num_iters": prob.solver_stats.num_iters,
            "value": float(prob.value)}


def _timings(prob: cp.Problem, wall: float, stats: bool = True) -> dict:
    """``wall_time``, ``solve_time`` (the solver's, else ``wall``) and ``compile_time``
    (cvxpy's, else 0: nothing compiled) of the solve that just ended, all finite."""
    st = prob.solver_stats if stats else None
    solve = getattr(st, "solve_time", None)
    solve = float(solve) if solve is not None and np.isfinite(solve) else float(wall)
    comp = getattr(prob, "compilation_time", None)
    comp = float(comp) if comp is not None and np.isfinite(comp) else 0.0
    return {"wall_time": float(wall), "solve_time": solve, "compile_time": comp}


def register(cls: type) -> type:
    """Class decorator: add ``cls`` to the registry under ``cls.name``.

    Refuses a class without a name, a known ``kind``/``cone``, or its own ``twin``.
    """
    if not cls.name:
        raise FormulationError(f"{cls.__name__} has no `name`")
    if cls.kind not in ("step", "problem") or cls.cone not in CONES:
        raise FormulationError(f"{cls.__name__}: `kind` must be 'step'|'problem' and `cone` "
                               f"one of {'|'.join(CONES)}; got {cls.kind!r}, {cls.cone!r}")
    if cls.twin is Formulation.twin or not cls.twin_name:
        raise FormulationError(f"formulation {cls.name!r} must define its closed-form twin "
                               "(`twin` and `twin_name`)")
    if cls.name in _REGISTRY and _REGISTRY[cls.name] is not cls:
        raise FormulationError(f"formulation name {cls.name!r} is already registered")
    _REGISTRY[cls.name] = cls
    return cls


def names(kind: str | None = None) -> tuple[str, ...]:
    """Registered formulation names (optionally only ``kind="step"`` or ``"problem"``)."""
    return tuple(n for n, c in _REGISTRY.items() if kind is None or c.kind == kind)


def get(name: str) -> Callable[..., Formulation]:
    """The formulation class registered as ``name``."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):   # TypeError: an unhashable name, e.g. a list
        raise FormulationError(f"unknown formulation {name!r}; registered: {list(_REGISTRY)}") \
            from None
