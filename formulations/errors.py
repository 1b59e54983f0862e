"""The one exception class of :mod:`formulations`."""

from __future__ import annotations

from pmuse_opt.errors import PmuseError

__all__ = ["FormulationError", "real_number"]


class FormulationError(PmuseError):
    """A formulation could not be built or solved, or was given a bad argument.

    Attributes
    ----------
    status : str or None
        cvxpy's status (``"infeasible"``, ``"optimal_inaccurate"``, ``"solver_error"``, ...);
        ``None`` for argument errors raised before any solve.
    solver : str or None
        The cvxpy solver name (``"CLARABEL"``, ``"HIGHS"``, ``"OSQP"``, ``"SCS"``).
    wall_time, solve_time, compile_time : float or None
        Seconds spent by a solve that failed (in ``cp.Problem.solve``; the solver's own
        figure; cvxpy's compilation); ``None`` when no solve was attempted.
    first_solve : bool or None
        Whether the failed solve was the formulation's first with that solver (it compiled
        the problem); ``None`` when no solve was attempted.
    """

    def __init__(self, message: str, *, status: str | None = None, solver: str | None = None,
                 timings: dict | None = None):
        super().__init__(message)
        self.status = status
        self.solver = solver
        t = timings or {}
        self.wall_time = t.get("wall_time")
        self.solve_time = t.get("solve_time")
        self.compile_time = t.get("compile_time")
        self.first_solve = None


def real_number(value, name: str, *, positive: bool = True) -> float:
    """``value`` as a finite float, positive (or ``>= 0`` with ``positive=False``), else
    :class:`FormulationError` naming ``name`` (bools, strings and arrays are refused)."""
    from numbers import Real

    import numpy as np

    ok = isinstance(value, Real) and not isinstance(value, (bool, np.bool_)) \
        and bool(np.isfinite(value)) and (value > 0 if positive else value >= 0)
    if not ok:
        what = "positive and finite" if positive else "a finite number >= 0"
        raise FormulationError(f"`{name}` must be {what}; got {value!r}")
    return float(value)
