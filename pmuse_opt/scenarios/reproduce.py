"""``pmuse reproduce``: the paper's Figs. 6–9 and a summary, from one command.

* Fig. 6 — solver convergence on IEEE 30 (:func:`.figures.fig6_data`);
* Fig. 7 — Newton–Raphson against Algorithm I on the lifted ``x^3 - 5x``
  (:func:`.figures.fig7_data`);
* Fig. 8 — dimension and Lyapunov exponent of the measured ``v_im`` at bus 12 of IEEE 30
  over the wind scenario (wind at bus 4 between 2 s and 14 s), with the alarms;
* Fig. 9 — the paper's "change of voltage" ``||v_est - v0|| / ||v_ref - v0||`` against
  the PMU sample index after the SCADA scan at the wind onset, and what the paper does
  not show: every estimator's error against the truth over the whole run.

The scenario starts before t = 0 (``warmup``) so that the monitor has a full window of
pre-event data when the wind switches on at 2 s: the correlation dimension needs
hundreds of samples and cannot see an event 60 samples into a stream.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass

import numpy as np

from ..monitor import SituationalAwareness

__all__ = ["reproduce", "scenario_monitor", "run_scenario", "ScenarioRun"]


def scenario_monitor(rate: float = 30.0) -> SituationalAwareness:
    """The monitor used by the scenarios: a 4 s window, updated every 6 samples.

    The defaults of :class:`SituationalAwareness` (10 s window, 16 s refractory period)
    cannot alarm twice 12 s apart; a 4 s window (120 samples at 30 Hz) with 6 estimates of
    history and 2 consecutive exceedances gives a refractory period of
    ``120 + 7 * 6 = 162`` samples (5.4 s).
    """
    return SituationalAwareness(window=int(round(4 * rate)), every=6, min_history=6,
                                persistence=2)


@dataclass(frozen=True, eq=False)
class ScenarioRun:
    scenario: object
    streams: object
    runs: dict          # label -> StreamRun
    seconds: float


def run_scenario(*, method: str = "paper", progress: bool = False,
                 seed: int = 0) -> ScenarioRun:
    """The IEEE 30 wind scenario, its streams, and the estimators (Algorithm I and
    curvilinear for the proposed and hybrid estimators)."""
    from .estimators import run_estimators
    from .profiles import make_scenario
    from .streams import make_streams

    t0 = time.perf_counter()
    # The same span in both modes: a shorter warm-up changes what the monitor has learnt
    # before the first event (measured: seed 0 with 8 s of warm-up misses the 14 s event).
    sc = make_scenario("case30", t_start=-20.0, t_end=20.0, seed=seed, progress=progress)
    st = make_streams(sc, seed=seed + 1)
    runs = {method: run_estimators(st, method=method, progress=progress)}
    if method != "curvilinear":
        runs["curvilinear"] = run_estimators(st, method="curvilinear",
                                             names=("hybrid", "proposed"), progress=progress)
    return ScenarioRun(scenario=sc, streams=st, runs=runs, seconds=time.perf_counter() - t0)


def _events_summary(run, scenario) -> dict:
    mon = run.monitor
    t = scenario.t
    alarms = [float(s.t) for s in mon if s.alarm]
    exps = []
    for a in alarms:
        after = [s for s in mon if s.t > a and s.tau_init == a and np.isfinite(s.exponent)]
        if after:
            lam = float(after[0].exponent)
            exps.append({"alarm_s": a, "first_exponent_s": float(after[0].t),
                         "exponent_per_s": lam,
                         "relevant_data_s": (1.0 / lam) if lam > 0 else None,
                         "median_exponent_until_next_event":
                             float(np.median([s.exponent for s in after]))})
    events = list(scenario.events)
    delays = [min([a - e for a in alarms if a >= e], default=None) for e in events]
    outside = [a for a in alarms if not any(0 <= a - e <= 6.0 for e in events)]
    return {"alarms_s": alarms, "events_s": events, "alarm_delays_s": delays,
            "alarms_outside_events": outside, "exponents": exps,
            "run_span_s": [float(t[0]), float(t[-1])]}


def _estimator_errors(runs, scenario) -> dict:
    t = scenario.t
    on, off = scenario.events
    windows = {"all_t>=0": t >= 0, "before_wind": (t >= 0) & (t < on),
               "wind_onset_2s": (t >= on) & (t < on + 2), "wind_event": (t >= on) & (t < off),
               "after_wind": t >= off}
    out = {}
    first = next(iter(runs))
    for label, run in runs.items():
        for name in run.states:
            err = run.error_to_truth(name)
            key = name if label == first else f"{name} ({label})"
            out[key] = {w: float(err[m].mean()) for w, m in windows.items()}
            out[key]["median_frame_ms"] = float(np.median(run.seconds[name]) * 1e3)
            out[key]["failed_frames"] = int(run.failures[name].sum())
            out[key]["median_iterations"] = float(np.median(run.iterations[name]))
    return out


def _change_of_voltage(run, scenario, streams):
    """Fig. 9: ||v_est - v0|| / ||v_ref - v0|| over the SCADA interval at the wind onset."""
    on = scenario.events[0]
    s = int(np.searchsorted(scenario.t[streams.scada_frames], on - 1e-9))
    k0 = int(streams.scada_frames[s])
    k1 = int(streams.scada_frames[s + 1]) if s + 1 < streams.scada_frames.size else scenario.t.size
    N = scenario.net.n_bus
    truth = np.concatenate([scenario.V.real, scenario.V.imag], 1)
    v0 = truth[k0]
    vref = np.concatenate([np.ones(N), np.zeros(N)])
    den = np.linalg.norm(vref - v0)
    curves = {"truth": np.linalg.norm(truth[k0:k1] - v0, axis=1) / den}
    for name in run.states:
        curves[name] = np.linalg.norm(run.states[name][k0:k1] - v0, axis=1) / den
    return k0, k1, curves


def _plot_fig8(run, scenario, path):
    import matplotlib.pyplot as plt
    mon = run.monitor
    t = np.array([s.t for s in mon])
    d = np.array([s.dimension for s in mon])
    upd = np.array([s.dimension_updated for s in mon])
    lam = np.array([s.exponent for s in mon])
    alarms = [s.t for s in mon if s.alarm]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    a1.plot(t[upd], d[upd], ".-", ms=3, lw=0.8)
    a1.set_ylabel("correlation dimension\n(fixed radius band)")
    a2.plot(t, lam, ".", ms=2)
    a2.axhline(0, color="k", lw=0.5)
    a2.set_ylabel("Lyapunov exponent [1/s]")
    a2.set_xlabel("time [s]")
    for ax in (a1, a2):
        ax.axvspan(*scenario.events, color="tab:green", alpha=0.1,
                   label="wind at bus 4 (truth)")
        ax.axvspan(t[0], 0, color="grey", alpha=0.1, label="warm-up")
        for a in alarms:
            ax.axvline(a, color="r", lw=1)
    a1.plot([], [], "r-", label="alarm")
    a1.legend(fontsize=7, loc="best")
    a1.set_title("IEEE 30: monitor on the measured Im V at bus 12")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _plot_fig9(runs, scenario, streams, path):
    import matplotlib.pyplot as plt
    main = runs[next(iter(runs))]
    k0, k1, curves = _change_of_voltage(main, scenario, streams)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    idx = np.arange(k1 - k0)
    a1.plot(idx, curves.pop("truth"), "k-", lw=2, label="truth")
    for name, c in curves.items():
        a1.plot(idx, c, lw=1, label=name)
    a1.set_xlabel(f"PMU sample since the SCADA scan at t = {scenario.t[k0]:.1f} s")
    a1.set_ylabel(r"$\|v_{est} - v_0\| / \|v_{ref} - v_0\|$")
    a1.set_title("change of voltage (paper Fig. 9)")
    a1.legend(fontsize=7)
    m = scenario.t >= 0
    for label, run in runs.items():
        for name in run.states:
            style = "-" if label == main.method else ":"
            a2.semilogy(scenario.t[m], run.error_to_truth(name)[m], style, lw=0.8,
                        label=name if label == main.method else f"{name} ({label})")
    a2.axvspan(*scenario.events, color="tab:green", alpha=0.1)
    a2.set_xlabel("time [s]")
    a2.set_ylabel(r"$\|v_{est} - v_{true}\|_2$ [p.u.]")
    a2.set_title("error against the truth (not in the paper)")
    a2.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def reproduce(out: str, *, quick: bool = False, progress: bool = True) -> dict:
    """Write fig6.png … fig9.png, summary.json and summary.md to ``out``; return the summary."""
    import sys

    import matplotlib
    matplotlib.use("Agg")
    from .figures import fig6_data, fig7_data, plot_fig6, plot_fig7

    os.makedirs(out, exist_ok=True)
    progress = progress and sys.stderr.isatty()
    t0 = time.perf_counter()
    f6 = fig6_data(max_iter=400)
    plot_fig6(f6, os.path.join(out, "fig6.png"))
    f7 = fig7_data(np.arange(0.5, 8.01, 1.0 if quick else 0.25),
                   bisect_tol=1e-3 if quick else 1e-6)
    plot_fig7(f7, os.path.join(out, "fig7.png"))
    sr = run_scenario(progress=progress)
    main = sr.runs["paper"]
    _plot_fig8(main, sr.scenario, os.path.join(out, "fig8.png"))
    _plot_fig9(sr.runs, sr.scenario, sr.streams, os.path.join(out, "fig9.png"))
    ev = _events_summary(main, sr.scenario)
    errs = _estimator_errors(sr.runs, sr.scenario)
    k0, k1, curves = _change_of_voltage(main, sr.scenario, sr.streams)
    onset = {n: e["wind_onset_2s"] for n, e in errs.items()}
    event = {n: e["wind_event"] for n, e in errs.items()}
    summary = {
        "quick": quick,
        "files": ["fig6.png", "fig7.png", "fig8.png", "fig9.png", "summary.json", "summary.md"],
        "fig6": {m: {"iterations": int(r.size - 1), "final_relative_error": float(r[-1]),
                     "success": f6.success[m]} for m, r in f6.relative_error.items()},
        "fig7": {"newton_iterates": f7.newton_iterates[:8].tolist(),
                 "threshold_y0": f7.threshold, "bracket": list(f7.bracket),
                 "paper_threshold_y0": f7.paper_threshold, "stationary_point": f7.stationary,
                 "sweep": {f"{r['y0']:g}": r["root"] for r in f7.sweep}},
        "alarms_s": ev["alarms_s"],
        "fig8": ev,
        "fig9": {"estimator_errors": errs,
                 "best_during_wind_event": min(event, key=event.get),
                 "best_at_wind_onset": min(onset, key=onset.get),
                 "change_of_voltage_end_of_interval": {n: float(c[-1]) for n, c in curves.items()},
                 "interval_frames": [k0, k1]},
        "scenario": sr.scenario.params,
        "seconds": time.perf_counter() - t0,
    }
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2, default=float)
    with open(os.path.join(out, "summary.md"), "w") as fh:
        fh.write(_markdown(summary))
    return summary


def _markdown(s: dict) -> str:
    ev = s["fig8"]
    lines = ["# pmuse reproduce — summary", "",
             f"quick = {s['quick']}, {s['seconds']:.1f} s", "",
             "## Fig. 6 — convergence on IEEE 30 (random start)", "",
             "| method | iterations | final relative error | success |", "|---|---|---|---|"]
    for m, r in s["fig6"].items():
        lines.append(f"| {m} | {r['iterations']} | {r['final_relative_error']:.2e} | {r['success']} |")
    f7 = s["fig7"]
    lines += ["", "## Fig. 7 — x^3 - 5x from x0 = 1", "",
              f"Newton–Raphson iterates: {f7['newton_iterates']}", "",
              f"Algorithm I reaches sqrt(5) for y0 above **{f7['threshold_y0']:.4f}** "
              f"(the paper says {f7['paper_threshold_y0']}), and 0 below it.", "",
              "## Fig. 8 — monitor on Im V at bus 12", "",
              f"Events (truth): {ev['events_s']} s. Alarms: {[round(a, 2) for a in ev['alarms_s']]} s "
              f"(delays {[None if d is None else round(d, 2) for d in ev['alarm_delays_s']]} s); "
              f"alarms away from the events: {ev['alarms_outside_events']}.", "",
              "| alarm [s] | first exponent at [s] | exponent [1/s] | relevant data [s] |",
              "|---|---|---|---|"]
    for e in ev["exponents"]:
        rel = "all" if e["relevant_data_s"] is None else f"{e['relevant_data_s']:.2f}"
        lines.append(f"| {e['alarm_s']:.2f} | {e['first_exponent_s']:.2f} | "
                     f"{e['exponent_per_s']:.3f} | {rel} |")
    lines += ["", "The paper quotes exponents 0.17 and 0.08 (5.88 s and 12.5 s of relevant data).",
              "", "## Fig. 9 — estimators (mean ||v_est - v_true||_2, p.u.)", "",
              "| estimator | before wind | wind onset (2 s) | wind event | after | ms/frame |",
              "|---|---|---|---|---|---|"]
    for n, e in s["fig9"]["estimator_errors"].items():
        lines.append(f"| {n} | {e['before_wind']:.4f} | {e['wind_onset_2s']:.4f} | "
                     f"{e['wind_event']:.4f} | {e['after_wind']:.4f} | {e['median_frame_ms']:.2f} |")
    lines += ["", f"Best during the wind event: **{s['fig9']['best_during_wind_event']}**; "
              f"best in the 2 s after the onset: **{s['fig9']['best_at_wind_onset']}**.", ""]
    return "\n".join(lines)
