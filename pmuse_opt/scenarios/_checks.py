"""Argument checks shared by the scenario modules; each raises :class:`ScenarioError` naming
the argument, what was expected and what arrived."""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

from ..errors import ScenarioError
from ..measurements import float_or_inf

__all__ = ["check_int", "check_index", "check_real", "check_flag"]



def check_int(value, name: str, low: int = 0, high: int | None = None) -> int:
    """``value`` as an int in ``[low, high]`` (booleans are not integers here)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Integral) or value < low \
            or (high is not None and value > high):
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ScenarioError(f"`{name}` must be an integer {bound}; got {value!r}")
    return int(value)


def check_index(value, name: str, n: int) -> int:
    """``value`` as an index into ``n`` items, negative ones counted from the end as in
    Python (``-1`` is the last): an int in ``[-n, n - 1]``, returned in ``[0, n - 1]``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Integral) \
            or not -n <= value < n:
        raise ScenarioError(f"`{name}` must be an integer index in [{-n}, {n - 1}] (negative "
                            f"from the end); got {value!r}")
    return int(value) % n


def check_real(value, name: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    """``value`` as a finite float, optionally ``> 0`` or ``>= 0``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Real) \
            or not math.isfinite(float_or_inf(value)):
        raise ScenarioError(f"`{name}` must be a finite real number; got {value!r}")
    if positive and not value > 0:
        raise ScenarioError(f"`{name}` must be positive; got {value!r}")
    if nonnegative and value < 0:
        raise ScenarioError(f"`{name}` must be non-negative; got {value!r}")
    return float(value)


def check_flag(value, name: str) -> bool:
    """``value`` as a bool (True/False only)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ScenarioError(f"`{name}` must be True or False; got {value!r}")
    return bool(value)
