"""Benchmark: where the time of one ``pmuse_opt.estimate`` goes, phase by phase.

The same measurement set as ``benchmarks/vs_power_grid_model.py`` (full SCADA, sigma 0.01,
seed 2024; ``--set scada+pmuV`` adds PMU voltages at 10 % of the buses).  Per repeat, in
this order and each on a freshly built model (so every phase pays what it pays inside
``estimate``):

* ``build``    -- ``build_model(net, ms)``;
* ``pattern``  -- the first Jacobian at the start (``QuadraticModel.jacobian`` with the
  free columns: the model's fixed patterns and the column restriction are built here);
* ``plan``     -- the gain plan of that Jacobian (``NormalSolver.prepare``: for a network the
  2x2-block plan, its AMD ordering and symbolic factorization);
* ``pre-check`` -- ``observability.observable_by_inertia`` with the plan in place (one
  product and one numeric factorization);
* ``solve``    -- ``solvers.solve(..., method="curvilinear")`` with plan and pre-check
  done: ``iterations`` (the sum of ``history.seconds``), then ``final`` (the rest: the
  chord check of convergence, the stationarity check and the result);
* ``estimate`` -- the whole ``estimate(net, ms)``, timed in the same loop, for comparison
  with the sum of the phases.

Medians of ``--repeat`` repeats, BLAS threads 1; one garbage collection before the phases
of a repeat and one before ``estimate``, none between phases.

Run:  .venv/bin/python benchmarks/estimate_phases.py [--cases case2869pegase ...]
      [--repeat 15] [--set scada]
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import sys
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np  # noqa: E402

try:
    from ._util import format_table, machine_line, timed
    from .vs_power_grid_model import measurement_set
except ImportError:  # run as a script
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _util import format_table, machine_line, timed
    from vs_power_grid_model import measurement_set

import pmuse_opt as po  # noqa: E402
from pmuse_opt.observability import observable_by_inertia  # noqa: E402
from pmuse_opt.solvers import SolvePlan, solve  # noqa: E402

PHASES = ("build", "pattern", "plan", "pre-check", "iterations", "final", "sum", "estimate")


def _clock(fn):
    """``(fn(), seconds)`` without a garbage collection first (as inside ``estimate``)."""
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def phases(net, ms) -> dict[str, float]:
    """One estimate, phase by phase (seconds); ``estimate`` is timed separately."""
    gc.collect()
    N, s = net.n_bus, net.slack_index
    x0 = net.flat_state()
    free = np.setdiff1d(np.arange(2 * N), [N + s])
    w = 1.0 / ms.sigma
    out = {}
    model, out["build"] = _clock(lambda: po.build_model(net, ms))
    z0 = np.append(x0, 1.0)
    J, out["pattern"] = _clock(lambda: model.jacobian(z0, free))
    plan = SolvePlan(model)
    normal = plan.normal(free)
    _, out["plan"] = _clock(lambda: normal.prepare(J))
    ok, out["pre-check"] = _clock(lambda: observable_by_inertia(model, x0, free, weights=w,
                                                                plan=plan))
    if not ok:
        raise RuntimeError(f"{net.name}: the pre-check did not show observability")
    res, total = _clock(lambda: solve(model, x0, weights=w, method="curvilinear",
                                     fixed=[N + s], plan=plan))
    out["iterations"] = float(np.sum(res.history.seconds))
    out["final"] = total - out["iterations"]
    out["sum"] = sum(out[k] for k in PHASES[:6])
    out["nit"] = res.nit
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=["case2869pegase"])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--set", default="scada", choices=("scada", "scada+pmuV"))
    args = ap.parse_args(argv)
    print(machine_line())
    rows = []
    for case in args.cases:
        net = po.load_case(case)
        V = po.solve_power_flow(net).V
        ms = measurement_set(net, V, args.set, pmu_fraction=0.1)
        phases(net, ms)  # warm the compiled kernels
        po.estimate(net, ms)
        got = {k: [] for k in PHASES}
        nit = None
        for _ in range(args.repeat):
            one = phases(net, ms)
            nit = one.pop("nit")
            for k, v in one.items():
                got[k].append(v)
            res, dt = timed(lambda: po.estimate(net, ms))
            got["estimate"].append(dt)
        med = {k: 1e3 * statistics.median(v) for k, v in got.items()}
        rows.append([case, args.set, str(nit)] + [f"{med[k]:.2f}" for k in PHASES])
    print(format_table(["case", "set", "it"] + [f"{k} ms" for k in PHASES], rows))


if __name__ == "__main__":
    main()
