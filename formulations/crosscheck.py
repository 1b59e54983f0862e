r"""Cross-validation harness: every step formulation x every compatible solver, at every
iteration of Algorithm I, against the closed-form twin.

Algorithm I is run by the front door, ``pmuse_opt.solve(model, x0, method="paper",
step="svd", max_iter=iterations, callback=...)``; its callback gives the iterate after each
step, so every formulation sees the same iterates ``x_0 (the start), x_1, ...,
x_{iterations-1}`` (fewer if Algorithm I stops first).  At each, the state
``(A_k, eps_k, mu)`` is handed to each formulation and each solver and compared with the
formulation's twin (a :class:`~formulations._registry.TwinResult`).  Deviations are in the
original units: ``abs = max_j |y_j - y_twin_j|``, ``rel = ||y - y_twin|| / ||y_twin||``.

Solvers: by default each formulation is solved by the solvers that *serve* it
(:meth:`~formulations._registry.Formulation.default_solvers`: Clarabel and HiGHS for the LP
``lav-step``, where OSQP and SCS need seconds to tens of seconds per solve); a solver asked
for by name is used on every formulation it *accepts*.  Every solve is capped at
``time_limit`` seconds (the solver's own setting, :data:`~formulations._registry.TIME_LIMIT_OPTION`);
a solve that fails or is stopped by the cap is a row with its status (``user_limit``) and
its measured times, and NaN deviations (nothing accepted to compare).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import pmuse_opt
from pmuse_opt.errors import SolverError
from pmuse_opt.solvers import Problem

from ._registry import SOLVER_CONES, TIME_LIMIT_OPTION, TwinResult, get, names as registry_names
from .errors import FormulationError
from .steps import StepState, deviation

__all__ = ["CrosscheckRow", "CrosscheckReport", "crosscheck", "crosscheck_case",
           "DEFAULT_TIME_LIMIT"]


@dataclass(frozen=True)
class CrosscheckRow:
    """One (formulation, solver, iteration) solve; NaN deviations if it failed (its
    ``status`` says why, e.g. ``user_limit`` at the time cap); times always measured.
    ``step_norm`` is ``||y_twin||``, also where optimal values are compared."""

    formulation: str
    solver: str
    iteration: int
    abs_dev: float
    rel_dev: float
    status: str
    wall_time: float
    solve_time: float
    compile_time: float
    first_solve: bool
    step_norm: float


@dataclass(frozen=True)
class CrosscheckReport:
    """All rows of a cross-check plus a description of the run (``title``)."""

    rows: tuple
    title: str = ""

    def pairs(self) -> list[tuple[str, str]]:
        seen = []
        for r in self.rows:
            if (r.formulation, r.solver) not in seen:
                seen.append((r.formulation, r.solver))
        return seen

    def select(self, formulation: str, solver: str) -> list[CrosscheckRow]:
        return [r for r in self.rows if r.formulation == formulation and r.solver == solver]

    def _compared(self, formulation: str, solver: str) -> list[CrosscheckRow]:
        """The rows where a solve was compared or failed (not ``twin-failed``: no solve)."""
        return [r for r in self.select(formulation, solver) if r.status != "twin-failed"]

    def max_rel(self, formulation: str, solver: str) -> float:
        """Largest relative deviation over the iterations (NaN -> inf: a failed solve;
        NaN if nothing was compared, every row ``twin-failed``)."""
        v = [r.rel_dev for r in self._compared(formulation, solver)]
        return float(np.max(np.nan_to_num(v, nan=np.inf))) if v else float("nan")

    def max_abs(self, formulation: str, solver: str) -> float:
        v = [r.abs_dev for r in self._compared(formulation, solver)]
        return float(np.max(np.nan_to_num(v, nan=np.inf))) if v else float("nan")

    def statuses(self, formulation: str, solver: str) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.select(formulation, solver):
            out[r.status] = out.get(r.status, 0) + 1
        return out

    def render(self, per_iteration: bool = False) -> str:
        """The summary table (and optionally every row)."""
        head = (f"{'formulation':<13} {'solver':<9} {'max abs dev':>11} {'max rel dev':>11} "
                f"{'first [s]':>9} {'later [s]':>9} {'solver [s]':>10} {'compile':>8}  status")
        lines = [self.title, head, "-" * len(head)] if self.title else [head, "-" * len(head)]
        for f, s in self.pairs():
            rows = self.select(f, s)
            first = [r.wall_time for r in rows if r.first_solve]
            later = [r.wall_time for r in rows if not r.first_solve]
            st = ", ".join(f"{k} x{v}" for k, v in self.statuses(f, s).items())
            lines.append(
                f"{f:<13} {s:<9} {self.max_abs(f, s):>11.2e} {self.max_rel(f, s):>11.2e} "
                f"{_seconds(first[0] if first else None, 9)} "
                f"{_seconds(np.median(later) if later else None, 9)} "
                f"{_seconds(_median([r.solve_time for r in rows]), 10)} "
                f"{_seconds(_median([r.compile_time for r in rows]), 8)}  {st}")
        lines.append("(a formulation whose minimiser is not unique, such as the LP lav-step, is "
                     "compared by its optimal value; twin-failed: the closed-form twin found "
                     "no minimiser, nothing compared)")
        lines.append("deviations: abs = max|y - y_twin|, rel = ||y - y_twin||/||y_twin|| (original "
                     "units); times: median wall time of later (DPP) solves vs the first")
        lines.append("a solve that failed or hit the time cap (status user_limit) counts as "
                     "deviation inf; its times are measured ('-': no such solve, e.g. no later "
                     "solve in a one-iteration run)")
        if per_iteration:
            lines.append("")
            lines.append(f"{'formulation':<13} {'solver':<9} {'it':>3} {'abs dev':>10} "
                         f"{'rel dev':>10} {'||y||':>10} {'wall [s]':>9}  status")
            for r in self.rows:
                lines.append(f"{r.formulation:<13} {r.solver:<9} {r.iteration:>3} "
                             f"{r.abs_dev:>10.2e} {r.rel_dev:>10.2e} {r.step_norm:>10.2e} "
                             f"{r.wall_time:>9.4f}  {r.status}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.render()


def _seconds(value, width: int) -> str:
    """``value`` seconds right-aligned in ``width`` columns; ``-`` when there is none."""
    if value is None or not np.isfinite(value):
        return f"{'-':>{width}}"
    return f"{value:>{width}.4f}"


def _median(values) -> float:
    """Median of the finite values (NaN if none: every solve of the pair failed)."""
    v = [x for x in values if np.isfinite(x)]
    return float(np.median(v)) if v else float("nan")


def _check_solvers(solvers) -> tuple[str, ...] | None:
    """``None`` (each formulation's default set) or a tuple of known solver names."""
    if solvers is None:
        return None
    try:
        items = tuple(solvers) if not isinstance(solvers, str) else None
    except TypeError:
        items = None
    if items is None or not all(isinstance(x, str) for x in items):
        raise FormulationError(f"`solvers` must be None or a sequence of solver names; got "
                               f"{solvers!r}")
    out = tuple(x.upper() for x in items)
    if not out:
        raise FormulationError("`solvers` is empty (pass None for each formulation's default "
                               "solvers)")
    for x in out:
        if x not in SOLVER_CONES:
            raise FormulationError(f"`solvers` entries must be among {sorted(SOLVER_CONES)}; "
                                   f"got {x!r}", solver=x)
    if len(set(out)) != len(out):
        raise FormulationError(f"`solvers` lists a solver twice; got {list(out)}")
    return out


def _check_time_limit(time_limit) -> float | None:
    if time_limit is None:
        return None
    if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float, np.integer,
                                                                   np.floating)) \
            or not (np.isfinite(time_limit) and time_limit > 0):
        raise FormulationError(f"`time_limit` must be None or a positive number of seconds; "
                               f"got {time_limit!r}")
    return float(time_limit)


