r"""The tracking estimator: a :class:`pmuse_opt.tracking.Tracker` over the stream.

The tracker's layout is the run's model (``MeasurementSet.concat([scada, pmu])``).  At every
frame it predicts from its previous posterior and updates with the PMU frame; at a SCADA
scan it updates with the scan *and* the PMU frame, fused with its prior: it answers the
scan frame with its own estimate instead of the snapshot scan estimate ``v_s``
(:meth:`Tracking.scan` returns it; :func:`~.runner.run_estimators` records which estimators
answered their scan frames).  The monitor's alarm at the frame (``Frame.alarm``) inflates
the tracker's process noise.  Options of the tracker are class attributes
(:attr:`Tracking.options`); setting :attr:`Tracking.truth` to the true state of the next
frame (a benchmark or a test does) fills in :attr:`pmuse_opt.tracking.TrackStep.nees`.
"""

from __future__ import annotations

import numpy as np

from ...measurements import MeasurementSet
from ...tracking import Tracker
from .base import Frame, FrameEstimate, StreamEstimator, StreamSetup

__all__ = ["Tracking"]


class Tracking(StreamEstimator):
    """Iterated EKF over the injections' random walk (:class:`pmuse_opt.tracking.Tracker`)."""

    name = "tracking"
    uses_monitor = True
    answers_scan = True
    #: keyword arguments of :class:`~pmuse_opt.tracking.Tracker`.
    options: dict = {}

    def __init__(self, setup: StreamSetup):
        super().__init__(setup)
        st = setup.streams
        self._layout = MeasurementSet.concat([st.scada, st.pmu])
        self._ns = setup.n_scada
        self._t = st.scenario.t
        self.tracker = Tracker(st.scenario.net, self._layout, **self.options)
        self._values = np.full(len(self._layout), np.nan)
        self.steps = []
        #: true state of the coming frame (for NEES), or None.
        self.truth = None

    def _step(self, frame: Frame, with_scan: bool) -> FrameEstimate:
        v = self._values
        if with_scan:
            v[:self._ns] = self.setup.streams.scada_values[frame.scan]
        else:
            v[:self._ns] = np.nan
        v[self._ns:] = frame.pmu_values
        out = self.tracker.step(float(self._t[frame.index]), v,
                                alarm=bool(getattr(frame, "alarm", False)), truth=self.truth)
        self.steps.append(out)
        return FrameEstimate(out.state, out.iterations, True)

    def scan(self, frame: Frame, scan_state: np.ndarray) -> FrameEstimate:
        """Fuse the fresh scan and the PMU frame with the prior; returns the estimate."""
        self.scan_state = scan_state
        out = self._step(frame, True)
        self.previous = out.state
        return out

    def update(self, frame: Frame) -> FrameEstimate:
        return self._step(frame, False)
