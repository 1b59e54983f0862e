"""The tracking estimator (issue 25) on the paper's scenario against the four estimators.

case30, PMUs at 1, 10, 12, 27 (sigma 0.002), SCADA every 2 s (sigma 0.01), wind event from
2 s, ``--seconds`` long (default 16 s), seeds 0 .. ``--seeds`` - 1 (default 20): the
scenario seed and the noise seed are both the seed.  The four estimators run through
:func:`run_estimators` with the curvilinear method; the tracker
(:class:`pmuse_opt.scenarios.estimators.tracking.Tracking`) is driven frame by frame with
the run's monitor alarms: the scenario's default (``Tracking.options`` None: the local
linear trend of :data:`pmuse_opt.tracking.CONSISTENCY_OPTIONS` on case30), the Tracker's own
defaults (random walk of the bus injections, process noise identified on line), the random
walk of the voltages with a fixed ``q = 1e-3`` (the
previous design), Holt's trend (``beta`` 0.1), the information form, without the held-row
projection, the previous default's held rows, faster noise identification
(``adapt_rate`` 0.05 and 0.1), the local linear trend (``transition="trend"``) and the trend
with ``q_init`` 1e-5, ``adapt_rate`` 0.05 and ``relinearize_settle``, then the options of
the scenario's default added one by one (``noise_split`` is the last before ``common_mode``,
which the default adds).

Printed: per-bus RMS error ``sqrt(mean_b |V_b - V_b^true|^2)`` per phase (wind event
2-4 s, steady 6-14 s, all frames; mean over seeds, and the range); the snapshot CRLB (RMS
per bus of ``crlb`` at the frame's true state, with the last scan and the frame's PMU
values, every 10th frame) and the tracker's error against it; the fraction of frames
whose NEES (``TrackStep.nees``, the filter's full covariance) lies in the 95 % chi-square
band (every variant); KS tests of the normalised PMU innovations (whole run, every variant;
and the steady phase);
bad-data detection of a 20-sigma error on one PMU value in one frame of each seed (steady
phase), false flags on clean data, and whether the wind onset (2-2.5 s) was flagged; the
tracker's time per frame between scans (median, and x real time at 30 Hz; from the
bad-data runs, which pass no truth) and every variant's (with the truth passed) -- one run's
times move with the machine's speed, ``benchmarks/tracking_time.py`` alternates the variants; then larger cases (``--large``, default case57,
case118, case300 and case2869pegase; ``--large-seconds``, default 4 s): the information
form (and the dense form where it is allowed; and the scenario's default where it is not
the Tracker's defaults, up to 100 buses) against the proposed and linear-update
estimators: error, time per frame between scans, NEES, frames with a flag
(``--large-options``: Tracker keyword arguments as JSON for those trackers; with
``transition="trend"`` the dense form only, so no tracker row where it is not allowed).

``--main VARIANT`` (a variant's name as printed) makes that variant the one of the CRLB
ratio, the consistency lines, the bad-data trials and the time without truth.

Run: ``python benchmarks/tracking.py [--seeds 20] [--seconds 16] [--main VARIANT] [--large case300 ...]
[--large-seconds 4] [--large-options '{"adapt_rate": 0.1}']`` (``--seeds 0`` runs the
larger cases only, ``--large`` with no case the case30 part only)
"""

from __future__ import annotations

import argparse
import json
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from pmuse_opt.build import build_model  # noqa: E402
from pmuse_opt.crlb import crlb  # noqa: E402
from pmuse_opt.measurements import MeasurementSet  # noqa: E402
from pmuse_opt.scenarios import make_scenario, make_streams, run_estimators  # noqa: E402
from pmuse_opt.scenarios.estimators import Frame, StreamSetup  # noqa: E402
from pmuse_opt.scenarios.estimators.tracking import Tracking, default_options  # noqa: E402
from pmuse_opt.tracking import CONSISTENCY_OPTIONS  # noqa: E402

