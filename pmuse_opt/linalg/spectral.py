r"""Rank, smallest eigenpairs and inverse diagonals of gain matrices (observability, bounds)."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .normal import gram

__all__ = ["ShiftedLDL", "smallest_eigenpairs", "numerical_rank", "spd_inverse_diagonal"]


class ShiftedLDL:
    """QDLDL factorization of ``G + shift I`` (``G`` symmetric positive semidefinite, the
    shift tiny), refined towards ``G^{-1} b``: the shift-invert operator of
    :func:`smallest_eigenpairs`, the null-space solves of :func:`pmuse_opt.check_observability`."""

    def __init__(self, G: sp.csc_matrix, shift: float):
        import qdldl

        self.G = G
        M = (G + shift * sp.identity(G.shape[0], format="csc")).tocsc()
        M.sort_indices()
        self._solver = qdldl.Solver(M)

    def solve(self, b: np.ndarray, refine: int = 0) -> np.ndarray:
        """``(G + shift I)^{-1} b``, refined ``refine`` times towards ``G^{-1} b``
        (``x <- x + (G + shift I)^{-1} (b - G x)``)."""
        b = np.asarray(b, dtype=float)
        if b.ndim == 2:
            return np.column_stack([self.solve(b[:, j], refine) for j in range(b.shape[1])])
        x = self._solver.solve(b)
        for _ in range(refine):
            x = x + self._solver.solve(b - self.G @ x)
        return x


def smallest_eigenpairs(G, factor: ShiftedLDL, shift: float, k: int, tol: float):
    """``k`` smallest eigenpairs ``(w, U)`` (ascending) of the sparse SPD(ish) ``G`` by
    shift-invert Lanczos with ``factor`` (of ``G + shift I``).

    ``tol`` is ARPACK's relative accuracy of the Ritz values (of ``(G + shift I)^{-1}``);
    dense ``eigh`` when ``G`` has at most ``3 k + 10`` rows.
    """
    n = G.shape[0]
    if n <= 3 * k + 10:
        w, U = np.linalg.eigh(G.toarray())
        return w[:k], U[:, :k]
    op = spla.LinearOperator((n, n), matvec=factor.solve, dtype=float)
    v0 = np.random.default_rng(0).standard_normal(n)
    try:
        w, U = spla.eigsh(G, k=k, sigma=-shift, OPinv=op, which="LM", tol=tol, v0=v0)
    except spla.ArpackNoConvergence:  # rerun with a wider Krylov basis and more restarts
        w, U = spla.eigsh(G, k=k, sigma=-shift, OPinv=op, which="LM", tol=tol, v0=v0,
                          ncv=min(n - 1, 6 * k + 20), maxiter=20 * n)
    order = np.argsort(w)
    return w[order], U[:, order]


def numerical_rank(A, rtol: float, *, dense_limit: int, pivot_rtol: float) -> int | None:
    """The numerical rank of the sparse ``A``: by a dense SVD (singular values above
    ``rtol s_max``) up to ``dense_limit`` columns, else by the pivots (above ``pivot_rtol``
    times the largest) of SuperLU's symmetric-mode factorization of ``A^T A`` (an estimate);
    None when that factorization breaks down (rank deficient by an unknown amount)."""
    n = A.shape[1]
    if n <= dense_limit:
        s = np.linalg.svd(A.toarray(), compute_uv=False)
        return int(np.sum(s > rtol * s.max())) if s.size and s.max() > 0 else 0
    try:
        lu = spla.splu(sp.csc_matrix(gram(A)), permc_spec="MMD_AT_PLUS_A",
                       diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError:
        return None
    d = np.abs(lu.U.diagonal())
    return int(np.sum(d > pivot_rtol * d.max()))


def spd_inverse_diagonal(F: np.ndarray) -> np.ndarray | None:
    """``diag(F^{-1})`` of a dense symmetric positive definite ``F`` (Cholesky); None if
    ``F`` is not positive definite."""
    n = F.shape[0]
    try:
        return np.diag(sla.cho_solve(sla.cho_factor(F), np.eye(n)))
    except sla.LinAlgError:
        return None
