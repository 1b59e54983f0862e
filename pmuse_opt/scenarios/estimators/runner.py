r"""Run the streaming estimators over every frame of a stream, with the monitor.

At every SCADA scan all estimators start from the same *scan estimate* ``v_s``: the WLS
estimate from the fresh scan plus the PMU frame of that instant (paper §III.B: "estimate the
voltages when data from SCADA and PMUs are available"), solved by ``"curvilinear"`` from the
previous scan estimate.  Between scans each estimator of :data:`~.registry.ESTIMATORS`
updates on its own (see their modules).

The monitor is a :class:`~pmuse_opt.monitor.SituationalAwareness` fed with the measured
imaginary part of the voltage at ``monitor_bus`` (paper §V.A: bus 12 of IEEE 30) at every
frame; its weight factor reaches the estimators as ``Frame.scada_weight``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from numbers import Integral

import numpy as np
from tqdm.auto import tqdm

from ...build import build_model
from ...errors import ScenarioError
from ...measurements import MeasurementSet
from ...measurement_files import VM_MAX
from ...monitor import SituationalAwareness
from ...solvers import CRITERIA, METHODS, SolvePlan, solve
from ...tracking import DROPOUT_VM, voltage_phasor_rows
from .._checks import check_flag, check_int, check_real
from ..streams import Streams
from .base import Frame, StreamSetup, targets_of
from .registry import ESTIMATORS

__all__ = ["StreamRun", "run_estimators", "scenario_monitor", "monitor_states"]


def scenario_monitor(rate: float = 30.0) -> SituationalAwareness:
    """The monitor of the scenarios: a 4 s window, updated every 6 samples.

    The defaults of :class:`SituationalAwareness` (10 s window, 16 s refractory period)
    cannot alarm twice 12 s apart; a 4 s window (120 samples at 30 Hz) with 6 estimates of
    history and 2 consecutive exceedances gives a refractory period of
    ``120 + 7 * 6 = 162`` samples (5.4 s).
    """
    rate = check_real(rate, "rate", positive=True)
    if not round(4 * rate) >= 30:  # the monitor's shortest window (SituationalAwareness)
        raise ScenarioError(f"the scenario monitor's 4 s window needs at least 30 samples, a "
                            f"rate of 7.5 Hz or more; got {rate} Hz (pass a `monitor` of "
                            f"your own)")
    return SituationalAwareness(window=int(round(4 * rate)), every=6, min_history=6,
                                persistence=2)


def monitor_states(streams: Streams, *, monitor=None, monitor_bus: int = 12) -> list:
    """The monitor alone over ``streams``: one MonitorState per frame, as in a run.

    Feeds ``monitor`` (a fresh one, default :func:`scenario_monitor`) with the measured ``v_im`` at
    ``monitor_bus``, marking the SCADA scan frames, exactly as :func:`run_estimators` does,
    without estimating anything (the alarm statistics of Fig. 8 need only this).
    """
    _, _, col, monitor = _checked(streams, None, "paper", monitor, monitor_bus, 1, 0, False)
    scans = set(int(f) for f in streams.scada_frames)
    return [monitor.update(float(t), float(v), scada=k in scans)
            for k, (t, v) in enumerate(zip(streams.scenario.t, _monitor_signal(streams, col)))]


def _monitor_signal(streams: Streams, col: int) -> np.ndarray:
    """The monitored ``v_im`` (column ``col`` of ``pmu_values``) per frame, a dropout of its
    PMU (voltage phasor below :data:`~pmuse_opt.tracking.DROPOUT_VM` p.u.) held at the
    last reading before it (the first reading before any): the monitor takes a dropout's
    frames as held values (:meth:`~pmuse_opt.monitor.SituationalAwareness.update`); a zero
    there, a step of the whole reading, raised a false alarm."""
    values = np.asarray(streams.pmu_values, dtype=float)
    re, im = voltage_phasor_rows(streams.pmu)
    re = re[im == col]
    v = values[:, col]
    if not re.size:
        return v
    ok = np.hypot(values[:, re[0]], v) >= DROPOUT_VM
    if ok.all() or not ok.any():  # every frame a dropout: refused by run_estimators
        return v
    last = np.maximum.accumulate(np.where(ok, np.arange(v.size), -1))
    return v[np.where(last >= 0, last, np.flatnonzero(ok)[0])]


@dataclass(frozen=True, eq=False)
class StreamRun:
    """Estimates of every estimator at every frame.

    Attributes
    ----------
    streams : Streams
    states : dict
        name -> array (n_frames, 2N) of Cartesian estimates (NaN before ``start``).
    seconds : dict
        name -> array (n_frames,) wall time per frame: at a scan, the scan estimate plus the
        estimator's own preparation; the monitor's time (``monitor_seconds``) is added for the
        estimators that use its weight (``"proposed"``).
    monitor : list of MonitorState
        One per frame, from frame 0.
    monitor_seconds : ndarray
    scada_weight : ndarray
        The monitor's factor for the SCADA weights at each frame (used by ``"proposed"``).
    iterations : dict
        name -> array of solver iterations per frame (0 for the closed-form updates).
    failures : dict
        name -> boolean array, True where the frame's solver did not report success
        (e.g. Algorithm I hitting ``max_iter``); the estimate is then its last iterate.
    method : str
        Solver of the estimators with ``uses_solver``.
    start : int
        First estimated frame (a scan frame); the monitor runs from frame 0.
    answered_scan : tuple of str
        Estimators that answered the scan frames with their own estimate
        (``answers_scan``); the others report ``v_s`` there.
    """

    streams: Streams = field(repr=False)
    states: dict = field(repr=False)
    seconds: dict = field(repr=False)
    monitor: list = field(repr=False)
    monitor_seconds: np.ndarray = field(repr=False)
    scada_weight: np.ndarray = field(repr=False)
    iterations: dict = field(repr=False)
    failures: dict = field(repr=False)
    method: str = "paper"
    start: int = 0
    answered_scan: tuple = ()

    def _states_of(self, name) -> np.ndarray:
        """``states[name]``; ScenarioError naming ``name`` if this run has no such estimator."""
        if not isinstance(name, str) or name not in self.states:
            raise ScenarioError(f"estimator {name!r} is not in this run; it ran "
                                f"{tuple(self.states)}")
        return self.states[name]

    def voltages(self, name: str) -> np.ndarray:
        """Complex bus voltages ``v_x + j v_y`` of estimator ``name``, (n_frames, N)."""
        s = self._states_of(name)
        N = s.shape[1] // 2
        return s[:, :N] + 1j * s[:, N:]

    def error_to_truth(self, name: str) -> np.ndarray:
        """``||v_est - v_true||_2`` per frame (Cartesian, p.u.; NaN before ``start``)."""
        truth = np.concatenate([self.streams.scenario.V.real, self.streams.scenario.V.imag], 1)
        return np.linalg.norm(self._states_of(name) - truth, axis=1)


def _check_names(names) -> tuple:
    if names is None:
        return tuple(ESTIMATORS)
    if isinstance(names, str) or not hasattr(names, "__iter__"):
        raise ScenarioError(f"`names` must be a sequence of estimator names (some of "
                            f"{tuple(ESTIMATORS)}); got {names!r}")
    names = tuple(names)
    unknown = [n for n in names if not isinstance(n, str) or n not in ESTIMATORS]
    if unknown:
        raise ScenarioError(f"unknown estimator(s) {unknown}; expected some of "
                            f"{tuple(ESTIMATORS)}")
    if not names or len(set(names)) != len(names):
        raise ScenarioError(f"`names` must list distinct estimators, at least one; got {names}")
    return names


def _check_stream_arrays(streams: Streams) -> None:
    """The arrays of a (possibly hand-built) :class:`Streams` against its measurement sets
    and scenario: shapes, finite values (no estimator takes a missing value, so a dropped
    frame given as NaN is refused), and scan frames that are integers, strictly increasing
    and within the stream."""
    n_frames = streams.scenario.t.size
    for what, values, ms, rows, row in (
            ("pmu_values", streams.pmu_values, streams.pmu, n_frames, "frame"),
            ("scada_values", streams.scada_values, streams.scada,
             np.size(streams.scada_frames), "scan")):
        values = np.asarray(values)
        if values.dtype.kind not in "iuf" or values.shape != (rows, len(ms)):
            raise ScenarioError(f"`streams.{what}` must be a real array of shape ({rows}, "
                                f"{len(ms)}) (one row per {row}, one column per measurement); "
                                f"got {values.dtype} {values.shape}")
        bad = np.argwhere(~np.isfinite(values))
        if bad.size:
            k, j = (int(i) for i in bad[0])
            raise ScenarioError(f"`streams.{what}` must be finite; {row} {k}, {ms.describe(j)} "
                                f"is {values[k, j]} (the estimators take no missing values)")
    frames = np.asarray(streams.scada_frames)
    if frames.ndim != 1 or frames.dtype.kind not in "iu" or (
            frames.size and (frames.min() < 0 or frames.max() >= n_frames
                             or np.any(np.diff(frames) <= 0))):
        raise ScenarioError(f"`streams.scada_frames` must be strictly increasing integer frame "
                            f"indices in [0, {n_frames - 1}]; got {frames!r}")


def _check_dropouts(streams: Streams, names: tuple, start: int) -> None:
    """A PMU whose voltage phasor reads below :data:`~pmuse_opt.tracking.DROPOUT_VM` p.u.
    in a frame from ``start`` on is a dropout filled with zeros (as the tracker reads it):
    refused when an estimator of ``names`` does not take dropouts (``takes_dropouts``: the
    snapshot estimators would paste or fit the zeros), and a frame whose every PMU is one
    always (nothing to estimate from).  Frames before ``start`` only feed the monitor,
    which holds the last reading over a dropout (:func:`_monitor_signal`).  A voltage
    phasor part above :data:`~pmuse_opt.measurement_files.VM_MAX` p.u. in any frame is
    refused for every estimator (kV read as p.u.; the tracker refused it mid-run)."""
    pmu = streams.pmu
    values = np.asarray(streams.pmu_values, dtype=float)
    parts = np.flatnonzero(np.isin(np.asarray(pmu.kind), ("v_re", "v_im")))
    big = np.argwhere(np.abs(values[:, parts]) > VM_MAX)
    if big.size:
        k, c = (int(i) for i in big[0])
        raise ScenarioError(f"`streams.pmu_values`: frame {k}, row {int(parts[c])} "
                            f"({pmu.describe(int(parts[c]), streams.scenario.net)}) is a "
                            f"voltage phasor part of {values[k, parts[c]]:.6g} p.u., above "
                            f"{VM_MAX:g} p.u.: is the unit right (kV read as p.u.)?")
    re, im = voltage_phasor_rows(pmu)
    if not re.size:
        return
    low = np.hypot(values[:, re], values[:, im]) < DROPOUT_VM
    low[:start] = False
    if not low.any():
        return
    k, g = (int(i) for i in np.argwhere(low)[0])
    bus = int(pmu.bus[re[g]])
    blind = [n for n in names if not ESTIMATORS[n].takes_dropouts]
    if blind:
        raise ScenarioError(f"`streams.pmu_values`: frame {k}, the PMU at bus {bus} reads "
                            f"|V| = {np.hypot(values[k, re[g]], values[k, im[g]]):.3g} p.u., "
                            f"below {DROPOUT_VM} (a dropout filled with zeros); {blind} take "
                            f"no dropouts (run names=('tracking',), or fill the frame, e.g. "
                            f"with the previous one)")
    whole = np.flatnonzero(low.all(axis=1))
    net = streams.scenario.net
    # no row left at such a frame: every PMU row metered at a bus with a voltage phasor
    if whole.size and np.isin(pmu.located_at(net), net.bus_positions(pmu.bus[re])).all():
        raise ScenarioError(f"`streams.pmu_values`: every PMU of frame {int(whole[0])} reads "
                            f"below {DROPOUT_VM} p.u. (a dropped frame filled with zeros); "
                            f"every frame needs a PMU reading (fill it, e.g. with the "
                            f"previous frame)")


def _checked(streams, names, method, monitor, monitor_bus, max_iter, start, progress):
    """Validate the arguments of :func:`run_estimators`; return names, start, the PMU column
    of the monitored signal and the monitor."""
    if not isinstance(streams, Streams):
        raise ScenarioError(f"`streams` must be a Streams (from make_streams); got "
                            f"{type(streams).__name__}")
    _check_stream_arrays(streams)
    names = _check_names(names)
    if not isinstance(method, str) or method not in METHODS:
        raise ScenarioError(f"`method` must be one of {sorted(METHODS)}; got {method!r}")
    if method not in CRITERIA["wls"]:
        raise ScenarioError(f"`method` {method!r} does not minimise the WLS objective the "
                            f"estimators solve; use one of {CRITERIA['wls']}")
    check_int(max_iter, "max_iter", 1)
    if monitor is not None and not isinstance(monitor, SituationalAwareness):
        raise ScenarioError(f"`monitor` must be a SituationalAwareness or None; got "
                            f"{type(monitor).__name__}")
    if monitor is not None and monitor.samples_seen:  # its lag, history, alarms: another's
        raise ScenarioError(f"`monitor` must be fresh; it has been fed {monitor.samples_seen} "
                            f"samples already (the last at t = {monitor.last_time:g}): pass "
                            f"a new SituationalAwareness")
    check_flag(progress, "progress")
    pmu = streams.pmu
    pmu_buses = sorted(set(pmu.bus[pmu.kind == "v_im"].tolist()))
    if isinstance(monitor_bus, (bool, np.bool_)) or not isinstance(monitor_bus, Integral) \
            or int(monitor_bus) not in pmu_buses:
        raise ScenarioError(f"`monitor_bus` {monitor_bus!r} has no PMU (PMU buses: "
                            f"{pmu_buses})")
    n_frames = streams.n_frames
    scan_frames = [int(f) for f in streams.scada_frames]
    if not scan_frames or scan_frames[0] != 0:
        raise ScenarioError("the stream must start with a SCADA scan at frame 0; its first "
                            f"scan is at frame {scan_frames[0] if scan_frames else None}")
    start = check_int(start, "start", 0, n_frames - 1)
    if start not in scan_frames:
        raise ScenarioError(f"`start` {start} is not a SCADA scan frame (scans at frames "
                            f"{scan_frames[:4]}{' ...' if len(scan_frames) > 4 else ''})")
    mon_col = int(np.flatnonzero((pmu.kind == "v_im") & (pmu.bus == monitor_bus))[0])
    monitor = scenario_monitor(streams.scenario.rate) if monitor is None else monitor
    return names, start, mon_col, monitor


def run_estimators(streams: Streams, *, names=None, method: str = "paper", monitor=None,
                   monitor_bus: int = 12, max_iter: int = 300, start: int = 0,
                   progress: bool = False, fast_frames: bool = True,
                   xtol: float = 1e-12) -> StreamRun:
    """Run the estimators over every frame of ``streams``.

    Parameters
    ----------
    streams : Streams
        Must start with a SCADA scan at frame 0; a hand-built one (``dataclasses.replace``)
        needs one finite row of ``pmu_values`` per instant of its scenario, one of
        ``scada_values`` per scan, and strictly increasing ``scada_frames``.  A PMU whose
        voltage phasor reads below :data:`~pmuse_opt.tracking.DROPOUT_VM` p.u. (a dropout
        filled with zeros) at a frame from ``start`` on is taken only by ``"tracking"``,
        which leaves it out; with any other estimator such a stream is refused, and a frame
        whose every PMU is a dropout always, as a voltage phasor part above
        :data:`~pmuse_opt.measurement_files.VM_MAX` (3) p.u. (kV read as p.u.).
    names : sequence of str, optional
        Estimators to run, names of :data:`~.registry.ESTIMATORS` (default all).
    method : str
        Solver of the estimators that solve a WLS problem per frame (``"hybrid"``,
        ``"proposed"``), a WLS method (``pmuse_opt.solvers.CRITERIA["wls"]``); default ``"paper"``
        (Algorithm I).  The scan estimates always use ``"curvilinear"``.
    monitor : SituationalAwareness, optional
        A fresh monitor (one already fed is refused); default :func:`scenario_monitor` at
        the scenario's rate.
    monitor_bus : int
        Bus whose measured ``v_im`` feeds the monitor (needs a PMU there); the default 12
        is the paper's (IEEE 30): give a PMU bus of your own case.  A dropout of its PMU
        (above) is fed to the monitor as the last reading before it.
    max_iter : int
        Iteration limit of ``method`` per frame.
    start : int
        First frame to estimate, a SCADA scan frame (default 0).  The monitor is fed from
        frame 0 whatever ``start`` is, so a warm-up before ``start`` trains it without
        costing estimates.
    progress : bool
        Show a tqdm bar over the frames.
    fast_frames : bool
        Solve the frames of ``"hybrid"`` and ``"proposed"`` with a
        :class:`~pmuse_opt.solvers.frames.FrameSolver` when ``method`` is ``"curvilinear"``
        or ``"gauss-newton"`` (the same iterates as :func:`pmuse_opt.solve`, set up once);
        False: :func:`pmuse_opt.solve` at every frame.  Algorithm I always uses ``solve``.
    xtol : float
        Step tolerance of ``method`` per frame (``xtol`` of :func:`pmuse_opt.solve`); the
        default 1e-12 resolves the WLS minimiser far below the measurement noise, a stream
        may take 1e-8.

    Returns
    -------
    StreamRun

    Raises
    ------
    ScenarioError
        On any invalid argument (a dropout as above), before the first frame.
    """
    check_flag(fast_frames, "fast_frames")
    xtol = check_real(xtol, "xtol", nonnegative=True)
    names, start, mon_col, monitor = _checked(streams, names, method, monitor, monitor_bus,
                                              max_iter, start, progress)
    _check_dropouts(streams, names, start)
    # Models built once; only targets and weights change from frame to frame.
    net, pmu, scada = streams.scenario.net, streams.pmu, streams.scada
    ms_scan = MeasurementSet.concat([scada, pmu])
    model = build_model(net, ms_scan)
    scan_targets = targets_of(ms_scan)  # a correlated pair's second row whitened
    setup = StreamSetup(streams=streams, model=model, w_scada=1.0 / scada.sigma,
                        w_pmu=1.0 / pmu.sigma, method=method, max_iter=max_iter,
                        fast_frames=bool(fast_frames), xtol=xtol)
    w_scan = np.concatenate([setup.w_scada, setup.w_pmu])
    mon_values = _monitor_signal(streams, mon_col)
    estimators = {n: ESTIMATORS[n](setup) for n in names}

    n_frames = streams.n_frames
    nan_state = np.full(2 * net.n_bus, np.nan)
    states = {n: np.tile(nan_state, (n_frames, 1)) for n in names}
    seconds = {n: np.zeros(n_frames) for n in names}
    iters = {n: np.zeros(n_frames, dtype=int) for n in names}
    failed = {n: np.zeros(n_frames, dtype=bool) for n in names}
    mstates, msecs, wfac = [], np.zeros(n_frames), np.ones(n_frames)
    v_s = net.flat_state()
    is_scan = np.zeros(n_frames, dtype=bool)
    is_scan[streams.scada_frames] = True
    scan_plan = SolvePlan(model)  # the scan estimates' symbolic work, once per run
    for k in tqdm(range(n_frames), desc="estimators", unit="frame", leave=False,
                  disable=not progress):
        pm = streams.pmu_values[k]
        t0 = time.perf_counter()
        st = monitor.update(float(streams.scenario.t[k]), float(mon_values[k]),
                            scada=bool(is_scan[k]))
        msecs[k] = time.perf_counter() - t0
        mstates.append(st)
        wfac[k] = st.weight
        if k < start:
            continue
        frame = Frame(index=k, scan=streams._last_scan(k), pmu_values=pm,
                      scada_weight=float(st.weight), alarm=bool(st.alarm))
        if is_scan[k]:
            t0 = time.perf_counter()
            target = scan_targets(np.concatenate([streams.scada_values[frame.scan], pm]))
            r = solve(model.with_target(target), v_s, weights=w_scan, method="curvilinear",
                      plan=scan_plan)
            v_s = r.x
            scan_time = time.perf_counter() - t0
            for n, est in estimators.items():
                t0 = time.perf_counter()
                own = est.scan(frame, v_s)
                seconds[n][k] = scan_time + time.perf_counter() - t0
                if own is None:
                    states[n][k] = v_s
                    iters[n][k] = r.nit
                    failed[n][k] = not r.success
                else:
                    states[n][k] = own.state
                    iters[n][k] = own.iterations
                    failed[n][k] = not own.success
            continue
        for n, est in estimators.items():
            t0 = time.perf_counter()
            out = est.frame(frame)
            seconds[n][k] = time.perf_counter() - t0
            states[n][k] = out.state
            iters[n][k] = out.iterations
            failed[n][k] = not out.success
    for n, est in estimators.items():
        if est.uses_monitor:
            seconds[n][start:] += msecs[start:] * ~is_scan[start:]
    return StreamRun(streams=streams, states=states, seconds=seconds, monitor=mstates,
                     monitor_seconds=msecs, scada_weight=wfac, iterations=iters,
                     failures=failed, method=method, start=start,
                     answered_scan=tuple(n for n, e in estimators.items() if e.answers_scan))
