"""Argument checks shared by the solver front doors (``solve``, ``FrameSolver``)."""

from __future__ import annotations

import numpy as np

from ..errors import SolverError

__all__ = ["real_vector", "nonneg_number", "nonneg_int"]


def real_vector(x, name: str) -> np.ndarray:
    """``x`` as a real float64 array; a complex or non-numeric array is refused."""
    if type(x) is np.ndarray and x.dtype == np.float64:
        return x
    try:
        arr = np.asarray(x)
    except Exception:  # noqa: BLE001 - numpy raises assorted types on ragged input
        raise SolverError(f"`{name}` must be an array of real numbers; got {type(x).__name__}") from None
    if np.iscomplexobj(arr):
        raise SolverError(f"`{name}` must be real; got a complex array (pass [Re V; Im V])")
    if arr.dtype.kind not in "biuf":
        raise SolverError(f"`{name}` must be an array of real numbers; got dtype {arr.dtype}")
    return arr.astype(np.float64)


def nonneg_number(v, name: str) -> float:
    """``v`` as a finite float >= 0 (bool refused)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise SolverError(f"`{name}` must be a number >= 0; got {v!r}")
    v = float(v)
    if not (np.isfinite(v) and v >= 0):
        raise SolverError(f"`{name}` must be a finite number >= 0; got {v}")
    return v


def nonneg_int(v, name: str) -> int:
    """``v`` as an int >= 0 (an integral float is accepted; bool refused)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise SolverError(f"`{name}` must be a non-negative integer; got {v!r}")
    if not np.isfinite(v) or v < 0 or int(v) != v:
        raise SolverError(f"`{name}` must be a non-negative integer; got {v!r}")
    return int(v)
