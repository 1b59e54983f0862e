"""The one exception class of :mod:`formulations`."""

from __future__ import annotations

from pmuse_opt.errors import PmuseError

__all__ = ["FormulationError"]


class FormulationError(PmuseError):
    """A formulation could not be built or solved, or was given a bad argument.

    Attributes
    ----------
    status : str or None
        cvxpy's status (``"infeasible"``, ``"optimal_inaccurate"``, ``"solver_error"``, ...);
        ``None`` for argument errors raised before any solve.
    solver : str or None
        The cvxpy solver name (``"CLARABEL"``, ``"OSQP"``, ``"SCS"``).
    """

    def __init__(self, message: str, *, status: str | None = None, solver: str | None = None):
        super().__init__(message)
        self.status = status
        self.solver = solver
