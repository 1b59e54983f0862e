r"""Pair counts and nearest neighbours of the monitor's short windows, by direct loops.

The streaming monitor (:mod:`pmuse_opt.monitor.procedure`) re-estimates the correlation
dimension and the Lyapunov exponent on a window of ``M`` ~ 100 delay vectors every few
samples.  At that size a KD-tree costs more to build and traverse than comparing all
``M (M - 1) / 2`` pairs, so the two kernels below compare them directly:

* :func:`far_pair_counts` -- for increasing radii ``r_q``, the number of pairs ``i < j``
  with ``j - i > theiler`` and ``||X_i - X_j||^2 <= r_q^2`` (the counts of
  :func:`pmuse_opt.monitor.dimension.correlation_sum`; squared distances compared with
  squared radii, as :class:`scipy.spatial.cKDTree` does for ``p = 2``);
* :func:`nearest_outside` -- for each of the first ``n`` vectors, its nearest neighbour
  among them with ``|i - j| > theiler`` (``-1`` if none; ties go to the lowest index), as
  :func:`pmuse_opt.monitor.embedding.nearest_outside_window` except among equidistant
  neighbours, which the KD-tree there returns in its own order (a quantised series has many:
  the exponents of 24 windows of a stream quantised to 0.1 then differed by up to 0.03 per s);
* :func:`track_distances` -- ``||X_{i+k} - X_{j+k}||`` for the pairs and ``k = 0..horizon``
  (Rosenstein's divergence curve before its logarithm and mean), each squared norm summed
  in order (the compiled code may contract products and sums differently from numpy, so
  the distances agree with numpy's to a few units in the last place, not bit for bit).

Values float64, indices int64 (one compiled signature per kernel).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["far_pair_counts", "nearest_outside", "track_distances"]


@njit(cache=True)
def _far_pair_counts(points, r2, theiler, counts):
    m, dim = points.shape
    nr = r2.size
    hist = np.zeros(nr + 1, dtype=np.int64)
    for i in range(m):
        for j in range(i + theiler + 1, m):
            d2 = 0.0
            for k in range(dim):
                u = points[i, k] - points[j, k]
                d2 += u * u
            q = nr
            for t in range(nr):
                if d2 <= r2[t]:
                    q = t
                    break
            hist[q] += 1
    acc = 0
    for t in range(nr):
        acc += hist[t]
        counts[t] = acc
    return counts


def far_pair_counts(points, radii, theiler):
    """Counts (int64, one per radius, radii increasing) of the pairs ``j - i > theiler``
    within each radius."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    r = np.ascontiguousarray(radii, dtype=np.float64)
    counts = np.empty(r.size, dtype=np.int64)
    return _far_pair_counts(points, r * r, np.int64(theiler), counts)


@njit(cache=True)
def _nearest_outside(points, n, theiler, out):
    dim = points.shape[1]
    for i in range(n):
        best = np.inf
        bj = -1
        for j in range(n):
            if abs(i - j) > theiler:
                d2 = 0.0
                for k in range(dim):
                    u = points[i, k] - points[j, k]
                    d2 += u * u
                if d2 < best:
                    best = d2
                    bj = j
        out[i] = bj
    return out


def nearest_outside(points, n, theiler):
    """Index of the nearest of ``points[:n]`` outside the Theiler window of each (or -1)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    out = np.empty(int(n), dtype=np.int64)
    return _nearest_outside(points, np.int64(n), np.int64(theiler), out)


@njit(cache=True)
def _track_distances(points, i_idx, j_idx, horizon, out):
    dim = points.shape[1]
    for k in range(horizon + 1):
        for p in range(i_idx.size):
            a = i_idx[p] + k
            b = j_idx[p] + k
            d2 = 0.0
            for c in range(dim):
                u = points[a, c] - points[b, c]
                d2 += u * u
            out[k, p] = math.sqrt(d2)
    return out


def track_distances(points, i_idx, j_idx, horizon):
    """``out[k, p] = ||points[i_p + k] - points[j_p + k]||``, ``k = 0..horizon``."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    i_idx = np.ascontiguousarray(i_idx, dtype=np.int64)
    j_idx = np.ascontiguousarray(j_idx, dtype=np.int64)
    out = np.empty((int(horizon) + 1, i_idx.size))
    return _track_distances(points, i_idx, j_idx, np.int64(horizon), out)
