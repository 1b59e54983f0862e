r"""The hybrid estimator of the paper's ref. [15], with its pseudo-measurements.

Ref. [15] assumes that the injections and voltage magnitudes of the buses *not* monitored
by PMUs are available.  Here they are obtained as the paper says they would be in practice:
computed from the scan estimate ``v_s`` (``p_inj``, ``q_inj`` and ``vm2`` at every non-PMU
bus, with the median SCADA sigma), refreshed at every scan and combined with each new PMU
frame in the nonlinear WLS

.. math::

    v_t = \arg\min_v \|W_h (h(v_s) - h(v))\|^2 + \|W_p (m_t - L v)\|^2,

solved by the run's ``method`` from the previous frame's estimate (with ``"curvilinear"`` or
``"gauss-newton"``, by one :class:`~pmuse_opt.solvers.frames.FrameSolver`, as
:class:`~.proposed.Proposed`).
"""

from __future__ import annotations

import numpy as np

from ...build import build_model
from ...measurements import MeasurementSet, measurement_values
from ...solvers import SolvePlan, solve
from .base import Frame, FrameEstimate, StreamEstimator, StreamSetup, frame_solver, targets_of

__all__ = ["Hybrid"]


class Hybrid(StreamEstimator):
    """Pseudo-measurements from ``v_s`` at the non-PMU buses plus the PMU frame (WLS)."""

    name = "hybrid"
    uses_solver = True

    def __init__(self, setup: StreamSetup):
        super().__init__(setup)
        streams = setup.streams
        net, pmu, scada = streams.scenario.net, streams.pmu, streams.scada
        self._net = net
        pmu_buses = set(pmu.bus[pmu.kind == "v_re"].tolist())
        non_pmu = [int(b) for b in net.bus_ids if b not in pmu_buses]
        sigma = float(np.median(scada.sigma))
        records = [{"kind": k, "bus": b, "value": 0.0, "sigma": sigma}
                   for k in ("p_inj", "q_inj", "vm2") for b in non_pmu]
        # PMUs at every bus: no pseudo-measurement, the PMU frame alone
        self._pseudo = MeasurementSet.from_records(records) if records else None
        self._n_pseudo = len(records)
        self._model = build_model(net, pmu if self._pseudo is None
                                  else MeasurementSet.concat([self._pseudo, pmu]))
        self._weights = np.concatenate([np.full(self._n_pseudo, 1.0 / sigma), setup.w_pmu])
        self._pseudo_values = None
        self._solver = frame_solver(setup, self._model)
        self._plan = SolvePlan(self._model)  # the frames through solve() share it
        self._target = np.empty(self._model.m)
        self._pmu_targets = targets_of(pmu)  # correlated pairs whitened

    def on_scan(self, frame: Frame) -> None:
        v, n = self.scan_state, self._net.n_bus
        p = self._pseudo
        self._pseudo_values = np.zeros(0) if p is None else measurement_values(
            self._net, v[:n] + 1j * v[n:], p.kind, p.bus, p.branch, p.side)
        self._target[:self._n_pseudo] = self._pseudo_values

    def update(self, frame: Frame) -> FrameEstimate:
        if self._solver is None:
            target = np.concatenate([self._pseudo_values, self._pmu_targets(frame.pmu_values)])
            r = solve(self._model.with_target(target), self.previous, weights=self._weights,
                      method=self.setup.method, max_iter=self.setup.max_iter,
                      xtol=self.setup.xtol, plan=self._plan)
            return FrameEstimate(r.x, r.nit, bool(r.success))
        self._target[self._n_pseudo:] = self._pmu_targets(frame.pmu_values)
        r = self._solver.solve(self.previous, self._target, self._weights)
        return FrameEstimate(r.x, r.nit, r.success)