def _pair_solvers(cls, solvers) -> tuple[str, ...]:
    """The solvers ``cls`` is solved with: its default set, or those of ``solvers`` that
    accept its cone and are installed."""
    if solvers is None:
        return cls.default_solvers()
    ok = cls.solvers()
    return tuple(s for s in solvers if s in ok)


def _check_iterations(iterations) -> int:
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) \
            or iterations < 1:
        raise FormulationError(f"`iterations` must be a positive integer; got {iterations!r}")
    return int(iterations)


def _twin_step(form, state) -> tuple[np.ndarray, bool, float]:
    """``(the twin's step, True, ||step||)``, or ``(its optimal value as a 1-vector, False,
    ||step||)`` when the minimiser is not unique (``form.unique`` False: an LP whose
    optimum may be a whole face; or the twin's ``info["unique"]`` False at this state)."""
    tw = form.twin(state)
    if not isinstance(tw, TwinResult):
        raise FormulationError(f"formulation {form.name!r}: `twin` returned "
                               f"{type(tw).__name__}, expected a TwinResult")
    y = np.asarray(tw.value, dtype=float)
    norm = float(np.linalg.norm(y))
    if not form.unique or not tw.info.get("unique", True):
        return np.array([float(tw.objective)]), False, norm
    return y, True, norm


