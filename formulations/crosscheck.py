r"""Cross-validation harness: every step formulation x every compatible solver, at every
iteration of Algorithm I, against the closed-form twin.

Algorithm I is driven by its own closed form (step (8), :func:`pmuse_opt.solvers.paper.step_svd`),
so every formulation sees the same iterates ``x_0, x_1, ...``; at each, the state
``(A_k, eps_k, mu)`` is handed to each formulation and each solver.  Deviations are measured
in the original units: ``abs = max_j |y_j - y_twin_j|``, ``rel = ||y - y_twin|| / ||y_twin||``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import pmuse_opt
from pmuse_opt.solvers._core import Problem
from pmuse_opt.solvers.paper import step_svd

from ._registry import SOLVER_CONES, get, names as registry_names
from .errors import FormulationError
from .steps import StepState, deviation

__all__ = ["CrosscheckRow", "CrosscheckReport", "crosscheck", "crosscheck_cli"]


@dataclass(frozen=True)
class CrosscheckRow:
    """One (formulation, solver, iteration) solve; NaN deviations if it failed."""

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

    def max_rel(self, formulation: str, solver: str) -> float:
        """Largest relative deviation over the iterations (NaN -> inf: a failed solve)."""
        v = [r.rel_dev for r in self.select(formulation, solver)]
        return float(np.max(np.nan_to_num(v, nan=np.inf))) if v else float("nan")

    def max_abs(self, formulation: str, solver: str) -> float:
        v = [r.abs_dev for r in self.select(formulation, solver)]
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
                f"{(first[0] if first else np.nan):>9.4f} "
                f"{(np.median(later) if later else np.nan):>9.4f} "
                f"{np.nanmedian([r.solve_time for r in rows]):>10.4f} "
                f"{np.nanmedian([r.compile_time for r in rows]):>8.4f}  {st}")
        lines.append("deviations: abs = max|y - y_twin|, rel = ||y - y_twin||/||y_twin|| (original "
                     "units); times: median wall time of later (DPP) solves vs the first")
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


def crosscheck(model, x0, *, weights, iterations: int = 10,
               solvers=("CLARABEL", "OSQP", "SCS"), names=None, fixed=(),
               posing: str = "reduced", tight: bool = True, title: str = "") -> CrosscheckReport:
    """Run Algorithm I for ``iterations`` steps; at each, solve every selected step
    formulation with every compatible solver and compare with its twin.

    Parameters
    ----------
    model : QuadraticModel
    x0 : ndarray, shape (n,)
    weights : ndarray, shape (m,)
        ``1/sigma``.
    iterations : int
    solvers : sequence of str
        Each formulation is paired only with those supporting its cone (OSQP: QP only).
    names : sequence of str, optional
        Step formulations (default: every registered ``kind="step"``).
    fixed : sequence of int
        Coordinates kept at ``x0`` (as in :func:`pmuse_opt.solve`).
    posing : {"reduced", "direct"}
    tight : bool
        Tightened solver tolerances (default).  ``optimal_inaccurate`` solves are kept and
        counted in the status column; other failures are recorded with NaN deviations.
    """
    if int(iterations) != iterations or iterations < 1:
        raise FormulationError(f"`iterations` must be a positive integer; got {iterations!r}")
    sel = registry_names("step") if names is None else tuple(names)
    for nm in sel:
        if get(nm).kind != "step":
            raise FormulationError(f"crosscheck compares step formulations; {nm!r} is a "
                                   f"{get(nm).kind!r} formulation")
    solvers = tuple(s.upper() for s in solvers)
    for s in solvers:
        if s not in SOLVER_CONES:
            raise FormulationError(f"`solvers` entries must be among {sorted(SOLVER_CONES)}; "
                                   f"got {s!r}", solver=s)
    problem = Problem(model, weights, np.asarray(x0, dtype=float), fixed)
    x = problem.z0[problem.free].copy()
    forms: dict[tuple[str, str], object] = {}
    rows = []
    for k in range(int(iterations)):
        state = StepState.from_problem(problem, x)
        for nm in sel:
            cls = get(nm)
            twin = None
            for s in solvers:
                if cls.cone not in SOLVER_CONES[s] or s not in cls.solvers():
                    continue
                form = forms.get((nm, s))
                if form is None:
                    form = forms[(nm, s)] = cls.for_state(state, posing=posing)
                if twin is None:
                    twin = form.twin(state)
                try:
                    res = form.solve(state, s, tight=tight, accept_inaccurate=True)
                except FormulationError as exc:
                    rows.append(CrosscheckRow(nm, s, k, np.nan, np.nan, exc.status or "error",
                                              np.nan, np.nan, np.nan, False,
                                              float(np.linalg.norm(twin))))
                    continue
                ab, rel = deviation(res.y, twin)
                rows.append(CrosscheckRow(nm, s, k, ab, rel, res.status, res.wall_time,
                                          res.solve_time, res.compile_time, res.first_solve,
                                          float(np.linalg.norm(twin))))
        x = x + step_svd(state.A, state.eps, state.mu)[0]
    return CrosscheckReport(rows=tuple(rows), title=title)


def crosscheck_cli(case: str, pmu=(1, 10, 12, 27), iterations: int = 10,
                   solvers=("CLARABEL", "OSQP", "SCS"), sigma: float = 0.0, *, seed: int = 0,
                   names=None, per_iteration: bool = False) -> str:
    """The text of ``pmuse crosscheck CASE --pmu ... --iterations ...``.

    Builds ``case`` with SCADA plus PMUs at the external bus ids ``pmu`` (noise ``sigma``
    p.u., ``rng=seed``; weights ``1/sigma`` recorded, 0.01 p.u. when noise-free), starts at
    the flat state and returns :meth:`CrosscheckReport.render`.
    """
    net = pmuse_opt.load_case(case)
    V = pmuse_opt.solve_power_flow(net).V
    pmu = tuple(int(b) for b in pmu)
    ms = pmuse_opt.synthesize(net, V, "scada", pmu=list(pmu) or None, sigma=sigma, rng=seed)
    model = pmuse_opt.build_model(net, ms)
    title = (f"crosscheck {case}: SCADA + PMU {list(pmu)}, sigma={sigma}, m={model.m}, "
             f"n={model.n}, {iterations} iterations of Algorithm I from flat")
    rep = crosscheck(model, net.flat_state(), weights=1.0 / ms.sigma, iterations=iterations,
                     solvers=solvers, names=names, title=title)
    return rep.render(per_iteration=per_iteration)
