"""Calibration of the situational-awareness monitor: false alarms per hour against detection.

The monitor under calibration is the one of the scenarios
(:func:`pmuse_opt.scenarios.scenario_monitor`: 4 s window, every 6 samples, 6 estimates of
history, 2 consecutive exceedances) with the options of
:class:`pmuse_opt.monitor.SituationalAwareness` that step 2 (:class:`pmuse_opt.monitor.AlarmRule`)
uses: ``z_threshold``, ``min_history``, ``persistence`` and the calibration options
``hysteresis``, ``scale`` and ``warmup_history`` (see ``docs/monitor_calibration.md``).
For every setting the table gives

* **false alarms per hour** on long continuous stationary streams at 30 Hz:

  - *Lorenz*: the ``x`` coordinate of the Lorenz flow advanced 0.03 time units per sample,
    scaled to standard deviation ``1 / sqrt(2)``, plus white noise of 0.05 (the chaotic
    stream of ``benchmarks/monitor.py``), one stream per seed;
  - *load noise*: the measured Im V at bus 12 of IEEE 30 without wind, load scale
    ``1 + cycle sin(2 pi t / period) + AR(1)`` (the profile of
    :func:`pmuse_opt.scenarios.load_profile` without its ramp: a 0.2 %/s ramp over an hour
    would take the loads to 8 times their base), plus the PMU noise ``sigma_pmu = 0.002``.
    ``make_scenario`` solves one power flow per instant (12-35 ms each here, 0.5-1 h per
    hour of stream), so the stream is built from its profile pieces: without wind, Im V12
    is a function of the load scale alone, tabulated by power flows on a grid of scales and
    interpolated by a cubic spline (the script prints the spline's error against direct
    power flows and against a ``make_scenario(wind_mw=0)`` run);

  the monitor starts once per stream (start-up included once per hour, as in continuous
  operation); the rate is given with its 95 % upper bound (Poisson);
* **the wind events** of the IEEE 30 scenario of ``pmuse reproduce`` (wind at bus 4 from 2 s
  to 14 s, 20 s of warm-up, 40 s runs) over ``--seeds`` scenario seeds (noise seed
  ``seed + 1``, the convention of ``pmuse reproduce``): per event, the runs alarmed within
  4 s (:data:`pmuse_opt.scenarios.figures.ALARM_WINDOW_S`), the median and 90 % delay of
  those, and the false alarms of the 40 s runs (alarms not within 4 s after an event, as in
  Fig. 8), also as a rate per hour of scenario;
* **scenario start-up**: false alarms per hour on 40 s no-wind runs of the scenario (same
  interpolated power flow, with the ramp), the start-up cost the scenario runs pay.

The first row is the paper's rule as ``pmuse reproduce`` runs it. Rows marked ``**<=**``
reach at most 1 false alarm per hour on every stationary measure that was run (Lorenz, load
noise, no-wind runs, the scenario's false alarms) and detect the 2 s event in at least as many
runs as the paper rule; the last line names the one of them that detects the 14 s event most
often, or says that none qualifies.

Run from the repository root (the scenario's Im V12 cached in ``--cache``; ``--only 1,5``
runs some rows; ``--first-seed 40 --hours 0 --startup-runs 0`` gives held-out scenario seeds
and skips the stationary streams):

    PYTHONPATH=. nice -n 10 .venv/bin/python benchmarks/monitor_calibration.py \
        [--seeds 40] [--first-seed 0] [--hours 2] [--startup-runs 100] \
        [--cache /tmp/monitor_calibration.npz] [--only 1,5]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from datetime import date  # noqa: E402

import numpy as np  # noqa: E402
from scipy.interpolate import CubicSpline  # noqa: E402
from scipy.stats import chi2  # noqa: E402

from pmuse_opt import load_case, solve_power_flow  # noqa: E402
from pmuse_opt.monitor import SituationalAwareness  # noqa: E402
from pmuse_opt.monitor.synthetic import lorenz_series  # noqa: E402
from pmuse_opt.scenarios import (load_profile, make_scenario, make_streams,  # noqa: E402
                                 scenario_monitor)
from pmuse_opt.scenarios.figures import ALARM_WINDOW_S  # noqa: E402
from pmuse_opt.scenarios.run import SPAN_S, WARMUP_S  # noqa: E402

RATE = 30.0
BUS = 12
SIGMA_PMU = 0.002
#: the scenario monitor (pmuse_opt.scenarios.scenario_monitor at 30 Hz)
BASE = dict(window=120, every=6, min_history=6, persistence=2)


def _column(streams) -> int:
    pmu = streams.pmu
    return int(np.flatnonzero((pmu.kind == "v_im") & (pmu.bus == BUS))[0])


def scenario_runs(seeds: range, cache: str | None) -> dict:
    """Measured Im V12 of the wind scenario for the scenario ``seeds`` (noise seed
    ``seed + 1``), and the truth, from ``cache`` if it holds exactly these seeds."""
    if cache and os.path.exists(cache):
        data = dict(np.load(cache))
        if list(data["seeds"]) == list(seeds):
            return data
    values, truth = [], []
    t0 = time.perf_counter()
    for seed in seeds:
        sc = make_scenario("case30", t_start=-WARMUP_S, t_end=SPAN_S, seed=seed)
        st = make_streams(sc, seed=seed + 1)
        values.append(st.pmu_values[:, _column(st)])
        truth.append(sc.V[:, sc.net.bus_index[BUS]].imag)
        print(f"  scenario seed {seed}: {time.perf_counter() - t0:.0f} s", flush=True)
    data = dict(t=sc.t, values=np.array(values), truth=np.array(truth),
                events=np.array(sc.events, dtype=float), seeds=np.array(list(seeds)))
    if cache:
        np.savez(cache, **data)
    return data


class LoadNoiseStream:
    """Im V12 of IEEE 30 without wind as a function of the load scale (cubic spline through
    power flows on a grid of scales), and stationary measured streams from it."""

    def __init__(self, lo: float = 0.9, hi: float = 1.2, step: float = 0.0025):
        self.net = load_case("case30")
        self._base = self.net.ppc["bus"][:, [2, 3]].copy()  # PD, QD of the MATPOWER bus table
        self._k = self.net.bus_index[BUS]
        grid = np.arange(lo, hi + step / 2, step)
        self.spline = CubicSpline(grid, [self.power_flow(s) for s in grid])
        self.range = (lo, hi)

    def power_flow(self, scale: float) -> float:
        """Im V12 of the power flow with every load scaled by ``scale`` (no wind)."""
        return float(solve_power_flow(self.net, loads=self._base * scale).V[self._k].imag)

    def spline_error(self, n: int = 25, seed: int = 7) -> float:
        """Largest |spline - power flow| at ``n`` random scales in the grid's range."""
        s = np.random.default_rng(seed).uniform(*self.range, n)
        return float(max(abs(self.spline(x) - self.power_flow(x)) for x in s))

    def stream(self, seed: int, seconds: float, *, ramp: float = 0.0) -> tuple:
        """Times and measured Im V12 of a stationary no-wind run: the load profile of
        :func:`load_profile` (default cycle and AR(1) noise; ``ramp`` 0 for long streams) and
        PMU noise ``SIGMA_PMU``."""
        rng = np.random.default_rng(seed)
        t = np.arange(int(round(seconds * RATE))) / RATE
        scale = load_profile(t, ramp=ramp, rng=rng)
        if scale.min() < self.range[0] or scale.max() > self.range[1]:
            raise RuntimeError(f"load scale {scale.min():.3f}..{scale.max():.3f} outside the "
                               f"spline's range {self.range}")
        return t, self.spline(scale) + SIGMA_PMU * rng.standard_normal(t.size)