DEFAULT_TIME_LIMIT = 10.0
"""Seconds per solve at which :func:`crosscheck` stops a solver (``user_limit``; SCS ends
``optimal_inaccurate`` there): about five times the slowest solve of a default solver on
case30 (Clarabel on ``lav-step``, 2.1 s on a loaded 2-core machine; ``docs/formulations.md``)."""


def crosscheck(model, x0, *, weights, iterations: int = 10, solvers=None, names=None,
               fixed=(), posing: str = "reduced", tight: bool = True, title: str = "",
               time_limit: float | None = DEFAULT_TIME_LIMIT) -> CrosscheckReport:
    """Run Algorithm I for ``iterations`` steps; at each, solve every selected step
    formulation with every compatible solver and compare with its twin.

    Parameters
    ----------
    model : QuadraticModel
    x0 : ndarray, shape (n,)
    weights : ndarray, shape (m,)
        ``1/sigma``.
    iterations : int
        Steps of Algorithm I (``max_iter`` of ``pmuse_opt.solve``); the iterates compared
        are the start and the first ``iterations - 1`` iterates after it.
    solvers : sequence of str, optional
        Default ``None``: each formulation with the solvers that serve it
        (``default_solvers()``; OSQP and SCS are left out of the LP ``lav-step``).  Given,
        each formulation is paired with those of ``solvers`` that accept its cone
        (``solvers()``; OSQP: LP and QP only; HiGHS: LP only).
    names : sequence of str, optional
        Step formulations (default: every registered ``kind="step"``).
    fixed : sequence of int
        Coordinates kept at ``x0`` (as in :func:`pmuse_opt.solve`).
    posing : {"reduced", "direct"}
    tight : bool
        :data:`~formulations._registry.TIGHT_OPTIONS` (default) or the solvers' defaults.
        ``optimal_inaccurate`` solves are kept and counted in the status column; other
        failures are recorded with NaN deviations.
    title : str
        First line of :meth:`CrosscheckReport.render`.
    time_limit : float or None
        Cap in seconds on each solve (:data:`DEFAULT_TIME_LIMIT`; ``None``: no cap), passed
        as the solver's own setting (:data:`~formulations._registry.TIME_LIMIT_OPTION`).
        A solve stopped by it is a row with status ``user_limit`` and its measured times.

    Returns
    -------
    CrosscheckReport
        One row per (iterate, formulation, solver).
    """
    iterations = _check_iterations(iterations)
    if isinstance(names, str) or not (names is None or hasattr(names, "__iter__")):
        raise FormulationError(f"`names` must be None or a sequence of step formulation "
                               f"names; got {names!r} (one name: pass ({names!r},))")
    sel = registry_names("step") if names is None else tuple(names)
    if len(set(sel)) != len(sel):
        raise FormulationError(f"`names` lists a formulation twice; got {list(sel)}")
    for nm in sel:
        if get(nm).kind != "step":
            raise FormulationError(f"crosscheck compares step formulations; {nm!r} is a "
                                   f"{get(nm).kind!r} formulation")
    solvers = _check_solvers(solvers)
    # a formulation the caller names must be solved by something; of the default set
    # (names None) those no given solver accepts are left out, but not every one
    unserved = [nm for nm in sel if not _pair_solvers(get(nm), solvers)]
    if unserved and (names is not None or len(unserved) == len(sel)):
        nm = unserved[0]
        raise FormulationError(f"no solver of {list(solvers or ())} accepts the "
                               f"{get(nm).cone} {nm!r} (solvers that do: "
                               f"{list(get(nm).solvers())})")
    time_limit = _check_time_limit(time_limit)
    x0 = np.asarray(x0, dtype=float)
    problem = Problem(model, weights, x0, fixed)   # validates weights and fixed
    iterates = [x0]

    def record(k, x, cost):
        iterates.append(np.array(x, dtype=float))

    pmuse_opt.solve(model, x0, weights=weights, method="paper", step="svd", fixed=fixed,
                    max_iter=iterations, callback=record)
    forms: dict[tuple[str, str], object] = {}
    rows = []
    for k, x in enumerate(iterates[:iterations]):
        state = StepState.from_problem(problem, x[problem.free])
        for nm in sel:
            cls = get(nm)
            twin = twin_failed = None
            for s in _pair_solvers(cls, solvers):
                opts = {} if time_limit is None else {TIME_LIMIT_OPTION[s]: time_limit}
                form = forms.get((nm, s))
                if form is None:
                    form = forms[(nm, s)] = cls.for_state(state, posing=posing)
                if twin is None and twin_failed is None:
                    try:
                        twin, unique, step_norm = _twin_step(form, state)
                    except SolverError as exc:   # the twin found no minimiser: say so
                        twin_failed = str(exc)
                if twin_failed is not None:
                    rows.append(CrosscheckRow(nm, s, k, np.nan, np.nan, "twin-failed",
                                              np.nan, np.nan, np.nan, False, np.nan))
                    continue
                try:
                    res = form.solve(state, s, tight=tight, accept_inaccurate=True, **opts)
                except FormulationError as exc:
                    if exc.wall_time is None:      # an argument error, not a failed solve
                        raise
                    rows.append(CrosscheckRow(nm, s, k, np.nan, np.nan, exc.status or "error",
                                              exc.wall_time, exc.solve_time, exc.compile_time,
                                              bool(exc.first_solve),
                                              step_norm))
                    continue
                got = res.y if unique else np.array([float(res.objective)])
                ab, rel = deviation(got, twin)
                rows.append(CrosscheckRow(nm, s, k, ab, rel, res.status, res.wall_time,
                                          res.solve_time, res.compile_time, res.first_solve,
                                          step_norm))
    return CrosscheckReport(rows=tuple(rows), title=title)


