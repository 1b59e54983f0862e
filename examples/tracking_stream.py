"""Track your own stream: PMU frames at 30 Hz, SCADA scans every 2 s, one ``Tracker``.

The truth is a power flow per frame of case14 whose loads drift (a slow swing plus a
random walk per bus, generation following the load at the slack); the meters are full
SCADA (sigma 0.01) read every ``scan`` frames and PMU voltages at buses 2, 6 and 9 (sigma
0.002) read every frame.  Every frame goes to ``Tracker.step`` as one vector in the
layout's order, NaN for the rows absent at that frame (the SCADA rows between scans).  At
each scan the snapshot estimate of the same data (``Estimator.estimate``) is the
reference the tracker should beat.

    python examples/tracking_stream.py [--seconds 12] [--seed 0]

Rules the loop follows (docs/tracking.md, "Your own stream"): one ``step`` per frame, ``t``
increasing; a scan goes in the values of the PMU frame it arrives with (or, later, aged by
``taken_at``); a missing reading is NaN, never 0; ``TrackStep.converged`` is False when a
scan's rows could not be fitted (a unit error): they are then left out, ``flagged``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

import pmuse_opt as po
from pmuse_opt.measurements import MeasurementSet, measurement_values
from pmuse_opt.tracking import CONSISTENCY_OPTIONS

RATE = 30.0       # PMU frames per second
SCAN = 60         # frames between SCADA scans (2 s)
PMU_BUSES = (2, 6, 9)


@dataclass
class StreamRun:
    t: np.ndarray            # frame times (s)
    error: np.ndarray        # RMS |V - V_true| over the buses, per frame (tracker)
    snapshot_error: dict     # frame -> the snapshot estimate's RMS error at that scan
    within_3sd: float        # share of (frame, coordinate) errors within 3 of their sd
    converged: np.ndarray    # TrackStep.converged per frame
    flagged: int             # PMU values flagged as bad data over the run


def _layout(net, V):
    """Full SCADA (sigma 0.01) plus PMU voltage phasors (sigma 0.002) at PMU_BUSES."""
    scada = po.synthesize(net, V, "scada", sigma=0.01, rng=0)
    pmu = MeasurementSet.from_records([{"kind": k, "bus": b, "value": 0.0, "sigma": 0.002,
                                        "source": "pmu"}
                                       for b in PMU_BUSES for k in ("v_re", "v_im")])
    return MeasurementSet.concat([scada, pmu]), len(scada)


def run(seconds: float = 12.0, seed: int = 0, options=None) -> StreamRun:
    """The loop over ``seconds`` of frames; ``options`` are Tracker keywords (default
    :data:`pmuse_opt.tracking.CONSISTENCY_OPTIONS`)."""
    rng = np.random.default_rng(seed)
    net = po.load_case("case14")
    base = net.ppc["bus"][:, [2, 3]].copy()        # PD, QD (MW, Mvar)
    lay, ns = _layout(net, po.solve_power_flow(net).V)
    sigma = np.asarray(lay.sigma)
    opts = dict(CONSISTENCY_OPTIONS if options is None else options)
    tracker = po.Tracker(net, lay, **opts)
    estimator = po.Estimator(net, lay)
    n = int(round(seconds * RATE))
    t = np.arange(n) / RATE
    walk = np.zeros(net.n_bus)
    error, sd_ok, converged, flagged, snapshot = [], [], [], 0, {}
    for k in range(n):
        walk += 0.002 * rng.standard_normal(net.n_bus) / np.sqrt(RATE)
        scale = 1.0 + 0.05 * np.sin(2 * np.pi * t[k] / 20.0) + walk
        V = po.solve_power_flow(net, loads=base * scale[:, None]).V
        z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
        z = z + sigma * rng.standard_normal(len(lay))
        if k % SCAN:
            z[:ns] = np.nan                        # no scan at this frame
        else:
            snap = estimator.estimate(z)          # the same scan, alone
            snapshot[k] = float(np.sqrt(np.mean(np.abs(snap.V - V) ** 2)))
        step = tracker.step(float(t[k]), z)
        error.append(float(np.sqrt(np.mean(np.abs(step.V - V) ** 2))))
        e = step.state - np.concatenate([V.real, V.imag])
        sd_ok.append(np.abs(e) <= 3 * np.sqrt(step.covariance_diag))
        converged.append(step.converged)
        flagged += int(step.flagged[ns:].sum())
    return StreamRun(t=t, error=np.array(error), snapshot_error=snapshot,
                     within_3sd=float(np.mean(sd_ok)), converged=np.array(converged),
                     flagged=flagged)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=12.0)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    r = run(a.seconds, a.seed)
    scans = sorted(r.snapshot_error)
    print(f"{len(r.t)} frames, {len(scans)} scans; RMS error per bus (p.u.):")
    print("| scan at (s) | snapshot estimate | tracker at the scan | tracker, mean to the next |")
    print("|---|---|---|---|")
    for i, k in enumerate(scans):
        end = scans[i + 1] if i + 1 < len(scans) else len(r.t)
        print(f"| {r.t[k]:.1f} | {r.snapshot_error[k]:.2e} | {r.error[k]:.2e} | "
              f"{r.error[k:end].mean():.2e} |")
    print(f"errors within 3 of the tracker's standard deviations: {r.within_3sd:.3f}; "
          f"scans not converged: {int((~r.converged).sum())}; PMU values flagged: {r.flagged}")


if __name__ == "__main__":
    main()
