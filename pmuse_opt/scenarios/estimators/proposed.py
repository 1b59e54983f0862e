r"""The paper's estimator (§IV.B, steps 1–5): the old SCADA scan, down-weighted, plus the frame.

.. math::

    v_t = \arg\min_v \|\omega(t) W_s (b_s - h_s(v))\|^2 + \|W_p (m_t - L v)\|^2,

with ``b_s`` the most recent SCADA scan, ``omega(t) = scada_weight(age, lambda)`` the
monitor's factor (``Frame.scada_weight``), solved by the run's ``method`` (Algorithm I,
``"paper"``, by default; any method of :func:`pmuse_opt.solve`) from the previous frame's
estimate.  With ``"curvilinear"`` or ``"gauss-newton"`` (and ``StreamSetup.fast_frames``)
the frames go through one :class:`~pmuse_opt.solvers.frames.FrameSolver` built with the
estimator: the same iterates as :func:`pmuse_opt.solve`, without its per-call set-up; the
target and weight vectors are buffers refilled in place (the scan part only at a new scan).
"""

from __future__ import annotations

import numpy as np

from ...solvers import SolvePlan, solve
from .base import Frame, FrameEstimate, StreamEstimator, StreamSetup, frame_solver, targets_of

__all__ = ["Proposed"]


class Proposed(StreamEstimator):
    """The SCADA + PMU WLS with the SCADA weights multiplied by the monitor's factor."""

    name = "proposed"
    uses_solver = True
    uses_monitor = True

    def __init__(self, setup: StreamSetup):
        super().__init__(setup)
        self._solver = frame_solver(setup, setup.model)
        self._plan = SolvePlan(setup.model)  # the frames through solve() share it
        ns = setup.n_scada
        self._ns = ns
        self._target = np.empty(setup.model.m)
        self._weights = np.concatenate([setup.w_scada, setup.w_pmu])
        self._scan = -1          # the scan whose values are in the target buffer
        self._factor = None      # the factor applied to the SCADA weights in the buffer
        self._scada_targets = targets_of(setup.streams.scada)  # correlated pairs whitened
        self._pmu_targets = targets_of(setup.streams.pmu)

    def update(self, frame: Frame) -> FrameEstimate:
        s = self.setup
        if self._solver is None:
            target = np.concatenate([self._scada_targets(s.streams.scada_values[frame.scan]),
                                     self._pmu_targets(frame.pmu_values)])
            weights = np.concatenate([s.w_scada * frame.scada_weight, s.w_pmu])
            r = solve(s.model.with_target(target), self.previous, weights=weights,
                      method=s.method, max_iter=s.max_iter, xtol=s.xtol, plan=self._plan)
            return FrameEstimate(r.x, r.nit, bool(r.success))
        ns, b, w = self._ns, self._target, self._weights
        if frame.scan != self._scan:
            b[:ns] = self._scada_targets(s.streams.scada_values[frame.scan])
            self._scan = frame.scan
        b[ns:] = self._pmu_targets(frame.pmu_values)
        if frame.scada_weight != self._factor:
            np.multiply(s.w_scada, frame.scada_weight, out=w[:ns])
            self._factor = frame.scada_weight
        r = self._solver.solve(self.previous, b, w)
        return FrameEstimate(r.x, r.nit, r.success)
