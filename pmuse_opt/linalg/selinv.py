r"""Selected inversion: entries of ``G^{-1}`` on the pattern of the sparse factor of ``G``.

For a symmetric positive definite ``G`` (the gain matrix ``A^T A`` of a weighted
Jacobian) with the ``LDL^T`` factorization ``P G P^T = L D L^T`` of QDLDL (``L`` unit
lower triangular, AMD ordering ``P``), the inverse ``Z = (P G P^T)^{-1}`` satisfies

.. math::  Z = D^{-1} L^{-1} + (I - L^T) Z ,

so that, going through the columns from the last to the first, every entry of ``Z`` on
the (filled) pattern of ``L`` needs only entries of ``Z`` already computed on that
pattern (Takahashi, Fagan and Chen, 1973; Erisman and Tinney, 1975).  Here the
columns are grouped into *fundamental supernodes* ``J`` (consecutive columns whose
below-block row structure ``S`` is the same), and each supernode is one block step

.. math::  Z_{SJ} = -Z_{SS} L_{SJ} L_{JJ}^{-1}, \qquad
           Z_{JJ} = L_{JJ}^{-T} \left(D_J^{-1} L_{JJ}^{-1} - L_{SJ}^T Z_{SJ}\right),

with dense ``L_{JJ}`` (unit lower triangular) and ``L_{SJ}``; ``Z_{SS}`` is gathered
from the stored entries (the pattern of a Cholesky factor is chordal, so ``S x S`` lies
in it).  Nothing of size ``n x n`` is formed: the work is ``sum_J |S_J|^2 |J|`` and the
storage is ``nnz(L)``.

:func:`hat_diagonal` uses it for the diagonal of the hat matrix
``K = A G^{-1} A^T`` (``K_ii = a_i^T G^{-1} a_i`` needs ``G^{-1}`` only on the pattern
of ``G = A^T A``, which is contained in that of ``L + L^T``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dtrtri as _dtrtri
import scipy.sparse as sp

__all__ = ["SelectedInverse", "selected_inverse", "structural_gram", "hat_diagonal"]


@dataclass(frozen=True, eq=False)
class SelectedInverse:
    """Entries of ``G^{-1}`` on the pattern of the ``LDL^T`` factor of ``G``.

    Attributes
    ----------
    n : int
        Order of ``G``.
    perm : ndarray of int
        The fill-reducing ordering: ``G[perm][:, perm] = (I + L) D (I + L)^T``.
    L : scipy.sparse.csc_matrix
        Strictly lower triangle of the unit lower factor (sorted indices, explicit zeros
        of the structural pattern kept).
    d : ndarray
        ``D``.
    z_lower : ndarray
        ``Z[i, j]`` of ``Z = (G[perm][:, perm])^{-1}`` for every stored entry ``(i, j)``
        of ``L`` (same order as ``L.data``).
    z_diag : ndarray
        ``diag(Z)`` (permuted order).
    solver : object
        The QDLDL factorization (``solver.solve(rhs)`` solves ``G x = rhs``).
    """

    n: int
    perm: np.ndarray
    L: sp.csc_matrix = field(repr=False)
    d: np.ndarray = field(repr=False)
    z_lower: np.ndarray = field(repr=False)
    z_diag: np.ndarray = field(repr=False)
    solver: object = field(repr=False)

    @property
    def iperm(self) -> np.ndarray:
        ip = np.empty(self.n, dtype=np.int64)
        ip[self.perm] = np.arange(self.n)
        return ip

    def diagonal(self) -> np.ndarray:
        """``diag(G^{-1})`` in the original order."""
        return self.z_diag[self.iperm]

    def entries(self, rows, cols) -> np.ndarray:
        """``(G^{-1})[rows, cols]`` for positions on the pattern of ``G`` (original order).

        Raises
        ------
        KeyError
            If a position is outside the pattern of ``L + L^T + I`` (the entry is not
            computed by selected inversion).
        """
        ip = self.iperm
        i, j = ip[np.asarray(rows, dtype=np.int64)], ip[np.asarray(cols, dtype=np.int64)]
        hi, lo = np.maximum(i, j), np.minimum(i, j)
        out = np.empty(hi.size)
        diag = hi == lo
        out[diag] = self.z_diag[hi[diag]]
        off = ~diag
        out[off] = self.z_lower[_lookup(self.L, self.n, lo[off], hi[off])]
        return out


def _keys(L: sp.csc_matrix, n: int) -> np.ndarray:
    return np.repeat(np.arange(n, dtype=np.int64), np.diff(L.indptr)) * n + L.indices


def _lookup(L, n, cols, rows, keys=None) -> np.ndarray:
    """Positions in ``L.data`` of the entries ``(rows, cols)`` (rows > cols); KeyError if absent."""
    keys = _keys(L, n) if keys is None else keys
    q = np.asarray(cols, dtype=np.int64) * n + np.asarray(rows, dtype=np.int64)
    pos = np.minimum(np.searchsorted(keys, q), max(keys.size - 1, 0))
    if q.size and (keys.size == 0 or not np.array_equal(keys[pos], q)):
        bad = int(np.flatnonzero(keys[pos] != q)[0]) if keys.size else 0
        raise KeyError(f"entry ({int(np.asarray(rows).ravel()[bad])}, "
                       f"{int(np.asarray(cols).ravel()[bad])}) of the permuted inverse is "
                       "outside the pattern of the factor")
    return pos


def structural_gram(A) -> sp.csc_matrix:
    """``A^T A`` (CSC, sorted) on the *structural* pattern of the product.

    Entries that cancel numerically are kept as explicit zeros, so that the factor's
    pattern (and with it the selected inverse) covers every pair of columns that share
    a row of ``A``.
    """
    A = sp.csr_matrix(A)
    P = sp.csr_matrix((np.ones(A.nnz), A.indices, A.indptr), shape=A.shape)
    S = (P.T @ P).tocoo()
    V = (A.T @ A).tocoo()
    n = A.shape[1]
    G = sp.coo_matrix((np.r_[np.zeros(S.nnz), V.data], (np.r_[S.row, V.row], np.r_[S.col, V.col])),
                      shape=(n, n)).tocsc()
    G.sum_duplicates()
    G.sort_indices()
    return G


def _supernodes(L: sp.csc_matrix, n: int):
    """Starts and ends of fundamental supernodes (``struct(j) = {j+1} U struct(j+1)``)."""
    cnt = np.diff(L.indptr)
    first = np.full(n, -1, dtype=np.int64)
    has = cnt > 0
    first[has] = L.indices[L.indptr[:-1][has]]
    join = (cnt[:-1] == cnt[1:] + 1) & (first[:-1] == np.arange(1, n))
    starts = np.flatnonzero(np.r_[True, ~join])
    ends = np.r_[starts[1:], n]
    return starts, ends


def selected_inverse(G) -> SelectedInverse:
    r"""Factor ``G`` (QDLDL, AMD) and compute ``G^{-1}`` on the pattern of the factor.

    Parameters
    ----------
    G : sparse matrix, shape (n, n)
        Symmetric positive definite, both triangles stored (e.g. :func:`structural_gram`).

    Returns
    -------
    SelectedInverse

    Raises
    ------
    numpy.linalg.LinAlgError
        If the factorization fails or a pivot of ``D`` is not positive (``G`` is not
        positive definite: the Jacobian is rank deficient).
    """
    import qdldl

    G = sp.csc_matrix(G)
    n = G.shape[0]
    try:
        solver = qdldl.Solver(G)
    except RuntimeError as exc:
        raise np.linalg.LinAlgError(f"LDL^T factorization of the gain matrix failed: {exc}") \
            from None
    L, d, perm = solver.factors()
    L = sp.csc_matrix(L)
    L.sort_indices()
    d = np.asarray(d, dtype=float)
    if not np.all(d > 0):
        k = int(np.flatnonzero(~(d > 0))[0])
        raise np.linalg.LinAlgError(f"the gain matrix is not positive definite: pivot {k} of "
                                    f"D is {d[k]:.3e}")
    z_lower, z_diag = _takahashi(L, d, n)
    return SelectedInverse(n=n, perm=np.asarray(perm, dtype=np.int64), L=L, d=d,
                           z_lower=z_lower, z_diag=z_diag, solver=solver)


def _takahashi(L: sp.csc_matrix, d: np.ndarray, n: int):
    """The supernodal recursion of the module docstring; returns (z_lower, z_diag)."""
    indptr, indices, data = L.indptr, L.indices, L.data
    keys = _keys(L, n)
    z = np.zeros(L.nnz)
    zd = np.zeros(n)
    starts, ends = _supernodes(L, n)
    masks: dict[tuple[int, int], tuple] = {}
    for c0, c1 in zip(starts[::-1].tolist(), ends[::-1].tolist()):
        w = c1 - c0
        lo, hi = indptr[c0], indptr[c1]
        S = indices[indptr[c1 - 1]:hi]
        s = S.size
        if w == 1:  # a single column: Z_Sj = -Z_SS l, Z_jj = 1/d_j - l^T Z_Sj
            l = data[lo:hi]
            if s:
                zs = _gather(z, zd, keys, S, n) @ l
                z[lo:hi] = -zs
                zd[c0] = 1.0 / d[c0] + l @ zs
            else:
                zd[c0] = 1.0 / d[c0]
            continue
        key = (w, s)
        if key not in masks:
            mask = np.zeros((w + s, w), dtype=bool)
            r, c = np.tril_indices(w + s, -1, w)
            mask[r, c] = True
            cc, rr = np.nonzero(mask.T)  # column-major order of the stored entries
            masks[key] = (rr, cc)
        rr, cc = masks[key]
        Lb = np.zeros((w + s, w))
        Lb[rr, cc] = data[lo:hi]
        Lb[np.arange(w), np.arange(w)] = 1.0
        LJJ, LSJ = Lb[:w], Lb[w:]
        LJJinv, info = _dtrtri(LJJ, lower=1, unitdiag=1)
        rhs = LJJinv / d[c0:c1, None]
        Zb = np.empty((w + s, w))
        if s:
            ZSJ = -(_gather(z, zd, keys, S, n) @ LSJ) @ LJJinv
            rhs -= LSJ.T @ ZSJ
            Zb[w:] = ZSJ
        Zb[:w] = LJJinv.T @ rhs
        zd[c0:c1] = np.diagonal(Zb[:w])
        z[lo:hi] = Zb[rr, cc]
    return z, zd


def _gather(z, zd, keys, S, n) -> np.ndarray:
    """The dense symmetric ``Z[S, S]`` from the stored lower entries and the diagonal."""
    s = S.size
    out = np.empty((s, s))
    out[np.arange(s), np.arange(s)] = zd[S]
    if s > 1:
        a, b = np.tril_indices(s, -1)  # a > b: row S[a], column S[b]
        pos = np.searchsorted(keys, S[b] * n + S[a])
        v = z[pos]
        out[a, b] = v
        out[b, a] = v
    return out


def hat_diagonal(A, inverse: SelectedInverse | None = None):
    r"""Diagonal of the hat matrix ``K = A (A^T A)^{-1} A^T`` without forming it.

    ``K_ii = a_i^T G^{-1} a_i = sum_{p, q} A_ip A_iq (G^{-1})_pq`` over the pairs of
    nonzeros of row ``i``; every such pair lies on the pattern of ``G = A^T A``, where
    :func:`selected_inverse` provides ``G^{-1}``.

    Parameters
    ----------
    A : sparse matrix, shape (m, n)
        Full column rank (the weighted Jacobian on the free coordinates).
    inverse : SelectedInverse, optional
        Of :func:`structural_gram` ``(A)`` (computed if not given).

    Returns
    -------
    K : ndarray, shape (m,)
    inverse : SelectedInverse
    """
    A = sp.csr_matrix(A)
    A.sort_indices()
    if inverse is None:
        inverse = selected_inverse(structural_gram(A))
    m, n = A.shape
    counts = np.diff(A.indptr)
    row = np.repeat(np.arange(m), counts)
    # all ordered pairs (p, q) of nonzeros within each row
    per = np.repeat(counts, counts)
    e = np.repeat(np.arange(A.nnz), per)
    first = np.repeat(A.indptr[:-1], counts)
    within = np.arange(e.size) - np.repeat(np.cumsum(per) - per, per)
    partner = np.repeat(first, per) + within
    zval = inverse.entries(A.indices[e], A.indices[partner])
    K = np.bincount(row[e], weights=A.data[e] * A.data[partner] * zval, minlength=m)
    return K, inverse
