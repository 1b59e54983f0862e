"""Sparse normal-equation factorizations shared by the methods.

Every Gauss–Newton-type step solves ``(A^T A + lam I) y = A^T r`` with the sparse
Jacobian ``A``.  The matrix is symmetric positive (semi)definite; it is factorized
once per iteration with SuperLU (``scipy.sparse.linalg.splu``) in symmetric mode with
a minimum-degree ordering on ``A^T A`` and no pivoting off the diagonal, and the
factor is reused for every solve of that iteration (the curvilinear method needs two).
SuperLU does not expose its symbolic analysis for reuse, so each iteration repeats
the ordering; the sparsity pattern of ``A`` itself is fixed (see
``QuadraticModel.bilinear``).  Small systems use a dense Cholesky factorization.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["NormalFactor", "SingularSystem", "gram"]

_DENSE_N = 400


class SingularSystem(Exception):
    """Internal: the normal matrix is singular (numerically)."""


def gram(A: sp.csr_matrix):
    """``A^T A``: dense for small ``n`` (cheaper than a sparse product), else CSC."""
    if A.shape[1] <= _DENSE_N:
        Ad = A.toarray()
        return Ad.T @ Ad
    return (A.T @ A).tocsc()


class NormalFactor:
    """Factor of ``G + lam I`` for the Gram matrix ``G = A^T A``.

    Parameters
    ----------
    G : sparse matrix (n x n), symmetric positive semidefinite
    lam : float
        Damping added to the diagonal.
    """

    def __init__(self, G, lam: float = 0.0):
        n = G.shape[0]
        self.n = n
        if n <= _DENSE_N:
            M = G.toarray() if sp.issparse(G) else np.array(G, dtype=float, copy=True)
            M[np.diag_indices(n)] += lam
            try:
                self._chol = sla.cho_factor(M, lower=False, check_finite=True)
            except (sla.LinAlgError, ValueError) as exc:
                raise SingularSystem(str(exc)) from None
            d = np.abs(np.diag(self._chol[0]))
            if d.min() <= 1e-7 * d.max():  # pivot ratio (d^2) 1e-14
                raise SingularSystem(f"pivot ratio {d.min() / d.max():.1e}")
            self._lu = None
        else:
            M = sp.csc_matrix(G) + lam * sp.identity(n, format="csc")
            try:
                self._lu = spla.splu(M, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                     options={"SymmetricMode": True})
            except RuntimeError as exc:
                raise SingularSystem(str(exc)) from None
            d = np.abs(self._lu.U.diagonal())
            if not np.all(np.isfinite(d)) or d.min() <= 1e-14 * d.max():
                raise SingularSystem(f"pivot ratio {d.min() / d.max():.1e}")
            self._chol = None

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        if self._lu is not None:
            y = self._lu.solve(rhs)
        else:
            y = sla.cho_solve(self._chol, rhs, check_finite=False)
        if not np.all(np.isfinite(y)):
            raise SingularSystem("non-finite solution")
        return y
