"""The tracking estimator (issue 25) on the paper's scenario against the four estimators.

case30, PMUs at 1, 10, 12, 27 (sigma 0.002), SCADA every 2 s (sigma 0.01), wind event from
2 s, ``--seconds`` long (default 16 s), seeds 0 .. ``--seeds`` - 1 (default 20): the
scenario seed and the noise seed are both the seed.  The four estimators run through
:func:`run_estimators` with the curvilinear method; the tracker
(:class:`pmuse_opt.scenarios.estimators.tracking.Tracking`) is driven frame by frame with
the run's monitor alarms, with on-line process noise (the default) and with a fixed
``q = 1e-3``; ``dense EKF`` is the same filter with the full 2N x 2N covariance (the
reference for what the per-bus block prior gives up).

Printed: per-bus RMS error ``sqrt(mean_b |V_b - V_b^true|^2)`` per phase (wind event
2-4 s, steady 6-14 s, all frames; mean over seeds, and the range); the snapshot CRLB (RMS
per bus of ``crlb`` at the frame's true state, with the last scan and the frame's PMU
values, every 10th frame); the fraction of frames whose NEES lies in the 95 % chi-square
band; a KS test of the normalised PMU innovations; bad-data detection of a 20-sigma error
on one PMU value in one frame of each seed (steady phase) and false flags per frame on
clean data; the tracker's time per frame between scans (median, and x real time at 30 Hz).

Run: ``python benchmarks/tracking.py [--seeds 20] [--seconds 16]``
"""

from __future__ import annotations

import argparse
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
from pmuse_opt.scenarios.estimators.tracking import Tracking  # noqa: E402

FOUR = ("intuitive", "linear-update", "hybrid", "proposed")


def dense_ekf(st, q, alarms):
    """Full-covariance iterated EKF (random walk, Q = q I): the reference of the block prior."""
    net = st.scenario.net
    n, ns = 2 * net.n_bus, len(st.scada)
    ms = MeasurementSet.concat([st.scada, st.pmu])
    model = build_model(net, ms)
    s2 = ms.sigma ** 2
    t = st.scenario.t
    scans = set(int(f) for f in st.scada_frames)
    x, P = net.flat_state(), np.eye(n)
    out = np.empty((t.size, n))
    for k in range(t.size):
        dt = t[k] - t[k - 1] if k else 0.0
        P = P + q * dt * (10.0 if alarms[k] else 1.0) * np.eye(n)
        z = np.concatenate([st.scada_values[st.last_scan(k)], st.pmu_values[k]])
        use = np.ones(z.size, bool)
        use[:ns] = k in scans
        Li, xp, w = np.linalg.inv(P), x.copy(), 1 / s2[use]
        for _ in range(20):
            zz = np.append(x, 1.0)
            h, J = model.evaluate(zz)[use], model.jacobian(zz, dense=True)[use]
            G = J.T @ (w[:, None] * J) + Li
            dx = np.linalg.solve(G, J.T @ (w * (z[use] - h)) + Li @ (xp - x))
            x = x + dx
            if np.max(np.abs(dx)) < 1e-10:
                break
        P = np.linalg.inv(G)
        out[k] = x
    return out


def drive(st, alarms, options, inject=None):
    """Run Tracking over st; inject = (frame, column, error) adds a gross PMU error."""
    net = st.scenario.net
    setup = StreamSetup(streams=st, model=build_model(net, MeasurementSet.concat(
        [st.scada, st.pmu])), w_scada=1 / st.scada.sigma, w_pmu=1 / st.pmu.sigma,
        method="curvilinear")
    Tracking.options = options
    est = Tracking(setup)
    scans = set(int(f) for f in st.scada_frames)
    T = st.scenario.V
    truth = np.concatenate([T.real, T.imag], 1)
    states, secs, nees = np.empty_like(truth), [], []
    for k in range(st.n_frames):
        pm = st.pmu_values[k].copy()
        if inject is not None and inject[0] == k:
            pm[inject[1]] += inject[2]
        fr = Frame(index=k, scan=st.last_scan(k), pmu_values=pm)
        object.__setattr__(fr, "alarm", bool(alarms[k]))
        t0 = time.perf_counter()
        out = est.scan(fr, None) if k in scans else est.frame(fr)
        if k not in scans:
            secs.append(time.perf_counter() - t0)
        states[k] = out.state
        s = est.steps[-1]
        e = s.state - truth[k]
        nees.append(e)
    Tracking.options = {}
    return states, np.array(secs), est.steps


