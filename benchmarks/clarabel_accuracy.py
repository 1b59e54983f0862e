"""Benchmark: how close Clarabel gets to the closed forms on the steps of Algorithm I, for
every setting and posing tried (issue 14, part 1; the table of ``docs/formulations.md``).

Data: each case with exact SCADA (P/Q injections, P/Q flows at both ends, |V|^2) plus the
PMU placement of the tests (``tests/conftest.py``: case14 1, 6, 9; case30 1, 10, 12, 27;
case57 1, 12, 30, 45; case118 1, 30, 60, 90, 110), recorded sigma 0.01.  Algorithm I
(``pmuse_opt.solve(method="paper", step="svd")``) runs 10 iterations from the flat start;
at each of the 10 iterates before a step, the state ``(A_k, eps_k, mu)`` is solved by
``trust-region`` (6), ``tikhonov`` and ``eq5-literal`` (5) in the reduced QR posing and
compared with the twin: ``rel = ||y - y_twin|| / ||y_twin||``.

Each trial is one posing of the norms (``cones="single"``: one cone per norm, the posing
before this benchmark; ``"tree"``: 3-dimensional cones, the default now) and one set of
Clarabel settings (``tight=False`` plus the listed settings; ``TIGHT`` is
``formulations.TIGHT_OPTIONS["CLARABEL"]``).  A cell is the largest ``rel`` over all
iterations of the selected cases and ``[k/N]`` the number of solves with status
``optimal`` (others are ``optimal_inaccurate``; a failed solve counts as ``inf``).  One
formulation instance per (case, formulation, posing) is compiled once and re-solved (DPP)
for every trial; every solve is a fresh Clarabel solver (no warm start in
``formulations._registry.run_solver``), so a row does not depend on the rows before it.  A
second table gives the winning settings per case with the median solver time, and a last
row SCS (``TIGHT_OPTIONS["SCS"]``) as the second solver.

``--log`` instead prints Clarabel's own iteration log for one state (case30, iterate 3,
trust-region) with both posings of the norms at ``TIGHT`` settings but an unreachable gap
tolerance (1e-15) and ``max_iter=60``: with one cone per norm the primal residual ``pres``
grows from ~1e-11 to ~1e-5 in the last iterations while the gap keeps falling (so the
full-accuracy test is never met); with the tree of 3-cones it does not.

Run:  OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python \\
          benchmarks/clarabel_accuracy.py [--quick | --log]   (--quick: case14 and case30)
"""

from __future__ import annotations

import os
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

import formulations as F  # noqa: E402
import pmuse_opt  # noqa: E402
from pmuse_opt.solvers import Problem  # noqa: E402

PMU = {"case14": (1, 6, 9), "case30": (1, 10, 12, 27), "case57": (1, 12, 30, 45),
       "case118": (1, 30, 60, 90, 110)}
