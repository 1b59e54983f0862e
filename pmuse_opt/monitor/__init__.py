"""Situational-awareness monitor (paper §IV.A–B): dimension, exponent and the procedure.

* :mod:`.embedding` — delay embedding, lag by mutual information, dimension by false nearest
  neighbours;
* :mod:`.dimension` — Theiler-windowed correlation sum (eq. (1)) and the Grassberger–Procaccia
  correlation dimension, counted with a KD-tree;
* :mod:`.lyapunov` — largest Lyapunov exponent by Rosenstein's method;
* :mod:`.alarm` — :class:`AlarmRule`, the significance rule of step 2 and its calibration
  options (hysteresis, warm-up scale, warm-up length);
* :mod:`.procedure` — :class:`SituationalAwareness`, the streaming steps 1–5, and
  :func:`scada_weight`;
* :mod:`.synthetic` — Hénon, logistic and Lorenz series and streams with a known regime change
  (the test and benchmark data; not re-exported).
"""

from .alarm import AlarmRule
from .dimension import DimensionResult, correlation_dimension, correlation_sum
from .embedding import (
    FalseNeighboursResult,
    autocorrelation_time,
    average_mutual_information,
    delay_embed,
    false_nearest_neighbours,
    mutual_information_lag,
)
from .lyapunov import LyapunovResult, lyapunov_exponent
from .procedure import MonitorState, SituationalAwareness, scada_weight

__all__ = [
    "delay_embed",
    "autocorrelation_time",
    "average_mutual_information",
    "mutual_information_lag",
    "false_nearest_neighbours",
    "FalseNeighboursResult",
    "correlation_sum",
    "correlation_dimension",
    "DimensionResult",
    "lyapunov_exponent",
    "LyapunovResult",
    "SituationalAwareness",
    "AlarmRule",
    "MonitorState",
    "scada_weight",
]
