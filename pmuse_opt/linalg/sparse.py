r"""Gain matrices on a fixed pattern: ``G = A^T diag(d) A`` into a precomputed upper CSC pattern.

The normal matrix of a Gauss–Newton step has the structural pattern of ``A^T A`` for the
fixed pattern of the Jacobian ``A``.  :func:`gram_plan` computes it once (Gustavson's
column algorithm) with the position ("slot") in it of every product of two entries of a
row; :func:`gram_values` then fills the values in one pass over the rows:

.. math:: G_{c_a c_b} \mathrel{+}= d_r A_{r c_a} A_{r c_b}, \qquad a \le b
          \text{ entries of row } r.

Index arrays are int64, values float64 (one compiled signature per kernel).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

__all__ = ["gram_plan", "gram_values", "sym_upper_matvec", "csr_transpose_pattern"]


def csr_transpose_pattern(indptr, indices, n):
    """CSC of a CSR pattern: ``(t_indptr, t_rows, t_pos)``, column ``j`` holding the rows
    ``t_rows[t_indptr[j]:t_indptr[j+1]]`` (ascending) with the values ``data[t_pos[...]]``."""
    indptr = np.asarray(indptr, dtype=np.int64)
    slots = np.arange(indptr[-1], dtype=np.int64)
    T = sp.csr_matrix((slots, np.asarray(indices, dtype=np.int64), indptr),
                      shape=(indptr.size - 1, int(n))).tocsc()
    return T.indptr.astype(np.int64), T.indices.astype(np.int64), T.data


@njit(cache=True)
def _gram_plan(indptr, indices, t_indptr, t_rows, t_pos, n):
    L = indptr[1:] - indptr[:-1]
    pairs = L * (L + 1) // 2
    pair_start = np.cumsum(pairs) - pairs  # the first pair of each row
    n_pairs = np.sum(pairs)
    u_indptr = np.empty(n + 1, dtype=np.int64)
    u_indices = np.empty(n_pairs + n, dtype=np.int64)
    slots = np.empty(n_pairs, dtype=np.int32)  # positions < 2^31 (checked by the caller)
    mark = np.full(n, -1, dtype=np.int64)
    pos = np.zeros(n, dtype=np.int64)
    q = 0
    u_indptr[0] = 0
    for j in range(n):
        q0 = q
        mark[j] = j
        u_indices[q] = j
        q += 1
        for k in range(t_indptr[j], t_indptr[j + 1]):  # the rows of A in column j
            r = t_rows[k]
            for p in range(indptr[r], t_pos[k]):  # entries of row r left of column j
                c = indices[p]
                if mark[c] != j:
                    mark[c] = j
                    u_indices[q] = c
                    q += 1
        for t in range(q0 + 1, q):  # insertion sort (a column holds few rows)
            v = u_indices[t]
            i = t - 1
            while i >= q0 and u_indices[i] > v:
                u_indices[i + 1] = u_indices[i]
                i -= 1
            u_indices[i + 1] = v
        for t in range(q0, q):
            pos[u_indices[t]] = t
        for k in range(t_indptr[j], t_indptr[j + 1]):  # slots of the pairs (a, b = j)
            r = t_rows[k]
            s = indptr[r]
            b = t_pos[k] - s
            base = pair_start[r] + b * (b + 1) // 2
            for a in range(b + 1):
                slots[base + a] = pos[indices[s + a]]
        u_indptr[j + 1] = q
    return u_indptr, u_indices[:q].copy(), slots


def gram_plan(indptr, indices, n):
    r"""Symbolic product for ``A^T diag(d) A``: the upper CSC pattern and the pair slots.

    For a CSR pattern with sorted columns in each row, returns ``(u_indptr, u_indices,
    slots)``: the upper triangle of the structural pattern of ``A^T A + I`` (rows sorted
    within each column, so the diagonal is the last entry of its column), and for every
    pair ``a <= b`` of entries of a row (rows in order, then ``b``, then ``a``) the
    position of ``(c_a, c_b)`` in that pattern.  The pattern is structural (no cancellation).
    """
    indptr = np.asarray(indptr, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    counts = np.diff(indptr)
    if int(np.sum(counts * (counts + 1) // 2)) + int(n) >= 2 ** 31:
        raise ValueError("gram_plan: the product has 2^31 entries or more (int32 slots)")
    t_indptr, t_rows, t_pos = csr_transpose_pattern(indptr, indices, n)
    return _gram_plan(indptr, indices, t_indptr, t_rows, t_pos, int(n))


@njit(cache=True)
def _pair_values(data, indptr, slots, d, use_d, out):
    m = indptr.size - 1
    for q in range(out.size):
        out[q] = 0.0
    k = 0
    for r in range(m):
        s, e = indptr[r], indptr[r + 1]
        w = d[r] if use_d else 1.0
        for b in range(s, e):
            vb = w * data[b]
            for a in range(s, b + 1):
                out[slots[k]] += data[a] * vb
                k += 1
    return out


def gram_values(data, indptr, slots, size, d=None):
    r"""Values of ``G = A^T diag(d) A`` in the upper pattern of :func:`gram_plan` (the module
    docstring's sum).

    Parameters
    ----------
    data, indptr : ndarray
        The CSR values and row pointer of ``A`` (the pattern the plan was computed from).
    slots : ndarray
        From :func:`gram_plan`.
    size : int
        Number of entries of the pattern (``u_indptr[-1]``).
    d : ndarray, optional
        Row weights (default ones).
    """
    out = np.empty(int(size))
    use_d = d is not None
    dd = np.asarray(d, dtype=np.float64) if use_d else np.empty(0)
    return _pair_values(np.asarray(data, dtype=np.float64), indptr, slots, dd, use_d, out)


@njit(cache=True)
def _sym_upper_matvec(u_indptr, u_indices, u_data, x, y):
    n = u_indptr.size - 1
    for j in range(n):
        y[j] = 0.0
    for j in range(n):
        xj = x[j]
        s = 0.0
        for q in range(u_indptr[j], u_indptr[j + 1]):
            i = u_indices[q]
            v = u_data[q]
            if i == j:
                s += v * xj
            else:
                y[i] += v * xj
                s += v * x[i]
        y[j] += s
    return y


def sym_upper_matvec(u_indptr, u_indices, u_data, x):
    """``y = G x`` for the symmetric ``G`` given by its upper triangle (CSC)."""
    x = np.asarray(x, dtype=np.float64)
    return _sym_upper_matvec(u_indptr, u_indices, u_data, x, np.empty(x.size))
