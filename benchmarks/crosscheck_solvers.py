"""Which solver serves which step formulation: time and accuracy of every solver that
accepts a formulation (``Formulation.solvers()``) along the cross-check of case30 (SCADA +
PMU at buses 1, 10, 12, 27, noise-free, 10 iterations of Algorithm I from flat), each solve
capped at ``--time-limit`` seconds (default 40).  The table in docs/formulations.md
("Which solvers serve which formulation") is this script's output; it is what
``formulations.SOLVER_SERVES`` (the default solver set of ``crosscheck``) and
``formulations.DEFAULT_TIME_LIMIT`` are chosen from.  Run with threads pinned:

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/crosscheck_solvers.py [--time-limit S]
        [--iterations K] [--case CASE]
"""

from __future__ import annotations

import _util  # noqa: F401  (pins BLAS threads before numpy)

import argparse
import time

import numpy as np

import formulations as F
from _util import format_table, machine_line


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="case30")
    ap.add_argument("--pmu", default="1,10,12,27")
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--time-limit", type=float, default=40.0)
    args = ap.parse_args(argv)
    pmu = tuple(int(b) for b in args.pmu.split(","))
    every = tuple(s for s in F._registry.SOLVERS
                  if any(s in F.get(n).solvers() for n in F.names("step")))
    t0 = time.perf_counter()
    rep = F.crosscheck_case(args.case, pmu, args.iterations, solvers=every,
                            time_limit=args.time_limit)
    total = time.perf_counter() - t0
    print(machine_line())
    print(rep.title)
    print(f"every solve capped at {args.time_limit:g} s; whole run {total:.0f} s\n")
    rows = []
    for f, s in rep.pairs():
        sel = rep.select(f, s)
        ok = [r for r in sel if np.isfinite(r.rel_dev)]
        later = [r.wall_time for r in sel if not r.first_solve]
        st = ", ".join(f"{k} x{v}" for k, v in rep.statuses(f, s).items())
        rel = f"{max(r.rel_dev for r in ok):.1e}" if ok else "-"
        rows.append([f, F.get(f).cone, s, "yes" if s in F.get(f).default_solvers() else "no",
                     st, rel, f"{np.median(later):.3f}" if later else "-",
                     f"{max(r.wall_time for r in sel):.3f}",
                     f"{sum(r.wall_time for r in sel):.1f}"])
    print(format_table(["formulation", "cone", "solver", "default", "statuses",
                        "max rel dev (solved)", "median [s]", "max [s]", "total [s]"], rows))
    print("\nrel dev: ||y - y_twin|| / ||y_twin|| (lav-step: of the optimal value) over the "
          "solves that ended optimal or optimal_inaccurate; times: wall time per solve "
          "(median over the later, DPP, solves; max and total over all)")


if __name__ == "__main__":
    main()
