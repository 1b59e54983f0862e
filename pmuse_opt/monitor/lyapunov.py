"""Largest Lyapunov exponent by Rosenstein's method.

The paper (§IV.A) uses the largest Lyapunov exponent ``lambda`` through
``||delta(t)|| ~ ||delta_0|| e^{lambda t}``: the growth rate of the distance between two
initially close trajectories. Rosenstein, Collins & De Luca (Physica D 65, 117, 1993) estimate
it from one scalar series: embed it, pair every delay vector ``X_i`` with its nearest neighbour
``X_j`` outside the Theiler window ``|i - j| > theiler``, follow both for ``k`` steps and average
the logarithm of their distance,

    y(k) = < ln ||X_{i+k} - X_{j+k}|| >_i  ~  ln ||delta_0|| + lambda k dt.

``lambda`` is the slope of the linear part of ``y(k)``, divided by the sampling step ``dt``.
Nearest neighbours come from a KD-tree (:class:`scipy.spatial.cKDTree`); memory is
O(n theiler) for the neighbour query and O(n) for the curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real

import numpy as np

from pmuse_opt.errors import MonitorError
from pmuse_opt.measurements import float_or_inf

from .dimension import _default_theiler, most_linear_window
from .embedding import (
    _NON_NUMBERS,
    _as_series,
    _embedded_length,
    _pair,
    _positive_int,
    _real,
    delay_embed,
    nearest_outside_window,
)

__all__ = ["lyapunov_exponent", "LyapunovResult", "divergence_curve", "coincident_distance"]


@dataclass(frozen=True)
class LyapunovResult:
    """Largest Lyapunov exponent estimate (Rosenstein et al. 1993).

    Attributes
    ----------
    value : float
        Largest exponent per unit time (per iteration when ``dt = 1``).
    fit_range : tuple of int
        ``(k_lo, k_hi)``: the steps of the divergence curve that were fitted (inclusive).
    steps : ndarray of int
        ``k = 0 .. horizon``.
    divergence : ndarray
        ``y(k)``, the mean log distance of neighbouring trajectories after ``k`` steps.
    residual : float
        RMS residual of the straight-line fit of ``y`` on ``k``.
    dt : float
        Sampling step used to convert the slope to a rate per unit time.
    dim, lag, theiler : int
        Embedding parameters and Theiler window used.
    resolved : bool
        Whether an exponential divergence was resolved: the curve rises by at least
        ``min_rise`` after the first step the fit may use (``fit_range[0]`` if given,
        else ``skip``).  False where the automatic rule fell back to
        the whole curve (too short a series, a stable or noise-driven system: the value is
        then a slope of a flat curve, e.g. 0.16 on 1 000 Lorenz samples against 0.906).
    """

    value: float
    fit_range: tuple[int, int]
    steps: np.ndarray
    divergence: np.ndarray
    residual: float
    dt: float
    dim: int
    lag: int
    theiler: int
    resolved: bool = True


def divergence_curve(points: np.ndarray, horizon: int, theiler: int, *,
                     tiny: float = 0.0) -> np.ndarray:
    """Rosenstein's ``y(k)``, ``k = 0 .. horizon``, for delay vectors ``points``.

    Only vectors ``i < M - horizon`` take part (both trajectories must last ``horizon`` steps);
    their neighbours are searched among the same vectors. Pairs at distance ``<= tiny`` are
    ignored at every ``k`` (at zero their logarithm is undefined; just above it, the
    distance of two repeats of a series periodic on the sampling grid is rounding, whose
    random growth looks like divergence).
    """
    m = points.shape[0] - horizon
    base = points[:m]
    j, _ = nearest_outside_window(base, theiler)
    i = np.flatnonzero(j >= 0)
    j = j[i]
    y = np.empty(horizon + 1)
    for k in range(horizon + 1):
        d = np.sqrt(np.sum((points[i + k] - points[j + k]) ** 2, axis=1))
        d = d[d > tiny]
        y[k] = float(np.mean(np.log(d))) if d.size else np.nan
    return y


def coincident_distance(x: np.ndarray) -> float:
    """Distance up to which two delay vectors of ``x`` count as coincident: ``1e-9`` of the
    series' range.  ``sin(2 pi k / P)`` repeats every ``P`` samples only to rounding (its
    repeats are 1e-15 apart at ``k`` ~ 1e3, growing with ``k``); distances that small carry
    no dynamics (on such a sine, ``P`` = 15-200, they gave exponents of 0.04-0.13 instead of
    0)."""
    return 1e-9 * float(np.max(x) - np.min(x))


def _line(ks: np.ndarray, ys: np.ndarray) -> tuple[float, float]:
    slope, intercept = np.polyfit(ks, ys, 1)
    return float(slope), float(np.sqrt(np.mean((ys - slope * ks - intercept) ** 2)))


def _auto_fit(y: np.ndarray, min_rise: float, skip: int) -> tuple[int, int, float, float]:
    """Most linear window of ``y(k)`` that rises by ``min_rise`` and starts at ``k >= skip``.

    Only the part of the curve below 90 % of its total rise is considered, so the saturated
    end (distances of the order of the attractor's size) is not fitted. If the curve rises by
    less than ``min_rise`` in all, no exponential divergence is resolved and the whole curve
    from ``skip`` is fitted (its slope is then near zero or negative).
    """
    k = np.arange(y.size, dtype=float)
    y0 = y[skip]
    rise = float(np.max(y[skip:]) - y0)
    if rise < min_rise:
        slope, rms = _line(k[skip:], y[skip:])
        return skip, y.size - 1, slope, rms
    above = np.flatnonzero(y[skip:] >= y0 + 0.9 * rise)
    end = skip + int(above[0])
    ks, ys = k[skip: end + 1], y[skip: end + 1]
    if ks.size < 3:
        slope, rms = _line(k[skip: skip + 3], y[skip: skip + 3])
        return skip, skip + 2, slope, rms
    # a window rising by min_rise at the mean slope of the unsaturated part spans this many steps
    span = min_rise / ((ys[-1] - ys[0]) / (ks[-1] - ks[0]))
    a, b, slope, _, rms = most_linear_window(ks, ys, min(span, ks[-1] - ks[0]), min_points=3)
    return int(ks[a]), int(ks[b]), float(slope), rms


def lyapunov_exponent(x, *, dim: int, lag: int = 1, theiler: int | None = None,
                      dt: float = 1.0, horizon: int | None = None,
                      fit_range: tuple[int, int] | None = None, skip: int | None = None,
                      min_rise: float = float(np.log(10.0))) -> LyapunovResult:
    """Largest Lyapunov exponent by Rosenstein's method (Rosenstein, Collins & De Luca 1993).

    Parameters
    ----------
    x : array_like, shape (n,)
        Scalar finite real series sampled every ``dt`` (at least 10 samples). Complex, bool,
        object, string, masked or multi-dimensional input is refused with
        :class:`MonitorError`: pass one real channel of a complex phasor ``z``
        (``np.abs(z)``, ``z.real`` or ``z.imag``).
    dim : int
        Embedding dimension.
    lag : int
        Delay in samples.
    theiler : int, optional
        Neighbours must be more than ``theiler`` samples apart (Rosenstein's "mean period").
        Default ``max((dim - 1) lag, 1/e autocorrelation time)``, as for the dimension.
    dt : float
        Sampling step; the exponent is returned per unit of ``dt``'s time.
    horizon : int, optional
        Largest step ``k`` of the divergence curve. Default ``max(20, 10 * theiler)`` capped
        at a quarter of the delay vectors: long enough for the curve to saturate on the maps
        (dozens of steps) and on the Lorenz flow at ``dt = 0.01`` (several hundred steps).
    fit_range : (int, int), optional
        Steps ``(k_lo, k_hi)`` to fit instead of the automatic rule.
    skip : int, optional
        Automatic rule: first step allowed in the fit. Default ``1`` if ``lag == 1`` (maps and
        oversampled data alike are dominated at ``k = 0`` by the neighbour selection) and
        otherwise ``lag`` (on the Lorenz flow the divergence curve rises at 1.5–2.0 per time
        unit over its first 0.25 time units, against the exponent 0.906: ``benchmarks/monitor.py
        --fit-ranges``; the most-linear rule below skips the rest of that transient).
    min_rise : float
        Automatic rule: the fitted window rises by at least this much (default ``ln 10``: the
        distance grows by a decade).

    Returns
    -------
    LyapunovResult
        Its ``resolved`` is False where no exponential divergence shows (see Notes).

    Raises
    ------
    MonitorError
        Naming the argument, before any neighbour is searched: a bad ``x``, non-integer or
        non-positive ``dim``/``lag``, ``dt`` not a positive finite number, a negative
        ``theiler`` or ``skip``, ``horizon < 2``, ``dim``/``lag``/``theiler``/``horizon`` that
        leave fewer than ``2 theiler + 3`` delay vectors after the horizon, a ``fit_range``
        that is not integers ``0 <= k_lo < k_hi <= horizon``, ``skip >= horizon - 2``,
        ``min_rise <= 0``.

    Notes
    -----
    Automatic fit range: from ``k >= skip`` up to where ``y`` reaches 90 % of its total rise,
    the window rising by a decade (at the mean slope) on which ``y(k)`` is most linear (smallest
    RMS residual). If the curve rises by less than ``min_rise`` in all (no resolved
    exponential divergence, e.g. a stable or noise-driven system), the whole curve from
    ``skip`` is fitted. Because of the initial transient, a fit of the first time unit from
    ``k = 0`` on Lorenz gives 1.45–1.80 instead of 0.906, and this rule 0.82–0.92 (5 initial
    conditions, ``benchmarks/monitor.py --fit-ranges``); it meets the Hénon, logistic and Lorenz
    reference values of ``tests/monitor/test_lyapunov.py``.
    """
    arr = _as_series(x, min_length=10)
    dim = _positive_int(dim, "dim")
    lag = _positive_int(lag, "lag")
    if isinstance(dt, _NON_NUMBERS) or not isinstance(dt, Real) \
            or not (dt > 0 and math.isfinite(float_or_inf(dt))):
        raise MonitorError(f"`dt` must be a positive finite number; got {dt!r}")
    if theiler is not None:
        theiler = _positive_int(theiler, "theiler", minimum=0)
    if horizon is not None:
        horizon = _positive_int(horizon, "horizon", minimum=2)
    if fit_range is not None:
        lo, hi = _pair(fit_range, "fit_range", integer=True)
        if lo < 0:
            raise MonitorError(f"`fit_range` must be (k_lo, k_hi) with 0 <= k_lo < k_hi; got "
                               f"{fit_range}")
    if skip is not None:
        skip = _positive_int(skip, "skip", minimum=0)
    min_rise = _real(min_rise, "min_rise", low=0.0)
    m = _embedded_length(arr.size, dim, lag)
    if theiler is None:
        theiler = _default_theiler(arr, dim, lag)
    given_horizon = horizon
    if horizon is None:
        horizon = max(2, min(max(20, 10 * theiler), m // 4))
    if m - horizon < 2 * theiler + 3:
        raise MonitorError(f"`x` is too short for `horizon` = {horizon} and `theiler` = "
                           f"{theiler}: its {m} delay vectors (n = {arr.size}, `dim` = {dim}, "
                           f"`lag` = {lag}) leave {m - horizon} after the horizon, fewer than "
                           f"2 theiler + 3 = {2 * theiler + 3}")
    if fit_range is not None and hi > horizon:
        raise MonitorError(f"`fit_range` must be (k_lo, k_hi) with 0 <= k_lo < k_hi <= "
                           f"horizon = {horizon}; got {fit_range}")
    if fit_range is None:
        default_skip = skip is None
        if default_skip:
            skip = 1 if lag == 1 else lag
        if skip >= horizon - 2 and default_skip:  # `skip` not given: name what was
            what = (f"`horizon` = {horizon}" if given_horizon is not None else
                    f"`x` is too short for the automatic fit: its `horizon` = {horizon} (a "
                    f"quarter of its {m} delay vectors, n = {arr.size}, `dim` = {dim})")
            raise MonitorError(f"{what} must exceed skip + 2 = {skip + 2} (the default "
                               f"`skip` for `lag` = {lag}); pass a longer `x`, a larger "
                               f"`horizon` or a `fit_range`")
        if skip >= horizon - 2:
            raise MonitorError(f"`skip` must be below horizon - 2 = {horizon - 2}; got {skip}")
    points = delay_embed(arr, dim, lag)
    y = divergence_curve(points, horizon, theiler, tiny=coincident_distance(arr))
    if np.any(~np.isfinite(y)):
        raise MonitorError("`x` has only coincident neighbours (zero distances, or rounding "
                           "below 1e-9 of its range); it is constant or periodic on the "
                           "sampling grid")
    steps = np.arange(horizon + 1)
    if fit_range is not None:
        slope, rms = _line(steps[lo: hi + 1].astype(float), y[lo: hi + 1])
    else:
        lo, hi, slope, rms = _auto_fit(y, min_rise, skip)
    first = lo if fit_range is not None else skip  # the automatic rule's test (_auto_fit)
    resolved = bool(np.max(y[first:]) - y[first] >= min_rise)
    return LyapunovResult(float(slope / dt), (lo, hi), steps, y, rms, float(dt), dim, lag,
                          theiler, resolved)
