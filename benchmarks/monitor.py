"""Benchmarks of the situational-awareness monitor (``pmuse_opt.monitor``).

1. Correlation dimension of a Hénon series at ``n = 10 000`` (dim 2) against nolds 0.6.2
   (``nolds.corr_dim``, n x n distance matrix; nolds 0.6.3 does not import on Python 3.11).
   Every run is a fresh subprocess; the runs alternate (ours, nolds, ours, nolds, ...) and the
   table reports medians. Memory is the peak RSS of the subprocess (``ru_maxrss``) minus its RSS
   just before the call (after imports and data generation). Three rows:

   * ``ours (auto)``   — :func:`correlation_dimension` with its defaults (Theiler window,
     automatic scaling range);
   * ``ours (nolds r)`` — the same radii as nolds (0.1–0.5 sd, factor 1.03), Theiler window 0,
     fitted over all of them: a like-for-like check of the pair counts;
   * ``nolds``         — ``nolds.corr_dim(x, 2, fit="poly")``.

2. Per-sample cost of :meth:`SituationalAwareness.update` on a 30 Hz stream with a regime
   change (amortised mean, median, 99th percentile, maximum, against the 33.3 ms budget).

3. Detection and false-alarm rates of the monitor on more seeds than the test suite uses
   (optional, ``--detection-trials``), including stationary *chaotic* streams.

4. Fit-range pitfalls on Lorenz (optional, ``--fit-ranges``; the facts cited by
   ``pmuse_opt/monitor/dimension.py`` and ``lyapunov.py``): the local slope of ``log C`` against
   ``log r`` (dim 3) at ``C`` = 3e-4, 3e-3, 1e-2, 3e-2, and Rosenstein's divergence curve: its
   slope over the first 0.25 time units, the exponent fitted from ``k = 0`` and the automatic
   fit, for 5 initial conditions (n = 10 000, dt = 0.01; reference: 2.05 and 0.906).

5. Rosenstein's exponent of stationary noise (optional, ``--noise-exponents TRIALS``): white
   noise and AR(1) noise with and without a cycle, 10 s at 30 Hz: whether a positive
   exponent (the paper's "period 1") tells chaos from noise, and the share of fits that
   resolved a divergence (``LyapunovResult.resolved``).

BLAS threads are pinned to one before numpy is imported. Run from the repository root:

    PYTHONPATH=. .venv/bin/python benchmarks/monitor.py [--repeats 5] [--detection-trials 200] \
        [--fit-ranges] [--noise-exponents 40] [--only-extras]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from pmuse_opt.monitor import (SituationalAwareness, correlation_dimension,  # noqa: E402
                               lyapunov_exponent, mutual_information_lag)
from pmuse_opt.monitor.synthetic import (henon_series, lorenz_series,  # noqa: E402
                                         regime_change_stream)


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _worker(kind: str, n: int) -> dict:

    x = henon_series(n)
    sd = np.std(x, ddof=1)
    if kind == "nolds":
        import warnings

        import nolds
        warnings.simplefilter("ignore")
        rvals = nolds.logarithmic_r(0.1 * sd, 0.5 * sd, 1.03)
        call = lambda: float(nolds.corr_dim(x, 2, rvals=rvals, fit="poly"))  # noqa: E731
    elif kind == "ours_auto":
        call = lambda: correlation_dimension(x, dim=2).value  # noqa: E731
    elif kind == "ours_nolds_r":
        import nolds
        rvals = np.asarray(nolds.logarithmic_r(0.1 * sd, 0.5 * sd, 1.03))
        call = lambda: correlation_dimension(  # noqa: E731
            x, dim=2, theiler=0, radii=rvals, fit_range=(rvals[0], rvals[-1])).value
    else:
        raise SystemExit(f"unknown worker {kind!r}")
    base = _rss_mb()
    start = time.perf_counter()
    d2 = call()
    elapsed = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"time": elapsed, "mem": max(peak - base, 0.0), "peak": peak, "d2": d2}


def _spawn(kind: str, n: int) -> dict:
    out = subprocess.run([sys.executable, __file__, "--worker", kind, "--n", str(n)],
                         check=True, capture_output=True, text=True, env=os.environ.copy())
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_dimension(n: int, repeats: int) -> None:
    kinds = ["ours_auto", "nolds", "ours_nolds_r"]
    runs = {k: [] for k in kinds}
    for _ in range(repeats):
        for k in kinds:
            runs[k].append(_spawn(k, n))
    med = {k: {f: float(np.median([r[f] for r in runs[k]])) for f in ("time", "mem", "peak", "d2")}
           for k in kinds}
    ref = med["nolds"]
    print(f"\n## Correlation dimension, Hénon x, n = {n}, dim = 2 "
          f"(median of {repeats} alternating subprocess runs, 1 BLAS thread)\n")
    print("| method | time [s] | peak RSS - base [MB] | peak RSS [MB] | D2 | speed-up | memory ratio |")
    print("|---|---|---|---|---|---|---|")
    for k, label in (("nolds", "nolds 0.6.2 corr_dim"), ("ours_auto", "ours (auto)"),
                     ("ours_nolds_r", "ours (nolds r, theiler 0)")):
        m = med[k]
        print(f"| {label} | {m['time']:.3f} | {m['mem']:.1f} | {m['peak']:.1f} | {m['d2']:.4f} | "
              f"{ref['time'] / m['time']:.1f}x | {m['mem'] / max(ref['mem'], 1e-9):.3f} |")
    print(f"\n|D2(ours auto) - D2(nolds)| = {abs(med['ours_auto']['d2'] - ref['d2']):.4f}; "
          f"|D2(ours, nolds r) - D2(nolds)| = {abs(med['ours_nolds_r']['d2'] - ref['d2']):.2e}")


def bench_update(duration: float) -> None:

    stream = regime_change_stream(3, duration=duration, change_time=duration / 2)
    monitor = SituationalAwareness()
    cost = np.empty(stream.t.size)
    for i, (t, v) in enumerate(zip(stream.t, stream.values)):
        start = time.perf_counter()
        monitor.update(t, v, scada=(i % 60 == 0))
        cost[i] = time.perf_counter() - start
    print(f"\n## SituationalAwareness.update, 30 Hz stream of {duration:.0f} s "
          f"({stream.t.size} samples, change at {duration / 2:.0f} s, defaults)\n")
    print("| amortised mean [ms] | median [ms] | p99 [ms] | max [ms] | mean / 33.3 ms budget |")
    print("|---|---|---|---|---|")
    print(f"| {1e3 * cost.mean():.3f} | {1e3 * np.median(cost):.3f} | "
          f"{1e3 * np.percentile(cost, 99):.3f} | {1e3 * cost.max():.3f} | "
          f"{cost.mean() / (1 / 30):.4f} |")


def bench_detection(trials: int) -> None:

    delays, missed, pre, stationary, chaotic = [], 0, 0, 0, 0
    for seed in range(trials):
        s = regime_change_stream(seed)
        m = SituationalAwareness()
        alarms = [t for t, v in zip(s.t, s.values) if m.update(t, v).alarm]
        pre += any(a < s.change_time for a in alarms)
        post = [a - s.change_time for a in alarms if a >= s.change_time]
        if post:
            delays.append(post[0])
        else:
            missed += 1
        s = regime_change_stream(10_000 + seed, change_time=None)
        m = SituationalAwareness()
        stationary += any(m.update(t, v).alarm for t, v in zip(s.t, s.values))
        rng = np.random.default_rng(20_000 + seed)
        x = lorenz_series(1200, dt=0.03, initial=rng.normal(0, 5, 3) + (0, 0, 25), discard=20.0,
                          rtol=1e-6, atol=1e-6)
        x = x / x.std() / np.sqrt(2) + 0.05 * rng.standard_normal(x.size)
        m = SituationalAwareness()
        chaotic += any(m.update(i / 30, v).alarm for i, v in enumerate(x))
    d = np.asarray(delays)
    print(f"\n## Detection (oscillation -> Lorenz at 20 s, 40 s streams, {trials} seeds)\n")
    print("| detected | delay median [s] | delay p95 [s] | delay max [s] | pre-change alarms | "
          "stationary oscillation alarmed | stationary chaos alarmed |")
    print("|---|---|---|---|---|---|---|")
    print(f"| {trials - missed}/{trials} | {np.median(d):.2f} | {np.percentile(d, 95):.2f} | "
          f"{d.max():.2f} | {pre}/{trials} | {stationary}/{trials} | {chaotic}/{trials} |")


def bench_fit_ranges(ics: int = 5) -> None:

    print(f"\n## Fit-range pitfalls, Lorenz x (n = 10 000, dt = 0.01, {ics} initial conditions)\n")
    print("| initial condition | local slope of log C at C = 3e-4 / 3e-3 / 1e-2 / 3e-2 | "
          "D2 (auto) | divergence slope over 0-0.25 time units | exponent, fit from k = 0 | "
          "exponent (auto) | auto fit starts at [time units] |")
    print("|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(5)
    for i in range(ics):
        initial = (1.0, 1.0, 1.0) if i == 0 else tuple(rng.normal(0, 5, 3) + (0, 0, 25))
        x = lorenz_series(10_000, dt=0.01, initial=initial)
        lag = mutual_information_lag(x)
        d = correlation_dimension(x, dim=3, lag=lag, max_csum=1.0)
        ok = d.csum > 0
        lr, lc = np.log(d.radii[ok]), np.log(d.csum[ok])
        local = np.gradient(lc, lr)
        slopes = [float(np.interp(np.log(c), lc, local)) for c in (3e-4, 3e-3, 1e-2, 3e-2)]
        auto_d = correlation_dimension(x, dim=3, lag=lag).value
        ly = lyapunov_exponent(x, dim=3, lag=lag, dt=0.01)
        k25 = int(round(0.25 / 0.01))
        early = float(np.polyfit(ly.steps[:k25 + 1] * 0.01, ly.divergence[:k25 + 1], 1)[0])
        from_zero = lyapunov_exponent(x, dim=3, lag=lag, dt=0.01, fit_range=(0, 100)).value
        print(f"| {i} | {' / '.join(f'{v:.2f}' for v in slopes)} | {auto_d:.3f} | {early:.2f} | "
              f"{from_zero:.3f} | {ly.value:.3f} | {ly.fit_range[0] * 0.01:.2f} |")


def bench_noise_exponents(trials: int = 40) -> None:
    """Section 5: Rosenstein's exponent of stationary *noise*, 10 s at 30 Hz (the span the
    scenario's monitor fits after an alarm), dim 3, lag by mutual information: white noise,
    the scenario's AR(1) load noise (rho 0.95 a sample) and the AR(1) noise on the load's
    3 s cycle.  None of them is chaotic: the share of positive exponents says whether a
    positive exponent tells chaos from noise."""
    print("\n## Rosenstein's exponent of stationary noise (10 s at 30 Hz, dim 3)\n")
    print("| stream | median exponent (1/s) | 10-90 % | positive | resolved | trials |")
    print("|---|---|---|---|---|---|")
    rng = np.random.default_rng(11)
    t = np.arange(300) / 30.0
    for name in ("white noise", "AR(1), rho 0.95", "3 s cycle + AR(1), rho 0.95"):
        vals, resolved = [], []
        for _ in range(trials):
            e = rng.standard_normal(t.size)
            if name == "white noise":
                x = e
            else:
                x = np.empty(t.size)
                x[0] = e[0]
                for i in range(1, t.size):
                    x[i] = 0.95 * x[i - 1] + np.sqrt(1 - 0.95 ** 2) * e[i]
                if name.startswith("3 s"):
                    x = x + 2.0 * np.sin(2 * np.pi * t / 3.0)
            lag = mutual_information_lag(x)
            r = lyapunov_exponent(x, dim=3, lag=lag, dt=1 / 30)
            vals.append(r.value)
            resolved.append(r.resolved)
        v = np.array(vals)
        ok = np.isfinite(v)
        print(f"| {name} | {np.median(v[ok]):.2f} | {np.quantile(v[ok], 0.1):.2f} to "
              f"{np.quantile(v[ok], 0.9):.2f} | {np.mean(v[ok] > 0):.2f} | "
              f"{np.mean(np.array(resolved)[ok]):.2f} | {ok.sum()} of "
              f"{trials} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worker", default=None)
    parser.add_argument("--n", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--stream-seconds", type=float, default=120.0)
    parser.add_argument("--detection-trials", type=int, default=0)
    parser.add_argument("--fit-ranges", action="store_true")
    parser.add_argument("--noise-exponents", type=int, default=0,
                        help="section 5: this many trials of each stationary noise stream")
    parser.add_argument("--only-extras", action="store_true",
                        help="skip sections 1 and 2 (nolds comparison, update cost)")
    args = parser.parse_args()
    if args.worker is not None:
        print(json.dumps(_worker(args.worker, args.n)))
        return
    if not args.only_extras:
        bench_dimension(args.n, args.repeats)
        bench_update(args.stream_seconds)
    if args.detection_trials:
        bench_detection(args.detection_trials)
    if args.fit_ranges:
        bench_fit_ranges()
    if args.noise_exponents:
        bench_noise_exponents(args.noise_exponents)


if __name__ == "__main__":
    main()
