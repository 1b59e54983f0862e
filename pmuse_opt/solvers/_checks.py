"""Argument checks shared by the solver front doors (``solve``, ``FrameSolver``)."""

from __future__ import annotations

import inspect

import numpy as np

from ..errors import ModelError, SolverError
import pmuse_opt.solvers.step_kernels as _sk
from ..measurements import SIGMA_MAX, SIGMA_MIN
from ..network import _is_number
from ..quadratic import QuadraticModel

__all__ = ["real_vector", "nonneg_number", "nonneg_int", "fixed_indices", "check_options",
           "check_weight_range", "WEIGHT_MIN", "WEIGHT_MAX", "safe_norm", "check_model",
           "check_finite", "check_positive"]

#: The representable range of a weight ``w = 1/sigma``: ``w^2`` (the weight of the normal
#: equations ``A^T A``) a normal float64, ``2^-511 <= w <= 2^511`` — the sigmas of
#: :data:`pmuse_opt.measurements.SIGMA_MIN` .. ``SIGMA_MAX``.
WEIGHT_MIN = 1.0 / SIGMA_MAX
WEIGHT_MAX = 1.0 / SIGMA_MIN


def check_weight_range(model, w: np.ndarray) -> None:
    """Refuse (:class:`ModelError`, naming the measurement) a positive, finite weight
    outside ``[WEIGHT_MIN, WEIGHT_MAX]``: its square ``1/sigma^2`` would overflow to inf
    or underflow (subnormal, then 0).  ``w`` has been checked positive and finite."""
    bad = np.flatnonzero((w < WEIGHT_MIN) | (w > WEIGHT_MAX))
    if bad.size:
        k = int(bad[0])
        raise ModelError(
            f"`weights` must lie in the representable range [{WEIGHT_MIN:.4g}, {WEIGHT_MAX:.4g}] "
            f"(1/sigma with sigma in [{SIGMA_MIN:.4g}, {SIGMA_MAX:.4g}]); measurement {k} "
            f"({model.label(k)}) has weight {w[k]:.6g} (sigma {1.0 / w[k]:.6g}), whose square "
            f"{'overflows' if w[k] > WEIGHT_MAX else 'underflows'} in float64")


def safe_norm(v) -> float:
    """``||v||_2`` without overflow or underflow of the squares (e.g. of a gradient
    ``A^T eps``, which scales like ``w^2``): :func:`~pmuse_opt.solvers.step_kernels.safe_norm`."""
    return float(_sk.safe_norm(np.ascontiguousarray(v, dtype=np.float64).ravel()))


def check_model(model) -> None:
    """Refuse a ``model`` that is not a :class:`~pmuse_opt.QuadraticModel`."""
    if not isinstance(model, QuadraticModel):
        raise SolverError(f"`model` must be a QuadraticModel; got {type(model).__name__}")


def check_finite(x: np.ndarray, name: str) -> None:
    """Refuse an array ``x`` with a non-finite entry, naming the first."""
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise SolverError(f"`{name}` must be finite; entry {int(bad[0])} is {x[bad[0]]}")


def check_positive(v, name: str, unit: str = "") -> None:
    """Refuse an option ``v`` that is not positive and finite (``unit``: a note after
    "finite" in the message)."""
    if not (np.isfinite(v) and v > 0):
        raise SolverError(f"`{name}` must be positive and finite{unit}; got {v}")


def real_vector(x, name: str) -> np.ndarray:
    """``x`` as a real float64 array; a complex, bool or non-numeric array is refused."""
    if type(x) is np.ndarray and x.dtype == np.float64:
        return x
    try:
        arr = np.asarray(x)
    except Exception:  # noqa: BLE001 - numpy raises assorted types on ragged input
        raise SolverError(f"`{name}` must be an array of real numbers; got {type(x).__name__}") from None
    if np.iscomplexobj(arr):
        raise SolverError(f"`{name}` must be real; got a complex array (pass [Re V; Im V])")
    if arr.dtype.kind not in "iuf":
        raise SolverError(f"`{name}` must be an array of real numbers; got dtype {arr.dtype}")
    return arr.astype(np.float64)


