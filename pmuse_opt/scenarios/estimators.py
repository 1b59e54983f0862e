r"""Four hybrid SCADA + PMU estimators run over a stream, frame by frame.

At every SCADA scan all four start from the same *scan estimate* ``v_s``: the WLS estimate
from the fresh scan plus the PMU frame of that instant (paper §III.B: "estimate the
voltages when data from SCADA and PMUs are available").  Between scans they differ:

``"intuitive"``
    Accept the PMU voltages into the last estimate: ``v = v_s`` with the voltage of every
    PMU bus replaced by its measured phasor.  Assumes the non-PMU buses did not move.
``"linear-update"``
    Linear update of the state from the change in PMU data, through the gain matrix of
    the last estimate: ``dv = argmin ||W_s J_s dv||^2 + ||W_p (m_t - L v_s - L dv)||^2``
    (``J_s`` the SCADA Jacobian at ``v_s``, ``L`` the linear PMU map).  Assumes the
    SCADA quantities did not change since the scan; factorized once per scan.
``"hybrid"``
    The hybrid method of the paper's ref. [15] with its assumption that injections and
    voltage magnitudes of the buses *not* monitored by PMUs are available.  Here they are
    obtained as the paper says they would be in practice: computed from the previous
    (scan) estimate ``v_s`` (P, Q and |V|^2 at every non-PMU bus, sigma of SCADA), and
    combined with the new PMU frame in a nonlinear WLS solved by ``method``.
``"proposed"``
    The paper's method (§IV.B, steps 1–5): the *old* SCADA scan itself, its weights
    multiplied by the monitor's factor ``scada_weight(age, lambda)``, plus the new PMU
    frame, solved by ``method`` (Algorithm I, ``"paper"``, by default; any method of
    :func:`pmuse_opt.solve` can be chosen) from the previous frame's estimate.

The monitor is a :class:`~pmuse_opt.monitor.SituationalAwareness` fed with the measured
imaginary part of the voltage at ``monitor_bus`` (paper §V.A: bus 12 of IEEE 30).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..build import build_model, measurement_values
from ..errors import PmuseError
from ..measurements import MeasurementSet
from ..solvers import solve
from ..solvers._linalg import NormalFactor
from .streams import Streams

__all__ = ["ESTIMATORS", "StreamRun", "run_estimators"]

ESTIMATORS = ("intuitive", "linear-update", "hybrid", "proposed")


@dataclass(frozen=True, eq=False)
class StreamRun:
    """Estimates of every estimator at every frame.

    Attributes
    ----------
    states : dict
        name -> array (n_frames, 2N) of Cartesian estimates.
    seconds : dict
        name -> array (n_frames,) wall time per frame (the monitor's time is in
        ``monitor_seconds`` and counted in ``"proposed"``).
    monitor : list of MonitorState
    monitor_seconds : ndarray
    scada_weight : ndarray
        The weight factor applied to the SCADA data by ``"proposed"`` at each frame.
    iterations : dict
        name -> array of solver iterations per frame (0 for the closed-form updates).
    failures : dict
        name -> boolean array, True where the frame's solver did not report success
        (e.g. Algorithm I hitting ``max_iter``); the estimate is then its last iterate.
    method : str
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

    def voltages(self, name: str) -> np.ndarray:
        s = self.states[name]
        N = s.shape[1] // 2
        return s[:, :N] + 1j * s[:, N:]

    def error_to_truth(self, name: str) -> np.ndarray:
        """``||v_est - v_true||_2`` per frame (Cartesian, p.u.)."""
        truth = np.concatenate([self.streams.scenario.V.real, self.streams.scenario.V.imag], 1)
        return np.linalg.norm(self.states[name] - truth, axis=1)