FOUR = ("intuitive", "linear-update", "hybrid", "proposed")
#: the trend with the priors of the consistency goal, then its options added one by one
TREND_PRIORS = {"transition": "trend", "q_init": 1e-6, "adapt_rate": 0.05, "slope_horizon": 2.0}
TREND_SCALE = {**TREND_PRIORS, "linearization_tol": 1.0, "scan_matching": "scale"}
LOAD_PRIOR = {**TREND_SCALE, "noise_prior": "load"}
CLOSEST = {**LOAD_PRIOR, "noise_split": "prior"}
# the chain of options ends at the scenario's default
assert {**CLOSEST, "common_mode": "load"} == dict(CONSISTENCY_OPTIONS)
VARIANTS = {"tracking (the scenario's default: CONSISTENCY_OPTIONS)": None,
            "tracking (random walk: the Tracker's defaults, injections, on-line q)": {},
            "tracking (voltages, q=1e-3)": {"space": "voltage", "process_noise": 1e-3},
            "tracking (injections, Holt, beta 0.1)": {"transition": "holt"},
            "tracking (injections, information form)": {"form": "information"},
            "tracking (injections, no held-row projection)": {"project_held": False},
            "tracking (previous default: no projection, held_ratio 1e-6)":
                {"project_held": False, "held_ratio": 1e-6},
            "tracking (adapt_rate 0.05)": {"adapt_rate": 0.05},
            "tracking (adapt_rate 0.1)": {"adapt_rate": 0.1},
            "tracking (local linear trend)": {"transition": "trend"},
            "tracking (trend, q_init 1e-5, adapt_rate 0.05, relinearize_settle)":
                {"transition": "trend", "q_init": 1e-5, "adapt_rate": 0.05,
                 "relinearize_settle": True},
            "tracking (trend, q_init 1e-6, adapt_rate 0.05, relinearize_settle, slope_horizon 2)":
                {**TREND_PRIORS, "relinearize_settle": True},
            "tracking (trend, q_init 1e-6, adapt_rate 0.05, slope_horizon 2, "
            "linearization_tol 1, scan_matching scale)": TREND_SCALE,
            "tracking (the same, noise_prior load)": LOAD_PRIOR,
            "tracking (the same, noise_split prior)": CLOSEST}


def drive(st, alarms, options, inject=None, truth=None):
    """Run Tracking over st; inject = (frame, column, error) adds a gross PMU error."""
    net = st.scenario.net
    setup = StreamSetup(streams=st, model=build_model(net, MeasurementSet.concat(
        [st.scada, st.pmu])), w_scada=1 / st.scada.sigma, w_pmu=1 / st.pmu.sigma,
        method="curvilinear")
    Tracking.options = options
    try:
        est = Tracking(setup)
    finally:
        Tracking.options = None
    scans = set(int(f) for f in st.scada_frames)
    states, secs = np.empty((st.n_frames, 2 * net.n_bus)), []
    for k in range(st.n_frames):
        pm = st.pmu_values[k].copy()
        if inject is not None and inject[0] == k:
            pm[inject[1]] += inject[2]
        fr = Frame(index=k, scan=st.last_scan(k), pmu_values=pm)
        object.__setattr__(fr, "alarm", bool(alarms[k]))
        est.truth = None if truth is None else truth[k]
        t0 = time.perf_counter()
        out = est.scan(fr, None) if k in scans else est.frame(fr)
        if k not in scans:
            secs.append(time.perf_counter() - t0)
        states[k] = out.state
    return states, np.array(secs), est.steps


