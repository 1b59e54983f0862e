"""Correlation sum and correlation dimension (Grassberger & Procaccia; paper eq. (1)).

The paper calls the monitored quantity the "Lyapunov dimension" but defines it by eq. (1), the
correlation integral of Grassberger & Procaccia (Phys. Rev. Lett. 50, 346, 1983; Physica D 9,
189, 1983) with the temporal exclusion of Theiler (Phys. Rev. A 34, 2427, 1986):

    C(eps) = (1 / P) #{(i, j) : i < j, j - i > theiler, ||X_i - X_j|| <= eps}  ~  eps^D2,

where ``X_i`` are the ``M`` delay vectors and ``P = (M - theiler)(M - theiler - 1) / 2`` is the
number of pairs in the allowed set. Eq. (1) writes the prefactor ``2 / (N (N - 1))`` (all pairs)
while summing only over ``j > i + n_min``; we normalise by the size of the allowed set so that
``C(eps) -> 1`` as ``eps -> diameter``. The two differ by a constant factor, which changes
``log C`` by a constant and leaves the slope ``D2`` unchanged.

Pairs are counted with a KD-tree (:meth:`scipy.spatial.cKDTree.count_neighbors`, a dual-tree
count of all ordered pairs within each radius) and the near-diagonal pairs ``|i - j| <= theiler``
are subtracted after computing their distances directly, offset by offset. Memory is O(M) and no
M x M matrix is ever built.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pmuse_opt.errors import MonitorError

from .embedding import (
    _as_series,
    _embedded_length,
    _numeric_array,
    _pair,
    _positive_int,
    _real,
    autocorrelation_time,
    delay_embed,
)

__all__ = ["correlation_sum", "correlation_dimension", "DimensionResult", "most_linear_window"]


def _radii(radii) -> np.ndarray:
    """``radii`` as a 1-D float array of positive finite numbers (MonitorError naming it)."""
    arr = np.atleast_1d(_numeric_array(radii, "radii")).astype(np.float64)
    if arr.ndim != 1 or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise MonitorError(f"`radii` must be a 1-D array of positive finite numbers; got "
                           f"{np.asarray(radii)!r}")
    return arr


def _default_theiler(x: np.ndarray, dim: int, lag: int) -> int:
    """Default Theiler window: ``max((dim - 1) * lag, autocorrelation time, 1)``.

    ``(dim - 1) * lag`` excludes vectors that share a coordinate; the 1/e autocorrelation time
    (Theiler 1986) excludes vectors that are close only because they are consecutive samples.
    It is capped at a tenth of the series so that short series keep most of their pairs.
    """
    tau = autocorrelation_time(x)
    return int(max(1, min(max((dim - 1) * lag, tau), x.size // 10)))


def _default_radii(points: np.ndarray, max_csum: float) -> np.ndarray:
    """Ten radii per decade over five decades below the radius where ``C`` reaches ``max_csum``.

    That radius is estimated (and then enlarged by 1.5) from the distances of 20 000 random
    pairs drawn with a fixed seed, so the result is deterministic. Counting only up to it, rather
    than up to the attractor's diameter, makes the dual-tree count about four times cheaper: its
    cost grows with the number of pairs inside the largest radius.
    """
    m = points.shape[0]
    rng = np.random.default_rng(0)
    i = rng.integers(0, m, 20000)
    j = rng.integers(0, m, 20000)
    d = np.sqrt(np.sum((points[i] - points[j]) ** 2, axis=1))
    d = d[i != j]
    top = 1.5 * float(np.quantile(d, min(1.0, 1.5 * max_csum)))
    if top <= 0.0:
        top = float(np.max(d)) if d.size and np.max(d) > 0 else 0.0
    if top == 0.0:
        raise MonitorError("`x` must not be constant; got a series whose delay vectors coincide")
    return top * np.logspace(-5.0, 0.0, 51)


def _pair_counts(points: np.ndarray, radii: np.ndarray, theiler: int) -> tuple[np.ndarray, int]:
    """Unordered pairs with ``j - i > theiler`` and distance ``<= r`` for each radius; and P."""
    m = points.shape[0]
    tree = cKDTree(points)
    ordered = np.asarray(tree.count_neighbors(tree, radii), dtype=np.int64)
    # ordered counts every pair twice and every point with itself once (offset 0); the tree
    # compares squared distances with squared radii, so the near-diagonal pairs are too (the
    # square root of a squared distance can round onto a radius the tree found it beyond)
    near = np.full(radii.size, m, dtype=np.int64)
    r2 = radii * radii
    for k in range(1, min(theiler, m - 1) + 1):
        d2 = np.sum((points[k:] - points[:-k]) ** 2, axis=1)
        d2.sort()
        near += 2 * np.searchsorted(d2, r2, side="right")
    counts = (ordered - near) // 2
    n_allowed = (m - theiler) * (m - theiler - 1) // 2 if m > theiler + 1 else 0
    return counts, int(n_allowed)


def correlation_sum(x, radii, *, dim: int, lag: int, theiler: int) -> np.ndarray:
    """Theiler-windowed correlation sum ``C(eps)`` of eq. (1) (Grassberger & Procaccia 1983).

    Parameters
    ----------
    x : array_like, shape (n,)
        Scalar finite real series; it is delay-embedded with ``dim`` and ``lag``. Complex
        input is refused (:class:`MonitorError`): pass one real channel of a phasor
        (``np.abs(z)``, ``z.real``, ``z.imag``).
    radii : array_like, shape (k,)
        Positive finite radii ``eps`` (a real array: complex, bool, object or string arrays
        are refused like such an ``x``).
    dim, lag : int
        Embedding dimension and delay (samples).
    theiler : int
        ``n_min`` of eq. (1): pairs with ``|i - j| <= theiler`` are excluded (``>= 0``).

    Returns
    -------
    ndarray, shape (k,)
        ``C(eps)``: the fraction of allowed pairs ``(i < j, j - i > theiler)`` whose Euclidean
        distance is ``<= eps``. Normalised by the number of allowed pairs (see module docstring).
    """
    arr = _as_series(x)
    dim = _positive_int(dim, "dim")
    lag = _positive_int(lag, "lag")
    theiler = _positive_int(theiler, "theiler", minimum=0)
    r = _radii(radii)
    if r.size == 0:
        raise MonitorError("`radii` must be a non-empty 1-D array of positive finite numbers; "
                           "got an empty array")
    m = _embedded_length(arr.size, dim, lag)
    if m < theiler + 2:
        raise MonitorError(f"`theiler` = {theiler} leaves no pair: `x` (n = {arr.size}, `dim` = "
                           f"{dim}, `lag` = {lag}) gives {m} delay vectors, at least theiler + 2 "
                           f"= {theiler + 2} needed")
    points = delay_embed(arr, dim, lag)
    counts, n_allowed = _pair_counts(points, r, theiler)
    return counts / n_allowed


def most_linear_window(u: np.ndarray, v: np.ndarray, min_span: float,
                       min_points: int = 4) -> tuple[int, int, float, float, float]:
    """Window ``[a, b]`` of ``(u, v)`` on which a straight line fits best.

    Among all contiguous windows whose ``u``-span is at least ``min_span`` and that hold at
    least ``min_points`` points, the one with the smallest root-mean-square residual of the
    least-squares line is returned. Only the shortest admissible window from each start is
    tried: on a curve that bends, extending a window does not lower its residual.

    Returns
    -------
    a, b : int
        Inclusive indices of the window.
    slope, intercept, rms : float
    """
    n = u.size
    best = None
    for a in range(n):
        ends = np.flatnonzero(u[a:] - u[a] >= min_span - 1e-12)
        if ends.size == 0:
            break
        b = a + max(int(ends[0]), min_points - 1)
        if b >= n:
            break
        uu, vv = u[a: b + 1], v[a: b + 1]
        um, vm = uu.mean(), vv.mean()
        du = uu - um
        slope = float(np.dot(du, vv - vm) / np.dot(du, du))
        rms = float(np.sqrt(np.mean((vv - vm - slope * du) ** 2)))
        if best is None or rms < best[4]:
            best = (a, b, slope, float(vm - slope * um), rms)
    if best is None:
        raise MonitorError(f"no window spans {min_span:g} with at least {min_points} points; "
                           f"the usable range spans {u[-1] - u[0] if n else 0.0:g}")
    return best


@dataclass(frozen=True)
class DimensionResult:
    """Correlation dimension estimate (Grassberger–Procaccia).

    Attributes
    ----------
    value : float
        ``D2``, slope of ``log C`` against ``log eps`` on the scaling range.
    fit_range : tuple of float
        ``(eps_lo, eps_hi)``: the scaling range used.
    radii : ndarray
        All radii at which ``C`` was evaluated.
    csum : ndarray
        ``C(eps)`` at ``radii`` (eq. (1)).
    residual : float
        RMS residual of the straight-line fit in natural-log units of ``C``.
    dim, lag, theiler : int
        Embedding parameters and Theiler window used.
    """

    value: float
    fit_range: tuple[float, float]
    radii: np.ndarray
    csum: np.ndarray
    residual: float
    dim: int
    lag: int
    theiler: int


def correlation_dimension(x, *, dim: int, lag: int = 1, theiler: int | None = None,
                          radii=None, fit_range: tuple[float, float] | None = None,
                          min_pairs: int = 1000, max_csum: float = 0.1,
                          min_decades: float = 1.0) -> DimensionResult:
    """Correlation dimension ``D2`` (Grassberger & Procaccia 1983; paper eq. (1)).

    ``D2`` is the slope of ``log C(eps)`` against ``log eps`` over a scaling range.

    Parameters
    ----------
    x : array_like, shape (n,)
        Scalar finite real series (int or float dtype, at least 10 samples). Complex, bool,
        object, string, masked or multi-dimensional input is refused with
        :class:`MonitorError`: pass one real channel of a complex phasor ``z``
        (``np.abs(z)``, ``z.real`` or ``z.imag``).
    dim : int
        Embedding dimension.
    lag : int
        Delay in samples. Default 1 (maps); use :func:`mutual_information_lag` for flows.
    theiler : int, optional
        Theiler window ``n_min``. Default ``max((dim - 1) lag, autocorrelation time)``
        (capped at ``n / 10``), see :func:`autocorrelation_time`.
    radii : array_like, optional
        Radii at which ``C`` is evaluated. Default: 10 per decade over the five decades below
        the radius where ``C`` is about ``1.5 max_csum`` (estimated from a fixed-seed sample of
        20 000 pairs): the dual-tree count costs in proportion to the pairs inside the largest
        radius, so radii that the automatic fit never uses are not counted.
    fit_range : (float, float), optional
        Scaling range ``(eps_lo, eps_hi)`` to fit instead of the automatic rule.
    min_pairs : int
        Automatic rule: radii whose count holds fewer than this many pairs are not used
        (relative count error above about 1/sqrt(min_pairs)). 1000 rather than 200 cut the
        worst Lorenz estimate over 20 initial conditions (n = 10 000) from 2.29 to 2.16 and
        left Hénon unchanged.
    max_csum : float
        Automatic rule: radii with ``C > max_csum`` are not used. Near the attractor's size the
        curve bends (Lorenz, dim 3: the local slope of ``log C`` is 2.04–2.14 at C = 3e-4 but
        1.67–1.84 at C = 3e-2; ``benchmarks/monitor.py --fit-ranges``).
    min_decades : float
        Automatic rule: the scaling range spans at least this many decades of radius.

    Returns
    -------
    DimensionResult

    Raises
    ------
    MonitorError
        Naming the argument, before any pair is counted: a bad ``x``, non-integer or
        non-positive ``dim``/``lag``/``min_pairs``, a negative ``theiler``, ``dim``/``lag``/
        ``theiler`` that leave fewer than ``theiler + 10`` delay vectors, ``radii`` not
        increasing positive, a ``fit_range`` that is not ``0 < lo < hi`` (or covers fewer
        than 2 radii), ``max_csum`` outside ``(0, 1]``, ``min_decades <= 0``.

    Notes
    -----
    Automatic scaling range: among the usable radii (``min_pairs`` pairs at least,
    ``C <= max_csum``, at least twice the series' resolution: the smallest gap between two
    distinct sample values, below which ``C`` counts only coincident vectors and is flat), the
    window spanning ``min_decades`` decades on which ``log C`` is most linear (smallest RMS
    residual); if the usable radii span less than that, all of them are fitted (at least 4
    radii are needed, else :class:`MonitorError`). A leading plateau of ``C`` (delay vectors
    that repeat: a series periodic on the sampling grid, e.g. a sine of 100 samples per
    period, or held values) is left out but for its last radius; the rest must then span
    ``min_decades``, else :class:`MonitorError`. This rule
    reproduced Hénon (1.21), Lorenz (2.05) and the growth of ``D2`` with ``dim`` for white
    noise on series of 6 000–12 000 points. The spread over initial conditions is that of the
    data, not of the rule: over 20 random initial conditions at
    n = 10 000, Hénon gave 1.17–1.24 (17 of 20 within 1.21 +- 0.03; the local slope of Hénon's
    ``log C`` oscillates) and Lorenz 1.94–2.16 (17 of 20 within 2.05 +- 0.1); windows of 1.5 or
    2 decades, or a flatness-of-local-slope criterion, did no better on both at once.
    """
    arr = _as_series(x, min_length=10)
    dim = _positive_int(dim, "dim")
    lag = _positive_int(lag, "lag")
    if theiler is not None:
        theiler = _positive_int(theiler, "theiler", minimum=0)
    if radii is not None:
        r = _radii(radii)
        if r.size < 2 or np.any(np.diff(r) <= 0):
            raise MonitorError(f"`radii` must be an increasing 1-D array of at least 2 "
                               f"positive numbers; got {np.asarray(radii)!r}")
    if fit_range is not None:
        lo, hi = _pair(fit_range, "fit_range")
        if not lo > 0:
            raise MonitorError(f"`fit_range` must be (lo, hi) with 0 < lo < hi; got {fit_range}")
        if radii is not None and np.count_nonzero((r >= lo) & (r <= hi)) < 2:
            raise MonitorError(f"`fit_range` must cover at least 2 of the `radii`; got "
                               f"{fit_range} for radii {r[0]:g}..{r[-1]:g}")
    min_pairs = _positive_int(min_pairs, "min_pairs")
    max_csum = _real(max_csum, "max_csum", low=0.0, high=1.0, high_open=False)
    min_decades = _real(min_decades, "min_decades", low=0.0)
    m = _embedded_length(arr.size, dim, lag)
    if m < 10:
        raise MonitorError(f"`x` must give at least 10 delay vectors; got {m} (n = {arr.size}, "
                           f"`dim` = {dim}, `lag` = {lag})")
    if theiler is None:
        theiler = _default_theiler(arr, dim, lag)
    if m < theiler + 10:
        raise MonitorError(f"`theiler` = {theiler} is too large: `x` (n = {arr.size}, `dim` = "
                           f"{dim}, `lag` = {lag}) gives {m} delay vectors, at least "
                           f"theiler + 10 = {theiler + 10} needed")
    points = delay_embed(arr, dim, lag)
    if radii is None:
        r = _default_radii(points, max_csum)
    counts, n_allowed = _pair_counts(points, r, theiler)
    csum = counts / n_allowed
    log_r = np.log(r)
    if fit_range is not None:
        use = (r >= lo) & (r <= hi) & (counts > 0)
        if np.count_nonzero(use) < 2:
            raise MonitorError(f"`fit_range` must be (lo, hi) with 0 < lo < hi covering at least "
                               f"2 radii with nonzero C; got {fit_range}")
        u, v = log_r[use], np.log(csum[use])
        slope, intercept = np.polyfit(u, v, 1)
        rms = float(np.sqrt(np.mean((v - slope * u - intercept) ** 2)))
        return DimensionResult(float(slope), (lo, hi), r, csum, rms, dim, lag, theiler)
    # Below the series' resolution (the smallest gap between two distinct sample values) only
    # coincident delay vectors are within eps: C is flat there (slope 0, zero residual) and a
    # quantised series would be fitted on that plateau.  Radii below twice it are not used.
    levels = np.unique(arr)
    resolution = float(np.min(np.diff(levels))) if levels.size > 1 else 0.0
    use = np.flatnonzero((counts >= min_pairs) & (csum <= max_csum) & (r >= 2.0 * resolution))
    if use.size == 0 or use[-1] - use[0] < 3:  # most_linear_window fits 4 radii at least
        raise MonitorError(f"fewer than 4 radii have between {min_pairs} pairs and C = "
                           f"{max_csum} above twice the series' resolution ({resolution:g}); "
                           f"the series (n = {arr.size}) is too short, too coarsely quantised, "
                           f"or `radii` misses the scaling range")
    use = np.arange(use[0], use[-1] + 1)
    # A series periodic on the sampling grid (a sine of P samples per period) repeats its
    # delay vectors, exactly or to rounding: C is flat (only the repeats, C = 1/P) from the
    # smallest radius up to the spacing of distinct vectors, and a line fits that plateau
    # exactly (slope 0).  The plateau is not used, except its last radius, where C starts to
    # grow; what is left must span `min_decades` (the steps of C between the P vectors
    # bias the slope upwards on a shorter range: 1.14 for P = 100, 1.70 for P = 30).
    flat = 0
    while flat + 1 < use.size and counts[use[flat]] == counts[use[flat + 1]]:
        flat += 1
    if flat:
        use = use[flat:]
        if use.size < 4 or log_r[use[-1]] - log_r[use[0]] < min_decades * np.log(10.0) - 1e-12:
            raise MonitorError(f"`x` repeats its delay vectors (periodic on the sampling grid or "
                               f"held values: C = {csum[use[0]]:.3g}, flat up to radius "
                               f"{r[use[0]]:g}); "
                               f"above that plateau the radii up to C = {max_csum} span "
                               f"{(log_r[use[-1]] - log_r[use[0]]) / np.log(10.0):.2f} of the "
                               f"{min_decades:g} decades needed: more samples per period, or "
                               f"pass `fit_range`")
    u, v = log_r[use], np.log(csum[use])
    span = min(min_decades * np.log(10.0), u[-1] - u[0])
    a, b, slope, _, rms = most_linear_window(u, v, span)
    return DimensionResult(float(slope), (float(r[use[a]]), float(r[use[b]])), r, csum, rms,
                           dim, lag, theiler)