def lorenz_stream(seed: int, seconds: float) -> tuple:
    """Times and values of the stationary chaotic stream (see the module docstring)."""
    rng = np.random.default_rng(20_000 + seed)
    n = int(round(seconds * RATE))
    x = lorenz_series(n, dt=0.03, initial=rng.normal(0, 5, 3) + (0, 0, 25), discard=20.0,
                      rtol=1e-6, atol=1e-6)
    return np.arange(n) / RATE, x / x.std() / np.sqrt(2) + 0.05 * rng.standard_normal(n)


def alarm_times(t: np.ndarray, values: np.ndarray, options: dict) -> list:
    """Alarm times of the scenario monitor with ``options`` over one stream."""
    m = SituationalAwareness(**{**BASE, **options})
    return [ti for ti, vi in zip(t.tolist(), values.tolist()) if m.update(ti, vi).alarm]


def _delay_stats(delays: list) -> str:
    if not delays:
        return "–"
    return f"{np.median(delays):.2f} / {np.percentile(delays, 90):.2f}"


def scenario_metrics(data: dict, options: dict) -> dict:
    """Per event: runs alarmed within ALARM_WINDOW_S and their delays; the false alarms."""
    t, events = data["t"], data["events"]
    hits = [[] for _ in events]
    false = 0
    for v in data["values"]:
        alarms = alarm_times(t, v, options)
        for i, e in enumerate(events):
            post = [a - e for a in alarms if a >= e]
            if post and post[0] <= ALARM_WINDOW_S:
                hits[i].append(post[0])
        false += sum(not any(0 <= a - e <= ALARM_WINDOW_S for e in events) for a in alarms)
    runs = data["values"].shape[0]
    span_h = runs * (t[-1] - t[0] + 1 / RATE) / 3600.0
    return dict(hits=[len(h) for h in hits], delays=hits, false=false, runs=runs,
                hours=span_h)


