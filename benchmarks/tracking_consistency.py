"""Where the tracker's covariance is dishonest on the paper's scenario (issue 25's NEES goal).

case30 with the streams of ``benchmarks/tracking.py`` (PMUs 1, 10, 12, 27, SCADA every 2 s,
wind from 2 s to 14 s, 16 s), seeds ``--first-seed`` .. ``--first-seed`` + ``--seeds`` - 1
(default 0 .. 7), the Tracker (dense form) with its own defaults (the random walk) and
``--options`` (the scenario's ``"tracking"`` estimator runs with
:data:`~pmuse_opt.tracking.CONSISTENCY_OPTIONS` on case30), driven with the run's monitor
alarms.  Printed per phase (0-2 s: before the first scan
interval ends; 2-4 s: the wind onset; 4-6; 6-14: steady; 14-16: after the wind): the share
of frames whose NEES (60 dof) is inside its 95 % chi-square band, below it (the covariance
too large) and above it (too small), the median NEES and the standard deviation of the
normalised PMU innovations (1 when their variance ``S`` is honest; below 1, ``S`` too large);
the share in band over all frames and the Kolmogorov–Smirnov p-value of the clean normalised
PMU innovations over the run (as ``benchmarks/tracking.py`` computes both; with the seeds'
p-values taken together: the binomial probability of the count passing, Fisher's combination
and a KS test of the p-values against uniform), the same without
each phase's frames (which phase makes the test fail), and the RMS error per bus
``sqrt(mean_b |V_b - V_b,true|^2)`` (mean over frames, then seeds); then, in the steady phase, NEES
split into the held coordinates of ``y = T x`` (zero injections, ``|V|^2`` set points, the
slack angle) and the others (the load rows), each with its own dof, from the filter's
covariance in ``y``; the load rows' NEES split once more, into the span of the loads' common
pattern ``c`` and the wind bus's ``p_inj`` row (where the scenario's truth moves: the share of
the true increments' variance in that span is printed) and the other directions (where it
does not move), each with its dof; and the median identified noise row ``d`` of the load rows
(p.u.^2/s) at 2, 6, 10, 14 and 16 s.

With ``--oracle`` it also asks whether a random walk *can* be consistent here: the same table
for a tracker told the true noise rows (``process_noise`` = the per-row variance per second
of the true specification increments ``s(x_k) - s(x_{k-1})`` over 6-14 s of that seed,
nothing identified), and the variance ratio of the scenario's two driving profiles (load
scale, wind), ``var(sum of L increments) / (L var(one increment))`` over 6-14 s: 1 at every
``L`` for a random walk, above 1 for a drift smoother than one (increments correlated in
time), below 1 for a mean-reverting one.

With ``--figure PATH`` it draws NEES over time on seed 0 (``--seeds 0``: the figure only) for the Tracker's defaults,
``transition="trend"``, the tracker told the true noise rows and the scenario's default
(:data:`~pmuse_opt.tracking.CONSISTENCY_OPTIONS`), against the 95 % band
(docs/figures/tracking_nees.png).

Run: ``python benchmarks/tracking_consistency.py [--seeds 8] [--first-seed 0] [--options '{"project_held":
false}'] [--oracle] [--figure docs/figures/tracking_nees.png]`` (``--options``: Tracker
keyword arguments as JSON).
"""

from __future__ import annotations

import argparse
import json
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from pmuse_opt.measurements import MeasurementSet  # noqa: E402
from pmuse_opt.scenarios import make_scenario, make_streams, run_estimators  # noqa: E402
from pmuse_opt.tracking import CONSISTENCY_OPTIONS, Tracker  # noqa: E402

PHASES = {"0-2 s": (0, 2), "2-4 s (onset)": (2, 4), "4-6 s": (4, 6), "6-14 s (steady)": (6, 14),
          "14-16 s (after)": (14, 16)}


STEADY = (6, 14)
LAGS = (2, 15, 60)   # frames: 1/15 s, 0.5 s, 2 s (the scan interval)


