r"""Symmetric matrices on one chordal pattern: factor, selected inverse, max-det completion.

A :class:`ChordalPlan` fixes a fill-reducing ordering ``p`` (the package's AMD, postordered)
of a symmetric pattern ``S`` and the pattern ``F`` of the Cholesky factor of ``S[p][:, p]``:
*chordal*, with ``0, ..., n-1`` a perfect elimination ordering (for every column ``j``,
``K_j = {j} \cup S_j``, ``S_j = struct(L[:, j])``, is a clique of ``F``).  Every matrix
here is stored on ``F`` in the permuted order: its diagonal (``n``) and its strict lower
triangle at the positions of ``L`` (``nnz(L)``).  These operations (and the product
``(I + L) D (I + L)^T`` of the completion's factor, :meth:`ChordalPlan.completion_gram`)
keep a matrix on ``F`` without fill:

* **factor** -- ``A = (I + L) D (I + L)^T`` for ``A`` on ``F`` (QDLDL's up-looking
  ``LDL^T`` on the fixed symbolic pattern);
* **selected inverse** -- ``Z = A^{-1}`` on ``F`` (Takahashi's recurrence, :mod:`.selinv`);
* **maximum-determinant completion** -- of the entries ``C_F`` of a covariance on ``F``,
  the positive definite ``W`` that agrees with ``C`` on ``F`` with maximal determinant
  (Dempster's covariance selection: the Gaussian of maximal entropy) has an inverse
  ``Λ = W^{-1}`` that is *zero outside* ``F``, with the factor ``Λ = (I + L') D' (I +
  L')^T`` given column by column by

  .. math::  L'_{S_j j} = -C_{S_j S_j}^{-1} C_{S_j j}, \qquad
             D'_j = \bigl(C_{jj} - C_{j S_j} C_{S_j S_j}^{-1} C_{S_j j}\bigr)^{-1}

  (Dempster 1972; Grone, Johnson, Sá and Wolkowicz 1984; Vandenberghe and Andersen,
  *Chordal Graphs and Semidefinite Optimization*, 2015, §10).  The ``k`` columns of a
  fundamental supernode (``j, ..., j+k-1``, nested structures) are the first ``k`` steps
  of the ``LDL^T`` factorization of ``C_{KK}^{-1}``, ``K = K_j`` (the Schur complement of
  an inverse is the inverse of the sub-block): one dense factorization per supernode
  (:func:`_completion`).

They serve the information filter of :mod:`pmuse_opt.tracking` (``form="information"``).
"""

from __future__ import annotations

import numpy as np
from numba import njit
import scipy.sparse as sp

from .block_ldl import _amd, _postordered, _symbolic, _symmetric_adjacency
from .selinv import _position, _takahashi_kernel

__all__ = ["ChordalPlan", "RowPairs"]


