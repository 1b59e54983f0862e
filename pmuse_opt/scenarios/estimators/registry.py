"""The streaming estimators by name: one line per estimator module."""

from __future__ import annotations

from types import MappingProxyType

from .hybrid import Hybrid
from .intuitive import Intuitive
from .linear_update import LinearUpdate
from .proposed import Proposed
from .tracking import Tracking

__all__ = ["ESTIMATORS"]

#: name -> :class:`~.base.StreamEstimator` subclass, in the order of the paper's Fig. 9.
ESTIMATORS = MappingProxyType({cls.name: cls for cls in (Intuitive, LinearUpdate, Hybrid,
                                                         Proposed, Tracking)})