def run_estimators(streams: Streams, *, names=ESTIMATORS, method: str = "paper",
                   monitor=None, monitor_bus: int = 12, max_iter: int = 300,
                   progress: bool = False) -> StreamRun:
    """Run the estimators over every frame of ``streams``.

    Parameters
    ----------
    streams : Streams
    names : sequence of str
        Subset of :data:`ESTIMATORS`.
    method : str
        Solver of the ``"hybrid"`` and ``"proposed"`` estimators (default ``"paper"``,
        Algorithm I); the scan estimates always use ``"curvilinear"``.
    monitor : SituationalAwareness, optional
        Default ``SituationalAwareness()`` with the scenario defaults of
        :func:`pmuse_opt.scenarios.reproduce.scenario_monitor`.
    monitor_bus : int
        Bus whose measured ``v_im`` feeds the monitor (needs a PMU there).
    """
    from .reproduce import scenario_monitor

    unknown = set(names) - set(ESTIMATORS)
    if unknown:
        raise PmuseError(f"unknown estimator(s) {sorted(unknown)}; expected some of {ESTIMATORS}")
    net = streams.scenario.net
    N = net.n_bus
    pmu, scada = streams.pmu, streams.scada
    sel = np.flatnonzero((pmu.kind == "v_im") & (pmu.bus == monitor_bus))
    if sel.size != 1:
        raise PmuseError(f"`monitor_bus` {monitor_bus} has no PMU (PMU buses: "
                         f"{sorted(set(pmu.bus[pmu.kind == 'v_im'].tolist()))})")
    mon_col = int(sel[0])
    monitor = scenario_monitor(streams.scenario.rate) if monitor is None else monitor

    # Models built once; only targets and weights change from frame to frame.
    full = MeasurementSet.concat([scada, pmu])
    model_full = build_model(net, full)
    w_scada, w_pmu = 1.0 / scada.sigma, 1.0 / pmu.sigma
    n_s = len(scada)
    pmu_buses = sorted(set(pmu.bus[pmu.kind == "v_re"].tolist()))
    non_pmu = np.array([b for b in net.bus_ids if b not in set(pmu_buses)])
    hyb_rec = [{"kind": k, "bus": int(b), "value": 0.0, "sigma": float(np.median(scada.sigma))}
               for k in ("p_inj", "q_inj", "vm2") for b in non_pmu]
    hyb_pseudo = MeasurementSet.from_records(hyb_rec)
    model_hyb = build_model(net, MeasurementSet.concat([hyb_pseudo, pmu]))
    w_hyb = np.concatenate([1.0 / hyb_pseudo.sigma, w_pmu])
    model_pmu = build_model(net, pmu)
    L = model_pmu.jacobian(np.append(net.flat_state(), 1.0))  # linear map, constant
    L_const = model_pmu.evaluate(np.append(np.zeros(2 * N), 1.0))    # zero for phasors
    pos_re = net.bus_positions(pmu.bus[pmu.kind == "v_re"])
    col_re = np.flatnonzero(pmu.kind == "v_re")
    col_im = np.flatnonzero(pmu.kind == "v_im")

    nF = streams.n_frames
    states = {n: np.empty((nF, 2 * N)) for n in names}
    seconds = {n: np.zeros(nF) for n in names}
    iters = {n: np.zeros(nF, dtype=int) for n in names}
    failed = {n: np.zeros(nF, dtype=bool) for n in names}
    mstates, msecs, wfac = [], np.zeros(nF), np.ones(nF)
    prev = {n: net.flat_state() for n in names}
    v_s = net.flat_state()
    lin = None
    frames = range(nF)
    if progress:
        from tqdm.auto import tqdm
        frames = tqdm(frames, desc="estimators", unit="frame", leave=False)
    for k in frames:
        s = streams.last_scan(k)
        is_scan = s >= 0 and int(streams.scada_frames[s]) == k
        pm = streams.pmu_values[k]
        t0 = time.perf_counter()
        st = monitor.update(float(streams.scenario.t[k]), float(pm[mon_col]), scada=is_scan)
        msecs[k] = time.perf_counter() - t0
        mstates.append(st)
        if s < 0:
            raise PmuseError("the stream must start with a SCADA scan at frame 0")
        wfac[k] = st.weight
        if is_scan:
            t0 = time.perf_counter()
            b = np.concatenate([streams.scada_values[s], pm])
            r = solve(model_full.with_target(b), v_s, weights=np.concatenate([w_scada, w_pmu]),
                      method="curvilinear")
            v_s = r.x
            scan_failed = not r.success
            scan_time = time.perf_counter() - t0
            Js = model_full.jacobian(np.append(v_s, 1.0))[:n_s]
            Ws = w_scada[:, None]
            G = (Js.multiply(Ws)).T @ (Js.multiply(Ws)) + (L.multiply(w_pmu[:, None])).T @ \
                (L.multiply(w_pmu[:, None]))
            lin = NormalFactor(G.tocsc())
            hyb_vals = measurement_values(net, v_s[:N] + 1j * v_s[N:], hyb_pseudo.kind,
                                          hyb_pseudo.bus, hyb_pseudo.branch, hyb_pseudo.side)
            for n in names:
                states[n][k] = v_s
                prev[n] = v_s
                seconds[n][k] = scan_time
                iters[n][k] = r.nit
                failed[n][k] = scan_failed
            continue
        for n in names:
            t0 = time.perf_counter()
            if n == "intuitive":
                v = v_s.copy()
                v[pos_re] = pm[col_re]
                v[N + pos_re] = pm[col_im]
            elif n == "linear-update":
                dm = pm - (L @ v_s + L_const)
                v = v_s + lin.solve(L.T @ (w_pmu**2 * dm))
            elif n == "hybrid":
                r = solve(model_hyb.with_target(np.concatenate([hyb_vals, pm])), prev[n],
                          weights=w_hyb, method=method, max_iter=max_iter)
                v, iters[n][k], failed[n][k] = r.x, r.nit, not r.success
            else:  # proposed
                b = np.concatenate([streams.scada_values[s], pm])
                w = np.concatenate([w_scada * wfac[k], w_pmu])
                r = solve(model_full.with_target(b), prev[n], weights=w, method=method,
                          max_iter=max_iter)
                v, iters[n][k], failed[n][k] = r.x, r.nit, not r.success
            seconds[n][k] = time.perf_counter() - t0
            states[n][k] = v
            prev[n] = v
        if "proposed" in names:
            seconds["proposed"][k] += msecs[k]
    return StreamRun(streams=streams, states=states, seconds=seconds, monitor=mstates,
                     monitor_seconds=msecs, scada_weight=wfac, iterations=iters,
                     failures=failed, method=method)