def crosscheck_case(case: str, pmu=(1, 10, 12, 27), iterations: int = 10,
                    solvers=None, sigma: float = 0.0, *, seed: int = 0, names=None,
                    time_limit: float | None = DEFAULT_TIME_LIMIT) -> CrosscheckReport:
    """:func:`crosscheck` on a MATPOWER case (what ``pmuse crosscheck`` prints).

    Builds ``case`` with the full SCADA plan plus PMUs at the external bus ids ``pmu``
    (noise ``sigma`` p.u., ``rng=seed``; weights ``1/sigma`` recorded, 0.01 p.u. when
    noise-free), starts at the flat state and runs :func:`crosscheck` (``solvers``
    ``None``: each formulation's default solvers; ``time_limit`` per solve, as there);
    ``report.render()`` gives the table.

    Returns
    -------
    CrosscheckReport

    Raises
    ------
    FormulationError
        For a bad ``case`` type, ``pmu``, ``iterations``, ``solvers``, ``sigma``, ``seed``
        or ``time_limit``
        (a case that cannot be loaded raises the network layer's ``CaseError``).
    """
    if not isinstance(case, str) or not case:
        raise FormulationError(f"`case` must be a MATPOWER case name or .m path; got {case!r}")
    try:
        pmu = tuple(pmu)
    except TypeError:
        raise FormulationError(f"`pmu` must be a sequence of bus ids; got {pmu!r}") from None
    bad = [b for b in pmu if isinstance(b, bool) or not isinstance(b, (int, np.integer))]
    if bad:
        raise FormulationError(f"`pmu` must hold integer bus ids; got {bad[0]!r}")
    pmu = tuple(int(b) for b in pmu)
    iterations = _check_iterations(iterations)
    solvers = _check_solvers(solvers)
    time_limit = _check_time_limit(time_limit)
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float, np.floating, np.integer)) \
            or not (np.isfinite(sigma) and sigma >= 0):
        raise FormulationError(f"`sigma` must be a finite number >= 0; got {sigma!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise FormulationError(f"`seed` must be an integer; got {seed!r}")
    net = pmuse_opt.load_case(case)
    V = pmuse_opt.solve_power_flow(net).V
    ms = pmuse_opt.synthesize(net, V, "scada", pmu=list(pmu) or None, sigma=float(sigma),
                              rng=int(seed))
    model = pmuse_opt.build_model(net, ms)
    title = (f"crosscheck {case}: SCADA + PMU {list(pmu)}, sigma={sigma}, m={model.m}, "
             f"n={model.n}, {iterations} iterations of Algorithm I from flat")
    return crosscheck(model, net.flat_state(), weights=1.0 / ms.sigma, iterations=iterations,
                      solvers=solvers, names=names, title=title, time_limit=time_limit)
