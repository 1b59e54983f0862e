"""Time-series scenarios, measurement streams, hybrid estimators and the reproduction."""

from .profiles import Scenario, load_profile, make_scenario, wind_profile
from .streams import Streams, make_streams
from .estimators import ESTIMATORS, StreamRun, run_estimators

__all__ = ["Scenario", "make_scenario", "load_profile", "wind_profile", "Streams",
           "make_streams", "ESTIMATORS", "StreamRun", "run_estimators"]
