r"""Convex formulations of Algorithm I's step and of the whole problem, cross-validated.

Researchers pose a step or a whole problem as a convex program (cvxpy), choose a solver,
and compare with the closed form.  Registered formulations (``names()``):

* ``"trust-region"`` — eq. (6), twin step (8);
* ``"tikhonov"`` — ``min ||eps - A y||^2 + mu ||y||^2``, twin step (8);
* ``"eq5-literal"`` — eq. (5) as printed, twin the secular step of ``"paper-eq5"``;
* ``"lav-step"``, ``"huber-step"`` — the LAV trust-region LP and the linearised Huber QP
  (:mod:`formulations.robust`);
* ``"shor-sdp"`` — Shor's SDP relaxation of the WLS problem (lower bound, rank, rank-one point);
* ``"shor-socp"`` — its SOCP relaxation by 2x2 minors (a weaker bound);
* ``"penalized-sdp"``, ``"penalized-sdp-wlav"`` — penalised SDP estimators (WLS, WLAV).

Every formulation is built once with ``cp.Parameter`` s (asserted DPP) and re-solved with
``solve(state, solver=...)``; statuses other than optimal raise :class:`FormulationError`.
:func:`crosscheck` runs the comparison along Algorithm I and :func:`crosscheck_case` runs it
on a MATPOWER case (``pmuse crosscheck``); ``twin(state)`` returns a :class:`TwinResult`
for every formulation.
"""

from .errors import FormulationError
from ._registry import (SOLVER_CONES, SOLVER_OPTIONS, SOLVER_SERVES, TIGHT_OPTIONS,
                        TIME_LIMIT_OPTION, Formulation, TwinResult, compatible_solvers, get,
                        names, register, serving_solvers)
from .steps import (Eq5Literal, StepResult, StepState, Tikhonov, TrustRegion, deviation)
from .shor import Certificate, SDPResult, SDPState, ShorSDP, certificate
from .chordal import CliqueTree, clique_tree, measurement_graph
from .socp import SOCPRelaxation
from .penalized import (PenalizedEstimate, PenalizedSDP, PenalizedWLAVSDP, lav_polish,
                        penalized_estimate, voltage_laplacian)
from .robust import HuberStep, LavStep  # registers "lav-step" and "huber-step"
from .crosscheck import (DEFAULT_TIME_LIMIT, CrosscheckReport, CrosscheckRow, crosscheck,
                         crosscheck_case)

__all__ = [
    "LavStep", "HuberStep",
    "FormulationError", "Formulation", "TwinResult", "register", "names", "get", "compatible_solvers",
    "SOLVER_CONES", "SOLVER_OPTIONS", "SOLVER_SERVES", "TIGHT_OPTIONS", "TIME_LIMIT_OPTION",
    "serving_solvers", "DEFAULT_TIME_LIMIT",
    "StepState", "StepResult", "TrustRegion", "Tikhonov", "Eq5Literal", "deviation",
    "ShorSDP", "SDPState", "SDPResult", "Certificate", "certificate",
    "CliqueTree", "clique_tree", "measurement_graph", "SOCPRelaxation",
    "PenalizedSDP", "PenalizedWLAVSDP", "PenalizedEstimate", "penalized_estimate", "lav_polish",
    "voltage_laplacian",
    "CrosscheckReport", "CrosscheckRow", "crosscheck", "crosscheck_case",
]