def variance_ratios(profile, t):
    """``var(sum of L increments) / (L var(one increment))`` over the steady phase."""
    inc = np.diff(profile)[(t[1:] >= STEADY[0]) & (t[1:] < STEADY[1])]
    return [np.var(np.convolve(inc, np.ones(L), "valid")) / (L * np.var(inc)) for L in LAGS]


def true_noise(sc, tr, truth):
    """Per-row variance per second of the true specification increments, steady phase."""
    s = np.array([tr._spec_model.evaluate(np.append(x, 1.0)) for x in truth])
    inc = np.diff(s, axis=0)[(sc.t[1:] >= STEADY[0]) & (sc.t[1:] < STEADY[1])]
    return np.maximum(np.var(inc, axis=0) * sc.rate, 1e-12)


def streams(seed):
    """The scenario of ``seed``: ``(scenario, streams, truth, alarms, layout, n_scada)``, the
    alarms those of the run's monitor (the linear-update estimator's run)."""
    sc = make_scenario("case30", t_end=16, seed=seed)
    st = make_streams(sc, seed=seed)
    truth = np.concatenate([sc.V.real, sc.V.imag], 1)
    alarms = [m.alarm for m in run_estimators(st, names=("linear-update",),
                                              method="curvilinear").monitor]
    return sc, st, truth, alarms, MeasurementSet.concat([st.scada, st.pmu]), len(st.scada)


def moving_basis(sc, tr, K):
    """Orthonormal bases, in the load rows ``K`` of ``y``, of the span of the loads' common
    pattern ``c`` and the wind bus's ``p_inj`` row (where the scenario's truth moves: every
    load follows one scale, the wind one bus) and of its complement."""
    c = np.zeros(tr.n)
    c[:tr.n_noise] = tr._c if tr._c is not None else 0.0
    wind = np.zeros(tr.n)
    bus = sc.params.get("wind_bus", 4)
    wind[np.flatnonzero((np.asarray(tr.spec.kind) == "p_inj")
                        & (np.asarray(tr.spec.bus) == bus))] = 1.0
    Q = np.linalg.qr(np.stack([c[K], wind[K]], 1))[0]
    U = np.linalg.svd(np.eye(K.size) - Q @ Q.T)[0]
    return Q, U[:, :K.size - Q.shape[1]]


def run(seed, options, oracle=False):
    sc, st, truth, alarms, lay, ns = streams(seed)
    tr = Tracker(sc.net, lay, form="dense", **options)
    if oracle:
        tr = Tracker(sc.net, lay, form="dense", **{**options,
                                                   "process_noise": true_noise(sc, tr, truth)})
    H = np.append(tr._held, tr.n - 1)
    K = np.setdiff1d(np.arange(tr.n), H)
    scans = set(int(f) for f in st.scada_frames)
    v = np.full(len(lay), np.nan)
    nees, split, dload, inno = np.empty(st.n_frames), [], {}, []
    rms = np.empty(st.n_frames)
    at = {int(round(t * sc.rate)) - 1: t for t in (2, 6, 10, 14, 16)}
    load = np.setdiff1d(np.arange(tr.n_noise), tr._held)
    Qm, Zs = moving_basis(sc, tr, K)
    moving = []
    for k in range(st.n_frames):
        v[:ns] = st.scada_values[st.last_scan(k)] if k in scans else np.nan
        v[ns:] = st.pmu_values[k]
        r = tr.step(float(sc.t[k]), v, alarm=bool(alarms[k]), truth=truth[k])
        nees[k] = r.nees
        rms[k] = np.sqrt(np.mean(np.abs(r.V - sc.V[k]) ** 2))
        if k:
            inno.append(r.normalized_innovation[ns:])
        if k in at:
            dload[at[k]] = float(np.median(tr.d[load]))
        if 6 <= sc.t[k] < 14:
            ey = tr.T @ (tr.x - truth[k])
            split.append([ey[I] @ np.linalg.solve(tr.Py[np.ix_(I, I)], ey[I]) for I in (H, K)])
            P = tr.Py[np.ix_(K, K)]
            moving.append([(B.T @ ey[K]) @ np.linalg.solve(B.T @ P @ B, B.T @ ey[K])
                           for B in (Qm, Zs)])
    # the share of the true steady-phase increments of the load rows inside that span
    s = np.array([tr._spec_model.evaluate(np.append(x, 1.0)) for x in truth])
    steady = (sc.t[1:] >= STEADY[0]) & (sc.t[1:] < STEADY[1])
    Kn = K[K < tr.n_noise]
    inc = np.diff(s, axis=0)[steady][:, Kn]
    Qn = moving_basis(sc, tr, Kn)[0]
    share = float(np.sum((inc @ Qn) ** 2) / np.sum(inc ** 2))
    inno = np.array(inno)
    ks = stats.kstest(np.ravel(inno), "norm").pvalue
    # per phase: the innovations' sd, and the KS p-value over the run without the phase
    ti = sc.t[1:]
    sd, ks_wo = {}, {}
    for p, (t0, t1) in PHASES.items():
        m = (ti >= t0) & (ti < t1)
        sd[p] = float(np.std(inno[m]))
        ks_wo[p] = stats.kstest(np.ravel(inno[~m]), "norm").pvalue
    return sc.t, nees, np.array(split), H.size, K.size, dload, sc, ks, \
        float(np.mean(rms)), sd, ks_wo, np.mean(moving, 0), share


