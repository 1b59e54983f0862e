"""Benchmark: one ``estimate`` of this tree against the same estimate of another commit, A/B.

Timings on this machine drift by 10-15 % from minute to minute, more than most single
changes gain; two runs at different moments cannot show a 3 % step.  This script checks
out ``--base`` (default ``HEAD``) into a temporary git worktree and starts two worker
processes, one importing ``pmuse_opt`` from that worktree and one from this tree, on the
same case and measurement set (full SCADA, sigma 0.01, seed 2024, as
``benchmarks/vs_power_grid_model.py``).  They then take turns, ``--rounds`` rounds of
``--per-round`` estimates each (the order of the two alternating between rounds), and the
medians of the rounds' medians are compared.  The first estimates of each worker (numba
compiling into the worktree's cache) are not timed.

Run:  .venv/bin/python benchmarks/ab_estimate.py [--base REV] [--case case2869pegase]
      [--rounds 20] [--per-round 5] [--set scada]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def worker(tree: str, case: str, which: str) -> None:
    """Serve timing requests on stdin: a line ``n`` -> the median of ``n`` estimates."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    sys.path.insert(0, tree)
    sys.path.insert(1, HERE)
    import time

    import numpy as np
    import pmuse_opt as po
    from vs_power_grid_model import measurement_set

    if not os.path.abspath(po.__file__).startswith(os.path.abspath(tree)):
        raise SystemExit(f"pmuse_opt imported from {po.__file__}, not from {tree}")
    net = po.load_case(case)
    V = po.solve_power_flow(net).V
    ms = measurement_set(net, V, which, pmu_fraction=0.1)
    for _ in range(3):
        res = po.estimate(net, ms)
    print(f"ready {res.nit} {float(np.abs(res.V - V).max()):.3e}", flush=True)
    for line in sys.stdin:
        ts = []
        for _ in range(int(line)):
            t0 = time.perf_counter()
            po.estimate(net, ms)
            ts.append(time.perf_counter() - t0)
        print(statistics.median(ts), flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", default="HEAD")
    ap.add_argument("--case", default="case2869pegase")
    ap.add_argument("--set", default="scada", choices=("scada", "scada+pmuV"))
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--per-round", type=int, default=5)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.worker, args.case, args.set)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        base = os.path.join(tmp, "base")
        subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", base, args.base],
                       check=True, capture_output=True)
        try:
            trees = {f"base ({args.base})": base, "this tree": ROOT}
            procs = {k: subprocess.Popen(
                [sys.executable, os.path.abspath(__file__), "--worker", t, "--case", args.case,
                 "--set", args.set], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
                for k, t in trees.items()}
            for k, p in procs.items():
                print(f"{k}: {p.stdout.readline().strip()} (iterations, max|dV| truth)")
            got = {k: [] for k in procs}
            items = list(procs.items())
            for r in range(args.rounds):
                for k, p in (items if r % 2 == 0 else items[::-1]):
                    p.stdin.write(f"{args.per_round}\n")
                    p.stdin.flush()
                    got[k].append(float(p.stdout.readline()))
            for p in procs.values():
                p.stdin.close()
                p.wait()
        finally:
            subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", base],
                           capture_output=True)
    (kb, vb), (kn, vn) = ((k, statistics.median(v)) for k, v in got.items())
    print(f"{args.case} ({args.set}): {kb} {1e3 * vb:.2f} ms, {kn} {1e3 * vn:.2f} ms, "
          f"ratio {vn / vb:.3f} (medians of {args.rounds} rounds x {args.per_round})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
