"""Benchmark: what missing readings (NaN values) cost ``Estimator.series``.

A series of ``--snapshots`` snapshots of full SCADA (sigma 0.01 p.u., new noise each) on
each case, estimated by one ``Estimator`` with ``x0="warm"``:

* ``complete``: every reading present;
* ``one pattern``: the same ``--missing`` readings missing in every snapshot (one Estimator
  of the layout without them, built at the first such snapshot and reused);
* ``new patterns``: ``--missing`` other readings missing in each snapshot (an Estimator
  per snapshot: its model, plan and observability verdict at flat, then the solve).

Per repeat the three run in turn (alternating); medians over ``--repeat`` repeats of the
whole call over T, and the ratio to ``complete``.  Then ``read_series`` of a CSV of
``--read-stamps`` time stamps of each case's full SCADA (a row per reading) against
``read_wide`` of the same readings (a meter table and a column per meter), alternating:
seconds and readings per second.  Checked: every snapshot converged, and
the missing snapshots against a one-shot ``estimate`` of the rows left from the same start
(flat: max |dV|, the contract 1e-8) in the first repeat.

BLAS threads are pinned to 1.

Run:  .venv/bin/python benchmarks/series_missing.py [--cases case118 case2869pegase]
      [--snapshots 10] [--missing 1] [--repeat 3]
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
from _util import format_table, machine_line, timed  # noqa: E402

SIGMA = 0.01


def bench_case(case: str, T: int, k: int, repeat: int):
    net = po.load_case(case)
    V = po.solve_power_flow(net).V
    sets = [po.synthesize(net, V, "scada", sigma=SIGMA, rng=t) for t in range(T)]
    layout = sets[0]
    m = len(layout)
    values = np.stack([s.value for s in sets])
    rng = np.random.default_rng(0)
    one = values.copy()
    one[:, rng.choice(m, k, replace=False)] = np.nan
    new = values.copy()
    for t in range(T):
        new[t, rng.choice(m, k, replace=False)] = np.nan
    est = po.Estimator(net, layout)
    est.series(values[:2])                    # the plan and the kernels, outside the timing
    runs = {"complete": values, "one pattern": one, "new patterns": new}
    times = {name: [] for name in runs}
    outs = {}
    for r in range(repeat):
        for name, vals in runs.items():
            out, sec = timed(lambda: est.series(vals, x0="warm"))
            times[name].append(sec / T)
            outs[name] = out
    # the contract, once: flat series against one-shot estimates of the rows left
    worst = 0.0
    flat = est.series(new, x0="flat")
    for t in range(min(T, 3)):
        keep = ~np.isnan(new[t])
        ref = po.estimate(net, layout.subset(keep).replace(value=new[t][keep]))
        worst = max(worst, float(np.max(np.abs(ref.V - flat.V[t]))))
    base = statistics.median(times["complete"])
    rows = []
    for name in runs:
        med = statistics.median(times[name])
        rows.append([case, m, name, f"{1e3 * med:.1f}", f"{med / base:.2f}",
                     bool(outs[name].success.all()),
                     f"{worst:.1e}" if name == "new patterns" else ""])
    return rows


def bench_read(case: str, T: int, repeat: int):
    """``read_series`` of a CSV of ``T`` time stamps of ``case``'s full SCADA (per unit, a
    row per reading) and ``read_wide`` of the same readings as a meter table and a table
    of a column per meter, alternating: readings, seconds (median), readings per second."""
    import tempfile

    import pandas as pd

    net = po.load_case(case)
    V = po.solve_power_flow(net).V
    frame = po.synthesize(net, V, "scada", sigma=SIGMA, rng=0).to_frame(net)
    names = [f"m{i}" for i in range(len(frame))]
    rng = np.random.default_rng(1)
    vals = frame["value"].to_numpy(dtype=float)[None, :] * (1.0 + 0.001 * rng.standard_normal(
        (T, len(frame))))
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "series.csv")
        pd.concat([frame.assign(value=vals[t], time=float(t)) for t in range(T)],
                  ignore_index=True).to_csv(path, index=False)
        meters, history = os.path.join(tmp, "meters.csv"), os.path.join(tmp, "history.csv")
        frame.drop(columns=["value", "time"]).assign(name=names).to_csv(meters, index=False)
        wide = pd.DataFrame(vals, columns=names)
        wide.insert(0, "time", np.arange(T, dtype=float))
        wide.to_csv(history, index=False)
        long_s, wide_s = [], []
        for _ in range(repeat):
            a, ta = timed(lambda: po.read_series(path, net))
            b, tb = timed(lambda: po.read_wide(meters, history, net))
            long_s.append(ta)
            wide_s.append(tb)
        same = float(np.max(np.abs(a.values - b.values)))
    readings = T * len(frame)
    out = []
    for name, secs in (("read_series (a row per reading)", long_s),
                       ("read_wide (a column per meter)", wide_s)):
        med = statistics.median(secs)
        out.append([case, name, T, readings, f"{med:.2f}", f"{readings / med:,.0f}",
                    f"{same:.1e}"])
    return out


def bench_read_wide(case: str, T: int, repeat: int):
    """``read_wide`` alone of ``T`` time stamps (a historian's export is long): readings,
    seconds (median), readings per second."""
    import tempfile

    import pandas as pd

    net = po.load_case(case)
    frame = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=SIGMA,
                          rng=0).to_frame(net)
    names = [f"m{i}" for i in range(len(frame))]
    rng = np.random.default_rng(1)
    with tempfile.TemporaryDirectory() as tmp:
        meters, history = os.path.join(tmp, "meters.csv"), os.path.join(tmp, "history.csv")
        frame.drop(columns=["value", "time"]).assign(name=names).to_csv(meters, index=False)
        wide = pd.DataFrame(frame["value"].to_numpy(dtype=float)[None, :] * (
            1.0 + 0.001 * rng.standard_normal((T, len(frame)))), columns=names)
        wide.insert(0, "time", np.arange(T, dtype=float))
        wide.to_csv(history, index=False)
        secs = [timed(lambda: po.read_wide(meters, history, net))[1] for _ in range(repeat)]
    med = statistics.median(secs)
    readings = T * len(frame)
    return [case, "read_wide (a column per meter)", T, readings, f"{med:.2f}",
            f"{readings / med:,.0f}", "-"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["case118", "case2869pegase"])
    ap.add_argument("--snapshots", type=int, default=10)
    ap.add_argument("--missing", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--read-stamps", type=int, default=20,
                    help="time stamps of the read_series timing")
    ap.add_argument("--wide-stamps", type=int, default=200,
                    help="time stamps of read_wide timed alone")
    args = ap.parse_args(argv)
    print(machine_line())
    print(f"{args.snapshots} snapshots, {args.missing} reading(s) missing per snapshot, "
          f"medians of {args.repeat} alternating repeats\n")
    rows = []
    for case in args.cases:
        rows += bench_case(case, args.snapshots, args.missing, args.repeat)
    print(format_table(["case", "meters", "series", "ms/snapshot", "vs complete",
                        "all converged", "vs one-shot (flat)"], rows))
    print(f"\nReading CSV files (full SCADA, {args.read_stamps} time stamps, median of "
          f"{args.repeat} alternating; `same`: the largest difference of the two readers' "
          f"values):\n")
    print(format_table(["case", "reader", "time stamps", "readings", "seconds",
                        "readings per second", "same"],
                       [r for c in args.cases for r in bench_read(c, args.read_stamps,
                                                                   args.repeat)]
                       + [bench_read_wide(c, args.wide_stamps, args.repeat)
                          for c in args.cases]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
