"""The intuitive estimator: paste the PMU voltages into the last scan estimate.

``v = v_s`` with the voltage of every PMU bus replaced by its measured phasor (paper
§III.B); it assumes that the buses without a PMU did not move since the scan.
"""

from __future__ import annotations

import numpy as np

from .base import Frame, FrameEstimate, StreamEstimator, StreamSetup

__all__ = ["Intuitive"]


class Intuitive(StreamEstimator):
    """``v_i = m_i`` at every PMU bus ``i``, ``v_j = (v_s)_j`` elsewhere (closed form)."""

    name = "intuitive"

    def __init__(self, setup: StreamSetup):
        super().__init__(setup)
        pmu = setup.streams.pmu
        net = setup.streams.scenario.net
        self._n_bus = net.n_bus
        # each part at the bus of its own row (a set may list v_im in another bus order)
        self._pos_re = net.bus_positions(pmu.bus[pmu.kind == "v_re"])
        self._pos_im = net.bus_positions(pmu.bus[pmu.kind == "v_im"])
        self._col_re = np.flatnonzero(pmu.kind == "v_re")
        self._col_im = np.flatnonzero(pmu.kind == "v_im")

    def update(self, frame: Frame) -> FrameEstimate:
        v = self.scan_state.copy()
        v[self._pos_re] = frame.pmu_values[self._col_re]
        v[self._n_bus + self._pos_im] = frame.pmu_values[self._col_im]
        return FrameEstimate(v)
