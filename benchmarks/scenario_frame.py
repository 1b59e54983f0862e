"""Per-frame cost of the streaming estimators (PMUs at 30 Hz, SCADA every 2 s), old path vs new.

IEEE 30, the scenario of ``pmuse reproduce`` (40 s, 1200 frames).  For each estimator (the
proposed and hybrid ones with Algorithm I, and with the curvilinear method through
:func:`pmuse_opt.solve` at every frame, the *old path*, and through one
:class:`~pmuse_opt.solvers.frames.FrameSolver`, the *new path*), the median, 95th
percentile and mean wall time per PMU frame between scans (the monitor's time included in
"proposed", which uses its weight), the speed against real time (33.3 ms between frames),
the median iterations, and for the new path two differences to the old one: between the
two runs (chained: a rounding-level difference in one frame's stopping decision carries
over to the frames after it) and frame by frame from the same start (each frame re-solved
by the old path from the new path's previous estimate).  The runs alternate (old, new,
old, new) and the second run of each is reported.

Then the monitor alone on the scenario's monitored signal: the per-sample update with the
previous implementation of its two estimates (KD-tree correlation sum and Rosenstein
neighbours, kept below as the reference) against the current one (direct loops), alternating;
and the largest difference between their states.

Then case2869pegase (``--pegase-seconds``, default 4 s: 120 frames, 2 scans): the same
scenario profile on that case, PMUs at a random 10 % of the buses, the full SCADA scan every
2 s; the proposed estimator with the curvilinear method, old path vs new path, and with
Gauss–Newton on the new path, and curvilinear with ``xtol = 1e-8`` (every other row
1e-12, the default), alternating (the difference column is against the old curvilinear
run: the same WLS minimiser).

First (unless ``--skip-truth``), the cost of the scenario's truth (one Newton power flow per
frame): started from the case's voltages (``warm_start=False``) against from the previous
frame's solution (the default), alternating, median of the CPU times, and the largest
difference between the two sets of voltages.  BLAS threads pinned to 1.

Run: ``python benchmarks/scenario_frame.py [--seconds 40] [--skip-truth] [--no-pegase]``
"""

from __future__ import annotations

import argparse
import dataclasses
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from pmuse_opt.build import build_model  # noqa: E402
from pmuse_opt.errors import MonitorError  # noqa: E402
from pmuse_opt.measurements import MeasurementSet  # noqa: E402
from pmuse_opt.monitor import (SituationalAwareness, correlation_dimension,  # noqa: E402
                               lyapunov_exponent)
from pmuse_opt.network import load_case  # noqa: E402
from pmuse_opt.scenarios import make_scenario, make_streams, run_estimators  # noqa: E402
from pmuse_opt.scenarios.estimators import (ESTIMATORS, Frame, StreamSetup,  # noqa: E402
                                            scenario_monitor)


class KDTreeMonitor(SituationalAwareness):
    """The monitor with the previous implementation of steps 1 and 3 (the reference)."""

    def _dimension_now(self, values):
        std = float(np.std(values))
        if std == 0.0:
            return np.nan
        z = (values - values.mean()) / std
        try:
            return correlation_dimension(z, dim=self.dim, lag=self.lag, theiler=self.theiler,
                                         radii=self._radii,
                                         fit_range=(self._radii[0], self._radii[-1])).value
        except MonitorError:
            return np.nan

    def _exponent_now(self, values, times):
        dt = float((times[-1] - times[0]) / (times.size - 1))
        try:
            return lyapunov_exponent(values, dim=self.dim, lag=self.lag, theiler=self.theiler,
                                     dt=dt).value
        except MonitorError:
            return np.nan


def _per_frame_diff(st, run, name, method, xtol=1e-12):
    """Largest ``|new - old|`` over the frames between scans, each frame solved by the old
    path (``fast_frames=False``) from the new path's previous estimate."""
    model = build_model(st.scenario.net, MeasurementSet.concat([st.scada, st.pmu]))
    setup = StreamSetup(streams=st, model=model, w_scada=1.0 / st.scada.sigma,
                        w_pmu=1.0 / st.pmu.sigma, method=method, max_iter=300,
                        fast_frames=False, xtol=xtol)
    ref = ESTIMATORS[name](setup)
    scans = set(int(f) for f in st.scada_frames)
    diff = 0.0
    for k in range(run.start, st.n_frames):
        frame = Frame(index=k, scan=st.last_scan(k), pmu_values=st.pmu_values[k],
                      scada_weight=float(run.scada_weight[k]))
        if k in scans:
            ref.scan(frame, run.states[name][k])
            continue
        ref.previous = run.states[name][k - 1]
        diff = max(diff, float(np.max(np.abs(ref.update(frame).state - run.states[name][k]))))
    return diff


