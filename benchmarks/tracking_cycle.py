"""The tracker's NEES over the SCADA scan cycle on the paper's scenario (issue 25).

case30 with the streams of ``benchmarks/tracking.py`` (PMUs 1, 10, 12, 27 at 30 Hz, SCADA
every 2 s = every 60 frames, wind from 2 s to 14 s, 16 s), seeds ``--first-seed`` ..
``--first-seed`` + ``--seeds`` - 1 (default 0 .. 7), the tracker (dense form) with the
``--options`` given, driven with the run's monitor alarms as
``benchmarks/tracking_consistency.py`` drives it.  Each frame ``k`` is binned by its
position in the scan cycle, ``p = k - k_scan`` frames since the last scan (0 the scan's own
frame, 59 the frame before the next one).  Per bin (all frames, then the steady phase
6-14 s only) it prints the share of frames whose NEES (60 dof) is inside its 95 %
chi-square band, below it (the covariance too large) and above it (too small), with the
range of the per-seed shares in band, the median NEES, the standard deviation of the
normalised PMU innovations (1 when their variance ``S`` is honest) and NEES split into
three groups of the coordinates ``y = T x`` of the filter (marginal NEES of each group,
``e_G^T P_GG^{-1} e_G`` with ``e = T (x - x_true)``, chi-square with ``|G|`` dof for an
honest filter; printed as the median over frames divided by the chi-square median, 1 when
honest, below 1 the group's covariance too large):

* **held**: the held rows (zero injections, ``|V|^2`` set points) and the slack angle;
* **PMU-seen**: the other rows whose variance the PMU frames of one scan interval at least
  halve, and
* **scan-only**: the rest (rows only the scans resolve).

The partition is fixed per seed and independent of ``--options``: at the tracker's first
linearization (flat start) the covariance of the noise rows is propagated by the random
walk with the load-shaped initial rows ``q_ref L_i^2 / mean(L^2)`` (``q_ref`` = 1e-6, the
closest variant's ``q_init``) from its 2 s growth ``P = 2 s diag(d)`` through the Kalman
updates of 60 PMU frames (PMU rows only, no values needed); a row is PMU-seen when its
variance after them is below half its open-loop ``4 s diag(d)``.  Then the summary of the
run as ``tracking_consistency.py`` prints it: the share in band over all frames (with the
seeds' range), per phase, the Kolmogorov-Smirnov p-value of the clean normalised PMU
innovations over each run (median, and the seeds with p > 0.05) and the RMS error per bus;
and the swing over the cycle per seed: the mean NEES of the frames 0-14 after a scan minus
that of the frames 30-59 after it, in the steady phase without its last half second (the
wind's ramp-down at 13.7-14 s falls on the frames before the 14 s scan).

Run: ``python benchmarks/tracking_cycle.py [--seeds 8] [--first-seed 0]
[--options '{"transition": "trend"}']`` (``--options``: Tracker keyword arguments as JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from pmuse_opt.tracking import Tracker  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tracking_consistency import streams  # noqa: E402  (the same streams and alarms)

PHASES = {"0-2 s": (0, 2), "2-4 s (onset)": (2, 4), "4-6 s": (4, 6), "6-14 s (steady)": (6, 14),
          "14-16 s (after)": (14, 16)}
STEADY = (6, 14)
BINS = ((0, 0), (1, 4), (5, 14), (15, 29), (30, 44), (45, 59))  # frames since the last scan
GROUPS = ("held", "PMU-seen", "scan-only")
Q_REF = 1e-6        # the load-shaped rows of the partition (the closest variant's q_init)
SEEN = 0.5          # PMU-seen: the PMU frames of one interval at least halve the variance
EARLY, LATE = 14, 30   # the swing's early (0..EARLY) and late (LATE..59) frames of a cycle


def partition(net, lay, period):
    """The coordinates of ``y`` in the three groups (module docstring): index arrays."""
    tr = Tracker(net, lay, form="dense", noise_prior="load", q_init=Q_REF)
    held = np.append(tr._held, tr.n - 1)
    pmu = np.flatnonzero(np.asarray(lay.source == "pmu"))
    G = tr._to_y(tr._L[pmu])
    R = tr.sigma2[pmu]
    dt = 1.0 / 30.0
    q = np.zeros(tr.n)
    q[:tr.n_noise] = tr.d
    P = np.diag(period * dt * q)
    for _ in range(period):
        P += np.diag(dt * q)
        GP = G @ P
        S = GP @ G.T + np.diag(R)
        P -= GP.T @ np.linalg.solve(S, GP)
        P = 0.5 * (P + P.T)
    free = np.setdiff1d(np.arange(tr.n), held)
    ratio = np.diag(P)[free] / (2 * period * dt * q[free])
    return held, free[ratio < SEEN], free[ratio >= SEEN]


def run(seed, options):
    """One seed: per frame its position in the cycle, time, NEES and the groups' NEES."""
    sc, st, truth, alarms, lay, ns = streams(seed)
    frames = np.asarray(st.scada_frames)
    groups = partition(sc.net, lay, int(np.min(np.diff(frames))))
    tr = Tracker(sc.net, lay, form="dense", **options)
    scans = set(int(f) for f in frames)
    v = np.full(len(lay), np.nan)
    nf = st.n_frames
    nees, gn, rms = np.empty(nf), np.empty((nf, len(GROUPS))), np.empty(nf)
    pos = np.empty(nf, dtype=int)
    inno = np.full((nf, len(st.pmu)), np.nan)
    for k in range(nf):
        last = st.last_scan(k)
        pos[k] = k - int(frames[last]) if last >= 0 else -1
        v[:ns] = st.scada_values[last] if k in scans else np.nan
        v[ns:] = st.pmu_values[k]
        r = tr.step(float(sc.t[k]), v, alarm=bool(alarms[k]), truth=truth[k])
        nees[k] = r.nees
        rms[k] = np.sqrt(np.mean(np.abs(r.V - sc.V[k]) ** 2))
        if k:
            inno[k] = r.normalized_innovation[ns:]
        ey = tr.T @ (tr.x - truth[k])
        Py = tr.Py
        gn[k] = [ey[I] @ np.linalg.solve(Py[np.ix_(I, I)], ey[I]) for I in groups]
    return dict(t=sc.t, pos=pos, nees=nees, groups=gn, rms=rms, inno=inno,
                sizes=[I.size for I in groups])