class ChordalPlan:
    """Ordering and factor pattern ``F`` of a symmetric pattern (see the module docstring).

    Parameters
    ----------
    pattern : sparse matrix, (n, n)
        Its stored entries (one or both triangles; values ignored) and the diagonal: ``S``.

    Attributes
    ----------
    n, perm, iperm : int, ndarray, ndarray
        Order, the ordering ``p`` (``A[p][:, p]`` is factored) and its inverse.
    indptr, indices : ndarray
        CSC of the strict lower triangle of ``F`` (permuted order, sorted rows).
    nnz : int
        ``nnz(L)``.
    """

    def __init__(self, pattern):
        A = sp.csc_matrix(pattern)
        n = A.shape[0]
        if A.shape != (n, n) or n == 0:
            raise ValueError(f"ChordalPlan: the pattern must be square and non-empty; got "
                             f"{A.shape}")  # internal: the callers validate their inputs
        U = sp.triu(A + A.T, k=1, format="csc")
        U.sort_indices()
        ptr, adj = _symmetric_adjacency(U.indptr.astype(np.int64), U.indices.astype(np.int64), n)
        perm = _postordered(ptr, adj, _amd(ptr, adj, n), n)
        iperm = np.argsort(perm)
        S = sp.csr_matrix((np.ones(adj.size), adj, ptr), shape=(n, n))[perm][:, perm]
        Up = (sp.triu(S, k=1) + sp.eye(n)).tocsc()   # the permuted upper pattern
        Up.sort_indices()
        Ap, Ai = Up.indptr.astype(np.int64), Up.indices.astype(np.int64)
        Lp, Li, Rp, Rc, Rs = _symbolic(Ap, Ai, n)
        self.n, self.perm, self.iperm = n, np.asarray(perm, dtype=np.int64), iperm
        self.indptr, self.indices = Lp, Li
        self._rows = (Rp, Rc, Rs)
        self.nnz = int(Lp[-1])
        self.snodes = _supernodes(Lp, Li, n)

    # ------------------------------------------------------------------ storage
    def zeros(self):
        """``(diag, lower)`` of the zero matrix on ``F``."""
        return np.zeros(self.n), np.zeros(self.nnz)

    def positions(self, rows, cols) -> np.ndarray:
        """Storage of the entries ``(rows[t], cols[t])`` (original order): ``-1 - i`` for the
        diagonal entry ``i`` (permuted), else the position in ``lower``.

        Raises
        ------
        KeyError
            If an entry lies outside ``F``.
        """
        rows = self.iperm[np.asarray(rows, dtype=np.int64).ravel()]
        cols = self.iperm[np.asarray(cols, dtype=np.int64).ravel()]
        out = np.empty(rows.size, dtype=np.int64)
        bad = _positions(self.indptr, self.indices, rows, cols, out)
        if bad >= 0:
            raise KeyError(f"entry {bad} of the positions lies outside the factor's pattern")
        return out

    # ------------------------------------------------------------------ operations
    def factor(self, diag, lower):
        """``A = (I + L) D (I + L)^T`` of ``A = (diag, lower)`` on ``F``.

        Returns
        -------
        Lx, d : ndarray
            ``L`` on ``lower``'s positions, and ``D``.

        Raises
        ------
        numpy.linalg.LinAlgError
            If a pivot is not positive (``A`` is not positive definite).
        """
        Lx = np.empty(self.nnz)
        d = np.empty(self.n)
        k = _ldl(self.indptr, self.indices, *self._rows, diag, lower, Lx, d)
        if k >= 0:
            raise np.linalg.LinAlgError(f"pivot {k} of the LDL^T factor is {d[k]:.3e}: the "
                                        f"matrix is not positive definite")
        return Lx, d

    def solve(self, Lx, d, b) -> np.ndarray:
        """``A^{-1} b`` (original order) from :meth:`factor`'s ``(Lx, d)``."""
        y = np.asarray(b, dtype=float)[self.perm].copy()
        _ldl_solve(self.indptr, self.indices, Lx, d, y)
        return y[self.iperm]

    def inverse(self, Lx, d):
        """``(diag, lower)`` of ``A^{-1}`` on ``F`` (Takahashi's recurrence)."""
        zl, zd = np.zeros(self.nnz), np.zeros(self.n)
        _takahashi_kernel(self.indptr, self.indices, Lx, d, zl, zd)
        return zd, zl

    def completion(self, diag, lower):
        """Factor ``(L', D')`` of the inverse of the max-det completion of ``C = (diag,
        lower)``, i.e. ``Λ = (I + L') D' (I + L')^T`` with ``Λ^{-1} = C`` on ``F``.

        Raises
        ------
        numpy.linalg.LinAlgError
            If a clique's block ``C_{KK}`` is not positive definite (``C`` has no positive
            definite completion on ``F``).
        """
        return self._complete(diag, lower, False)[:2]

    def completion_gram(self, diag, lower):
        """``(diag, lower)`` of ``Λ = (I + L') D' (I + L')^T`` itself, on ``F`` (chordal: no
        fill); each supernode adds its columns to its clique."""
        return self._complete(diag, lower, True)[2:]

    def _complete(self, diag, lower, with_gram):
        Lx, d = np.empty(self.nnz), np.empty(self.n)
        gd, gl = self.zeros()
        j = _completion(self.indptr, self.indices, self.snodes, diag, lower, Lx, d, gd, gl,
                        with_gram)
        if j >= 0:
            raise np.linalg.LinAlgError(f"the clique of column {j} of the covariance is not "
                                        f"positive definite: no positive definite completion")
        return Lx, d, gd, gl

    def matvec(self, diag, lower, x) -> np.ndarray:
        """``A x`` (original order) for ``A = (diag, lower)``."""
        xp = np.asarray(x, dtype=float)[self.perm]
        yp = diag * xp
        _symv_lower(self.indptr, self.indices, lower, xp, yp)
        return yp[self.iperm]


