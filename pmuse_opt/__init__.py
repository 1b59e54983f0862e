"""pmuse_opt: SCADA + PMU state estimation as one sparse quadratic least-squares problem.

Pipeline: case -> measurements -> quadratic model -> solvers -> result; the monitor
turns PMU streams into weights for old SCADA data.
"""

from .errors import (BadDataError, CaseError, MeasurementError, ModelError, MonitorError,
                     NotObservableError, ObservabilityError, PmuseError, PowerFlowError,
                     ScenarioError, SolverError, SweepError)
from .network import Network, PowerFlowResult, available_cases, load_case, solve_power_flow
from .measurements import KINDS, MeasurementSet, Plan, synthesize
from .measurement_files import MeterSeries, read_measurements, read_series, read_wide
from .quadratic import QuadraticModel
from .build import build_model, model_targets, state_to_voltage, voltage_to_state
from .solvers import CRITERIA, METHODS, SolveResult, solve
from .estimate import EstimationResult, estimate
from .estimator import Estimator, SeriesResult
from .baddata import BadDataReport, identify_bad_data, identify_bad_data_series
from .crlb import CRLB, crlb
from .observability import (ObservabilityReport, RestorationResult, check_observability,
                            restore_observability)
from .placement import Placement, place_pmus, zero_injection_buses
from .interop import from_pandapower, to_pandapower
from .interop.power_grid_model import from_power_grid_model
from .plotting import plot_network, plot_series
from .tracking import TrackStep, Tracker
from .lifting import LiftedSystem, PolynomialSystem, RootsResult, lift, real_roots

__version__ = "0.1.0"

__all__ = [
    "CaseError", "MeasurementError", "ModelError", "MonitorError", "NotObservableError",
    "PmuseError", "PowerFlowError", "SolverError", "ScenarioError", "ObservabilityError",
    "BadDataError", "SweepError",
    "Network", "PowerFlowResult", "available_cases", "load_case", "solve_power_flow",
    "KINDS", "MeasurementSet", "Plan", "synthesize", "read_measurements", "read_series",
    "read_wide", "MeterSeries", "plot_network", "plot_series",
    "QuadraticModel", "build_model", "model_targets", "state_to_voltage", "voltage_to_state",
    "METHODS", "CRITERIA", "SolveResult", "solve", "EstimationResult", "estimate",
    "Estimator", "SeriesResult",
    "BadDataReport", "identify_bad_data", "identify_bad_data_series", "CRLB", "crlb",
    "ObservabilityReport", "RestorationResult", "check_observability", "restore_observability",
    "Placement", "place_pmus", "zero_injection_buses", "from_pandapower", "to_pandapower",
    "from_power_grid_model", "Tracker", "TrackStep",
    "LiftedSystem", "PolynomialSystem", "RootsResult", "lift", "real_roots",
]