def _between(st):
    mask = np.ones(st.n_frames, dtype=bool)
    mask[st.scada_frames] = False
    return mask


def _row(name, solver, path, sec_ms, iters, budget_ms, diff=None):
    d = " | " if diff is None else f"{diff[0]:.1e} | {diff[1]:.1e}"
    print(f"| {name} | {solver} | {path} | {np.median(sec_ms):.3f} | "
          f"{np.percentile(sec_ms, 95):.3f} | {sec_ms.mean():.3f} | "
          f"{budget_ms / np.median(sec_ms):.0f} | {budget_ms / sec_ms.mean():.0f} | "
          f"{np.median(iters):.0f} | {d} |")


def _header():
    print("| estimator | solver | path | median ms/frame | p95 ms/frame | mean ms/frame | "
          "x real time (median) | x real time (mean) | median iterations | "
          "max abs diff to old run | max abs diff per frame |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")


def _truth(args, span):
    cpu, scenarios = {True: [], False: []}, {}
    for _ in range(args.repeats):
        for warm in (False, True):
            t0 = time.process_time()
            scenarios[warm] = make_scenario("case30", warm_start=warm, **span)
            cpu[warm].append(time.process_time() - t0)
    volts = {warm: sc.V for warm, sc in scenarios.items()}
    n = volts[True].shape[0]
    print(f"scenario truth, {n} power flows: CPU {np.median(cpu[False]):.2f} s from the case's "
          f"start, {np.median(cpu[True]):.2f} s warm-started (ratio "
          f"{np.median(cpu[False]) / np.median(cpu[True]):.2f}); max |V_warm - V_cold| = "
          f"{np.abs(volts[True] - volts[False]).max():.1e} p.u.\n")
    return scenarios[True]


def _ieee30(st, budget_ms):
    print(f"IEEE 30, {st.n_frames} PMU frames at {st.scenario.rate:g} Hz, SCADA scans at "
          f"{st.scada_frames.size} frames; budget {budget_ms:.1f} ms per frame\n")
    between = _between(st)
    plan = [("paper", False), ("curvilinear", False), ("curvilinear", True)]
    runs = {}
    for key in plan + plan:  # alternate; the second run of each is reported
        method, fast = key
        runs[key] = run_estimators(st, method=method, fast_frames=fast)
    _header()
    for (method, fast), run in runs.items():
        for name in run.states:
            if method == "curvilinear" and name in ("intuitive", "linear-update"):
                continue
            solver = method if name in ("hybrid", "proposed") else "closed form"
            path = "new (FrameSolver)" if fast and solver != "closed form" else \
                ("old (solve)" if solver != "closed form" else "-")
            diff = None
            if fast:
                old = runs[("curvilinear", False)].states[name]
                diff = (float(np.nanmax(np.abs(run.states[name] - old))),
                        _per_frame_diff(st, run, name, method))
            _row(name, solver, path, run.seconds[name][between] * 1e3,
                 run.iterations[name][between], budget_ms, diff)
    new = runs[("curvilinear", True)]
    fails = {n: int(new.failures[n].sum()) for n in ("hybrid", "proposed")}
    print(f"\nframes reported unconverged (new path): {fails}")
    scan = new.seconds["proposed"][st.scada_frames] * 1e3
    print(f"scan estimate at SCADA frames (curvilinear from the previous scan, solve): median "
          f"{np.median(scan):.2f} ms")