@njit(cache=True)
def _supernodes(Lp, Li, n):
    """Starts of the fundamental supernodes (and ``n``): column ``j + 1`` continues ``j``'s
    when ``struct(L_j) = {j + 1} \\cup struct(L_{j+1})`` (first row ``j + 1``, one entry more)."""
    starts = np.empty(n + 1, dtype=np.int64)
    starts[0] = 0
    k = 1
    for j in range(n - 1):
        cnt = Lp[j + 1] - Lp[j]
        if not (cnt == Lp[j + 2] - Lp[j + 1] + 1 and cnt > 0 and Li[Lp[j]] == j + 1):
            starts[k] = j + 1
            k += 1
    starts[k] = n
    return starts[:k + 1].copy()


@njit(cache=True)
def _positions(Lp, Li, rows, cols, out):
    for t in range(rows.size):
        i, j = rows[t], cols[t]
        if i == j:
            out[t] = -1 - i
            continue
        p = _position(Lp, Li, min(i, j), max(i, j))
        if p < 0:
            return t
        out[t] = p
    return -1


@njit(cache=True)
def _ldl(Lp, Li, Rp, Rc, Rs, diag, lower, Lx, d):
    """Up-looking ``LDL^T`` (QDLDL's numeric phase) on ``F`` (``A_{Kc}`` at the slots ``Rs`` of
    row ``K``); the first non-positive pivot, or -1."""
    n = d.size
    y = np.zeros(n)
    for K in range(n):
        for q in range(Rp[K], Rp[K + 1]):
            y[Rc[q]] = lower[Rs[q]]
        dk = diag[K]
        for q in range(Rp[K], Rp[K + 1]):
            c = Rc[q]
            s = Rs[q]
            yc = y[c]
            y[c] = 0.0
            for p in range(Lp[c], s):
                y[Li[p]] -= Lx[p] * yc
            lkc = yc / d[c]
            Lx[s] = lkc
            dk -= yc * lkc
        d[K] = dk
        if not dk > 0.0:
            return K
    return -1


@njit(cache=True)
def _ldl_solve(Lp, Li, Lx, d, y):
    n = d.size
    for c in range(n):
        yc = y[c]
        for p in range(Lp[c], Lp[c + 1]):
            y[Li[p]] -= Lx[p] * yc
    for c in range(n):
        y[c] /= d[c]
    for c in range(n - 1, -1, -1):
        acc = y[c]
        for p in range(Lp[c], Lp[c + 1]):
            acc -= Lx[p] * y[Li[p]]
        y[c] = acc


