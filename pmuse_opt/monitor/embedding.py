"""Delay embedding and the choice of its parameters.

A scalar series ``x_0, x_1, ...`` (e.g. the imaginary part of a PMU voltage, paper §V.A) is
mapped to points of a reconstructed phase space by the delay method the paper invokes before
eq. (1) (Takens 1981):

    X_i = (x_i, x_{i+lag}, ..., x_{i+(dim-1) lag}),   i = 0 .. n - (dim-1) lag - 1.

The lag is chosen by the first minimum of the average mutual information (Fraser & Swinney,
Phys. Rev. A 33, 1134, 1986) and the dimension by the method of false nearest neighbours
(Kennel, Brown & Abarbanel, Phys. Rev. A 45, 3403, 1992).

Nearest neighbours are found with :class:`scipy.spatial.cKDTree`; no n x n distance matrix is
ever formed. Temporal neighbours ``|i - j| <= theiler`` are excluded (Theiler, Phys. Rev. A 34,
2427, 1986) so that points that are close only because they are consecutive samples on the same
stretch of trajectory are not mistaken for neighbours on the attractor.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
from scipy.spatial import cKDTree

from pmuse_opt.errors import MonitorError
from pmuse_opt.measurements import float_or_inf

__all__ = [
    "delay_embed",
    "average_mutual_information",
    "mutual_information_lag",
    "false_nearest_neighbours",
    "FalseNeighboursResult",
    "autocorrelation_time",
]


#: Not numbers although numbers.Real/Integral accept them: bools, and np.timedelta64 (a numpy
#: signed integer, so an Integral, whose float() and comparisons with floats raise TypeError).
_NON_NUMBERS = (bool, np.bool_, np.timedelta64)

_COMPLEX_HINT = ("a complex PMU phasor z is two real channels: pass one of them as the series, "
                 "np.abs(z), np.angle(z), z.real or z.imag (the paper monitors the imaginary "
                 "part of a bus voltage), or monitor each channel separately")


def _numeric_array(x, name: str) -> np.ndarray:
    """``x`` as a real numeric ndarray (int, uint or float dtype), before any conversion.

    Refused with :class:`MonitorError` naming ``name``: strings, ``None``, complex values (the
    imaginary part would be lost: the message says how to pass a phasor), bools, object,
    datetime and structured arrays, ragged sequences and masked samples.
    """
    if x is None or isinstance(x, (str, bytes)):
        raise MonitorError(f"`{name}` must be an array of real numbers; got {x!r}")
    if np.ma.isMaskedArray(x) and np.ma.getmaskarray(x).any():
        raise MonitorError(f"`{name}` must not have masked samples; got "
                           f"{int(np.ma.getmaskarray(x).sum())} masked (fill or drop them)")
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise MonitorError(f"`{name}` must be an array of real numbers; got "
                           f"{type(x).__name__} ({exc})") from None
    kind = arr.dtype.kind
    if kind == "c":
        raise MonitorError(f"`{name}` must be real; got a complex array (dtype {arr.dtype}), "
                           f"whose imaginary part would be discarded: {_COMPLEX_HINT}")
    if kind == "b":
        raise MonitorError(f"`{name}` must be an array of real numbers; got a bool array "
                           f"(convert it explicitly, e.g. x.astype(float), if that is meant)")
    if kind not in "iuf":
        what = {"O": "an object array", "U": "strings", "S": "bytes", "M": "datetimes",
                "m": "timedeltas", "V": "a structured array"}.get(kind, f"dtype {arr.dtype}")
        raise MonitorError(f"`{name}` must be an array of real numbers; got {what} "
                           f"(dtype {arr.dtype})")
    return arr


def _as_series(x, name: str = "x", min_length: int = 2) -> np.ndarray:
    """Validate a one-dimensional finite real series and return it as float64.

    Accepts int, uint and float arrays (and sequences of such numbers); refuses everything
    :func:`_numeric_array` refuses, arrays that are not one-dimensional, fewer than
    ``min_length`` samples and non-finite samples, each with a :class:`MonitorError` that
    names ``name``.
    """
    arr = _numeric_array(x, name)
    if arr.ndim != 1:
        raise MonitorError(f"`{name}` must be one-dimensional (one scalar series); got an array "
                           f"of shape {arr.shape}")
    if arr.size < min_length:
        raise MonitorError(f"`{name}` must have at least {min_length} samples; got {arr.size}")
    with np.errstate(over="ignore"):
        arr = arr.astype(np.float64, copy=False)
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise MonitorError(f"`{name}` must be finite; sample {bad} is {arr[bad]}")
    return arr


def _positive_int(value, name: str, minimum: int = 1) -> int:
    """Validate an integer argument ``>= minimum`` (bools and integral floats refused)."""
    if isinstance(value, _NON_NUMBERS) or not isinstance(value, Integral):
        raise MonitorError(f"`{name}` must be an integer >= {minimum}; got {value!r}")
    if value < minimum:
        kind = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise MonitorError(f"`{name}` must be {kind}; got {value}")
    return int(value)


def _real(value, name: str, *, low: float | None = None, high: float | None = None,
          low_open: bool = True, high_open: bool = True) -> float:
    """Validate a finite real number (not a bool, not a string, not complex) in a range.

    ``low``/``high`` bound it (open ends unless ``low_open``/``high_open`` is False).
    """
    ok = not isinstance(value, _NON_NUMBERS) and isinstance(value, Real)
    if ok:
        v = float_or_inf(value)  # an int beyond float64 (10**400) is inf
        ok = np.isfinite(v) and (low is None or (v > low if low_open else v >= low)) \
            and (high is None or (v < high if high_open else v <= high))
    if not ok:
        if low is None and high is None:
            rng = ""
        elif high is None:
            rng = f" {'>' if low_open else '>='} {low:g}"
        elif low is None:
            rng = f" {'<' if high_open else '<='} {high:g}"
        else:
            rng = f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise MonitorError(f"`{name}` must be a finite real number{rng}; got {value!r}")
    return v


def _pair(value, name: str, *, integer: bool = False) -> tuple:
    """Validate a pair ``(lo, hi)`` of finite reals (or integers) with ``lo < hi``."""
    what = "integers" if integer else "finite real numbers"
    if isinstance(value, (str, bytes)) or not np.iterable(value):
        raise MonitorError(f"`{name}` must be a pair (lo, hi) of {what}; got {value!r}")
    items = list(value)
    if len(items) != 2:
        raise MonitorError(f"`{name}` must be a pair (lo, hi) of {what}; got {len(items)} "
                           f"items: {value!r}")
    for v in items:
        bad = isinstance(v, _NON_NUMBERS) or not isinstance(v, Integral if integer else Real)
        if not bad and not integer:
            bad = not np.isfinite(float(v))
        if bad:
            raise MonitorError(f"`{name}` must be a pair (lo, hi) of {what}; got {v!r} in "
                               f"{value!r}")
    lo, hi = (int(v) for v in items) if integer else (float(v) for v in items)
    if not lo < hi:
        raise MonitorError(f"`{name}` must be (lo, hi) with lo < hi; got {value!r}")
    return lo, hi


def _embedded_length(n: int, dim: int, lag: int) -> int:
    """Number of delay vectors ``n - (dim - 1) lag`` (MonitorError naming x, dim and lag)."""
    m = n - (dim - 1) * lag
    if m < 1:
        raise MonitorError(f"`x` must have more than (dim - 1) * lag = {(dim - 1) * lag} samples "
                           f"for `dim` = {dim}, `lag` = {lag}; got {n}")
    return m


def delay_embed(x, dim: int, lag: int) -> np.ndarray:
    """Delay embedding of a scalar series (the delay method of paper §IV.A).

    Parameters
    ----------
    x : array_like, shape (n,)
        Scalar time series.
    dim : int
        Embedding dimension, >= 1.
    lag : int
        Delay in samples, >= 1.

    Returns
    -------
    ndarray, shape (n - (dim - 1) * lag, dim)
        Row ``i`` is ``(x[i], x[i + lag], ..., x[i + (dim - 1) * lag])`` (C-contiguous copy).

    Raises
    ------
    MonitorError
        If ``dim`` or ``lag`` is not a positive integer, ``x`` is too short to hold one point,
        or ``x`` is not a finite real one-dimensional series (complex, bool, object, string
        or masked input included: a complex phasor must be passed as one real channel).
    """
    dim = _positive_int(dim, "dim")
    lag = _positive_int(lag, "lag")
    arr = _as_series(x, min_length=1)
    m = _embedded_length(arr.size, dim, lag)
    idx = np.arange(m)[:, None] + lag * np.arange(dim)[None, :]
    return np.ascontiguousarray(arr[idx])


def autocorrelation_time(x, *, level: float = float(np.exp(-1.0))) -> int:
    """First lag at which the sample autocorrelation falls below ``level`` (default 1/e).

    Used as the default Theiler window: samples closer in time than this are strongly
    correlated and their closeness in phase space says nothing about the attractor
    (Theiler 1986). Computed by FFT in O(n log n).

    Parameters
    ----------
    x : array_like, shape (n,)
    level : float
        Threshold in (0, 1).

    Returns
    -------
    int
        A lag >= 1 (``n - 1`` if the autocorrelation never falls below ``level``).
    """
    arr = _as_series(x, min_length=3)
    level = _real(level, "level", low=0.0, high=1.0)
    if arr.min() == arr.max():   # the mean's rounding would be its 'autocorrelation'
        raise MonitorError("`x` must not be constant; got a series with zero variance")
    y = arr - arr.mean()
    n = y.size
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    spec = np.fft.rfft(y, nfft)
    acf = np.fft.irfft(spec * np.conj(spec), nfft)[:n]
    if acf[0] <= 0.0:
        return 1
    acf = acf / acf[0]
    below = np.flatnonzero(acf[1:] < level)
    return int(below[0] + 1) if below.size else n - 1


def average_mutual_information(x, max_lag: int, *, bins: int | None = None) -> np.ndarray:
    """Average mutual information ``I(tau)`` between ``x_t`` and ``x_{t+tau}``, tau = 0..max_lag.

    ``I(tau) = sum_ab p_ab(tau) log(p_ab(tau) / (p_a p_b))`` in nats, estimated with a
    ``bins x bins`` histogram of equal-width cells over the range of ``x`` (Fraser & Swinney 1986).

    Parameters
    ----------
    x : array_like, shape (n,)
    max_lag : int
        Largest lag, ``1 <= max_lag < n - 1``.
    bins : int, optional
        Cells per axis. Default ``ceil(log2(n)) + 1`` (Sturges' rule), which keeps the
        expected count per occupied cell large for the series lengths used here.

    Returns
    -------
    ndarray, shape (max_lag + 1,)
    """
    arr = _as_series(x, min_length=4)
    max_lag = _positive_int(max_lag, "max_lag")
    if max_lag > arr.size - 2:
        raise MonitorError(f"`max_lag` must be at most n - 2 = {arr.size - 2}; got {max_lag}")
    if bins is None:
        bins = int(np.ceil(np.log2(arr.size))) + 1
    bins = _positive_int(bins, "bins", minimum=2)
    if bins > arr.size:  # more cells per axis than samples (and bins^2 counters)
        raise MonitorError(f"`bins` must be at most n = {arr.size} (cells per axis of the "
                           f"joint histogram); got {bins if bins < 10**20 else '10**20 or more'}")
    lo, hi = float(arr.min()), float(arr.max())
    if hi == lo:
        return np.zeros(max_lag + 1)
    cell = np.minimum(((arr - lo) / (hi - lo) * bins).astype(np.int64), bins - 1)
    ami = np.empty(max_lag + 1)
    for tau in range(max_lag + 1):
        a = cell[: arr.size - tau]
        b = cell[tau:]
        joint = np.bincount(a * bins + b, minlength=bins * bins).astype(float)
        joint /= joint.sum()
        pa = joint.reshape(bins, bins).sum(axis=1)
        pb = joint.reshape(bins, bins).sum(axis=0)
        outer = np.outer(pa, pb).ravel()
        nz = joint > 0
        ami[tau] = float(np.sum(joint[nz] * np.log(joint[nz] / outer[nz])))
    return ami


def mutual_information_lag(x, *, max_lag: int | None = None, bins: int | None = None) -> int:
    """Embedding lag: the first local minimum of the average mutual information.

    Fraser & Swinney (1986) proposed the first minimum of ``I(tau)``: coordinates that are as
    independent as possible without being unrelated. For a sine of period ``P`` samples one
    expects ``P / 4``, but the histogram estimate of a clean or slightly noisy sine has small
    ripples whose first local minimum comes much earlier (n = 8000: lag 4 for ``P = 100``, 2
    for ``P = 40``; 19 and 8 with noise of 5 % of the amplitude). If ``I(tau)`` has no local
    minimum up to ``max_lag``, the first lag at which it falls below ``I(0) / e`` is returned
    (a common fallback), else ``max_lag``.

    Parameters
    ----------
    x : array_like, shape (n,)
    max_lag : int, optional
        Largest lag examined. Default ``min(n // 10, 500)`` (at least 2).
    bins : int, optional
        Passed to :func:`average_mutual_information`.

    Returns
    -------
    int
        Lag >= 1 in samples.
    """
    arr = _as_series(x, min_length=8)
    if arr.min() == arr.max():   # I(tau) = 0 at every lag: no lag to choose
        raise MonitorError("`x` must not be constant; got a series with zero variance")
    if max_lag is None:
        max_lag = max(2, min(arr.size // 10, 500))
    ami = average_mutual_information(arr, max_lag, bins=bins)
    inner = np.flatnonzero((ami[1:-1] < ami[:-2]) & (ami[1:-1] <= ami[2:])) + 1
    if inner.size:
        return int(inner[0])
    below = np.flatnonzero(ami[1:] < ami[0] / np.e) + 1
    return int(below[0]) if below.size else int(max_lag)


def nearest_outside_window(points: np.ndarray, theiler: int, *,
                           tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Nearest neighbour of every point among the points with ``|i - j| > theiler``.

    At most ``2 theiler + 1`` points (the point itself included) lie inside the window, so the
    ``2 theiler + 2`` nearest neighbours returned by the KD-tree always contain one outside it.
    Memory is O(n theiler), time O(n theiler log n).

    Returns
    -------
    index : ndarray of int, shape (n,)
        Neighbour index, ``-1`` where none exists (fewer than ``2 theiler + 2`` points).
    dist : ndarray, shape (n,)
        Euclidean distance to it (``inf`` where none exists).
    """
    n = points.shape[0]
    if tree is None:
        tree = cKDTree(points)
    k = min(2 * theiler + 2, n)
    dist, idx = tree.query(points, k=k)
    if k == 1:
        dist, idx = dist[:, None], idx[:, None]
    allowed = np.abs(idx - np.arange(n)[:, None]) > theiler
    has = allowed.any(axis=1)
    first = np.argmax(allowed, axis=1)
    rows = np.arange(n)
    index = np.where(has, idx[rows, first], -1)
    d = np.where(has, dist[rows, first], np.inf)
    return index, d


@dataclass(frozen=True)
class FalseNeighboursResult:
    """Outcome of :func:`false_nearest_neighbours`.

    Attributes
    ----------
    dim : int
        Smallest tested dimension whose false-neighbour fraction is below ``threshold``
        (the largest tested dimension if none is).
    dims : ndarray of int
        Dimensions tested, ``1 .. max_dim``.
    fraction : ndarray
        Fraction of false nearest neighbours at each dimension.
    """

    dim: int
    dims: np.ndarray
    fraction: np.ndarray


def false_nearest_neighbours(x, *, lag: int = 1, max_dim: int = 10, rtol: float = 15.0,
                             atol: float = 2.0, theiler: int = 0,
                             threshold: float = 0.01) -> FalseNeighboursResult:
    """Embedding dimension by false nearest neighbours (Kennel, Brown & Abarbanel 1992).

    For each ``d`` the nearest neighbour ``j`` of ``X_i`` in dimension ``d`` is false if adding
    the coordinate ``x_{. + d lag}`` separates them:

        |x_{i + d lag} - x_{j + d lag}| / R_d(i) > rtol      (criterion 1), or
        R_{d+1}(i) / R_A > atol                               (criterion 2),

    with ``R_A`` the standard deviation of ``x``. The defaults ``rtol = 15`` and ``atol = 2`` are
    Kennel et al.'s. Pairs at zero distance are ignored.

    Parameters
    ----------
    x : array_like, shape (n,)
    lag : int
        Delay in samples.
    max_dim : int
        Largest dimension tested.
    rtol, atol : float
        Thresholds of the two criteria.
    theiler : int
        Neighbours with ``|i - j| <= theiler`` are excluded (0: only the point itself).
    threshold : float
        The chosen ``dim`` is the first with a false-neighbour fraction below this.

    Returns
    -------
    FalseNeighboursResult
    """
    arr = _as_series(x, min_length=8)
    lag = _positive_int(lag, "lag")
    max_dim = _positive_int(max_dim, "max_dim")
    theiler = _positive_int(theiler, "theiler", minimum=0)
    rtol = _real(rtol, "rtol", low=0.0)
    atol = _real(atol, "atol", low=0.0)
    threshold = _real(threshold, "threshold", low=0.0, high=1.0)
    if arr.size - max_dim * lag < 2 * theiler + 3:
        raise MonitorError(f"`x` is too short for max_dim = {max_dim}, lag = {lag}, "
                           f"theiler = {theiler}; got {arr.size} samples")
    r_a = float(np.std(arr))
    if r_a == 0.0:
        raise MonitorError("`x` must not be constant; got a series with zero variance")
    dims = np.arange(1, max_dim + 1)
    fraction = np.empty(max_dim)
    for d in dims:
        m = arr.size - d * lag  # points that also exist in dimension d + 1
        pts = delay_embed(arr[: m + (d - 1) * lag], d, lag)
        j, r_d = nearest_outside_window(pts, theiler)
        i = np.arange(m)
        ok = (j >= 0) & (r_d > 0)
        i, j, r_d = i[ok], j[ok], r_d[ok]
        extra = np.abs(arr[i + d * lag] - arr[j + d * lag])
        r_next = np.sqrt(r_d ** 2 + extra ** 2)
        false = (extra > rtol * r_d) | (r_next > atol * r_a)
        fraction[d - 1] = float(np.mean(false)) if false.size else 1.0
    below = np.flatnonzero(fraction < threshold)
    chosen = int(dims[below[0]]) if below.size else int(max_dim)
    return FalseNeighboursResult(dim=chosen, dims=dims, fraction=fraction)
