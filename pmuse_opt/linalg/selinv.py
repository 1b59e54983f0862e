r"""Selected inversion: entries of ``G^{-1}`` on the pattern of the sparse factor of ``G``.

For a symmetric positive definite ``G`` (a gain ``A^T A``) with QDLDL's factorization
``P G P^T = (I + L) D (I + L)^T`` (``L`` strictly lower triangular, AMD ordering ``P``),
``Z = (P G P^T)^{-1}`` satisfies ``Z = D^{-1} (I + L)^{-1} - L^T Z`` (the first term lower
triangular with diagonal ``1/d``).  Column by column from the last, with ``S =
struct(L[:, j])``, its lower triangle is Takahashi's recurrence (Takahashi, Fagan and Chen,
1973; Erisman and Tinney, 1975):

.. math::  Z_{Sj} = -Z_{SS} L_{Sj}, \qquad
           Z_{jj} = 1/d_j - L_{Sj}^T Z_{Sj}.

Every entry it reads is on the pattern of ``L``, already computed (a Cholesky pattern is
chordal: for ``S_a > S_b`` in ``S`` the entry ``(S_a, S_b)`` is stored in column ``S_b``):
the storage is ``nnz(L)``.  :func:`hat_diagonal` needs ``G^{-1}`` only on the pattern of
``G = A^T A`` (within that of ``L + L^T``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .sparse import gram_plan, gram_values

__all__ = ["SelectedInverse", "selected_inverse", "structural_gram", "hat_diagonal",
           "constrained_hat_diagonal"]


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
        return np.argsort(self.perm)

    def diagonal(self) -> np.ndarray:
        """``diag(G^{-1})`` in the original order."""
        return self.z_diag[self.iperm]

    def entries(self, rows, cols) -> np.ndarray:
        """``(G^{-1})[rows, cols]`` for positions on the pattern of ``G`` (original order).

        Raises
        ------
        KeyError
            If a position is outside the pattern of ``L + L^T + I`` (not computed).
        """
        rows = np.asarray(rows, dtype=np.int64).ravel()
        cols = np.asarray(cols, dtype=np.int64).ravel()
        out = np.empty(rows.size)
        bad = _entries_kernel(self.L.indptr, self.L.indices, self.z_lower, self.z_diag,
                              self.iperm, rows, cols, out)
        if bad >= 0:
            raise KeyError(f"entry ({int(rows[bad])}, {int(cols[bad])}) of the inverse is "
                           "outside the pattern of the factor")
        return out


@njit(cache=True)
def _position(indptr, indices, col, row):
    """Position in ``L.data`` of the entry ``(row, col)``, ``row > col`` (binary search); -1
    if it is not stored."""
    lo, hi = indptr[col], indptr[col + 1]
    p = lo + np.searchsorted(indices[lo:hi], row)
    return p if p < hi and indices[p] == row else -1


@njit(cache=True)
def _entries_kernel(indptr, indices, z, zd, ip, rows, cols, out):
    """``out[t] = Z[ip[rows[t]], ip[cols[t]]]`` (symmetric); the first ``t`` whose entry is
    not stored, or -1."""
    for t in range(rows.size):
        i = ip[rows[t]]
        j = ip[cols[t]]
        if i == j:
            out[t] = zd[i]
            continue
        p = _position(indptr, indices, min(i, j), max(i, j))
        if p < 0:
            return t
        out[t] = z[p]
    return -1


def structural_gram(A) -> sp.csc_matrix:
    """``A^T A`` (CSC, sorted) on the *structural* pattern of the product: entries that cancel
    are kept as explicit zeros, so that the factor's pattern (and the selected inverse)
    covers every pair of columns that share a row of ``A``."""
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
    return _factor_and_invert(sp.csc_matrix(G), upper=False)


def _factor_and_invert(G: sp.csc_matrix, upper: bool) -> SelectedInverse:
    """:func:`selected_inverse` of ``G`` given by both triangles or (``upper``) the upper one."""
    import qdldl

    n = G.shape[0]
    try:
        solver = qdldl.Solver(G, upper=upper)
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
    z_lower, z_diag = _takahashi(L, d)
    return SelectedInverse(n=n, perm=np.asarray(perm, dtype=np.int64), L=L, d=d,
                           z_lower=z_lower, z_diag=z_diag, solver=solver)


def _takahashi(L: sp.csc_matrix, d: np.ndarray):
    """The recurrence of the module docstring on ``L`` (CSC, sorted rows); ``(z_lower, z_diag)``."""
    z = np.zeros(L.nnz)
    zd = np.zeros(d.size)
    indptr = np.asarray(L.indptr, dtype=np.int64)
    indices = np.asarray(L.indices, dtype=np.int64)
    j = _takahashi_kernel(indptr, indices, np.asarray(L.data, dtype=np.float64),
                          np.asarray(d, dtype=np.float64), z, zd)
    if j >= 0:  # not a Cholesky pattern: an entry Z_{S_a S_b} is not stored
        raise KeyError(f"column {j} of the factor: the pattern is not closed under "
                       "elimination (an entry of Z[S, S] is not stored)")
    return z, zd


@njit(cache=True)
def _takahashi_kernel(indptr, indices, data, d, z, zd):
    r"""Takahashi's recurrence (module docstring) in place into ``z`` (``L.data``'s positions)
    and ``zd``, ``Z_{S_a S_b}`` (``a > b``) read from column ``S_b`` by a merge scan.  -1, or
    the column ``j`` whose ``Z[S, S]`` is not stored (not a factor's pattern; nothing is read
    out of bounds)."""
    n = d.size
    for j in range(n - 1, -1, -1):
        lo = indptr[j]
        hi = indptr[j + 1]
        for t in range(lo, hi):
            z[t] = 0.0
        for b in range(lo, hi):
            c = indices[b]
            lb = data[b]
            acc = -zd[c] * lb
            p = indptr[c]
            pend = indptr[c + 1]
            for a in range(b + 1, hi):
                r = indices[a]
                while p < pend and indices[p] < r:
                    p += 1
                if p == pend or indices[p] != r:
                    return j
                zac = z[p]
                z[a] -= zac * lb  # Z_{S_a j} -= Z_{S_a S_b} L_{S_b j}
                acc -= zac * data[a]  # Z_{S_b j} -= Z_{S_b S_a} L_{S_a j}
                p += 1
            z[b] += acc
        zjj = 1.0 / d[j]
        for t in range(lo, hi):
            zjj -= data[t] * z[t]
        zd[j] = zjj
    return -1


@njit(cache=True)
def _hat_pairs(data, indptr, slots, zu, K):
    r"""``K_r = sum_{a <= b} (2 - [a = b]) A_ra A_rb Z_{c_a c_b}`` per row ``r`` of ``A`` (CSR),
    ``Z_{c_a c_b} = zu[slots[k]]`` in the pair order of :func:`.sparse.gram_plan`."""
    k = 0
    for r in range(indptr.size - 1):
        s = indptr[r]
        e = indptr[r + 1]
        acc = 0.0
        for b in range(s, e):
            vb = data[b]
            for a in range(s, b):
                acc += 2.0 * data[a] * vb * zu[slots[k]]
                k += 1
            acc += vb * vb * zu[slots[k]]
            k += 1
        K[r] = acc
    return K


def hat_diagonal(A, inverse: SelectedInverse | None = None):
    r"""Diagonal of the hat matrix ``K = A (A^T A)^{-1} A^T`` without forming it.

    ``K_ii = a_i^T G^{-1} a_i = sum_{p, q} A_ip A_iq (G^{-1})_pq`` over the pairs of
    nonzeros of row ``i``, which lie on the pattern of ``G = A^T A`` (the slots of
    :func:`.sparse.gram_plan`), where :func:`selected_inverse` provides ``G^{-1}``.

    Parameters
    ----------
    A : sparse matrix, shape (m, n)
        Full column rank (the weighted Jacobian on the free coordinates).
    inverse : SelectedInverse, optional
        Of :func:`structural_gram` ``(A)``, or of any matrix whose factor's pattern covers
        that of ``A^T A``; computed if not given.

    Returns
    -------
    K : ndarray, shape (m,)
    inverse : SelectedInverse

    Raises
    ------
    numpy.linalg.LinAlgError
        If ``A^T A`` is not positive definite (``A`` is rank deficient).
    KeyError
        If ``inverse`` is given and its factor's pattern does not cover that of
        ``A^T A`` (it is not of this matrix's gain).
    """
    A = sp.csr_matrix(A)
    A.sum_duplicates()  # canonical: sorted columns, no duplicates
    m, n = A.shape
    indptr = np.asarray(A.indptr, dtype=np.int64)
    u_indptr, u_indices, slots = gram_plan(indptr, A.indices, n)
    data = np.asarray(A.data, dtype=np.float64)
    if inverse is None:
        u = gram_values(data, indptr, slots, int(u_indptr[-1]))
        inverse = _factor_and_invert(sp.csc_matrix((u, u_indices, u_indptr), shape=(n, n)),
                                     upper=True)
    cols = np.repeat(np.arange(u_indptr.size - 1, dtype=np.int64), np.diff(u_indptr))
    try:
        zu = inverse.entries(u_indices, cols)
    except KeyError as exc:
        raise KeyError(f"A^T A: {exc.args[0]}: `inverse` is not of this matrix's gain") from None
    return _hat_pairs(data, indptr, slots, zu, np.empty(m)), inverse


def constrained_hat_diagonal(A, C):
    r"""``K_ii = a_i^T E a_i`` for the rows of ``A`` when the rows of ``C`` are constraints.

    ``E`` is the covariance of the WLS step ``min ||A y - r||`` subject to ``C y = c``: on
    the null space of ``C``, ``E = Z (Z^T A^T A Z)^{-1} Z^T`` (the limit of the gain's
    inverse as the weights of ``C``'s rows grow; zero-injection rows with ``sigma`` 1e-10
    are such rows, and ``A^T A + w^2 C^T C`` is then too ill-conditioned to factor).  With
    ``C`` scaled to ``A``'s row norms (``E`` does not change) and ``G_a = A^T A + C^T C``
    (positive definite when ``A`` and ``C`` together determine ``y``),

    .. math::  E = G_a^{-1} - X S^{-1} X^T, \qquad X = G_a^{-1} C^T, \quad S = C X

    (the inverse's ``(1, 1)`` block of ``[[G_a, C^T], [C, 0]]``; adding ``C^T C`` to the
    ``(1, 1)`` block does not change it), so ``K_ii = (a_i^T G_a^{-1} a_i)
    - ||(A X S^{-1/2})_i||^2``: :func:`hat_diagonal` of ``[A; C]`` and ``p = rows(C)``
    solves with its factor.  Dependent rows of ``C`` (eigenvalues of ``S`` below ``1e-12``
    of the largest) are dropped.

    Returns
    -------
    K : ndarray, shape (rows(A),)
    inverse : SelectedInverse
        Of ``G_a``.
    W : ndarray, shape (n, rank C)
        ``X S^{-1/2}``: ``E v = G_a^{-1} v - W (W^T v)``.
    spectrum : tuple (Q, lam)
        The kept eigenvectors ``Q`` (rows(C), rank C) and eigenvalues ``lam`` (in
        ``(0, 1]``) of ``S`` for the scaled ``C``, ``W = X Q lam^{-1/2}``: the constraints'
        multipliers and their covariance (:mod:`pmuse_opt.residuals`).

    Raises
    ------
    numpy.linalg.LinAlgError
        If ``G_a`` is not positive definite (``A`` and ``C`` do not determine ``y``).
    """
    A, C = sp.csr_matrix(A), sp.csr_matrix(C)
    typical = float(np.median(spla.norm(A, axis=1))) if A.shape[0] else 1.0
    cn = spla.norm(C, axis=1)
    C = sp.diags(np.where(cn > 0, typical / np.where(cn > 0, cn, 1.0), 0.0)) @ C
    K_all, inverse = hat_diagonal(sp.vstack([A, C], format="csr"))
    Ct = C.T.toarray()
    X = np.column_stack([inverse.solver.solve(Ct[:, k]) for k in range(Ct.shape[1])]) \
        if Ct.shape[1] else np.zeros((A.shape[1], 0))
    S = C @ X
    lam, Q = np.linalg.eigh(0.5 * (S + S.T))
    keep = lam > 1e-12 * (lam.max() if lam.size else 0.0)
    W = X @ (Q[:, keep] / np.sqrt(lam[keep]))
    AW = A @ W
    return K_all[:A.shape[0]] - np.einsum("ij,ij->i", AW, AW), inverse, W, \
        (Q[:, keep], lam[keep])