@njit(cache=True)
def _clique(Lp, Li, j, diag, lower, M, pos):
    """The upper triangle of ``C_{KK}`` (dense, ``K = {j} \\cup struct(L_j)``) and in ``pos``
    the storage of its lower entries (``-1 - i``: diagonal ``i``); ``|K|``, or -1 if an entry
    is not stored."""
    lo, hi = Lp[j], Lp[j + 1]
    k = hi - lo + 1
    M[0, 0] = diag[j]
    pos[0, 0] = -1 - j
    for a in range(lo, hi):
        M[0, a - lo + 1] = lower[a]
        pos[a - lo + 1, 0] = a
    for b in range(lo, hi):
        c = Li[b]
        M[b - lo + 1, b - lo + 1] = diag[c]
        pos[b - lo + 1, b - lo + 1] = -1 - c
        p = Lp[c]
        pend = Lp[c + 1]
        for a in range(b + 1, hi):
            r = Li[a]
            while p < pend and Li[p] < r:
                p += 1
            if p == pend or Li[p] != r:
                return -1
            M[b - lo + 1, a - lo + 1] = lower[p]
            pos[a - lo + 1, b - lo + 1] = p
            p += 1
    return k


@njit(cache=True)
def _completion(Lp, Li, snodes, diag, lower, Lx, d, gd, gl, with_gram):
    """The supernodal max-det completion of the module docstring; -1, or a failing column.

    Per supernode ``j0 .. j1-1`` with clique ``K`` (``k = |K|``): ``C_{KK}^{-1} = \tilde L
    \tilde L^T`` with ``\tilde L = U^{-T}`` for the reverse-order Cholesky ``C_{KK} = U U^T``
    (``U`` upper: the Cholesky factor ``R`` of ``C`` in reversed order, ``U = J R J``), so
    ``L'_{aj} = \tilde L_{aj} / \tilde L_{jj}`` and ``D'_j = \tilde L_{jj}^2`` for the
    supernode's columns ``j`` -- the last ``j1 - j0`` rows of ``R^{-1}`` (back substitutions):
    ``k^3 / 3 + (j1 - j0) k^2 / 2`` flops."""
    kmax = np.max(Lp[1:] - Lp[:-1]) + 1
    buf = np.empty((kmax, kmax))
    pos = np.empty((kmax, kmax), dtype=np.int64)
    R = np.empty((kmax, kmax))
    y = np.empty(kmax)
    lt = np.empty((kmax, kmax))             # \tilde L[:, supernode columns] (natural order)
    for s in range(snodes.size - 1):
        j0, j1 = snodes[s], snodes[s + 1]
        k = _clique(Lp, Li, j0, diag, lower, buf, pos)
        if k < 0:
            return j0
        # Cholesky of the reversed clique: R R^T = C[rev, rev], R[a', b'] = C[k-1-a', k-1-b']
        for c in range(k):
            acc = buf[k - 1 - c, k - 1 - c]
            for q in range(c):
                acc -= R[c, q] * R[c, q]
            if not acc > 0.0:
                return j0
            rc = np.sqrt(acc)
            R[c, c] = rc
            for r in range(c + 1, k):
                acc = buf[k - 1 - r, k - 1 - c]
                for q in range(c):
                    acc -= R[r, q] * R[c, q]
                R[r, c] = acc / rc
        for i in range(j1 - j0):
            ip = k - 1 - i                  # row ip of R^{-1}: R^T y = e_ip
            y[ip] = 1.0 / R[ip, ip]
            for a in range(ip - 1, -1, -1):
                acc = 0.0
                for q in range(a + 1, ip + 1):
                    acc -= R[q, a] * y[q]
                y[a] = acc / R[a, a]
            # natural index of the clique a = k-1-a'; \tilde L[a, i] = y[a'] for a >= i
            lii = y[ip]
            col = j0 + i
            d[col] = lii * lii
            base = Lp[col]
            for a in range(i + 1, k):
                Lx[base + a - i - 1] = y[k - 1 - a] / lii
            if with_gram:
                for a in range(i):
                    lt[a, i] = 0.0
                for a in range(i, k):
                    lt[a, i] = y[k - 1 - a]
        if with_gram:
            # Λ_KK += \tilde L_{K,cols} \tilde L_{K,cols}^T: columns j0..j1-1 of (I+L') D' (I+L')^T
            ns = j1 - j0
            for b in range(k):
                for a in range(b, k):
                    acc = 0.0
                    for i in range(min(b + 1, ns)):
                        acc += lt[a, i] * lt[b, i]
                    q = pos[a, b]
                    if q < 0:
                        gd[-1 - q] += acc
                    else:
                        gl[q] += acc
    return -1