def stationary_rate(streams: list, options: dict) -> tuple[int, float]:
    """Alarms and hours of stream (start-up included) over ``streams``."""
    alarms, hours = 0, 0.0
    for t, v in streams:
        alarms += len(alarm_times(t, v, options))
        hours += (t[-1] - t[0] + 1 / RATE) / 3600.0
    return alarms, hours


#: (label, options on top of the scenario monitor). The first row is the paper rule.
SETTINGS = [
    ("paper rule (scenario monitor)", {}),
    ("z_threshold=8", dict(z_threshold=8.0)),
    ("warmup_history=60", dict(warmup_history=60)),
    ("warmup_history=60, min_history=12", dict(warmup_history=60, min_history=12)),
    ("warmup_history=60, min_history=12, z_threshold=6",
     dict(warmup_history=60, min_history=12, z_threshold=6.0)),
    ("warmup_history=60, min_history=12, persistence=3, hysteresis=0.75",
     dict(warmup_history=60, min_history=12, persistence=3, hysteresis=0.75)),
    ("scale=warmup, warmup_history=60", dict(scale="warmup", warmup_history=60)),
    ("scale=warmup, warmup_history=80, z_threshold=4",
     dict(scale="warmup", warmup_history=80, z_threshold=4.0)),
    ("scale=warmup, warmup_history=80", dict(scale="warmup", warmup_history=80)),
    ("scale=warmup, warmup_history=80, z_threshold=6",
     dict(scale="warmup", warmup_history=80, z_threshold=6.0)),
]


