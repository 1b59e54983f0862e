r"""The linear-update estimator: the change of the PMU data through the gain of the scan.

.. math::

    \Delta v = \arg\min_{\Delta v} \|W_s J_s \Delta v\|^2
               + \|W_p (m_t - L v_s - L \Delta v)\|^2
             = G^{-1} L^T W_p^2 (m_t - L v_s),
    \qquad G = J_s^T W_s^2 J_s + L^T W_p^2 L,

with ``J_s`` the SCADA Jacobian at the scan estimate ``v_s`` and ``L`` the (constant)
linear map of the PMU phasors.  It assumes that the SCADA quantities did not change since
the scan; ``G`` is factorized once per scan (sparse, :class:`pmuse_opt.linalg.NormalFactor`).
"""

from __future__ import annotations

import numpy as np

from ...build import build_model
from ...linalg import NormalFactor
from .base import Frame, FrameEstimate, StreamEstimator, StreamSetup

__all__ = ["LinearUpdate"]


class LinearUpdate(StreamEstimator):
    """``v = v_s + G^{-1} L^T W_p^2 (m_t - L v_s)`` (closed form, one factor per scan)."""

    name = "linear-update"

    def __init__(self, setup: StreamSetup):
        super().__init__(setup)
        net = setup.streams.scenario.net
        model_pmu = build_model(net, setup.streams.pmu)
        n = 2 * net.n_bus
        self._L = model_pmu.jacobian(np.append(net.flat_state(), 1.0))  # constant: linear rows
        self._L_const = model_pmu.evaluate(np.append(np.zeros(n), 1.0))  # zero for phasors
        self._LW = self._L.multiply(setup.w_pmu[:, None])
        self._factor = None

    def on_scan(self, frame: Frame) -> None:
        s = self.setup
        J_s = s.model.jacobian(np.append(self.scan_state, 1.0))[:s.n_scada]
        JW = J_s.multiply(s.w_scada[:, None])
        self._factor = NormalFactor((JW.T @ JW + self._LW.T @ self._LW).tocsc())

    def update(self, frame: Frame) -> FrameEstimate:
        dm = frame.pmu_values - (self._L @ self.scan_state + self._L_const)
        dv = self._factor.solve(self._L.T @ (self.setup.w_pmu**2 * dm))
        return FrameEstimate(self.scan_state + dv)
