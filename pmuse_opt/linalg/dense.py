r"""The dense backend: LAPACK's Cholesky factorization, compiled, with the package's
singularity rule.

``G + lam I = L L^T`` (``numpy.linalg.cholesky`` inside numba: LAPACK ``potrf``) is singular
when the factorization fails (not positive definite, or not finite), the pivot ratio
``min |L_jj| / max |L_jj| <= 1e-7`` (``d^2`` 1e-14) or the solution is not finite.  Used by
:class:`~pmuse_opt.linalg.normal.NormalSolver` for small systems and from the compiled
30 Hz frame loop (:mod:`pmuse_opt.solvers.frame_kernels`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["dense_factor", "dense_solve"]


@njit(cache=True)
def dense_factor(G, lam, diag):
    """Cholesky factor ``L`` of ``G + lam I`` and a flag: 0 ok, 1 singular.  The damping is
    added to ``G``'s diagonal in place, then the diagonal saved in ``diag`` put back."""
    nf = G.shape[0]
    for i in range(nf):
        diag[i] = G[i, i]
        G[i, i] = diag[i] + lam
    ok = True
    try:
        L = np.linalg.cholesky(G)
    except Exception:  # not positive definite (or not finite): singular
        ok = False
        L = G
    for i in range(nf):
        G[i, i] = diag[i]
    if not ok:
        return L, 1
    dmin, dmax = np.inf, 0.0
    for i in range(nf):
        d = abs(L[i, i])
        dmin = min(dmin, d)
        dmax = max(dmax, d)
    if not dmin > 1e-7 * dmax:  # pivot ratio (d^2) 1e-14
        return L, 1
    return L, 0


@njit(cache=True)
def dense_solve(L, rhs, out):
    """``out = (L L^T)^{-1} rhs``; returns False if the solution is not finite."""
    nf = rhs.size
    for i in range(nf):
        s = rhs[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(nf - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, nf):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]
    for i in range(nf):
        if not np.isfinite(out[i]):
            return False
    return True