def _rate(alarms: int, hours: float) -> str:
    """``n / h = rate (95 % upper bound)``, the bound from the Poisson law (chi-square)."""
    if hours == 0:
        return "–"
    upper = chi2.ppf(0.975, 2 * (alarms + 1)) / 2 / hours
    return f"{alarms} / {hours:.2f} h = {alarms / hours:.2f} (<= {upper:.2f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40, help="scenario seeds (40 s runs)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--hours", type=int, default=2,
                    help="hours of each stationary stream (one 1 h stream per seed)")
    ap.add_argument("--startup-runs", type=int, default=100,
                    help="40 s no-wind runs for the start-up rate")
    ap.add_argument("--cache", default=None, help=".npz file for the scenario's Im V12")
    ap.add_argument("--only", default=None,
                    help="comma-separated row numbers of SETTINGS to run (1 = paper rule)")
    args = ap.parse_args()
    ref = scenario_monitor(RATE)
    if {k: getattr(ref, k) for k in BASE} != BASE:
        raise SystemExit(f"BASE {BASE} is no longer the scenario monitor")
    t0 = time.perf_counter()
    data = scenario_runs(range(args.first_seed, args.first_seed + args.seeds), args.cache)
    print(f"{date.today().isoformat()}, {platform.machine()}, {platform.processor() or '?'}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}")
    load = LoadNoiseStream()
    check = make_scenario("case30", t_start=-WARMUP_S, t_end=-WARMUP_S + 5.0, seed=0,
                          wind_mw=0.0)
    err_sc = float(np.max(np.abs(load.spline(check.load_scale)
                                 - check.V[:, check.net.bus_index[BUS]].imag)))
    print(f"Im V12 spline: max error {load.spline_error():.1e} against 25 direct power flows, "
          f"{err_sc:.1e} against make_scenario(wind_mw=0) over 5 s (PMU noise: {SIGMA_PMU})")
    lorenz = [lorenz_stream(s, 3600.0) for s in range(args.hours)]
    noise = [load.stream(10_000 + s, 3600.0) for s in range(args.hours)]
    startup = [load.stream(20_000 + s, WARMUP_S + SPAN_S, ramp=0.002)
               for s in range(args.startup_runs)]
    seeds = data["seeds"]
    print(f"scenario seeds {seeds[0]}-{seeds[-1]} (noise seed + 1); streams ready after "
          f"{time.perf_counter() - t0:.0f} s\n")
    print(f"| # | setting | Lorenz: alarms / h | load noise: alarms / h | no-wind 40 s runs: "
          f"alarms / h | 2 s event within {ALARM_WINDOW_S:g} s | delay median / p90 [s] | "
          f"14 s event within {ALARM_WINDOW_S:g} s | delay median / p90 [s] | scenario: false "
          f"alarms / h |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows = range(1, len(SETTINGS) + 1) if args.only is None \
        else [int(r) for r in args.only.split(",")]
    paper_hits = scenario_metrics(data, SETTINGS[0][1])["hits"][0]  # the reference
    good = []
    for row in rows:
        label, options = SETTINGS[row - 1]
        lor = stationary_rate(lorenz, options)
        noi = stationary_rate(noise, options)
        sta = stationary_rate(startup, options)
        sc = scenario_metrics(data, options)
        span = (sc["false"], sc["hours"])
        rates = [n / h for n, h in (lor, noi, sta, span) if h > 0]
        ok = all(r <= 1.0 for r in rates) and sc["hits"][0] >= paper_hits and row != 1
        if ok:
            good.append((sc["hits"][1], -row, row, label))
        n = sc["runs"]
        print(f"| {row} | {label}{' **<=**' if ok else ''} | {_rate(*lor)} | {_rate(*noi)} | "
              f"{_rate(*sta)} | {sc['hits'][0]}/{n} | {_delay_stats(sc['delays'][0])} | "
              f"{sc['hits'][1]}/{n} | {_delay_stats(sc['delays'][1])} | {_rate(*span)} |",
              flush=True)
    if good:
        best = max(good)
        print(f"\nMarked **<=**: at most 1 false alarm per hour on every stationary measure "
              f"(Lorenz, load noise, no-wind runs, the scenario's false alarms) with the paper "
              f"rule's {paper_hits}/{data['values'].shape[0]} detections of the 2 s event or "
              f"more; of those, the most detections of the 14 s event: row {best[2]} "
              f"({best[3]}).")
    else:
        print(f"\nNo setting reaches at most 1 false alarm per hour on every stationary measure "
              f"with the paper rule's {paper_hits}/{data['values'].shape[0]} detections of the "
              f"2 s event.")
    print(f"Total {time.perf_counter() - t0:.0f} s.")


if __name__ == "__main__":
    main()
