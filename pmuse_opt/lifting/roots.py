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
   ``f_i``) and a non-singular Jacobian: for square systems by Smale's alpha test,
   ``alpha < alpha_max`` (:func:`smale_alpha`, which proves a simple root within twice the
   Newton step); for overdetermined
   systems by ``s_min(J) / max(1, ||J_abs||_2) >= jac_tol`` (``J_abs`` built from the
   absolute values of the terms).  A bare singular-value threshold cannot tell a double
   root (polished only to ``sqrt(eps)``) from a pair of simple roots 1e-3 apart when the
   coefficients are large; alpha can (measured: scaled ``s_min`` 7.7e-9 for such a pair);
5. **deduplicate**: certified points within ``dedup_tol * max(1, ||x||)`` are one root.

A root is only reported if it passes step 4, so no spurious root survives; a real root
is missed only if no start reaches its basin (more ``starts`` help).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field

from math import comb, factorial

import numpy as np
import sympy
from scipy.stats import qmc

from ..errors import ModelError
from .lift import LiftedSystem, _build, lift

__all__ = ["RootsResult", "real_roots", "root_box", "smale_alpha", "ALPHA_0"]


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
        Scaled smallest singular value of the original Jacobian,
        ``s_min(J) / max(1, ||J_abs||_2)`` (``>= jac_tol`` for non-square systems).
    alpha : ndarray, shape (k,)
        Smale's ``alpha`` (upper bound) at the root (:func:`smale_alpha`,
        ``< alpha_max``; NaN for non-square systems).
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
    expected : int or None
        Number of distinct real roots by Sturm's theorem (one equation in one unknown),
        else None.
    rounds : int
        Multistart rounds run (the first, plus deflation rounds).
    seconds : float
    """

    roots: np.ndarray
    residuals: np.ndarray
    abs_residuals: np.ndarray
    jacobian_smin: np.ndarray
    alpha: np.ndarray
    hits: np.ndarray
    starts: np.ndarray = field(repr=False)
    failed: np.ndarray = field(repr=False)
    solver_success: np.ndarray = field(repr=False)
    lifted: LiftedSystem = field(repr=False)
    box: np.ndarray = field(repr=False)
    method: str = "curvilinear"
    expected: int | None = None
    rounds: int = 1
    seconds: float = 0.0

    @property
    def complete(self) -> bool | None:
        """True when the Sturm count is met (every real root found), None when unknown."""
        return None if self.expected is None else self.n_roots == self.expected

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


#: Smale's constant: alpha < (13 - 3 sqrt 17) / 4 certifies a simple root (alpha theory).
ALPHA_0 = (13.0 - 3.0 * np.sqrt(17.0)) / 4.0


def smale_alpha(lifted: LiftedSystem, x) -> float:
    r"""Smale's ``alpha = beta gamma`` of the (square) original system at ``x``.

    ``beta = || |J^{-1}| (|f(x)| + delta) ||`` bounds the Newton step, with ``delta`` the
    rounding bound ``(deg + #terms) eps sum_t |c_t m_t(x)|`` of the computed ``f`` (without
    it a double root, where ``f`` rounds to exactly 0, would pass), and
    ``gamma = max_{k >= 2} ||J^{-1} D^k f(x) / k!||^{1/(k-1)}``.  ``D^k f(x) / k!`` is the
    degree-``k`` part of the Taylor expansion ``f(x + u) = sum_a g_a u^a`` (exact for a
    polynomial); its norm is bounded by the Frobenius norm of the symmetric tensor,
    ``sqrt(sum_{|a| = k} ||J^{-1} g_a||^2 / multinomial(a))`` (equality for one unknown),
    so the returned value is an upper bound of alpha.  ``alpha < ALPHA_0 ≈ 0.1577`` proves
    that Newton's method from ``x`` converges quadratically to a *simple* root within
    ``2 beta`` (Blum, Cucker, Shub, Smale, *Complexity and Real Computation*, ch. 8, Thm 2),
    i.e. a root with a non-singular Jacobian.  ``inf`` when ``J(x)`` is singular.
    """
    x = np.asarray(x, dtype=float)
    n = lifted.n_original
    if lifted.n_equations != n:
        raise ModelError(f"alpha theory needs a square system; got {lifted.n_equations} "
                         f"equations in {n} unknowns")
    taylor: dict = {}
    for i, terms in enumerate(lifted._terms):
        for e, c in terms:
            for a in itertools.product(*(range(v + 1) for v in e)):
                k = sum(a)
                if k == 0:
                    continue
                w = c * float(np.prod([comb(ej, aj) * xj ** (ej - aj)
                                       for ej, aj, xj in zip(e, a, x)]))
                taylor.setdefault(a, np.zeros(n))[i] += w
    J = np.zeros((n, n))
    for j in range(n):
        unit = tuple(int(i == j) for i in range(n))
        if unit in taylor:
            J[:, j] = taylor[unit]
    F = np.array([sum(c * float(np.prod(x ** np.array(e, dtype=float))) for e, c in terms)
                  for terms in lifted._terms])
    # rounding bound of the computed f: (degree + number of terms) eps sum_t |c_t m_t(x)|
    F_err = np.array([(max(sum(e) for e, _ in terms) + len(terms)) * np.finfo(float).eps
                      * sum(abs(c * float(np.prod(x ** np.array(e, dtype=float))))
                            for e, c in terms) for terms in lifted._terms])
    try:
        Jinv = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        return float("inf")
    if not np.all(np.isfinite(Jinv)):
        return float("inf")
    by_degree: dict = {}
    for a, g in taylor.items():
        k = sum(a)
        if k >= 2:
            mult = factorial(k) / float(np.prod([factorial(v) for v in a]))
            by_degree[k] = by_degree.get(k, 0.0) + float(np.sum((Jinv @ g) ** 2)) / mult
    gamma = max((v ** 0.5) ** (1.0 / (k - 1)) for k, v in by_degree.items()) if by_degree else 0.0
    beta = float(np.linalg.norm(np.abs(Jinv) @ (np.abs(F) + F_err)))
    return beta * gamma


# ---------------------------------------------------------------------- univariate helpers
def _coefficients(lifted: LiftedSystem) -> np.ndarray:
    """Dense coefficients (highest degree first) of a univariate single equation."""
    terms = lifted._terms[0]
    d = max(e[0] for e, _ in terms)
    c = np.zeros(d + 1)
    for e, v in terms:
        c[d - e[0]] += v
    return c


def _sturm_count(coef: np.ndarray) -> int:
    """Number of distinct real roots of the polynomial with these (float) coefficients,
    exactly: Sturm's theorem (``sympy.Poly.count_roots``) on the floats as rationals."""
    x = sympy.Dummy("x")
    return int(sympy.Poly([sympy.Rational(float(v)) for v in coef], x).count_roots())


