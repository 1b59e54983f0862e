"""Benchmark: ``Estimator.series`` per snapshot against power-grid-model's batch estimate.

A time series of ``--snapshots`` (default 30) snapshots of the same SCADA meters (full
SCADA, sigma 0.01 p.u., new noise per snapshot: ``synthesize(..., rng=SEED + t)``) on one
network, estimated

* by power-grid-model (PGM) Newton-Raphson as one batch: one ``PowerGridModel`` of the
  first snapshot (``benchmarks/vs_power_grid_model.py``'s mapping), then one
  ``calculate_state_estimation(update_data=...)`` with the sensors' new values and
  sigmas (``sym_power_sensor``: ``p_measured, q_measured``; ``sym_voltage_sensor``:
  ``u_measured, u_sigma``), ``threading=-1`` (sequential), error tolerance 1e-8;
* by ``pmuse_opt.Estimator(net, first).series(values, x0="warm")`` (each snapshot from the
  previous estimate) and ``x0="flat"``;
* for reference, the loop this replaces: ``pmuse_opt.estimate(net, ms_t, x0=V_{t-1})``
  (a model, a plan and an observability check per snapshot).

Per repeat, in this order: PGM batch, series warm, series flat, the estimate loop (only in
the first ``--loop-repeats`` repeats); medians over ``--repeat`` repeats.  "per snapshot"
is the whole call over T (PGM reports no per-snapshot time; for the series the median of
``SeriesResult.seconds`` is printed too).  The construction of PGM's model and of the
Estimator is timed once, outside.  Checks printed: every series snapshot against a one-shot
``estimate`` from the same start (max |dV|, the contract: <= 1e-8) and against PGM (the
objectives differ at second order in the |V| sensors, see vs_power_grid_model.py).

BLAS threads are pinned to 1.

Run:  .venv/bin/python benchmarks/series.py [--cases case2869pegase case9241pegase]
      [--snapshots 30] [--repeat 3] [--loop-repeats 1]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import pmuse_opt as po  # noqa: E402
from pmuse_opt.estimator import Estimator  # noqa: E402
from _util import format_table, machine_line, timed  # noqa: E402
from vs_power_grid_model import SEED, SIGMA, TOL, pgm_batch, pgm_batch_update  # noqa: E402

DEFAULT_CASES = ("case2869pegase", "case9241pegase")


def snapshots(net, V, T: int):
    """T SCADA measurement sets of the true state ``V`` with new noise each."""
    return [po.synthesize(net, V, "scada", sigma=SIGMA, rng=SEED + t) for t in range(T)]


def bench_case(case: str, T: int, repeat: int, loop_repeats: int):
    from power_grid_model import PowerGridModel

    net = po.load_case(case)
    V_true = po.solve_power_flow(net).V
    sets = snapshots(net, V_true, T)
    values = np.stack([ms.value for ms in sets])
    first, upd = pgm_batch_update(net, sets)
    pgm_model, t_pgm_build = timed(lambda: PowerGridModel(first))
    est, t_est_build = timed(lambda: Estimator(net, sets[0]))
    est.series(values[:2])           # numba kernels compiled, observability checked
    slack = np.deg2rad(net.slack_angle)
    t = {"pgm": [], "warm": [], "flat": [], "loop": [], "warm_med": [], "flat_med": []}
    res = {}
    for r in range(repeat):
        res["pgm"], dt = timed(lambda: pgm_batch(pgm_model, upd, slack))
        t["pgm"].append(dt / T)
        res["warm"], dt = timed(lambda: est.series(values, x0="warm"))
        t["warm"].append(dt / T)
        t["warm_med"].append(float(np.median(res["warm"].seconds)))
        res["flat"], dt = timed(lambda: est.series(values, x0="flat"))
        t["flat"].append(dt / T)
        t["flat_med"].append(float(np.median(res["flat"].seconds)))
        if r < loop_repeats:
            def loop():
                prev, out = "flat", []
                for ms in sets:
                    e = po.estimate(net, ms, x0=prev)
                    prev = e.V
                    out.append(e)
                return out
            res["loop"], dt = timed(loop)
            t["loop"].append(dt / T)
    med = {k: statistics.median(v) for k, v in t.items() if v}
    # the contract: every snapshot equals a one-shot estimate from the same start
    W = res["warm"].V
    gap_warm = max(float(np.abs(po.estimate(net, sets[k], x0=(W[k - 1] if k else "flat")).V
                                - W[k]).max()) for k in range(T))
    gap_flat = max(float(np.abs(po.estimate(net, sets[k]).V - res["flat"].V[k]).max())
                   for k in (0, T // 2, T - 1))
    d_pgm = float(np.abs(res["pgm"] - W).max())
    d_truth = float(np.abs(W - V_true).max())
    rows = [
        [case, str(net.n_bus), str(len(sets[0])), "PGM NR batch", f"{1e3 * med['pgm']:.1f}",
         "", "1.00", f"{np.abs(res['pgm'] - V_true).max():.1e}", "",
         f"model {1e3 * t_pgm_build:.0f} ms"],
        ["", "", "", "series warm", f"{1e3 * med['warm']:.1f}", f"{1e3 * med['warm_med']:.1f}",
         f"{med['warm'] / med['pgm']:.2f}", f"{d_truth:.1e}", f"{gap_warm:.1e}",
         f"Estimator {1e3 * t_est_build:.0f} ms; nit {np.median(res['warm'].nit):.0f}; "
         f"max|dV| PGM {d_pgm:.1e}"],
        ["", "", "", "series flat", f"{1e3 * med['flat']:.1f}", f"{1e3 * med['flat_med']:.1f}",
         f"{med['flat'] / med['pgm']:.2f}", f"{np.abs(res['flat'].V - V_true).max():.1e}",
         f"{gap_flat:.1e}", f"nit {np.median(res['flat'].nit):.0f}"],
    ]
    if "loop" in med:
        rows.append(["", "", "", "estimate loop warm", f"{1e3 * med['loop']:.1f}", "",
                     f"{med['loop'] / med['pgm']:.2f}", "", "",
                     f"nit {np.median([e.nit for e in res['loop']]):.0f}"])
    ok = all(bool(r.success.all()) for r in (res["warm"], res["flat"]))
    return rows, ok


HEADER = ("case", "N", "m", "tool", "ms/snapshot", "median ms", "/ PGM", "max|dV| truth",
          "vs one-shot", "notes")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES))
    ap.add_argument("--snapshots", type=int, default=30)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--loop-repeats", type=int, default=1)
    a = ap.parse_args(argv)
    import importlib.metadata

    load0 = os.getloadavg()
    print(machine_line() + f", power-grid-model {importlib.metadata.version('power-grid-model')}"
          f"; {a.snapshots} snapshots, sigma {SIGMA}, PGM tolerance {TOL:g}; load average "
          f"{load0[0]:.1f}\n", flush=True)
    rows, all_ok = [], True
    for c in a.cases:
        new, ok = bench_case(c, a.snapshots, a.repeat, a.loop_repeats)
        all_ok &= ok
        print(format_table(HEADER, new), "\n", flush=True)
        rows += new
    print(format_table(HEADER, rows))
    load1 = os.getloadavg()
    print(f"\nmedians of {a.repeat} repeats (ms/snapshot: the whole call / T); load average "
          f"at the end {load1[0]:.1f}; every series snapshot converged: {all_ok}")
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
