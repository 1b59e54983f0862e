r"""The paper's Figs. 6–9: for each, a function that computes its numbers and one that draws it.

* Fig. 6 — solver convergence on IEEE 30 (:func:`fig6_data`, :func:`plot_fig6`);
* Fig. 7 — Newton–Raphson against Algorithm I on the lifted ``x^3 - 5x``
  (:func:`fig7_data`, :func:`plot_fig7`);
* Fig. 8 — dimension and Lyapunov exponent of the measured ``v_im`` at bus 12 of IEEE 30 over
  the wind scenario, with the alarms (:func:`fig8_data`, :func:`plot_fig8`);
* Fig. 9 — the paper's "change of voltage" ``||v_est - v0|| / ||v_ref - v0||`` against the PMU
  sample index after the SCADA scan at the wind onset, and what the paper does not show:
  every estimator's error against the truth (:func:`fig9_data`, :func:`plot_fig9`).

The data functions return frozen dataclasses; the plot functions draw with matplotlib's
object-oriented API (no pyplot state, no backend switch) and save a PNG.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..build import build_model
from ..errors import ScenarioError
from ..lifting import lift
from ..measurements import synthesize
from ..monitor import MonitorState
from ..network import load_case, solve_power_flow
from ..solvers import solve
from ._checks import check_int, check_real
from .estimators import ESTIMATORS, StreamRun
from .profiles import Scenario
from .streams import Streams

__all__ = ["METHODS", "LABELS", "Fig6", "fig6_data", "plot_fig6", "Fig7", "fig7_data",
           "plot_fig7", "Fig8", "fig8_data", "plot_fig8", "Fig9", "fig9_data", "plot_fig9",
           "ALARM_WINDOW_S"]

#: An alarm counts for an event if it comes at most this many seconds after it (Fig. 8).
ALARM_WINDOW_S = 4.0

# ---------------------------------------------------------------------- Fig. 6
# Relative error against iteration for the solvers on IEEE 30.  The paper's error measure is
# ||W (Atil (z (x) z) - b)||_2 / ||W b||_2.  IEEE 30 with exact SCADA measurements plus PMUs at
# buses 1, 10, 12 and 27 (sigma recorded 0.01), from a seeded random start
# (v_re ~ U(0.5, 1.5), v_im ~ U(-0.5, 0.5)).  The paper shows ALS, modified ALS and
# Algorithm I; Gauss–Newton and the curvilinear method are added.

METHODS = ("als", "modified-als", "paper", "gauss-newton", "curvilinear")
LABELS = {"als": "ALS", "modified-als": "modified ALS", "paper": "Algorithm I (8)",
          "gauss-newton": "Gauss–Newton", "curvilinear": "curvilinear"}


@dataclass(frozen=True)
class Fig6:
    """The numbers of Fig. 6.

    Attributes
    ----------
    relative_error : dict
        method -> array, entry ``k`` = ``||W eps_k|| / ||W b||`` after ``k`` iterations.
    success : dict
        method -> bool (the solver's own convergence test).
    error_to_truth : dict
        method -> ``max |x - x_true|`` at the end.
    seed : int
        Seed of the random start.
    """

    relative_error: dict
    success: dict
    error_to_truth: dict
    seed: int


def fig6_data(case: str = "case30", pmu=(1, 10, 12, 27), seed: int = 0,
              max_iter: int = 400) -> Fig6:
    """Relative error per iteration of every method of Fig. 6 from one random start."""
    check_int(seed, "seed")
    check_int(max_iter, "max_iter", 1)
    net = load_case(case)
    pf = solve_power_flow(net)
    ms = synthesize(net, pf.V, "scada", pmu=pmu)
    model = build_model(net, ms)
    w = 1.0 / ms.sigma
    rng = np.random.default_rng(seed)
    x0 = np.concatenate([rng.uniform(0.5, 1.5, net.n_bus), rng.uniform(-0.5, 0.5, net.n_bus)])
    scale = float(np.linalg.norm(w * ms.value))
    rel, ok, err = {}, {}, {}
    for m in METHODS:
        opts = {"step": "svd"} if m == "paper" else {}
        res = solve(model, x0, weights=w, method=m, max_iter=max_iter, **opts)
        rel[m] = res.history.cost / scale
        ok[m] = bool(res.success)
        err[m] = float(np.abs(res.x - pf.state).max())
    return Fig6(relative_error=rel, success=ok, error_to_truth=err, seed=seed)


def plot_fig6(fig6: Fig6, path) -> str:
    """Save Fig. 6 as a PNG; returns the path.

    The iteration axis is linear up to 1 and logarithmic beyond (``symlog``), so that the
    methods that converge in a handful of iterations are as readable as the linear ones.
    """
    fig = Figure(figsize=(7.0, 4.4))
    ax = fig.subplots()
    markers = {"als": "^", "modified-als": "s", "paper": "o", "gauss-newton": "x",
               "curvilinear": "d"}
    for m, r in fig6.relative_error.items():
        k = np.arange(r.size)
        # a marker at every one of the first 10 iterates, about 8 per decade beyond
        every = np.unique(np.concatenate([k[:10], np.round(np.geomspace(
            10, max(r.size - 1, 10), 1 + int(8 * np.log10(max(r.size - 1, 10) / 10)))
        ).astype(int)]))
        ax.plot(k, np.maximum(r, 1e-17), marker=markers[m], markevery=list(every[every < r.size]),
                ms=4, lw=1, label=f"{LABELS[m]} ({r.size - 1} it)")
    ax.set_yscale("log")
    ax.set_xscale("symlog", linthresh=1.0, linscale=0.4)
    ax.set_xlim(0, max(r.size for r in fig6.relative_error.values()) * 1.1)
    ticks = [t for t in (0, 1, 2, 5, 10, 20, 50, 100, 200, 400)
             if t <= max(r.size for r in fig6.relative_error.values())]
    ax.set_xticks(ticks, [str(t) for t in ticks])
    ax.set_xlabel("iteration (linear to 1, logarithmic beyond)")
    ax.set_ylabel(r"$\|W(\tilde A (z\otimes z) - b)\|_2 / \|W b\|_2$")
    ax.set_title("IEEE 30, SCADA + PMUs at 1, 10, 12, 27 (random start)")
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    return str(path)


# ---------------------------------------------------------------------- Fig. 7
# Fig. 7 of the paper: roots of f(x) = x^3 - 5x from x0 = 1 (Sec. IV.E, eq. 9).
# Newton-Raphson on f from x0 = 1 cycles 1, -1, 1, ...  Algorithm I (method="paper", unit
# weights) on the lifting x^2 - y = 0, x y - 5x = 0 over z = (x, y, 1) converges, to sqrt(5)
# or to 0 depending on y0.  The paper puts the threshold at y0 = 3.5; measured it is 3.0:
# (x, y) = (1, 3) is a stationary point that is not a root (A^T eps = 0 there).

SQRT5 = float(np.sqrt(5.0))


@dataclass(frozen=True)
class Fig7:
    """The numbers of Fig. 7 (everything :func:`run` plots or prints).

    Attributes
    ----------
    newton_iterates : ndarray
        Newton–Raphson on ``f`` from ``x0 = 1``: ``x_0, x_1, ...``.
    trajectories : dict
        ``y0 -> ndarray (k+1, 2)`` of Algorithm I iterates ``(x_k, y_k)`` from ``(1, y0)``.
    sweep : list of dict
        One row per ``y0`` of the sweep: ``y0, x, y, nit, status, root`` where ``root`` is
        ``"sqrt5"``, ``"0"``, ``"stationary"`` or ``"other"``.
    threshold : float
        Bisection estimate of the smallest ``y0`` that leads to ``sqrt(5)``.
    bracket : tuple of float
        Final bisection bracket ``(lo -> not sqrt5, hi -> sqrt5)``.
    stationary : dict
        Result from ``y0 = 3``: ``x``, ``y``, ``nit``, ``cost``, ``gradient`` (``||A^T eps||``).
    paper_threshold : float
        3.5, as printed.
    """

    newton_iterates: np.ndarray
    trajectories: dict
    sweep: list
    threshold: float
    bracket: tuple
    stationary: dict
    paper_threshold: float = 3.5
    lifted: object = field(default=None, repr=False)


def newton_raphson(x0: float = 1.0, iterations: int = 10) -> np.ndarray:
    """Newton–Raphson on ``x^3 - 5x``: ``x <- x - f(x) / f'(x)``."""
    xs = [float(x0)]
    for _ in range(iterations):
        x = xs[-1]
        xs.append(x - (x**3 - 5 * x) / (3 * x**2 - 5))
    return np.array(xs)


def classify(x: float, y: float, atol: float = 1e-8) -> str:
    if abs(x - SQRT5) <= atol and abs(y - 5.0) <= 10 * atol:
        return "sqrt5"
    if abs(x) <= atol and abs(y) <= atol:
        return "0"
    if abs(x - 1.0) <= 1e-6 and abs(y - 3.0) <= 1e-6:
        return "stationary"
    return "other"


def fig7_data(y0_sweep=None, *, bisect_tol: float = 1e-3, bracket=(2.0, 5.0),
        trajectory_y0=(2.5, 3.0, 3.5, 5.0), newton_iterations: int = 10) -> Fig7:
    """Reproduce Fig. 7 and measure the ``y0`` threshold.

    Parameters
    ----------
    y0_sweep : array_like, optional
        Starts of ``y`` for the sweep table (default ``0, 0.25, ..., 6``).
    bisect_tol : float
        Width of the final bisection bracket of the threshold.
    bracket : (float, float)
        Initial bracket; its ends must lead to ``0`` and to ``sqrt(5)``.
    trajectory_y0 : sequence of float
        Starts whose Algorithm I iterates are recorded (the curves of the figure).
    newton_iterations : int

    Returns
    -------
    Fig7
    """
    check_real(bisect_tol, "bisect_tol", positive=True)
    lifted = lift("x**3 - 5*x", "x")  # y1 = x**2: x**2 - y1 = 0, x*y1 - 5*x = 0 (eq. 9)

    def algorithm_one(y0, record=False):
        path = [(1.0, float(y0))]
        cb = (lambda k, z, cost: path.append((float(z[0]), float(z[1])))) if record else None
        res = lifted.solve([1.0], [y0], method="paper", callback=cb)
        return res, np.array(path)

    trajectories = {float(y0): algorithm_one(y0, record=True)[1] for y0 in trajectory_y0}
    if y0_sweep is None:
        y0_sweep = np.arange(0.0, 6.0 + 1e-9, 0.25)
    sweep = []
    for y0 in np.asarray(y0_sweep, dtype=float):
        res, _ = algorithm_one(y0)
        x, y = res.x
        sweep.append({"y0": float(y0), "x": float(x), "y": float(y), "nit": res.nit,
                      "status": res.status, "root": classify(x, y)})

    def to_sqrt5(y0):
        res, _ = algorithm_one(y0)
        return classify(*res.x) == "sqrt5"

    lo, hi = map(float, bracket)
    if to_sqrt5(lo) or not to_sqrt5(hi):
        raise ScenarioError(f"`bracket` {bracket} must lead to 0 (or stall) at its lower end "
                         f"and to sqrt(5) at its upper end")
    while hi - lo > bisect_tol:
        mid = 0.5 * (lo + hi)
        if to_sqrt5(mid):
            hi = mid
        else:
            lo = mid

    res3, _ = algorithm_one(3.0)
    z3 = lifted.lift_point(res3.x[:1])
    z3[1] = res3.x[1]
    z3 = np.append(z3, 1.0)
    A = lifted.model.jacobian(z3).toarray()
    eps = lifted.model.b - lifted.model.evaluate(z3)
    stationary = {"x": float(res3.x[0]), "y": float(res3.x[1]), "nit": res3.nit,
                  "cost": float(res3.cost), "gradient": float(np.linalg.norm(A.T @ eps))}
    return Fig7(newton_iterates=newton_raphson(1.0, newton_iterations),
                trajectories=trajectories, sweep=sweep, threshold=0.5 * (lo + hi),
                bracket=(lo, hi), stationary=stationary, lifted=lifted)


def plot_fig7(out: Fig7, path) -> Path:
    """Save the two panels of Fig. 7 (iterates; ``y0 -> root`` map) to ``path``."""
    fig = Figure(figsize=(11, 4.2))
    ax1, ax2 = fig.subplots(1, 2)
    k = np.arange(out.newton_iterates.size)
    ax1.plot(k, out.newton_iterates, "k--o", ms=4, label="Newton–Raphson")
    for y0, xy in out.trajectories.items():
        ax1.plot(np.arange(len(xy)), xy[:, 0], "-", label=f"Algorithm I, $y_0$ = {y0:g}")
    ax1.axhline(SQRT5, color="grey", lw=0.5)
    ax1.set_xlim(0, 60)
    ax1.set_xlabel("iteration")
    ax1.set_ylabel("$x_k$")
    ax1.set_title("$x^3 - 5x$ from $x_0 = 1$")
    ax1.legend(fontsize=8)
    y0 = [r["y0"] for r in out.sweep]
    xf = [r["x"] for r in out.sweep]
    ax2.plot(y0, xf, "o")
    ax2.axvline(out.threshold, color="C3", label=f"measured threshold {out.threshold:.3f}")
    ax2.axvline(out.paper_threshold, color="grey", ls=":", label="paper: 3.5")
    ax2.set_xlabel("$y_0$")
    ax2.set_ylabel("root reached by Algorithm I")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


# ---------------------------------------------------------------------- Fig. 8
# Fig. 8 of the paper: the monitor on the measured Im V at bus 12 of IEEE 30 while a wind
# turbine at bus 4 injects more than expected between 2 s and 14 s.


@dataclass(frozen=True, eq=False)
class Fig8:
    """The numbers of Fig. 8 (everything :func:`plot_fig8` draws and the summary reports).

    Attributes
    ----------
    t : ndarray
        Sample times (s), warm-up included.
    dimension, dimension_updated : ndarray
        The monitor's dimension (step 1) and whether it was recomputed at that sample.
    exponent : ndarray
        The latest Lyapunov exponent (step 3, 1/s; NaN before the first after an alarm).
    alarms : list of float
        Alarm times (step 2).
    events : tuple of float
        Times at which the wind switches on and off (the truth).
    warmup : tuple of float
        ``(t_first, 0)``: the monitor's warm-up before the reported span.
    alarm_delays : list
        Per event, the delay of the first alarm after it (None if none came).
    alarms_outside_events : list of float
        Alarms not within :data:`ALARM_WINDOW_S` after an event (false alarms; an alarm
        before the first event among them).
    exponents : list of dict
        Per alarm: ``alarm_s``, ``first_exponent_s`` (time of the first exponent),
        ``exponent_per_s``, ``relevant_data_s`` (``1 / lambda`` if positive, else None) and
        ``median_exponent_until_next_event`` (the median of the exponents until the next
        alarm, which restarts the data of step 3).
    """

    t: np.ndarray = field(repr=False)
    dimension: np.ndarray = field(repr=False)
    dimension_updated: np.ndarray = field(repr=False)
    exponent: np.ndarray = field(repr=False)
    alarms: list
    events: tuple
    warmup: tuple
    alarm_delays: list
    alarms_outside_events: list
    exponents: list

    def summary(self) -> dict:
        """The JSON-able numbers (``summary.json["fig8"]``)."""
        return {"alarms_s": list(self.alarms), "events_s": list(self.events),
                "alarm_delays_s": list(self.alarm_delays),
                "alarms_outside_events": list(self.alarms_outside_events),
                "exponents": list(self.exponents),
                "run_span_s": [float(self.t[0]), float(self.t[-1])]}


def fig8_data(monitor, scenario: Scenario) -> Fig8:
    """Alarms, delays, false alarms and exponents of a monitor run over ``scenario``.

    Parameters
    ----------
    monitor : sequence of MonitorState
        One state per sample, in time order (``StreamRun.monitor``, or the results of
        :meth:`SituationalAwareness.update` fed by hand).
    scenario : Scenario
        Gives the event times.
    """
    if not isinstance(scenario, Scenario):
        raise ScenarioError(f"`scenario` must be a Scenario; got {type(scenario).__name__}")
    mon = list(monitor) if hasattr(monitor, "__iter__") else None
    if not mon or not all(isinstance(s, MonitorState) for s in mon):
        raise ScenarioError("`monitor` must be a non-empty sequence of MonitorState "
                            "(e.g. StreamRun.monitor)")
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
    events = tuple(float(e) for e in scenario.events)
    delays = [min([a - e for a in alarms if a >= e], default=None) for e in events]
    outside = [a for a in alarms if not any(0 <= a - e <= ALARM_WINDOW_S for e in events)]
    t = np.array([s.t for s in mon])
    return Fig8(t=t, dimension=np.array([s.dimension for s in mon]),
                dimension_updated=np.array([s.dimension_updated for s in mon]),
                exponent=np.array([s.exponent for s in mon]), alarms=alarms, events=events,
                warmup=(float(t[0]), 0.0), alarm_delays=delays, alarms_outside_events=outside,
                exponents=exps)


def plot_fig8(f8: Fig8, path, *, paper_exponents=(0.17, 0.08)) -> str:
    """Save Fig. 8 (dimension; exponent) as a PNG; returns the path.

    Upper panel: the dimension of step 1 at each recomputation.  Lower panel: the exponent
    of step 3 at each recomputation (the monitor computes it only after an alarm), the
    first one after each alarm marked and labelled, and the paper's values as reference
    lines.  Both panels: the wind event (truth), the warm-up and the alarms.
    """
    fig = Figure(figsize=(8.5, 6.2))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    upd = f8.dimension_updated
    a1.plot(f8.t[upd], f8.dimension[upd], ".-", ms=3, lw=0.8, color="C0")
    a1.set_ylabel("correlation dimension\n(fixed radius band)")
    lam = f8.exponent
    new = np.isfinite(lam) & ~np.isclose(lam, np.r_[np.nan, lam[:-1]], equal_nan=True)
    a2.plot(f8.t[new], lam[new], "o", ms=3.5, color="C1")
    for e in f8.exponents:
        a2.plot(e["first_exponent_s"], e["exponent_per_s"], "*", ms=12, color="C3", mec="k",
                mew=0.5, zorder=5)
        a2.annotate(f"{e['exponent_per_s']:.2f} /s", (e["first_exponent_s"],
                                                      e["exponent_per_s"]),
                    xytext=(6, 6), textcoords="offset points", fontsize=8)
    for v in paper_exponents:
        a2.axhline(v, color="grey", ls="--", lw=0.8)
    a2.axhline(0, color="k", lw=0.5)
    a2.set_ylabel("Lyapunov exponent [1/s]")
    a2.set_xlabel("time [s]")
    for ax in (a1, a2):
        ax.axvspan(*f8.events, color="tab:green", alpha=0.12)
        ax.axvspan(*f8.warmup, color="grey", alpha=0.12)
        for a in f8.alarms:
            ax.axvline(a, color="r", lw=1)
    a1.set_title("IEEE 30: monitor on the measured Im V at bus 12")
    bands = [Patch(color="tab:green", alpha=0.3, label="wind at bus 4 (truth)"),
             Patch(color="grey", alpha=0.3, label="monitor warm-up (before t = 0)"),
             Line2D([], [], color="r", lw=1, label="alarm (step 2)")]
    a1.legend(handles=[Line2D([], [], color="C0", marker=".", lw=0.8,
                              label="dimension (step 1)")] + bands,
              fontsize=7, loc="lower left", framealpha=0.9)
    a2.legend(handles=[Line2D([], [], color="C1", marker="o", ls="", ms=3.5,
                              label="exponent (step 3, after an alarm)"),
                       Line2D([], [], color="C3", marker="*", ls="", ms=10, mec="k",
                              label="first exponent after each alarm"),
                       Line2D([], [], color="grey", ls="--", lw=0.8,
                              label="paper: " + ", ".join(f"{v:g}" for v in paper_exponents)
                              + " /s")],
              fontsize=7, loc="upper left", framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    return str(path)


# ---------------------------------------------------------------------- Fig. 9
# Fig. 9 of the paper: ||v_est - v0|| / ||v_ref - v0|| over the SCADA interval at the wind
# onset (v0 the truth at the scan, v_ref the flat profile), and, not in the paper, every
# estimator's error against the truth over the reported span t >= 0.

#: Windows of the error table: name -> (start, end) relative to the wind events (on, off).
_WINDOWS = ("all_t>=0", "before_wind", "wind_onset_2s", "wind_event", "after_wind")
_COLORS = {name: f"C{i}" for i, name in enumerate(ESTIMATORS)}


@dataclass(frozen=True, eq=False)
class Fig9:
    """The numbers of Fig. 9.

    Attributes
    ----------
    interval_frames : tuple of int
        ``(k0, k1)``: the frames of the SCADA interval that contains the wind onset.
    scan_time : float
        Time of the scan at ``k0`` (s).
    change_of_voltage : dict
        ``"truth"`` and each estimator of the main run -> array over ``k0 .. k1 - 1``.
    t : ndarray
        Times of the reported span (``t >= 0``).
    error_to_truth : dict
        Curve label -> ``||v_est - v_true||_2`` over ``t``; a label is the estimator name in
        the main run, ``"name (solver)"`` in the others.
    errors : dict
        Curve label -> mean error in each window (``all_t>=0``, ``before_wind``,
        ``wind_onset_2s``, ``wind_event``, ``after_wind``) and ``median_frame_ms``,
        ``failed_frames``, ``median_iterations`` over ``t >= 0``.
    events : tuple of float
    main_method : str
    """

    interval_frames: tuple
    scan_time: float
    change_of_voltage: dict = field(repr=False)
    t: np.ndarray = field(repr=False)
    error_to_truth: dict = field(repr=False)
    errors: dict = field(repr=False)
    events: tuple = ()
    main_method: str = "paper"

    def summary(self) -> dict:
        """The JSON-able numbers (``summary.json["fig9"]``)."""
        # among the curves with a mean (NaN where a window has frames a run did not
        # estimate); None if none has one
        onset = {n: e["wind_onset_2s"] for n, e in self.errors.items()
                 if np.isfinite(e["wind_onset_2s"])}
        event = {n: e["wind_event"] for n, e in self.errors.items()
                 if np.isfinite(e["wind_event"])}
        return {"estimator_errors": self.errors,
                "best_during_wind_event": min(event, key=event.get, default=None),
                "best_at_wind_onset": min(onset, key=onset.get, default=None),
                "change_of_voltage_end_of_interval":
                    {n: float(c[-1]) for n, c in self.change_of_voltage.items()},
                "interval_frames": list(self.interval_frames)}


def fig9_data(runs: dict, scenario: Scenario, streams: Streams) -> Fig9:
    """Change of voltage at the wind onset and error tables of every run in ``runs``.

    ``runs`` maps a solver label to a :class:`StreamRun` over ``streams``; the first is the
    main run (its estimators carry their bare names).  Streams not made from ``scenario``
    (other times or voltages), or a run over another scenario or other SCADA scans than
    ``streams``, are a :class:`ScenarioError`.
    """
    if not isinstance(runs, dict) or not runs \
            or not all(isinstance(r, StreamRun) for r in runs.values()):
        raise ScenarioError("`runs` must be a non-empty dict of label -> StreamRun")
    if not isinstance(scenario, Scenario) or not isinstance(streams, Streams):
        raise ScenarioError(f"fig9_data needs the Scenario and the Streams of the runs; got "
                            f"{type(scenario).__name__} and {type(streams).__name__}")
    # the truth of the change of voltage (scenario), the scans (streams) and each run's own
    # truth (its errors) must be one scenario's
    if streams.scenario is not scenario and not (
            np.array_equal(streams.scenario.t, scenario.t)
            and np.array_equal(streams.scenario.V, scenario.V)):
        raise ScenarioError("`streams` were not made from `scenario` (other times or voltages)")
    for label, run in runs.items():
        if run.streams is not streams and not (
                np.array_equal(run.streams.scada_frames, streams.scada_frames)
                and np.array_equal(run.streams.scenario.t, scenario.t)
                and np.array_equal(run.streams.scenario.V, scenario.V)):
            raise ScenarioError(f"`runs[{label!r}]` ran over other streams than `streams` "
                                "(another scenario or other SCADA scans)")
    main_label = next(iter(runs))
    main = runs[main_label]
    on, off = (float(e) for e in scenario.events)
    frames = streams.scada_frames
    # the last scan at or before the onset: the interval [k0, k1) contains it
    s = int(np.searchsorted(scenario.t[frames], on + 1e-9, side="right")) - 1
    if s < 0:
        raise ScenarioError(f"no SCADA scan at or before the wind onset {on} s")
    k0 = int(frames[s])
    k1 = int(frames[s + 1]) if s + 1 < frames.size else scenario.t.size
    N = scenario.net.n_bus
    truth = np.concatenate([scenario.V.real, scenario.V.imag], 1)
    v0 = truth[k0]
    den = np.linalg.norm(np.concatenate([np.ones(N), np.zeros(N)]) - v0)
    curves = {"truth": np.linalg.norm(truth[k0:k1] - v0, axis=1) / den}
    for name in main.states:
        curves[name] = np.linalg.norm(main.states[name][k0:k1] - v0, axis=1) / den
    t = scenario.t
    m = t >= 0
    windows = {"all_t>=0": m, "before_wind": m & (t < on),
               "wind_onset_2s": (t >= on) & (t < on + 2), "wind_event": (t >= on) & (t < off),
               "after_wind": t >= off}
    err_curves, table = {}, {}
    for label, run in runs.items():
        for name in run.states:
            key = name if label == main_label else f"{name} ({label})"
            err = run.error_to_truth(name)
            err_curves[key] = err[m]
            row = {w: float(err[windows[w]].mean()) for w in _WINDOWS}
            row["median_frame_ms"] = float(np.median(run.seconds[name][m]) * 1e3)
            row["failed_frames"] = int(run.failures[name][m].sum())
            row["median_iterations"] = float(np.median(run.iterations[name][m]))
            table[key] = row
    return Fig9(interval_frames=(k0, k1), scan_time=float(t[k0]), change_of_voltage=curves,
                t=t[m], error_to_truth=err_curves, errors=table, events=(on, off),
                main_method=main_label)


def plot_fig9(f9: Fig9, path) -> str:
    """Save Fig. 9 (change of voltage; error against the truth) as a PNG; returns the path.

    One colour per estimator; solid lines are the main run, dotted lines the same estimator
    with the other solver.  The legends sit below the panels so that no curve is hidden.
    """
    fig = Figure(figsize=(12, 5.0))
    a1, a2 = fig.subplots(1, 2)
    curves = dict(f9.change_of_voltage)
    idx = np.arange(f9.interval_frames[1] - f9.interval_frames[0])
    a1.plot(idx, curves.pop("truth"), "k-", lw=2.2, label="truth")
    for name, c in curves.items():
        a1.plot(idx, c, lw=1.1, color=_COLORS.get(name), label=name)
    a1.set_xlabel(f"PMU sample since the SCADA scan at t = {f9.scan_time:.1f} s (30 Hz)")
    a1.set_ylabel(r"$\|v_{est} - v_0\| / \|v_{ref} - v_0\|$")
    a1.set_title("change of voltage after the wind onset (paper Fig. 9)", fontsize=10)
    a1.text(0.98, 0.03, r"$v_0$: truth at the scan;  $v_{ref}$: flat profile (1 + j0)",
            transform=a1.transAxes, ha="right", va="bottom", fontsize=8)
    a1.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=5,
              frameon=False)
    for key, err in f9.error_to_truth.items():
        name, _, other = key.partition(" (")
        a2.semilogy(f9.t, err, ":" if other else "-", lw=1.3 if other else 0.8,
                    color=_COLORS.get(name), label=key)
    a2.axvspan(*f9.events, color="tab:green", alpha=0.12)
    a2.set_xlabel("time [s]")
    a2.set_ylabel(r"$\|v_{est} - v_{true}\|_2$ [p.u.]")
    a2.set_title("error against the truth (not in the paper)", fontsize=10)
    handles, labels = a2.get_legend_handles_labels()
    handles.append(Patch(color="tab:green", alpha=0.3))
    labels.append(f"wind at bus 4 ({f9.events[0]:g}–{f9.events[1]:g} s, truth)")
    a2.legend(handles, labels, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16),
              ncol=3, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    return str(path)