def nonneg_number(v, name: str) -> float:
    """``v`` as a finite float >= 0 (bool refused)."""
    if not _is_number(v):
        raise SolverError(f"`{name}` must be a number >= 0; got {v!r}")
    try:
        v = float(v)
    except OverflowError:  # an int beyond float64, e.g. 10**400
        raise SolverError(f"`{name}` must be a finite number >= 0; got an integer beyond "
                          f"float64 ({str(v)[:20]}...)") from None
    if not (np.isfinite(v) and v >= 0):
        raise SolverError(f"`{name}` must be a finite number >= 0; got {v}")
    return v


def nonneg_int(v, name: str) -> int:
    """``v`` as an int >= 0 (an integral float is accepted; bool refused)."""
    if (not _is_number(v) or (isinstance(v, (float, np.floating)) and not np.isfinite(v))
            or v < 0 or int(v) != v):
        raise SolverError(f"`{name}` must be a non-negative integer; got {v!r}")
    return int(v)


def fixed_indices(fixed, n: int) -> np.ndarray:
    """``fixed`` as int64 coordinates in ``0..n-1`` (duplicates allowed, kept once).

    A boolean mask is refused (``[True, False, ...]`` would otherwise be read as the
    indices 1 and 0), and so are strings, complex numbers, non-integral or non-finite
    values and nested lists."""
    if fixed is None:
        return np.zeros(0, dtype=np.int64)
    try:
        arr = np.asarray(fixed)
    except Exception:  # noqa: BLE001 - ragged input
        raise SolverError(f"`fixed` must be a sequence of integer indices; got {fixed!r}") from None
    if arr.dtype == bool:
        raise SolverError("`fixed` must hold integer indices, not a boolean mask; pass "
                          "np.flatnonzero(mask)")
    if arr.ndim > 1:
        raise SolverError(f"`fixed` must be a 1-D sequence of indices; got shape {arr.shape}")
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if arr.dtype.kind == "f":
        bad = ~np.isfinite(arr) | (arr != np.round(arr))
        if bad.any():
            raise SolverError(f"`fixed` must hold integer indices; got "
                              f"{float(arr.ravel()[bad.ravel()][0])!r}")
    elif arr.dtype.kind not in "iu":
        raise SolverError(f"`fixed` must hold integer indices in 0..{n - 1}; got "
                          f"{fixed!r} (dtype {arr.dtype})")
    arr = arr.ravel()
    bad = (arr < 0) | (arr >= n)
    if bad.any():
        raise SolverError(f"`fixed` indices must lie in 0..{n - 1}; got {int(arr[bad][0])}")
    return arr.astype(np.int64)


def check_options(fn, options: dict, method: str) -> dict:
    """The options of the method function ``fn`` (its keywords but ``problem``, ``tol``,
    ``xtol``, ``max_iter``, ``callback`` and those its ``partial`` binds) with their
    defaults, after checking ``options``: an unknown one is refused with the list, and
    types by the defaults: numbers finite and >= 0 (integers where the default is an
    integer), flags bool, names str; the methods check values further."""
    params = inspect.signature(fn).parameters
    accepted = {k: p.default for k, p in params.items() if k not in (
        "problem", "tol", "xtol", "max_iter", "callback", *(getattr(fn, "keywords", None) or {}))}
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise SolverError(f"method {method!r} does not take option(s) {unknown}; it takes "
                          f"{sorted(accepted) or 'no options'}")
    for name, value in options.items():
        default = params[name].default
        if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) \
                and abs(int(value)) > float(np.finfo(float).max):
            raise SolverError(f"option `{name}` of method {method!r} must be a finite number; "
                              f"got an integer beyond float64 ({str(value)[:20]}...)")
        if isinstance(default, bool):
            if not isinstance(value, (bool, np.bool_)):
                raise SolverError(f"option `{name}` of method {method!r} must be True or False; "
                                  f"got {value!r}")
        elif isinstance(default, int):
            nonneg_int(value, name)
        elif isinstance(default, float):
            nonneg_number(value, name)
        elif isinstance(default, str) and not isinstance(value, str):
            raise SolverError(f"option `{name}` of method {method!r} must be a string; got {value!r}")
    return accepted
