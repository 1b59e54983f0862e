r"""The linear-update estimator: the change of the PMU data through the gain of the scan.

.. math::

    \Delta v = \arg\min_{\Delta v} \|W_s J_s \Delta v\|^2
               + \|W_p (m_t - h_p(v_s) - L \Delta v)\|^2
             = G^{-1} L^T W_p^2 (m_t - h_p(v_s)),
    \qquad G = J_s^T W_s^2 J_s + L^T W_p^2 L,

with ``J_s`` the SCADA Jacobian and ``L`` the Jacobian of the PMU rows ``h_p``, both at the
scan estimate ``v_s`` (for phasor rows ``L`` is their constant linear map and
``h_p(v_s) = L v_s``; a PMU row of another kind is linearized there too).  It assumes
that the SCADA quantities did not change since the scan; ``G`` is factorized once per scan
(sparse, :class:`pmuse_opt.linalg.NormalFactor`).
"""

from __future__ import annotations

import numpy as np

from ...build import build_model
from ...linalg import NormalFactor
from .base import Frame, FrameEstimate, StreamEstimator, StreamSetup, targets_of

__all__ = ["LinearUpdate"]


class LinearUpdate(StreamEstimator):
    """``v = v_s + G^{-1} L^T W_p^2 (m_t - h_p(v_s))`` (closed form, one factor per scan)."""

    name = "linear-update"

    def __init__(self, setup: StreamSetup):
        super().__init__(setup)
        net = setup.streams.scenario.net
        self._model_pmu = build_model(net, setup.streams.pmu)
        self._L = self._h_s = None  # the PMU rows' Jacobian and values at the scan estimate
        self._factor = None
        self._pmu_targets = targets_of(setup.streams.pmu)  # correlated pairs whitened

    def on_scan(self, frame: Frame) -> None:
        s = self.setup
        z = np.append(self.scan_state, 1.0)
        J_s = s.model.jacobian(z)[:s.n_scada]
        JW = J_s.multiply(s.w_scada[:, None])
        # constant for phasor rows; any other PMU row linearized at v_s as the SCADA rows
        self._L = self._model_pmu.jacobian(z)
        self._h_s = self._model_pmu.evaluate(z)
        LW = self._L.multiply(s.w_pmu[:, None])
        self._factor = NormalFactor((JW.T @ JW + LW.T @ LW).tocsc())

    def update(self, frame: Frame) -> FrameEstimate:
        dm = self._pmu_targets(frame.pmu_values) - self._h_s
        dv = self._factor.solve(self._L.T @ (self.setup.w_pmu**2 * dm))
        return FrameEstimate(self.scan_state + dv)
