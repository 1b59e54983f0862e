r"""The tracking estimator: a :class:`pmuse_opt.tracking.Tracker` over the stream.

The tracker's layout is the run's model (``MeasurementSet.concat([scada, pmu])``).  At every
frame it predicts from its previous posterior and updates with the PMU frame; at a SCADA
scan it updates with the scan *and* the PMU frame, fused with its prior: it answers the
scan frame with its own estimate instead of the snapshot scan estimate ``v_s``
(:meth:`Tracking.scan` returns it; :func:`~.runner.run_estimators` records which estimators
answered their scan frames).  The monitor's alarm at the frame (``Frame.alarm``) inflates
the tracker's process noise.  Options of the tracker are a class attribute
(:attr:`Tracking.options`).  By default (``None``) the tracker runs with
:data:`pmuse_opt.tracking.CONSISTENCY_OPTIONS` (the local linear trend closest to the
consistency goal, dense form) wherever ``form="auto"`` would keep the dense covariance
(up to :data:`~pmuse_opt.tracking.AUTO_DENSE_MAX_N` coordinates, 100 buses), and with
:class:`~pmuse_opt.tracking.Tracker`'s own defaults (the random walk) beyond, where the
information form serves; a dict replaces that choice (``{}``: the Tracker's defaults at
every size).  The scenario's wind turbine is an injection the operator knows of: when its
bus (``Scenario.params["wind_bus"]``) is a zero-injection bus of the case
(:attr:`~pmuse_opt.network.Network.zero_injection_buses`: no load, shunt or generator in
the tables, e.g. bus 4 of IEEE 57) the tracker is told so, ``injection_buses=(wind_bus,)``
(unless the options name ``injection_buses`` themselves): otherwise ``hold_constant``
holds the wind's ``P`` and ``Q`` at zero and the wind is put into the neighbouring loads
(IEEE 57, 4 s, seeds 0-5 of ``benchmarks/tracking.py``'s larger-case streams: the
scenario's default's error 2.1e-3 instead of 3.7e-3).  Setting :attr:`Tracking.truth` to
the true state of the next frame (a benchmark or a test does) fills in
:attr:`pmuse_opt.tracking.TrackStep.nees`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ...errors import ScenarioError
from ...measurements import MeasurementSet
from ...tracking import AUTO_DENSE_MAX_N, CONSISTENCY_OPTIONS, Tracker
from .base import Frame, FrameEstimate, StreamEstimator, StreamSetup

__all__ = ["Tracking", "default_options"]


def default_options(net) -> dict:
    """:data:`~pmuse_opt.tracking.CONSISTENCY_OPTIONS` if ``form="auto"`` keeps ``net``'s
    2N coordinates dense (2N <= :data:`~pmuse_opt.tracking.AUTO_DENSE_MAX_N`), else ``{}``."""
    return dict(CONSISTENCY_OPTIONS) if 2 * net.n_bus <= AUTO_DENSE_MAX_N else {}


class Tracking(StreamEstimator):
    """Iterated EKF over the bus injections (:class:`pmuse_opt.tracking.Tracker`)."""

    name = "tracking"
    uses_monitor = True
    answers_scan = True
    takes_dropouts = True
    #: keyword arguments of :class:`~pmuse_opt.tracking.Tracker`; None: :func:`default_options`.
    options: dict | None = None

    def __init__(self, setup: StreamSetup):
        super().__init__(setup)
        st = setup.streams
        self._layout = MeasurementSet.concat([st.scada, st.pmu])
        if self._layout.has_pairs:
            raise ScenarioError("the tracking estimator weighs rows independently, and the "
                                "streams' meters have correlated pairs (partner/rho): leave "
                                "it out (names=...) or read the phasors with "
                                "read_measurements(..., correlated=False)")
        self._ns = setup.n_scada
        self._t = st.scenario.t
        net = st.scenario.net
        if self.options is not None and not isinstance(self.options, Mapping):
            raise ScenarioError(f"Tracking.options must be None or a mapping of Tracker "
                                f"keyword arguments; got {type(self.options).__name__}")
        #: the options the tracker was built with
        self.tracker_options = dict(default_options(net) if self.options is None
                                    else self.options)
        wind = getattr(st.scenario, "params", {}).get("wind_bus")
        if wind is not None and "injection_buses" not in self.tracker_options \
                and int(wind) in set(net.zero_injection_buses.tolist()):
            self.tracker_options["injection_buses"] = (int(wind),)
        self.tracker = Tracker(net, self._layout, **self.tracker_options)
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
