"""Sparse normal-equation factorizations shared by the methods.

Every Gauss–Newton-type step solves ``(A^T A + lam I) y = A^T r`` with the sparse
Jacobian ``A``.  The matrix is symmetric positive (semi)definite.

* Small systems (``n <= 400``) use a dense Cholesky factorization: a fixed size bound,
  so memory and time still grow linearly with the network; every real case beyond
  200 buses is factorized sparsely.
* Larger ones use the LDL^T factorization of QDLDL (the ``qdldl`` package, OSQP's
  factorization).  A :class:`NormalSolver` keeps the symbolic analysis (AMD ordering,
  elimination tree) of the first matrix and only refactors numerically afterwards
  (``qdldl.Solver.update``).  The sparsity pattern of ``A`` is fixed (see
  ``QuadraticModel.jacobian``); :meth:`NormalSolver.prepare` analyses the *structural*
  pattern of ``A^T A + I`` from it once (products of the pattern's ones never cancel).
  At an iterate, scipy drops the entries of ``A^T A`` that cancel exactly (measured: a
  different few hundred at every iterate on case2869pegase); they are scattered back
  into the structural pattern as zeros.  A matrix outside the stored pattern (no
  ``prepare``) triggers a new analysis of the union.
* :func:`superlu_pivots` (SuperLU) is kept for the rank estimate of
  :func:`pmuse_opt.estimate.rank_deficiency`.

A singular system raises :class:`SingularSystem`: a failed Cholesky or LDL^T, a tiny
pivot ratio (dense), a non-finite solution, or a solution whose residual
``||G y - rhs||`` exceeds ``1e-6 ||rhs||``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["NormalFactor", "NormalSolver", "SingularSystem", "gram", "superlu_pivots"]

_DENSE_N = 400


class SingularSystem(Exception):
    """Internal: the normal matrix is singular (numerically)."""


def gram(A: sp.csr_matrix):
    """``A^T A``: dense for small ``n`` (cheaper than a sparse product), else CSC."""
    if not sp.issparse(A):
        return A.T @ A
    if A.shape[1] <= _DENSE_N:
        Ad = A.toarray()
        return Ad.T @ Ad
    return (A.T @ A).tocsc()


class _DenseFactor:
    def __init__(self, G, lam):
        n = G.shape[0]
        M = G.toarray() if sp.issparse(G) else np.array(G, dtype=float, copy=True)
        M[np.diag_indices(n)] += lam
        try:
            self._chol = sla.cho_factor(M, lower=False, check_finite=True)
        except (sla.LinAlgError, ValueError) as exc:
            raise SingularSystem(str(exc)) from None
        d = np.abs(np.diag(self._chol[0]))
        if d.min() <= 1e-7 * d.max():  # pivot ratio (d^2) 1e-14
            raise SingularSystem(f"pivot ratio {(d.min() / d.max()) ** 2:.1e}")

    def solve(self, rhs):
        y = sla.cho_solve(self._chol, rhs, check_finite=False)
        if not np.all(np.isfinite(y)):
            raise SingularSystem("non-finite solution")
        return y


class _SparseFactor:
    def __init__(self, solver, M):
        self._solver, self._M = solver, M

    def solve(self, rhs):
        y = self._solver.solve(rhs)
        if not np.all(np.isfinite(y)):
            raise SingularSystem("non-finite solution")
        r = self._M @ y - rhs
        if np.linalg.norm(r) > 1e-6 * max(np.linalg.norm(rhs), 1e-300):
            raise SingularSystem(f"LDL^T solution residual {np.linalg.norm(r):.1e}")
        return y


class NormalSolver:
    """Factorizations of ``G + lam I`` that reuse one symbolic analysis.

    One instance per run of a method: :meth:`factor` is called once per iteration
    (or per trial damping) with matrices of the same sparsity pattern.
    """

    def __init__(self):
        self._keys = None
        self._indptr = self._indices = None
        self._solver = None
        self.analyses = 0       # symbolic analyses performed (1 in the common case)
        self.factorizations = 0

    def prepare(self, A) -> None:
        """Analyse the structural pattern of ``A^T A + I`` for the fixed pattern of ``A``."""
        import qdldl

        P = sp.csr_matrix((np.ones(A.nnz), A.indices, A.indptr), shape=A.shape)
        n = A.shape[1]
        S = (P.T @ P + sp.identity(n, format="csc")).tocsc()
        S.sort_indices()
        keys = np.repeat(np.arange(n, dtype=np.int64), np.diff(S.indptr)) * n + S.indices
        self._store(keys, S.indptr, S.indices)
        self._solver = qdldl.Solver(S)  # symbolic analysis on a positive definite matrix
        self.analyses += 1

    def _store(self, keys, indptr, indices) -> None:
        """Keep a pattern (sorted CSC) and the positions of its diagonal."""
        n = indptr.size - 1
        self._keys, self._indptr, self._indices = keys, indptr.copy(), indices.copy()
        diag = np.arange(n, dtype=np.int64) * (n + 1)
        pos = np.minimum(np.searchsorted(keys, diag), keys.size - 1)
        if not np.array_equal(keys[pos], diag):
            self._keys = None  # no full diagonal: never reuse this pattern
            return
        self._diag = pos
        self._counts = np.diff(self._indptr)
        col = np.repeat(np.arange(n, dtype=np.int64), self._counts)
        up = self._indices <= col
        self._upper = np.flatnonzero(up)
        self._up_indices = self._indices[up]
        self._up_indptr = np.searchsorted(col[up], np.arange(n + 1)).astype(np.int64)

    def _scatter(self, M):
        """``M``'s values in the stored pattern (None if ``M`` is not a sub-pattern).

        Columns with as many entries as the stored pattern are copied directly (a
        sub-pattern with the same count is the same pattern); only columns that lost
        entries to cancellation are located by a search.
        """
        n = M.shape[0]
        counts = np.diff(M.indptr)
        if counts.size != self._counts.size or np.any(counts > self._counts):
            return None
        col = np.repeat(np.arange(n, dtype=np.int64), counts)
        pos = self._indptr[col] + (np.arange(M.nnz) - M.indptr[col])
        short_col = counts != self._counts
        if short_col.any():
            short = short_col[col]
            sel = np.flatnonzero(short)
            keys = col[sel] * n + M.indices[sel]
            found = np.minimum(np.searchsorted(self._keys, keys), self._keys.size - 1)
            if not np.array_equal(self._keys[found], keys):
                return None
            pos[sel] = found
            full = ~short
        else:
            full = slice(None)
        # verify the copied columns (cheap: one comparison per entry)
        if not np.array_equal(self._indices[pos[full]], M.indices[full]):
            return None
        data = np.zeros(self._keys.size)
        data[pos] = M.data
        return data

    def factor(self, G, lam: float = 0.0):
        """Factor ``G + lam I``; returns an object with ``solve(rhs)``."""
        self.factorizations += 1
        n = G.shape[0]
        if n <= _DENSE_N or not sp.issparse(G):
            return _DenseFactor(G, lam)
        import qdldl

        M = sp.csc_matrix(G)
        if not M.has_sorted_indices:
            M = M.copy()
            M.sort_indices()
        if self._keys is not None:
            data = self._scatter(M)
            if data is not None:
                data[self._diag] += lam
                M = sp.csc_matrix((data, self._indices, self._indptr), shape=(n, n))
                # qdldl reads the upper triangle only: hand it over directly (no triu/sort)
                U = sp.csc_matrix((data[self._upper], self._up_indices, self._up_indptr),
                                  shape=(n, n))
                try:
                    self._solver.update(U, upper=True)
                except RuntimeError as exc:
                    raise SingularSystem(str(exc)) from None
                return _SparseFactor(self._solver, M)
        if lam:
            M = (M + lam * sp.identity(n, format="csc")).tocsc()
            M.sort_indices()
        keys = np.repeat(np.arange(n, dtype=np.int64), np.diff(M.indptr)) * n + M.indices
        if self._keys is not None:  # a new pattern: analyse the union once more
            union = np.concatenate([self._keys, keys])
            union.sort(kind="stable")
            union = union[np.r_[True, union[1:] != union[:-1]]]
            pos = np.searchsorted(union, keys)
            data = np.zeros(union.size)
            data[pos] = M.data
            cols, rows = union // n, union % n
            indptr = np.searchsorted(cols, np.arange(n + 1)).astype(np.int64)
            M = sp.csc_matrix((data, rows, indptr), shape=(n, n))
            keys = union
        self._store(keys, M.indptr, M.indices)
        self.analyses += 1
        try:
            self._solver = qdldl.Solver(M)
        except RuntimeError as exc:
            self._keys = None
            raise SingularSystem(str(exc)) from None
        return _SparseFactor(self._solver, M)


def NormalFactor(G, lam: float = 0.0):
    """One-off factor of ``G + lam I`` (no symbolic reuse); ``solve(rhs)``."""
    return NormalSolver().factor(G, lam)


def superlu_pivots(G) -> np.ndarray:
    """Absolute pivots of SuperLU's symmetric-mode factorization of ``G`` (rank estimate)."""
    try:
        lu = spla.splu(sp.csc_matrix(G), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
    except RuntimeError as exc:
        raise SingularSystem(str(exc)) from None
    return np.abs(lu.U.diagonal())