@njit(cache=True)
def _symv_lower(Lp, Li, lower, x, y):
    for c in range(x.size):
        for p in range(Lp[c], Lp[c + 1]):
            r = Li[p]
            y[r] += lower[p] * x[c]
            y[c] += lower[p] * x[r]


class RowPairs:
    """The pairs of entries of every row of a CSR matrix ``A`` (fixed pattern) located on a
    plan's ``F`` (which holds them when it contains the pattern of ``A^T A``): ``A^T diag(w)
    A`` scattered onto ``F``, and the forms ``a_i^T C a_i`` of a ``C`` stored on ``F``.

    Parameters
    ----------
    plan : ChordalPlan
    A : scipy.sparse matrix (m, plan.n)
        Its pattern (sorted CSR); the values passed later follow ``A.data``'s order.

    Raises
    ------
    KeyError
        If a pair of a row's columns lies outside ``F``.
    """

    def __init__(self, plan: ChordalPlan, A):
        A = sp.csr_matrix(A)
        A.sort_indices()
        self.indptr = A.indptr.astype(np.int64)
        self.indices = A.indices.astype(np.int64)
        cnt = np.diff(self.indptr)
        self.pair_ptr = np.r_[0, np.cumsum(cnt * (cnt + 1) // 2)].astype(np.int64)
        # the pairs (p, q >= p) of entries of every row, p then q ascending
        k = np.repeat(self.indptr[1:], cnt) - np.arange(self.indptr[-1])
        p = np.repeat(np.arange(self.indptr[-1]), k)
        q = p + np.arange(p.size) - np.repeat(np.cumsum(k) - k, k)
        self.pos = plan.positions(self.indices[p], self.indices[q])

    def scatter(self, data, w, diag, lower) -> None:
        """``(diag, lower) += A^T diag(w) A`` (rows with ``w_i = 0`` skipped)."""
        _scatter(self.indptr, self.pair_ptr, self.pos, data, w, diag, lower)

    def quad(self, data, rows, diag, lower) -> np.ndarray:
        """``a_i^T C a_i`` for ``i`` in ``rows``, ``C = (diag, lower)``."""
        rows = np.asarray(rows, dtype=np.int64)
        out = np.empty(rows.size)
        _quad(self.indptr, self.pair_ptr, self.pos, data, rows, diag, lower, out)
        return out


@njit(cache=True)
def _scatter(indptr, pair_ptr, pos, data, w, diag, lower):
    for i in range(indptr.size - 1):
        wi = w[i]
        if wi == 0.0:
            continue
        t = pair_ptr[i]
        for p in range(indptr[i], indptr[i + 1]):
            ap = wi * data[p]
            for q in range(p, indptr[i + 1]):
                v = ap * data[q]
                s = pos[t]
                if s < 0:
                    diag[-1 - s] += v
                else:
                    lower[s] += v
                t += 1


@njit(cache=True)
def _quad(indptr, pair_ptr, pos, data, rows, diag, lower, out):
    for k in range(rows.size):
        i = rows[k]
        acc = 0.0
        t = pair_ptr[i]
        for p in range(indptr[i], indptr[i + 1]):
            ap = data[p]
            for q in range(p, indptr[i + 1]):
                s = pos[t]
                if s < 0:
                    acc += ap * data[q] * diag[-1 - s]
                else:
                    acc += 2.0 * ap * data[q] * lower[s]
                t += 1
        out[k] = acc