def _monitor(st, monitor_bus=12):
    pmu = st.pmu
    col = int(np.flatnonzero((pmu.kind == "v_im") & (pmu.bus == monitor_bus))[0])
    scans = set(int(f) for f in st.scada_frames)
    samples = [(float(t), float(v), k in scans)
               for k, (t, v) in enumerate(zip(st.scenario.t, st.pmu_values[:, col]))]
    base = scenario_monitor(st.scenario.rate)
    kwargs = dict(window=base.window, every=base.every, min_history=base.min_history,
                  persistence=base.persistence)
    secs, states = {}, {}
    for cls in (KDTreeMonitor, SituationalAwareness) * 2:
        m = cls(**kwargs)
        ts, out = np.empty(len(samples)), []
        for k, (t, v, sc) in enumerate(samples):
            t0 = time.perf_counter()
            out.append(m.update(t, v, scada=sc))
            ts[k] = time.perf_counter() - t0
        secs[cls], states[cls] = ts * 1e3, out
    diff = 0.0
    for a, b in zip(states[SituationalAwareness], states[KDTreeMonitor]):
        for f in dataclasses.fields(a):
            x, y = getattr(a, f.name), getattr(b, f.name)
            if isinstance(x, float) and not (np.isnan(x) and np.isnan(y)):
                diff = max(diff, abs(x - y))
            elif not isinstance(x, float) and x != y:
                diff = np.inf
    print("\nmonitor alone (scenario monitor, bus 12's v_im, per sample):\n")
    print("| implementation | median ms | p95 ms | mean ms | max ms |")
    print("|---|---|---|---|---|")
    for cls, label in ((KDTreeMonitor, "previous (KD-tree)"), (SituationalAwareness,
                                                               "current (direct loops)")):
        s = secs[cls]
        print(f"| {label} | {np.median(s):.4f} | {np.percentile(s, 95):.3f} | {s.mean():.4f} | "
              f"{s.max():.2f} |")
    print(f"\nlargest difference between their states: {diff:.1e} "
          f"(estimates: {sum(s.dimension_updated for s in states[KDTreeMonitor])} dimensions, "
          f"{states[KDTreeMonitor][-1].n_events} events)")


def _pegase(seconds):
    net = load_case("case2869pegase")
    rng = np.random.default_rng(0)
    pmu = sorted(rng.choice(net.bus_ids, size=net.n_bus // 10, replace=False).tolist())
    t0 = time.perf_counter()
    sc = make_scenario(net, t_start=0.0, t_end=seconds, wind_bus=int(net.bus_ids[3]), seed=0)
    st = make_streams(sc, pmu=pmu, seed=1)
    print(f"\ncase2869pegase: {st.n_frames} frames ({seconds:g} s, truth in "
          f"{time.perf_counter() - t0:.0f} s), PMUs at {len(pmu)} buses ({len(st.pmu)} "
          f"phasor rows), SCADA scan of {len(st.scada)} rows at {st.scada_frames.size} "
          f"frames\n")
    mb = int(pmu[0])
    between = _between(st)
    runs = {}
    keys = (("curvilinear", False, 1e-12), ("curvilinear", True, 1e-12),
            ("gauss-newton", True, 1e-12), ("curvilinear", True, 1e-8))
    for key in keys + keys[::-1]:
        method, fast, xtol = key
        runs[key] = run_estimators(st, names=("proposed",), method=method,
                                   monitor_bus=mb, fast_frames=fast, xtol=xtol)
    _header()
    ref = runs[("curvilinear", False, 1e-12)].states["proposed"]
    for (method, fast, xtol), run in runs.items():
        diff = None
        if fast:
            diff = (float(np.nanmax(np.abs(run.states["proposed"] - ref))),
                    _per_frame_diff(st, run, "proposed", method, xtol))
        _row("proposed", method + ("" if xtol == 1e-12 else f", xtol {xtol:g}"),
             "new (FrameSolver)" if fast else "old (solve)",
             run.seconds["proposed"][between] * 1e3, run.iterations["proposed"][between],
             1000.0 / sc.rate, diff)
    runs[True] = runs[("curvilinear", True, 1e-12)]
    print(f"\nframes reported unconverged (new path): "
          f"{int(runs[True].failures['proposed'].sum())}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=40.0, help="scenario length (s)")
    ap.add_argument("--repeats", type=int, default=3, help="scenario builds per start")
    ap.add_argument("--skip-truth", action="store_true",
                    help="skip the power-flow timing (build the scenario once)")
    ap.add_argument("--no-pegase", action="store_true", help="skip case2869pegase")
    ap.add_argument("--pegase-seconds", type=float, default=4.0,
                    help="case2869pegase scenario length (s)")
    args = ap.parse_args()
    span = dict(t_start=-args.seconds / 2, t_end=args.seconds / 2, seed=0)
    if args.skip_truth:
        sc = make_scenario("case30", **span)
    else:
        sc = _truth(args, span)
    st = make_streams(sc, seed=1)
    budget_ms = 1000.0 / sc.rate
    _ieee30(st, budget_ms)
    _monitor(st)
    if not args.no_pegase:
        _pegase(args.pegase_seconds)


if __name__ == "__main__":
    main()