def rms_bus(states, truth):
    return np.sqrt(np.mean((states - truth) ** 2, 1) * 2)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=16.0)
    ap.add_argument("--large", nargs="*", default=["case57", "case118", "case300",
                                                   "case2869pegase"],
                    help="larger cases for the information form (PMUs at 10 %% of the buses)")
    ap.add_argument("--large-seconds", type=float, default=4.0)
    ap.add_argument("--large-options", default="{}",
                    help="Tracker keyword arguments (JSON) for the larger cases' trackers")
    ap.add_argument("--main", default=None, choices=list(VARIANTS), metavar="VARIANT",
                    help="the variant whose CRLB ratio, consistency, bad-data trials and time "
                    "without truth are printed (default: the first, the scenario's default)")
    a = ap.parse_args()
    if a.seeds > 0 and a.seconds < 7:
        ap.error(f"--seconds must be at least 7 for the case30 part (its bad-data trial is a "
                 f"frame of the steady phase, from 6 s); got {a.seconds:g}")
    if a.seeds > 0:
        case30(a)
    options = json.loads(a.large_options)
    for case in a.large:
        large(case, a.large_seconds, options)


def large(case, seconds, options):
    """The tracker on a larger network (scenario_frame.py's streams: PMUs at a random 10 %
    of the buses, seed 0, wind at the 4th bus): the information form (and the dense one
    where it is allowed), against the proposed and linear-update estimators.  Every tracker
    runs through the scenario's estimator, which lists the wind bus in ``injection_buses``
    where the case has no injection there (bus 4 of case57)."""
    from pmuse_opt.network import load_case
    from pmuse_opt.tracking import DENSE_MAX_N
    net = load_case(case)
    rng = np.random.default_rng(0)
    pmu = sorted(rng.choice(net.bus_ids, size=max(net.n_bus // 10, 4), replace=False).tolist())
    sc = make_scenario(net, t_start=0.0, t_end=seconds, wind_bus=int(net.bus_ids[3]), seed=0)
    st = make_streams(sc, pmu=pmu, seed=1)
    truth = np.concatenate([sc.V.real, sc.V.imag], 1)
    run = run_estimators(st, names=("linear-update", "proposed"), method="curvilinear",
                         monitor_bus=int(pmu[0]))
    alarms = np.array([m.alarm for m in run.monitor])
    between = np.setdiff1d(np.arange(st.n_frames), st.scada_frames)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * net.n_bus)
    print(f"\n{case}: {net.n_bus} buses, {st.n_frames} frames ({seconds:g} s), PMUs at "
          f"{len(pmu)} buses ({len(st.pmu)} rows), SCADA {len(st.scada)} rows every "
          f"{st.scada_frames[1] - st.scada_frames[0] if st.scada_frames.size > 1 else '-'} "
          "frames\n")
    print("| estimator | RMS error per bus (all frames) | second half | median ms between "
          "scans | x real time (30 Hz) | NEES in 95 % band | frames with a flag |")
    print("|---|---|---|---|---|---|---|")
    for n in ("linear-update", "proposed"):
        e = rms_bus(run.states[n][:, :2 * net.n_bus], truth)
        ms_ = 1e3 * np.median(run.seconds[n][between])
        print(f"| {n} | {np.mean(e):.2e} | {np.mean(e[e.size // 2:]):.2e} | {ms_:.2f} | "
              f"{1000 / 30 / ms_:.1f} | - | - |")
    forms = ("dense", "information") if 2 * net.n_bus <= DENSE_MAX_N else ("information",)
    if options.get("transition") == "trend":    # dense only
        forms = tuple(f for f in forms if f == "dense")
    rows = [(f"tracking, form={form}", {**options, "form": form}) for form in forms]
    if not options and default_options(net):     # the scenario's default differs here
        rows.append(("tracking, the scenario's default (CONSISTENCY_OPTIONS)", None))
    for label, opts in rows:
        states, secs_, steps = drive(st, alarms, opts, truth=truth)
        e = rms_bus(states, truth)
        ne = np.array([s.nees for s in steps])
        print(f"| {label} | {np.mean(e):.2e} | {np.mean(e[e.size // 2:]):.2e} | "
              f"{1e3 * np.median(secs_):.2f} | {(1 / 30) / np.median(secs_):.1f} | "
              f"{np.mean((ne > lo) & (ne < hi)):.2f} | "
              f"{np.mean([s.flagged.any() for s in steps]):.2f} |")
    print("(tracking timed with the truth passed, i.e. including its NEES)")


def case30(a):
    phases = {"wind event (2-4 s)": (2, 4), "steady (6-14 s)": (6, 14),
              "all frames": (-1, 1e9)}
    names = FOUR + tuple(VARIANTS)
    main_name = a.main if a.main is not None else next(iter(VARIANTS))
    err = {n: {p: [] for p in phases} for n in names}
    bound = {p: [] for p in phases}
    below = {p: [] for p in phases}
    nees_in, nees_med, ks_all, ks_steady, det, false_fl, frames_fl, onset_fl = ([] for _ in
                                                                               range(8))
    secs, sudden_t = [], []
    nees_var, ks_var, secs_var = {}, {}, {}
    for seed in range(a.seeds):
        sc = make_scenario("case30", t_end=a.seconds, seed=seed)
        st = make_streams(sc, seed=seed)
        t = sc.t
        truth = np.concatenate([sc.V.real, sc.V.imag], 1)
        run = run_estimators(st, names=FOUR, method="curvilinear")
        alarms = np.array([m.alarm for m in run.monitor])
        res = {n: run.states[n] for n in FOUR}
        steps = {}
        for n, opts in VARIANTS.items():
            res[n], s, steps[n] = drive(st, alarms, opts, truth=truth)
            secs_var.setdefault(n, []).append(np.median(s))
        # snapshot CRLB every 10th frame: last scan + the frame's PMU values, at the truth
        ms = MeasurementSet.concat([st.scada, st.pmu])
        kb = np.arange(0, st.n_frames, 10)
        cb = np.array([np.sqrt(2 * np.sum(crlb(sc.net, ms, sc.V[k]).covariance.diagonal())
                                / (2 * sc.net.n_bus)) for k in kb])
        e_main = rms_bus(res[main_name], truth)
        for p, (lo, hi) in phases.items():
            m = (t >= lo) & (t < hi)
            for n in names:
                err[n][p].append(np.mean(rms_bus(res[n], truth)[m]))
            mb = (t[kb] >= lo) & (t[kb] < hi)
            bound[p].append(np.mean(cb[mb]))
            below[p].append(np.mean(e_main[kb][mb] < cb[mb]))
        # consistency of the default tracker (and the NEES band of every variant)
        s1 = steps[main_name]
        lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * sc.net.n_bus)
        for n in VARIANTS:
            nv = np.array([s.nees for s in steps[n]])
            nees_var.setdefault(n, []).append(np.mean((nv > lo) & (nv < hi)))
            nv_in = np.array([s.normalized_innovation[len(st.scada):] for s in steps[n][1:]])
            ks_var.setdefault(n, []).append(stats.kstest(nv_in.ravel(), "norm").pvalue)
        ne = np.array([s.nees for s in s1])
        nees_in.append(np.mean((ne > lo) & (ne < hi)))
        nees_med.append(np.median(ne))
        ns = len(st.scada)
        nin = np.array([s.normalized_innovation[ns:] for s in s1[1:]])
        ks_all.append(stats.kstest(nin.ravel(), "norm").pvalue)
        steady = (t[1:] >= 6) & (t[1:] < 14)
        ks_steady.append(stats.kstest(nin[steady].ravel(), "norm").pvalue)
        fl = np.array([s.flagged.sum() for s in s1])
        false_fl.append(fl.mean())
        frames_fl.append(np.mean(fl > 0))
        onset_fl.append(bool(np.any(fl[(t >= 2) & (t < 2.5)])))
        sudden_t.append([float(x) for x in t[[s.sudden_change for s in s1]]])
        # gross error: 20 sigma on one PMU value in one steady frame
        rng = np.random.default_rng(1000 + seed)
        k = int(rng.integers(int(6 * sc.rate), min(int(14 * sc.rate), st.n_frames - 2)))
        if k in set(int(f) for f in st.scada_frames):
            k += 1
        col = int(rng.integers(len(st.pmu)))
        _, s, s3 = drive(st, alarms, VARIANTS[main_name],
                         inject=(k, col, 20 * st.pmu.sigma[col]))
        det.append(bool(s3[k].flagged[ns + col]))
        secs.append(np.median(s))   # timed without a truth (no NEES to compute)
        print(f"seed {seed} done", flush=True)
    print(f"\n{a.seeds} seeds, {a.seconds:.0f} s each; per-bus RMS error (p.u.), mean over "
          "seeds [min - max]\n")
    print("| estimator | " + " | ".join(phases) + " |")
    print("|---|" + "---|" * len(phases))
    for n in names:
        print(f"| {n} | " + " | ".join(
            f"{np.mean(err[n][p]):.5f} [{np.min(err[n][p]):.5f}-{np.max(err[n][p]):.5f}]"
            for p in phases) + " |")
    print("| snapshot CRLB (last scan + frame PMU, at truth) | "
          + " | ".join(f"{np.mean(bound[p]):.5f}" for p in phases) + " |")
    best = {p: min(np.mean(err[n][p]) for n in FOUR) for p in phases}
    for n in VARIANTS:
        print(f"\n{n}: ratio to the best of the four: " + ", ".join(
            f"{p} {np.mean(err[n][p]) / best[p]:.2f}" for p in phases))
        wins = {p: np.mean([all(err[n][p][i] < err[f][p][i] for f in FOUR)
                            for i in range(a.seeds)]) for p in phases}
        print("   seeds where it beats each of the four: " + ", ".join(
            f"{p} {w:.2f}" for p, w in wins.items()))
    print(f"\n{main_name}: error / snapshot CRLB: " + ", ".join(
        f"{p} {np.mean(err[main_name][p]) / np.mean(bound[p]):.2f} (frames below it "
        f"{np.mean(below[p]):.2f})" for p in phases))
    print("NEES in the 95 % band, by variant: " + ", ".join(
        f"{n} {np.mean(v):.2f}" for n, v in nees_var.items()))
    print("KS of the normalised PMU innovations over the whole run, by variant (median p; "
          "seeds with p > 0.05): " + ", ".join(
              f"{n} {np.median(v):.1e}; {np.mean(np.array(v) > 0.05):.2f}"
              for n, v in ks_var.items()))
    print(f"consistency: frames with NEES in the 95 % band: {np.mean(nees_in):.3f} "
          f"(median NEES {np.median(nees_med):.1f}, {2 * sc.net.n_bus} dof); KS p-value of "
          f"normalised PMU innovations: whole run median {np.median(ks_all):.1e}, steady "
          f"phase median {np.median(ks_steady):.1e} (seeds with p > 0.05: "
          f"{np.mean(np.array(ks_steady) > 0.05):.2f})")
    print(f"bad data: 20-sigma PMU error flagged in {np.mean(det):.2f} of {len(det)} trials; "
          f"clean data: flags per frame {np.mean(false_fl):.4f}, frames with a flag "
          f"{np.mean(frames_fl):.4f}; wind onset (2-2.5 s) flagged in {np.mean(onset_fl):.2f}"
          f" of the seeds; sudden changes at (s) {sudden_t[:3]} ...")
    print("time per frame between scans by variant (truth passed: NEES included; median of "
          "the seeds' medians, ms): " + ", ".join(
              f"{n} {1e3 * np.median(v):.3f}" for n, v in secs_var.items()))
    print(f"tracker time per frame between scans (run without truth): median "
          f"{1e3 * np.median(secs):.3f} ms, x real time at 30 Hz: "
          f"{(1 / 30) / np.median(secs):.0f}")


if __name__ == "__main__":
    main()