NAMES = ("trust-region", "tikhonov", "eq5-literal")
GOALS = {"trust-region": 1e-8, "tikhonov": 1e-8, "eq5-literal": 1e-7}
T12 = dict(tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
TIGHT = dict(F.TIGHT_OPTIONS["CLARABEL"])
OLD_TIGHT = dict(tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12, tol_ktratio=1e-10,
                 static_regularization_constant=1e-14, iterative_refinement_reltol=1e-16,
                 iterative_refinement_abstol=1e-16, iterative_refinement_max_iter=50)

#: (posing of the norms, label, settings, eq5 objective divisor or "cauchy": divisor 3 and
#: the step of (5) scaled by the Cauchy length of the Tikhonov QP)
TRIALS = [
    ("single", "defaults", {}, 1.0),
    ("single", "tolerances 1e-12", T12, 1.0),
    ("single", "tol 1e-12, static_regularization_constant=1e-13",
     dict(T12, static_regularization_constant=1e-13), 1.0),
    ("single", "tol 1e-12, static_regularization_enable=False",
     dict(T12, static_regularization_enable=False), 1.0),
    ("single", "tol 1e-12, equilibrate_enable=False, static_regularization_constant=1e-13",
     dict(T12, equilibrate_enable=False, static_regularization_constant=1e-13), 1.0),
    ("single", "tol 1e-12, iterative_refinement_max_iter=50",
     dict(T12, iterative_refinement_max_iter=50), 1.0),
    ("single",
     "previous TIGHT_OPTIONS (tol 1e-12, ktratio 1e-10, reg 1e-14, refinement 1e-16 x 50)",
     OLD_TIGHT, 1.0),
    ("single", "tol 1e-12, max_step_fraction=0.5",
     dict(T12, max_step_fraction=0.5, max_iter=500), 1.0),
    ("single", "gap 1e-12, feas 1e-10, max_step_fraction=0.5",
     dict(T12, tol_feas=1e-10, max_step_fraction=0.5, max_iter=500), 1.0),
    ("single", "TIGHT", TIGHT, 3.0),
    ("tree", "defaults", {}, 1.0),
    ("tree", "tolerances 1e-12", T12, 1.0),
    ("tree", "gap 1e-14, feas 1e-10", dict(T12, tol_gap_abs=1e-14, tol_gap_rel=1e-14,
                                          tol_feas=1e-10, max_iter=500), 1.0),
    ("tree", "TIGHT with max_step_fraction=0.7", dict(TIGHT, max_step_fraction=0.7), 3.0),
    ("tree", "TIGHT with max_step_fraction=0.9", dict(TIGHT, max_step_fraction=0.9), 3.0),
    ("tree", "TIGHT with tol_gap_abs=1e-13", dict(TIGHT, tol_gap_abs=1e-13), 3.0),
    ("tree", "TIGHT, eq5 step scaled by the Cauchy length (not the Tikhonov length)", TIGHT,
     "cauchy"),
    ("tree", "TIGHT, eq5 objective divided by 1 (not 3)", TIGHT, 1.0),
    ("tree", "TIGHT, eq5 objective divided by 2", TIGHT, 2.0),
    ("tree", "TIGHT, eq5 objective divided by 4", TIGHT, 4.0),
    ("tree", "TIGHT (the winner; eq5 objective divided by 3)", TIGHT, 3.0),
]


def iterate_states(case: str, iterations: int = 10) -> list[F.StepState]:
    """The states of Algorithm I at the start and the first ``iterations - 1`` iterates."""
    net = pmuse_opt.load_case(case)
    ms = pmuse_opt.synthesize(net, pmuse_opt.solve_power_flow(net).V, "scada", pmu=list(PMU[case]))
    model = pmuse_opt.build_model(net, ms)
    x0, w = net.flat_state(), 1.0 / ms.sigma
    xs = [x0]
    pmuse_opt.solve(model, x0, weights=w, method="paper", step="svd", max_iter=iterations,
                    callback=lambda k, x, cost: xs.append(np.array(x)))
    problem = Problem(model, w, x0)
    return [F.StepState.from_problem(problem, x[problem.free]) for x in xs[:iterations]]


def run_trial(forms, twins, states, cones, options, divisor, solver="CLARABEL", tight=False):
    """{(case, name): (rels, n_optimal, solve_times)} for one trial."""
    out = {}
    for case, sts in states.items():
        for name in NAMES:
            form = forms[(case, name, cones)]
            if name == "eq5-literal":
                form.objective_divisor = 3.0 if divisor == "cauchy" else divisor
                if divisor == "cauchy":
                    form._beta_for = lambda st: st.cauchy_length(st.mu)
                elif "_beta_for" in vars(form):
                    del form._beta_for
            rels, nopt, secs = [], 0, []
            for k, st in enumerate(sts):
                try:
                    res = form.solve(st, solver, tight=tight, accept_inaccurate=True, **options)
                except F.FormulationError:
                    rels.append(np.inf)
                    continue
                rels.append(F.deviation(res, twins[(case, name)][k])[1])
                nopt += res.status == "optimal"
                secs.append(res.solve_time)
            out[(case, name)] = (rels, nopt, secs)
    return out


def cell(out, cases, name):
    rels = [r for c in cases for r in out[(c, name)][0]]
    nopt = sum(out[(c, name)][1] for c in cases)
    return f"{max(rels):.1e} [{nopt}/{len(rels)}]"


def main(quick: bool = False):
    cases = ("case14", "case30") if quick else tuple(PMU)
    t0 = time.perf_counter()
    states = {c: iterate_states(c) for c in cases}
    forms, twins = {}, {}
    for c, sts in states.items():
        for name in NAMES:
            for cones in ("single", "tree"):
                forms[(c, name, cones)] = F.get(name).for_state(sts[0], cones=cones)
            twins[(c, name)] = [forms[(c, name, "tree")].twin(s) for s in sts]
    print(f"## Clarabel on the steps of Algorithm I: {', '.join(cases)} x 10 iterates, "
          f"relative deviation from the twin [solves with status optimal]\n")
    print("| norms | Clarabel settings | trust-region | tikhonov | eq5-literal |")
    print("|---|---|---|---|---|")
    winner = None
    for cones, label, options, divisor in TRIALS:
        out = run_trial(forms, twins, states, cones, options, divisor)
        print(f"| {cones} | {label} | " + " | ".join(cell(out, cases, n) for n in NAMES) + " |",
              flush=True)
        if label.startswith("TIGHT (the winner"):
            winner = out
    scs = run_trial(forms, twins, states, "tree", {}, 3.0, solver="SCS", tight=True)
    for f in forms.values():
        if isinstance(f, F.Eq5Literal):
            f.objective_divisor = F.Eq5Literal.objective_divisor
    print("| tree | SCS with TIGHT_OPTIONS['SCS'] (second solver) | "
          + " | ".join(cell(scs, cases, n) for n in NAMES) + " |")
    print(f"\nTIGHT = {TIGHT}\n")
    print("## The winning settings per case (goal: <= 1e-8 trust-region and tikhonov, "
          "<= 1e-7 eq5-literal, status optimal on every iterate)\n")
    print("| case | n | formulation | max rel dev | optimal | goal met | median solver time [s] |")
    print("|---|---|---|---|---|---|---|")
    for c in cases:
        n = states[c][0].shape[1]
        for name in NAMES:
            rels, nopt, secs = winner[(c, name)]
            met = max(rels) <= GOALS[name] and nopt == len(rels)
            print(f"| {c} | {n} | {name} | {max(rels):.1e} | {nopt}/{len(rels)} | "
                  f"{'yes' if met else '**no**'} | {np.median(secs):.3f} |")
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")


def log(case: str = "case30", k: int = 3):
    """Clarabel's verbose log for one trust-region step, one cone per norm vs the tree."""
    st = iterate_states(case, k + 1)[k]
    opts = dict(TIGHT, tol_gap_abs=1e-15, tol_gap_rel=1e-15, max_iter=60, verbose=True)
    for cones in ("single", "tree"):
        print(f"\n## {case}, iterate {k}, trust-region, cones={cones!r}", flush=True)
        form = F.TrustRegion.for_state(st, cones=cones)
        tw = form.twin(st)
        res = form.solve(st, "CLARABEL", tight=False, accept_inaccurate=True, **opts)
        print(f"status {res.status}, relative deviation {F.deviation(res, tw)[1]:.1e}",
              flush=True)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer cases and settings")
    ap.add_argument("--log", action="store_true",
                    help="Clarabel's iteration log for one state instead of the tables")
    args = ap.parse_args()
    if args.log:
        log()
    else:
        main(quick=args.quick)