def rms_bus(states, truth):
    return np.sqrt(np.mean((states - truth) ** 2, 1) * 2)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=16.0)
    a = ap.parse_args()
    phases = {"wind event (2-4 s)": (2, 4), "steady (6-14 s)": (6, 14),
              "all frames": (-1, 1e9)}
    names = FOUR + ("tracking (on-line q)", "tracking (q=1e-3)", "dense EKF (q=1e-3)")
    err = {n: {p: [] for p in phases} for n in names}
    bound = {p: [] for p in phases}
    nees_in, ks_p, det, false_flags, secs, qs = [], [], [], [], [], []
    for seed in range(a.seeds):
        sc = make_scenario("case30", t_end=a.seconds, seed=seed)
        st = make_streams(sc, seed=seed)
        t = sc.t
        truth = np.concatenate([sc.V.real, sc.V.imag], 1)
        run = run_estimators(st, method="curvilinear")
        alarms = np.array([m.alarm for m in run.monitor])
        res = {n: run.states[n] for n in FOUR}
        res["tracking (on-line q)"], s1, steps1 = drive(st, alarms, {})
        res["tracking (q=1e-3)"], s2, steps2 = drive(st, alarms, {"process_noise": 1e-3})
        res["dense EKF (q=1e-3)"] = dense_ekf(st, 1e-3, alarms)
        secs.append(np.median(s1))
        qs.append(np.median([s.process_noise for s in steps1]))
        # snapshot CRLB every 10th frame: last scan + the frame's PMU values, at the truth
        ms = MeasurementSet.concat([st.scada, st.pmu])
        kb = np.arange(0, st.n_frames, 10)
        cb = np.array([np.sqrt(2 * np.sum(crlb(sc.net, ms, sc.V[k]).covariance.diagonal())
                                / (2 * sc.net.n_bus)) for k in kb])
        for p, (lo, hi) in phases.items():
            m = (t >= lo) & (t < hi)
            for n in names:
                err[n][p].append(np.mean(rms_bus(res[n], truth)[m]))
            bound[p].append(np.mean(cb[(t[kb] >= lo) & (t[kb] < hi)]))
        # consistency of the default tracker
        n2 = 2 * sc.net.n_bus
        lo, hi = stats.chi2.ppf([0.025, 0.975], n2)
        ns = len(st.scada)
        nin = np.concatenate([s.normalized_innovation[ns:] for s in steps1[1:]])
        ks_p.append(stats.kstest(nin[np.isfinite(nin)], "norm").pvalue)
        false_flags.append(np.mean([s.flagged.sum() for s in steps1]))
        # NEES needs the truth: recompute with the posterior gain is inside the tracker;
        # here from the per-coordinate variances (diagonal approximation, stated)
        d = np.array([s.covariance_diag for s in steps1])
        nees_diag = np.sum((res["tracking (on-line q)"] - truth) ** 2 / d, 1)
        nees_in.append(np.mean((nees_diag > lo) & (nees_diag < hi)))
        # gross error: 20 sigma on one PMU value in one steady frame
        rng = np.random.default_rng(1000 + seed)
        k = int(rng.integers(int(6 * sc.rate), min(int(14 * sc.rate), st.n_frames - 2)))
        if k in set(int(f) for f in st.scada_frames):
            k += 1
        col = int(rng.integers(len(st.pmu)))
        _, _, steps3 = drive(st, alarms, {}, inject=(k, col, 20 * st.pmu.sigma[col]))
        det.append(bool(steps3[k].flagged[ns + col]))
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
    print("\nratio to the best of the four: " + ", ".join(
        f"{p}: on-line q {np.mean(err['tracking (on-line q)'][p]) / best[p]:.2f}, "
        f"q=1e-3 {np.mean(err['tracking (q=1e-3)'][p]) / best[p]:.2f}, dense EKF "
        f"{np.mean(err['dense EKF (q=1e-3)'][p]) / best[p]:.2f}" for p in phases))
    print(f"\nconsistency (on-line q): frames with NEES (diagonal covariance) in the 95 % "
          f"band: {np.mean(nees_in):.3f}; KS p-value of normalised PMU innovations: median "
          f"{np.median(ks_p):.2e}, max {np.max(ks_p):.2e}")
    print(f"bad data: 20-sigma PMU error flagged in {np.mean(det):.2f} of {len(det)} trials; "
          f"flags per frame on clean data {np.mean(false_flags):.3f} (mean per frame over "
          f"{len(st.pmu)} PMU rows: {np.mean(false_flags) / len(st.pmu):.4f})")
    print(f"identified q (median of per-seed medians) {np.median(qs):.2e}")
    print(f"tracker time per frame between scans: median {1e3 * np.median(secs):.3f} ms, "
          f"x real time at 30 Hz: {(1 / 30) / np.median(secs):.0f}")


if __name__ == "__main__":
    main()
