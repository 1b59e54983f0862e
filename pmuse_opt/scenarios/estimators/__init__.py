"""Hybrid SCADA + PMU estimators that run over a stream, frame by frame (paper §III.B, §IV.B).

* :mod:`.base` — the protocol (:class:`StreamEstimator`, :class:`Frame`,
  :class:`FrameEstimate`, :class:`StreamSetup`);
* one module per estimator: :mod:`.intuitive`, :mod:`.linear_update`, :mod:`.hybrid`,
  :mod:`.proposed`, :mod:`.tracking`; :mod:`.registry` lists them (:data:`ESTIMATORS`);
* :mod:`.runner` — :func:`run_estimators` (scan estimates, the monitor, the frame loop) and
  :func:`scenario_monitor`, :func:`monitor_states` (the monitor alone).
"""

from .base import Frame, FrameEstimate, StreamEstimator, StreamSetup
from .hybrid import Hybrid
from .intuitive import Intuitive
from .linear_update import LinearUpdate
from .proposed import Proposed
from .tracking import Tracking
from .registry import ESTIMATORS
from .runner import StreamRun, monitor_states, run_estimators, scenario_monitor

__all__ = ["ESTIMATORS", "StreamEstimator", "StreamSetup", "Frame", "FrameEstimate",
           "Intuitive", "LinearUpdate", "Hybrid", "Proposed", "Tracking", "StreamRun", "run_estimators",
           "scenario_monitor", "monitor_states"]
