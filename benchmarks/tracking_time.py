"""The tracker's time per frame between scans on IEEE 30, variants alternated in one run.

This shared machine's speed varies between runs by up to 1.8x (the same commit timed 0.19 to
0.35 ms a frame by ``benchmarks/tracking.py`` within an hour), so a single run's figure says
little.  This script drives each variant through ``benchmarks/tracking.py``'s ``drive`` (the
scenario protocol, the run's monitor alarms, no truth: no NEES) over the same frames, the
variants taking turns within every round (the order rotating from round to round), and
prints per variant the median over rounds of each round's median time per frame between
scans, its range, x real time at 30 Hz and the ratio to the first row (the Tracker's
defaults, the random walk; the scenario's default is the last trend row).

Run: ``python benchmarks/tracking_time.py [--rounds 6] [--seeds 2]`` (a round drives every
variant on one seed: seed ``round % seeds``; the scenario is built before the timing).
"""

from __future__ import annotations

import argparse
import os
import sys

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tracking import CLOSEST, FOUR, LOAD_PRIOR, TREND_PRIORS, TREND_SCALE, drive  # noqa: E402
from tracking import VARIANTS as BENCH  # noqa: E402  (benchmarks/tracking.py)

from pmuse_opt.scenarios import make_scenario, make_streams, run_estimators  # noqa: E402

VARIANTS = {"random walk (the Tracker's defaults)": {},
            "trend": {"transition": "trend"},
            "trend, q_init 1e-5, adapt_rate 0.05, relinearize_settle":
                BENCH["tracking (trend, q_init 1e-5, adapt_rate 0.05, relinearize_settle)"],
            "trend, q_init 1e-6, adapt_rate 0.05, relinearize_settle, slope_horizon 2":
                {**TREND_PRIORS, "relinearize_settle": True},
            "the same, linearization_tol 1":
                {**TREND_PRIORS, "relinearize_settle": True, "linearization_tol": 1.0},
            "the same, linearization_tol 1, scan_matching scale":
                {**TREND_SCALE, "relinearize_settle": True},
            "the same without relinearize_settle": TREND_SCALE,
            "the same, noise_prior load": LOAD_PRIOR,
            "the same, noise_split prior": CLOSEST,
            "the same, common_mode load (the scenario's default)": None,
            "information form": {"form": "information"}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--seeds", type=int, default=2)
    a = ap.parse_args()
    if a.rounds < 1 or a.seeds < 1:
        ap.error("--rounds and --seeds must be at least 1")
    streams = []
    for seed in range(a.seeds):
        st = make_streams(make_scenario("case30", t_end=16.0, seed=seed), seed=seed)
        run = run_estimators(st, names=FOUR, method="curvilinear")
        streams.append((st, np.array([m.alarm for m in run.monitor])))
    names = list(VARIANTS)
    for n in names:  # warm-up: numba kernels compiled or loaded from the cache
        drive(*streams[0], VARIANTS[n])
    med = {n: [] for n in names}
    for r in range(a.rounds):
        st, alarms = streams[r % a.seeds]
        for n in names[r % len(names):] + names[:r % len(names)]:
            med[n].append(1e3 * np.median(drive(st, alarms, VARIANTS[n])[1]))
    base = np.median(med[names[0]])
    print(f"IEEE 30, paper scenario, 16 s, {a.rounds} rounds alternating over seeds "
          f"0..{a.seeds - 1}; ms per frame between scans (median of the rounds' medians)\n")
    print("| variant | ms a frame | range over rounds | x real time at 30 Hz | to the random walk |")
    print("|---|---|---|---|---|")
    for n in names:
        m = np.median(med[n])
        print(f"| {n} | {m:.3f} | {min(med[n]):.3f}-{max(med[n]):.3f} | {1000 / 30 / m:.0f} | "
              f"{m / base:.2f}x |")


if __name__ == "__main__":
    main()