def table(a, options, oracle):
    lo, hi = stats.chi2.ppf([0.025, 0.975], 60)
    rows = {p: [] for p in PHASES}
    held, load, dl, vr, every, ks, rms, ks_wo = [], [], [], [], [], [], [], []
    moving, share = [], []
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        t, nees, split, nh, nk, dload, sc, p, e, sd, kw, mv, sh = run(seed, options, oracle)
        moving.append(mv)
        share.append(sh)
        every.append(np.mean((nees > lo) & (nees < hi)))
        ks.append(p)
        rms.append(e)
        ks_wo.append(kw)
        vr.append([variance_ratios(sc.load_scale, t), variance_ratios(sc.wind_mw, t)])
        dl.append(dload)
        for p, (t0, t1) in PHASES.items():
            m = (t >= t0) & (t < t1)
            e = nees[m]
            rows[p].append([np.mean((e > lo) & (e < hi)), np.mean(e <= lo), np.mean(e >= hi),
                            np.median(e), sd[p]])
        held.append(np.median(split[:, 0]))
        load.append(np.median(split[:, 1]))
        print(f"seed {seed} done: in band {every[-1]:.3f}, KS p {ks[-1]:.2g}, median NEES "
              f"{np.median(nees):.1f}, RMS error {rms[-1]:.3e}", flush=True)
    what = "told the true noise rows (oracle)" if oracle else "the default tracker"
    print(f"\n{a.seeds} seeds, options {options}; NEES of {what}, 60 dof, 95 % band "
          f"[{lo:.1f}, {hi:.1f}]\n")
    print("| phase | in band | below (covariance too large) | above (too small) | median NEES "
          "| sd of the PMU innovations |")
    print("|---|---|---|---|---|---|")
    for p, r in rows.items():
        r = np.mean(r, 0)
        print(f"| {p} | {r[0]:.2f} | {r[1]:.2f} | {r[2]:.2f} | {r[3]:.1f} | {r[4]:.3f} |")
    print(f"\nall frames: in band {np.mean(every):.3f} (seeds {np.min(every):.2f} - "
          f"{np.max(every):.2f}); KS of the clean normalised PMU innovations over the run: "
          f"median p {np.median(ks):.2g}, p > 0.05 in {np.sum(np.array(ks) > 0.05)} of "
          f"{len(ks)} seeds")
    if len(ks) > 1:
        # an honest filter passes a 5 % test in 95 % of the seeds on average: the count alone
        # says little; the seeds' p-values are uniform on (0, 1) when the innovations are
        n_pass = int(np.sum(np.array(ks) > 0.05))
        print(f"  the seeds' KS p-values together: {n_pass} or fewer passing has probability "
              f"{stats.binom.cdf(n_pass, len(ks), 0.95):.2f} for standard normal innovations; "
              f"Fisher's combination p = {stats.combine_pvalues(ks, method='fisher').pvalue:.3g}, "
              f"KS of the p-values against uniform p = {stats.kstest(ks, 'uniform').pvalue:.3g}")
    print("KS over the run without one phase's frames: " + "; ".join(
        f"{p}: median p {np.median([k[p] for k in ks_wo]):.2g}, > 0.05 in "
        f"{sum(k[p] > 0.05 for k in ks_wo)}" for p in PHASES))
    print(f"RMS error per bus (mean over frames, then seeds): {np.mean(rms):.3e}")
    print(f"\nsteady phase, NEES split in y (median over frames, mean over seeds): held rows "
          f"{np.mean(held):.1f} ({nh} dof, chi-square median {stats.chi2.median(nh):.1f}); "
          f"load rows {np.mean(load):.1f} ({nk} dof, chi-square median "
          f"{stats.chi2.median(nk):.1f})")
    mv = np.mean(moving, 0)
    print(f"load rows split (steady phase, mean over frames and seeds): in the span of the "
          f"loads' common pattern and the wind row, where the truth moves ({np.mean(share):.4f} "
          f"of the true increments' variance), {mv[0]:.2f} of 2 dof; in the other directions "
          f"{mv[1]:.2f} of {nk - 2} dof (below: the covariance too large there)")
    print(("median d of the load rows (p.u.^2/s, mean over seeds): " if oracle else
           "median identified d of the load rows (p.u.^2/s, mean over seeds): ") + ", ".join(
        f"{t} s {np.mean([d[t] for d in dl]):.1e}" for t in dl[0]))
    if oracle:
        vr = np.mean(vr, 0)
        print("\nvariance ratio of the true profiles, 6-14 s (1 for a random walk; mean over "
              "seeds)\n")
        print("| profile | " + " | ".join(f"L = {L} frames ({L / 30:.2g} s)" for L in LAGS)
              + " |")
        print("|---|" + "---|" * len(LAGS))
        for name, r in zip(("load scale", "wind"), vr):
            print(f"| {name} | " + " | ".join(f"{x:.2f}" for x in r) + " |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=0,
                    help="seeds --first-seed .. --first-seed + --seeds - 1")
    ap.add_argument("--options", default="{}", help="Tracker keyword arguments (JSON)")
    ap.add_argument("--oracle", action="store_true",
                    help="also the tracker told the true noise rows, and the profiles' "
                         "variance ratios")
    ap.add_argument("--figure", default=None, help="PNG of NEES over time on seed 0")
    a = ap.parse_args()
    options = json.loads(a.options)
    if a.seeds > 0:
        table(a, options, False)
        if a.oracle:
            table(a, options, True)
    if a.figure:
        figure(a.figure, options)


def figure(path, options):
    """NEES over time on seed 0: the Tracker's defaults, the trend, the tracker told the true
    noise, the scenario's default."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    lo, hi = stats.chi2.ppf([0.025, 0.975], 60)
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.axhspan(lo, hi, color="0.85", label="95 % band (60 dof)")
    for label, opts, oracle in (("random walk, noise identified (the Tracker's defaults)", options, False),
                                ('local linear trend (transition="trend")',
                                 {**options, "transition": "trend"}, False),
                                ("random walk told the true noise rows", options, True),
                                ("the scenario's default (CONSISTENCY_OPTIONS)",
                                 dict(CONSISTENCY_OPTIONS), False)):
        t, nees = run(0, opts, oracle)[:2]
        ax.plot(t, nees, lw=0.9, label=label)
    for t0 in (2, 14):
        ax.axvline(t0, color="k", lw=0.6, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("t (s); wind on at 2 s, off at 14 s; SCADA every 2 s")
    ax.set_ylabel("NEES")
    ax.set_title("case30, the paper's scenario, seed 0: is the filter's covariance honest?")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"figure: {path}")


if __name__ == "__main__":
    main()