def _deflate(coef: np.ndarray, roots) -> np.ndarray:
    """``f / prod (x - r)`` (quotient only), smallest roots first (forward deflation)."""
    q = np.array(coef, dtype=float)
    for r in sorted(roots, key=abs):
        if q.size <= 1:
            break
        q = np.polydiv(q, [1.0, -float(r)])[0]
    return q


def _lift_univariate(variable, coef: np.ndarray) -> LiftedSystem:
    d = coef.size - 1
    terms = [((d - i,), float(c)) for i, c in enumerate(coef) if c != 0.0]
    expr = sympy.Poly([float(c) for c in coef], variable).as_expr()
    return _build((variable,), (expr,), (terms,))


def _halton(n0: int, k: int, seed, bounds: np.ndarray) -> np.ndarray:
    u = qmc.Halton(d=n0, scramble=True, seed=np.random.default_rng(seed)).random(k)
    return bounds[:, 0] + u * (bounds[:, 1] - bounds[:, 0])


# ---------------------------------------------------------------------- front door
def real_roots(equations, variables, *, starts=None, seed: int = 0,
               method: str = "curvilinear", box=None, tol: float = 1e-10,
               alpha_max: float = 0.1, jac_tol: float = 1e-10, dedup_tol: float = 1e-6, deflate: bool = True,
               max_rounds: int = 12, solve_options: dict | None = None,
               lifted: LiftedSystem | None = None) -> RootsResult:
    r"""Certified real roots of a polynomial system by multistart on its lifting.

    Parameters
    ----------
    equations, variables
        As for :func:`~pmuse_opt.lifting.lift` (ignored when ``lifted`` is given).
    starts : int or array_like, optional
        Number of quasi-random starts of the first round (default ``d + 2`` for one
        equation of degree ``d`` in one unknown, then deflation rounds; ``max(32, 8 * Bezout number)`` otherwise),
        or explicit starts of shape ``(k, n_original)`` (new variables consistent) or
        ``(k, model.n)`` (full lifted states).
    seed : int
        Seed of the scrambled Halton sequences (the result is deterministic).
    method : str
        Solver of :func:`pmuse_opt.solve` for the lifted system.
    box : float or array_like (n_original, 2), optional
        Start box: ``R`` for ``[-R, R]^n`` or explicit bounds; default :func:`root_box`.
    tol : float
        Certification bound on the scaled residual.
    alpha_max : float
        Square systems: certification bound on Smale's alpha
        (``< ALPHA_0 ≈ 0.158`` proves a simple root nearby, hence a non-singular Jacobian).
    jac_tol : float
        Non-square (overdetermined) systems: certification bound on the scaled smallest
        singular value of the original Jacobian.
    dedup_tol : float
        Relative distance below which two certified points are the same root.
    deflate : bool
        One equation in one unknown only: after the first round, repeat the multistart on
        the lifting of the deflated polynomial ``f / prod (x - r)`` (roots found so far),
        polishing and certifying on ``f``, until Sturm's count of distinct real roots is
        reached or ``max_rounds`` rounds are spent (``max(4, deg)`` starts per round).
    max_rounds : int
    solve_options : dict, optional
        Extra keyword arguments of :func:`pmuse_opt.solve` (default ``max_iter=25``: the
        Newton polish finishes what the lifted solve starts).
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
    univariate = n0 == 1 and lifted.n_equations == 1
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
        starts = _bezout(lifted) + 2 if univariate else max(32, 8 * _bezout(lifted))
    if np.ndim(starts) == 0:
        k = int(starts)
        if k < 1:
            raise ModelError(f"`starts` must be a positive number of starts; got {starts!r}")
        X0 = _halton(n0, k, [seed, 0], bounds)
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
    opts = {"max_iter": 25}
    opts.update(solve_options or {})
    orig = _Original(lifted)
    square = lifted.n_equations == n0
    roots, rres, rabs, rsmin, ralpha, hits = [], [], [], [], [], []
    all_starts, all_good, all_ok = [], [], []

    def run_round(system: LiftedSystem, X0, Z0):
        ends = np.empty((Z0.shape[0], n0))
        ok = np.zeros(Z0.shape[0], dtype=bool)
        for s, z0 in enumerate(Z0):
            r = _solve(system.model, z0, method=method, **opts)
            ends[s] = system.project(r.x)
            ok[s] = r.success
        X = _polish(orig, ends)
        res, absres, smin = _certify(orig, X)
        alpha = np.full(X.shape[0], np.nan)
        if square:
            for s in np.flatnonzero(res <= tol):
                alpha[s] = smale_alpha(lifted, X[s])
            good = (res <= tol) & (alpha < alpha_max)
        else:
            good = (res <= tol) & (smin >= jac_tol)
        new = 0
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
                ralpha.append(alpha[s])
                hits.append(1)
                new += 1
        all_starts.append(X0)
        all_good.append(good)
        all_ok.append(ok)
        return new

    run_round(lifted, X0, Z0)
    expected, rounds = None, 1
    if univariate and deflate:
        coef = _coefficients(lifted)
        expected = _sturm_count(coef)
        while len(roots) < expected and rounds < max_rounds:
            g = _deflate(coef, [r[0] for r in roots])
            if g.size <= 1:
                break
            system = _lift_univariate(lifted.variables[0], g)
            k = max(4, g.size - 1) * (1 + rounds // 4)
            Xr = _halton(1, k, [seed, rounds], root_box(system))
            run_round(system, Xr, system.lift_point(Xr))
            rounds += 1
    roots_arr = np.array(roots).reshape(-1, n0)
    # sort on rounded values: 2.9999999999999996 and 3.0 are the same first coordinate
    order = np.lexsort(np.round(roots_arr, 8).T[::-1]) if roots_arr.size else np.arange(0)
    good = np.concatenate(all_good)
    return RootsResult(roots=roots_arr[order], residuals=np.array(rres)[order],
                       abs_residuals=np.array(rabs)[order],
                       jacobian_smin=np.array(rsmin)[order],
                       alpha=np.array(ralpha)[order],
                       hits=np.array(hits, dtype=int)[order],
                       starts=np.concatenate(all_starts), failed=np.flatnonzero(~good),
                       solver_success=np.concatenate(all_ok), lifted=lifted, box=bounds,
                       method=method, expected=expected, rounds=rounds,
                       seconds=time.perf_counter() - t0)