def cycle_table(runs, lo, hi, window, sizes):
    """The per-bin table (markdown) over the frames of ``window`` (t0, t1) or all."""
    med = [stats.chi2.median(s) for s in sizes]
    print("| frames since the scan | frames | in band (seeds' range) | below | above | "
          "median NEES | sd of the PMU innovations | " +
          " | ".join(f"{g} ({s} dof)" for g, s in zip(GROUPS, sizes)) + " |")
    print("|---|---|---|---|---|---|---|" + "---|" * len(GROUPS))
    for b0, b1 in BINS:
        e, g, inn, per_seed = [], [], [], []
        for r in runs:
            m = (r["pos"] >= b0) & (r["pos"] <= b1)
            if window is not None:
                m &= (r["t"] >= window[0]) & (r["t"] < window[1])
            e.append(r["nees"][m])
            g.append(r["groups"][m])
            inn.append(r["inno"][m & ~np.isnan(r["inno"][:, 0])])
            per_seed.append(np.mean((r["nees"][m] > lo) & (r["nees"][m] < hi)))
        e, g, inn = np.concatenate(e), np.concatenate(g), np.concatenate(inn)
        label = f"{b0}" if b0 == b1 else f"{b0}-{b1}"
        sd = f"{np.std(inn):.3f}" if inn.size else "-"
        print(f"| {label} | {e.size} | {np.mean((e > lo) & (e < hi)):.2f} "
              f"({np.min(per_seed):.2f}-{np.max(per_seed):.2f}) | {np.mean(e <= lo):.2f} | "
              f"{np.mean(e >= hi):.2f} | {np.median(e):.1f} | {sd} | " +
              " | ".join(f"{np.median(g[:, j]) / med[j]:.2f}" for j in range(len(GROUPS)))
              + " |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=0,
                    help="seeds --first-seed .. --first-seed + --seeds - 1")
    ap.add_argument("--options", default="{}", help="Tracker keyword arguments (JSON)")
    a = ap.parse_args()
    try:
        options = json.loads(a.options)
    except json.JSONDecodeError as e:
        ap.error(f"--options must be JSON ({e}); got {a.options!r}")
    if not isinstance(options, dict):
        ap.error(f"--options must be a JSON object of Tracker keyword arguments; got "
                 f"{a.options!r}")
    if a.seeds < 1:
        ap.error(f"--seeds must be at least 1; got {a.seeds}")
    lo, hi = stats.chi2.ppf([0.025, 0.975], 60)
    runs = []
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        runs.append(run(seed, options))
        r = runs[-1]
        print(f"seed {seed} done: in band {np.mean((r['nees'] > lo) & (r['nees'] < hi)):.3f}, "
              f"median NEES {np.median(r['nees']):.1f}, groups (held, PMU-seen, scan-only) "
              f"{r['sizes']}", flush=True)
    sizes = runs[0]["sizes"]
    if any(r["sizes"] != sizes for r in runs):
        print("(the partition's sizes differ between seeds; the columns' dof are seed "
              f"{a.first_seed}'s)")
    print(f"\n{a.seeds} seeds from {a.first_seed}, options {options}; NEES 60 dof, 95 % band "
          f"[{lo:.1f}, {hi:.1f}]; groups: median marginal NEES / chi-square median\n")
    print("All frames:\n")
    cycle_table(runs, lo, hi, None, sizes)
    print(f"\nSteady phase {STEADY[0]}-{STEADY[1]} s:\n")
    cycle_table(runs, lo, hi, STEADY, sizes)
    # the swing per seed: mean NEES early in the cycle minus late, steady phase without its
    # last half second (the wind's ramp-down, 13.7-14 s, falls on the frames before a scan)
    swing = []
    for r in runs:
        m = (r["t"] >= STEADY[0]) & (r["t"] < STEADY[1] - 0.5)
        swing.append(np.mean(r["nees"][m & (r["pos"] <= EARLY)])
                     - np.mean(r["nees"][m & (r["pos"] >= LATE)]))
    print(f"\nswing, steady {STEADY[0]}-{STEADY[1] - 0.5:g} s: mean NEES {EARLY + 1} frames "
          f"after a scan (0-{EARLY}) minus {LATE}-59 frames after it, per seed: " +
          ", ".join(f"{x:+.1f}" for x in swing) + f"; mean {np.mean(swing):+.1f}, positive in "
          f"{sum(x > 0 for x in swing)} of {len(swing)} seeds")
    every = [np.mean((r["nees"] > lo) & (r["nees"] < hi)) for r in runs]
    ks = [stats.kstest(r["inno"][1:].ravel(), "norm").pvalue for r in runs]
    phase = []
    for t0, t1 in PHASES.values():
        e = np.concatenate([r["nees"][(r["t"] >= t0) & (r["t"] < t1)] for r in runs])
        phase.append(np.mean((e > lo) & (e < hi)))
    print(f"\nall frames: in band {np.mean(every):.3f} (seeds {np.min(every):.2f} - "
          f"{np.max(every):.2f}); per phase " +
          ", ".join(f"{p} {s:.2f}" for p, s in zip(PHASES, phase)))
    print(f"KS of the normalised PMU innovations over the run: median p {np.median(ks):.2g}, "
          f"p > 0.05 in {sum(p > 0.05 for p in ks)} of {len(ks)} seeds; RMS error per bus "
          f"(mean over frames, then seeds) {np.mean([np.mean(r['rms']) for r in runs]):.3e}")


if __name__ == "__main__":
    main()
