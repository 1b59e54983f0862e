r"""Real roots of a polynomial system by multistart on its quadratic lifting.

:func:`real_roots` lifts the system (eq. 9, :func:`~pmuse_opt.lifting.lift`) and then

1. **starts**: a scrambled Halton sequence (``scipy.stats.qmc``, fixed ``seed``) in the box
   ``[-R, R]^n`` of the original variables; the new variables start consistent,
   ``lift_point(x0)``.  ``R`` is Fujiwara's bound on the moduli of the roots for one
   variable, ``R = 2 max_k |a_{d-k} / a_d|^{1/k}`` (the last term halved), which
   contains every real root; for several variables the same formula is applied to each
   equation with ``a_k`` the largest coefficient of total degree ``k`` (``a_d`` the
   largest top-degree coefficient) and the largest ``R`` is taken — a heuristic, not a
   bound (pass ``box`` to override);
2. **solve** the lifted system from every start with :func:`pmuse_opt.solve`
   (``method``, the homogenising 1 fixed);
3. **polish** the projection ``x`` of every end point by Newton's method on the
   *original* system (least-squares steps when there are more equations than unknowns),
   vectorised over the candidates;
4. **certify**: scaled residual ``max_i |f_i(x)| / max(1, sum_t |c_t m_t(x)|) <= tol``
   (the denominator is the size of the terms that cancel, i.e. the rounding scale of
   ``f_i``) and a non-singular Jacobian, ``s_min(J) / max(1, ||J_abs||_2) >= jac_tol``
   (``J_abs`` built from the absolute values of the terms);
5. **deduplicate**: certified points within ``dedup_tol * max(1, ||x||)`` are one root.

A root is only reported if it passes step 4, so no spurious root survives; a real root
is missed only if no start reaches its basin (more ``starts`` help).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import qmc

from ..errors import ModelError
from .lift import LiftedSystem, lift

__all__ = ["RootsResult", "real_roots", "root_box"]


@dataclass(frozen=True)
class RootsResult:
    """Certified real roots found by :func:`real_roots`.

    Attributes
    ----------
    roots : ndarray, shape (k, n_original)
        Distinct certified roots, sorted lexicographically.
    residuals : ndarray, shape (k,)
        Scaled residual ``max_i |f_i| / max(1, sum_t |c_t m_t|)`` at each root (``<= tol``).
    abs_residuals : ndarray, shape (k,)
        ``max_i |f_i|`` at each root.
    jacobian_smin : ndarray, shape (k,)
        Scaled smallest singular value of the Jacobian (``>= jac_tol``).
    hits : ndarray of int, shape (k,)
        Number of starts that ended at each root.
    starts : ndarray, shape (n_starts, n_original)
        The starting points used (original variables).
    failed : ndarray of int
        Indices of the starts whose end point was not certified.
    solver_success : ndarray of bool, shape (n_starts,)
        ``SolveResult.success`` of the lifted solve from each start.
    lifted : LiftedSystem
    box : ndarray, shape (n_original, 2)
    method : str
    seconds : float
    """

    roots: np.ndarray
    residuals: np.ndarray
    abs_residuals: np.ndarray
    jacobian_smin: np.ndarray
    hits: np.ndarray
    starts: np.ndarray = field(repr=False)
    failed: np.ndarray = field(repr=False)
    solver_success: np.ndarray = field(repr=False)
    lifted: LiftedSystem = field(repr=False)
    box: np.ndarray = field(repr=False)
    method: str = "curvilinear"
    seconds: float = 0.0

    @property
    def n_roots(self) -> int:
        return int(self.roots.shape[0])

    @property
    def n_starts(self) -> int:
        return int(self.starts.shape[0])

    @property
    def n_failed(self) -> int:
        return int(self.failed.size)


# ---------------------------------------------------------------------- pieces
def root_box(lifted: LiftedSystem) -> np.ndarray:
    """The default start box ``[-R, R]^n`` (Fujiwara's bound, see the module docstring)."""
    R = 0.0
    for terms in lifted._terms:
        by_degree: dict[int, float] = {}
        for e, c in terms:
            d = sum(e)
            by_degree[d] = max(by_degree.get(d, 0.0), abs(c))
        d = max(by_degree)
        if d == 0:
            continue
        lead = by_degree[d]
        r = 0.0
        for k in range(1, d + 1):
            a = by_degree.get(d - k, 0.0) / lead
            if k == d:
                a /= 2.0
            r = max(r, a ** (1.0 / k))
        R = max(R, 2.0 * r)
    R = max(R, 1e-3)
    # a little margin so that roots on the bound are inside, not on the edge
    return np.tile([-1.05 * R, 1.05 * R], (lifted.n_original, 1))


def _bezout(lifted: LiftedSystem) -> int:
    degs = sorted((max(sum(e) for e, _ in t) for t in lifted._terms), reverse=True)
    out = 1
    for d in degs[: lifted.n_original]:
        out *= max(d, 1)
    return out


class _Original:
    """Vectorised evaluation of the original system (values, Jacobians, scales)."""

    def __init__(self, lifted: LiftedSystem):
        self.n = lifted.n_original
        self.E = [np.array([e for e, _ in t], dtype=float) for t in lifted._terms]
        self.c = [np.array([c for _, c in t]) for t in lifted._terms]

    def _mono(self, X, E):
        return np.prod(X[:, None, :] ** E[None, :, :], axis=-1)  # (K, T)

    def values(self, X):
        return np.stack([self._mono(X, E) @ c for E, c in zip(self.E, self.c)], axis=1)

    def scales(self, X):
        return np.stack([np.abs(self._mono(X, E)) @ np.abs(c)
                         for E, c in zip(self.E, self.c)], axis=1)

    def jacobians(self, X, absolute=False):
        K = X.shape[0]
        J = np.zeros((K, len(self.E), self.n))
        for i, (E, c) in enumerate(zip(self.E, self.c)):
            for j in range(self.n):
                mask = E[:, j] > 0
                if not mask.any():
                    continue
                Ed = E[mask].copy()
                Ed[:, j] -= 1.0
                coef = c[mask] * E[mask, j]
                M = self._mono(X, Ed)
                J[:, i, j] = (np.abs(M) @ np.abs(coef)) if absolute else M @ coef
        return J


def _polish(orig: _Original, X: np.ndarray, max_iter: int = 40) -> np.ndarray:
    """Newton (least-squares Newton if overdetermined) on the original system."""
    X = X.copy()
    active = np.all(np.isfinite(X), axis=1)
    for _ in range(max_iter):
        if not active.any():
            break
        Xa = X[active]
        F = orig.values(Xa)
        J = orig.jacobians(Xa)
        with np.errstate(all="ignore"):
            dX = -np.einsum("kij,kj->ki", np.linalg.pinv(J), F)
            Xn = Xa + dX
        ok = np.all(np.isfinite(Xn), axis=1)
        idx = np.flatnonzero(active)
        X[idx[ok]] = Xn[ok]
        small = np.linalg.norm(dX, axis=1) <= 4e-16 * (1.0 + np.linalg.norm(Xa, axis=1))
        active[idx[~ok | small]] = False
    return X


def _certify(orig: _Original, X: np.ndarray):
    with np.errstate(all="ignore"):
        F = orig.values(X)
        scale = np.maximum(1.0, orig.scales(X))
        res = np.max(np.abs(F) / scale, axis=1)
        absres = np.max(np.abs(F), axis=1)
        J = orig.jacobians(X)
        Jabs = orig.jacobians(X, absolute=True)
    smin = np.full(X.shape[0], np.nan)
    finite = np.all(np.isfinite(J), axis=(1, 2)) & np.all(np.isfinite(Jabs), axis=(1, 2))
    if finite.any():
        s = np.linalg.svd(J[finite], compute_uv=False)[:, -1]
        nrm = np.linalg.svd(Jabs[finite], compute_uv=False)[:, 0]
        smin[finite] = s / np.maximum(1.0, nrm)
    res[~np.isfinite(res)] = np.inf
    return res, absres, smin


# ---------------------------------------------------------------------- front door
def real_roots(equations, variables, *, starts=None, seed: int = 0,
               method: str = "curvilinear", box=None, tol: float = 1e-10,
               jac_tol: float = 1e-8, dedup_tol: float = 1e-6,
               solve_options: dict | None = None, lifted: LiftedSystem | None = None
               ) -> RootsResult:
    r"""Certified real roots of a polynomial system by multistart on its lifting.

    Parameters
    ----------
    equations, variables
        As for :func:`~pmuse_opt.lifting.lift` (ignored when ``lifted`` is given).
    starts : int or array_like, optional
        Number of quasi-random starts (default ``max(32, 8 * Bezout number)``, the Bezout
        number being the product of the equations' degrees), or explicit starts of shape
        ``(k, n_original)`` (new variables consistent) or ``(k, model.n)`` (full lifted
        states).
    seed : int
        Seed of the scrambled Halton sequence (the result is deterministic).
    method : str
        Solver of :func:`pmuse_opt.solve` for the lifted system.
    box : float or array_like (n_original, 2), optional
        Start box: ``R`` for ``[-R, R]^n`` or explicit bounds; default :func:`root_box`.
    tol : float
        Certification bound on the scaled residual.
    jac_tol : float
        Certification bound on the scaled smallest singular value of the Jacobian.
    dedup_tol : float
        Relative distance below which two certified points are the same root.
    solve_options : dict, optional
        Extra keyword arguments of :func:`pmuse_opt.solve` (``max_iter``, ``weights``...).
    lifted : LiftedSystem, optional
        A lifting to reuse.

    Returns
    -------
    RootsResult

    Raises
    ------
    ModelError
        Bad input (see :func:`lift`), fewer equations than unknowns (roots not isolated),
        bad ``starts`` or ``box``.
    """
    t0 = time.perf_counter()
    from ..solvers import solve as _solve

    if lifted is None:
        lifted = lift(equations, variables)
    n0 = lifted.n_original
    if lifted.n_equations < n0:
        raise ModelError(f"real_roots needs at least as many equations as unknowns (isolated "
                         f"roots); got {lifted.n_equations} equation(s) in {n0} unknowns")
    if box is None:
        bounds = root_box(lifted)
    else:
        bounds = np.asarray(box, dtype=float)
        if bounds.ndim == 0:
            bounds = np.tile([-abs(float(bounds)), abs(float(bounds))], (n0, 1))
        if bounds.shape != (n0, 2) or not np.all(bounds[:, 1] > bounds[:, 0]):
            raise ModelError(f"`box` must be a positive radius or bounds of shape ({n0}, 2) "
                             f"with lower < upper; got {box!r}")
    if starts is None:
        starts = max(32, 8 * _bezout(lifted))
    if np.ndim(starts) == 0:
        k = int(starts)
        if k < 1:
            raise ModelError(f"`starts` must be a positive number of starts; got {starts!r}")
        u = qmc.Halton(d=n0, scramble=True, seed=seed).random(k)
        X0 = bounds[:, 0] + u * (bounds[:, 1] - bounds[:, 0])
        Z0 = lifted.lift_point(X0)
    else:
        S = np.atleast_2d(np.asarray(starts, dtype=float))
        if S.shape[1] == n0:
            X0, Z0 = S, lifted.lift_point(S)
        elif S.shape[1] == lifted.model.n:
            X0, Z0 = S[:, :n0], S
        else:
            raise ModelError(f"`starts` must have {n0} columns (original variables) or "
                             f"{lifted.model.n} (lifted state); got shape {S.shape}")
        if not np.all(np.isfinite(Z0)):
            raise ModelError("`starts` must be finite")
    opts = dict(solve_options or {})
    ends = np.empty((Z0.shape[0], n0))
    solver_ok = np.zeros(Z0.shape[0], dtype=bool)
    for s, z0 in enumerate(Z0):
        r = _solve(lifted.model, z0, method=method, **opts)
        ends[s] = lifted.project(r.x)
        solver_ok[s] = r.success
    orig = _Original(lifted)
    X = _polish(orig, ends)
    res, absres, smin = _certify(orig, X)
    good = (res <= tol) & (smin >= jac_tol)
    # deduplicate, best residual first
    roots, rres, rabs, rsmin, hits = [], [], [], [], []
    for s in np.flatnonzero(good)[np.argsort(res[good], kind="stable")]:
        x = X[s]
        for k, r in enumerate(roots):
            if np.linalg.norm(x - r) <= dedup_tol * max(1.0, np.linalg.norm(r)):
                hits[k] += 1
                break
        else:
            roots.append(x)
            rres.append(res[s])
            rabs.append(absres[s])
            rsmin.append(smin[s])
            hits.append(1)
    roots = np.array(roots).reshape(-1, n0)
    order = np.lexsort(roots.T[::-1]) if roots.size else np.arange(0)
    return RootsResult(roots=roots[order], residuals=np.array(rres)[order],
                       abs_residuals=np.array(rabs)[order],
                       jacobian_smin=np.array(rsmin)[order],
                       hits=np.array(hits, dtype=int)[order], starts=X0,
                       failed=np.flatnonzero(~good), solver_success=solver_ok,
                       lifted=lifted, box=bounds, method=method,
                       seconds=time.perf_counter() - t0)
