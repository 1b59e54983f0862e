r"""Real roots of a polynomial system by multistart on its quadratic lifting.

:func:`real_roots` validates the system into a
:class:`~pmuse_opt.lifting.PolynomialSystem`, lifts it (eq. 9,
:func:`~pmuse_opt.lifting.lift`) and then

1. **starts**: a scrambled Halton sequence (``scipy.stats.qmc``, fixed ``seed``) in the box
   ``[-R, R]^n`` of the original variables (:func:`root_box`, with a 5 % margin); the new
   variables start consistent, ``lift_point(x0)``.  ``R`` is Fujiwara's bound on the moduli
   of the roots for one variable, ``R = 2 max_k |a_{d-k} / a_d|^{1/k}`` (the last term
   halved), which contains every real root; for several variables the same formula is
   applied to each equation with ``a_k`` the largest coefficient of total degree ``k``
   (``a_d`` the largest top-degree coefficient) and the largest ``R`` is taken — a
   heuristic, not a bound (pass ``box`` to override);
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
   coefficients are large; alpha can.  Measured by ``benchmarks/lifting_roots.py``: the
   pair 2.9, 2.901 among eight roots near ``±2.8`` (coefficients up to 3.2e4) has
   scaled ``s_min`` 2.1e-9 and alpha 1.2e-3, the polished double root of
   ``1000 (x - 1)^2 (x + 2)`` (Newton from 1.1) scaled ``s_min`` 9.0e-9 and alpha 8.3;
   For one unknown the alpha ball is also checked exactly: Sturm's count of the
   coefficients read as rationals must find a real root within ``2 beta``
   (cancellation can spoil the computed Taylor coefficients, e.g. Wilkinson's polynomial);
5. **deduplicate**: certified points within ``dedup_tol * max(1, ||x||)`` and within
   Smale's uniqueness radius ``(3 - sqrt 7) / (2 gamma)`` of each other are one root (so
   ``x^2 - 1e-20`` gives both roots ``±1e-10``); roots of different square-free factors
   (step 6) are never merged (``(x - 1)^2 (x - 1.0000001)`` has both);
6. **multiple roots**: for one unknown, the exact square-free factorisation
   ``f = c prod_k g_k^k`` (``sympy.sqf_list`` over the rationals: the parsed coefficients when they are
   exact, ``1/3`` and not its float, a decimal ``0.1`` read as ``1/10`` and a constant
   ``pi`` as the shortest decimal of its float, else the floats read as rationals;
   Sturm's counts too; a constant is read where it is written, so the expanded
   ``x**2 - 2*pi*x + pi**2``, whose coefficients read one by one are not a square, has
   no real root to this step) gives the roots of
   multiplicity ``k`` as the simple roots of ``g_k``, found by steps 1-5 on ``g_k`` and
   reported with ``multiplicity = k``.  Points where ``f`` vanishes to rounding but that are
   not certified (several unknowns with a singular Jacobian, scaled ``s_min <= 1e-4``; or
   one unknown when Sturm finds an exact real root within ``1e-3 max(1, |x|)``) are
   reported as uncertified singular roots (``certified`` False, ``multiplicity`` 0).

A certified root passes step 4; a multiple or singular root is reported and flagged, never
dropped; a real root is missed only if no start reaches its basin (more ``starts`` help).
LAPACK failures (an SVD that does not converge on huge values) stop the affected start
instead of escaping; a start whose consistent new variables overflow (a start box of
``1e80`` and a monomial of degree 4) skips the lifted solve and is only polished.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from math import factorial

import numpy as np
import sympy
from scipy.stats import qmc

from ..errors import ModelError, SolverError
from ..measurements import float_or_inf
from ..solvers import METHODS, solve
from .lift import LiftedSystem, _build, as_system
from .polynomial import PolynomialSystem, check_flag, real_array

__all__ = ["RootsResult", "real_roots", "root_box", "smale_alpha", "ALPHA_0", "MAX_STARTS"]

#: Most quasi-random starts :func:`real_roots` takes as a count (each is one solve).
MAX_STARTS = 1_000_000


@dataclass(frozen=True)
class RootsResult:
    """Certified real roots found by :func:`real_roots`.

    Attributes
    ----------
    roots : ndarray, shape (k, n_original)
        Distinct roots, sorted lexicographically: the certified roots (simple, or multiple
        roots of one unknown certified on their square-free factor) and the uncertified
        singular roots (``certified`` False); none is dropped for being multiple.
    residuals : ndarray, shape (k,)
        Scaled residual ``max_i |f_i| / max(1, sum_t |c_t m_t|)`` at each root (``<= tol``),
        always of the original system ``f``.
    abs_residuals : ndarray, shape (k,)
        ``max_i |f_i|`` at each root.
    jacobian_smin : ndarray, shape (k,)
        Scaled smallest singular value of the original Jacobian,
        ``s_min(J) / max(1, ||J_abs||_2)`` (``>= jac_tol`` for non-square systems).
    alpha : ndarray, shape (k,)
        Smale's ``alpha`` (upper bound) at the root (:func:`smale_alpha`,
        ``< alpha_max``; NaN for non-square systems): of ``f`` for a simple root, of the
        square-free factor ``g_k`` for a root of multiplicity ``k >= 2`` (``f`` itself has
        ``alpha = inf`` there), ``inf`` for an uncertified singular root.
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
        Multistart rounds run (the first, plus deflation rounds; one first round per
        square-free factor when ``f`` has multiple roots).
    seconds : float
    multiplicity : ndarray of int, shape (k,)
        ``1`` for a certified simple root; ``k >= 2`` for a root of multiplicity ``k`` of one
        equation in one unknown (exact: ``f = c prod_k g_k^k`` by square-free factorisation
        of the coefficients read as exact rationals, the root certified as a simple root of
        ``g_k``); ``0`` for an uncertified singular root (multiplicity not determined).
    singular : ndarray of bool, shape (k,)
        True where the Jacobian of ``f`` is singular: ``multiplicity != 1``.
    certified : ndarray of bool, shape (k,)
        True where the root is certified (``multiplicity >= 1``).  An uncertified singular
        root is a point where ``f`` vanishes to rounding (scaled residual ``<= tol``) but
        neither alpha nor the Jacobian test certifies it: a multiple root of a system in
        several unknowns, or (one unknown) a cluster of roots closer than the floats
        resolve, whose exact polynomial may have fewer or more real roots there.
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
    multiplicity: np.ndarray | None = None
    singular: np.ndarray | None = None
    certified: np.ndarray | None = None

    def __post_init__(self):
        k = self.roots.shape[0]
        if self.multiplicity is None:
            object.__setattr__(self, "multiplicity", np.ones(k, dtype=int))
        if self.singular is None:
            object.__setattr__(self, "singular", self.multiplicity != 1)
        if self.certified is None:
            object.__setattr__(self, "certified", self.multiplicity > 0)

    @property
    def complete(self) -> bool | None:
        """True when the certified roots number the Sturm count of distinct real roots
        (every real root found), None when unknown (several unknowns or ``deflate=False``)."""
        return None if self.expected is None else int(self.certified.sum()) == self.expected

    @property
    def n_roots(self) -> int:
        return int(self.roots.shape[0])

    @property
    def n_singular(self) -> int:
        """Number of reported roots with a singular Jacobian (multiple or uncertified)."""
        return int(np.count_nonzero(self.singular))

    @property
    def n_starts(self) -> int:
        return int(self.starts.shape[0])

    @property
    def n_failed(self) -> int:
        return int(self.failed.size)


# ---------------------------------------------------------------------- pieces
def _system_of(system, name: str = "system") -> PolynomialSystem:
    if isinstance(system, LiftedSystem):
        return system.polynomials
    if isinstance(system, PolynomialSystem):
        return system
    raise ModelError(f"`{name}` must be a PolynomialSystem or a LiftedSystem; got "
                     f"{type(system).__name__}")


def root_box(system) -> np.ndarray:
    r"""The default start box ``[-1.05 R, 1.05 R]^n`` (Fujiwara's bound).

    For every equation, with ``a_k`` the largest ``|c_t|`` over the terms of total degree
    ``k`` and ``d`` its degree, ``R_i = 2 max_{1 <= k <= d} (a_{d-k} / a_d)^{1/k}`` with
    the ``k = d`` term halved; ``R = max_i R_i`` (``1e-3`` when it is 0, e.g. ``x**3``: a
    floor would keep the starts 1e-3 away from roots near 1e-30).  For one equation in one
    unknown this is Fujiwara's bound on the moduli of all (complex) roots, so every real
    root lies inside; for several variables it is a heuristic, not a bound.  The factor
    1.05 keeps roots on the bound away from the edge.

    Parameters
    ----------
    system : PolynomialSystem or LiftedSystem

    Returns
    -------
    ndarray, shape (n, 2)
        Lower and upper bound per variable.
    """
    system = _system_of(system)
    R = 0.0
    for terms in system.terms:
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
    R = R if R > 0.0 else 1e-3
    return np.tile([-1.05 * R, 1.05 * R], (system.n_variables, 1))


def _polish(system: PolynomialSystem, X: np.ndarray, max_iter: int = 40) -> np.ndarray:
    """Newton (least-squares Newton if overdetermined) on the original system,
    ``x <- x - J(x)^+ f(x)``, vectorised over the rows of ``X``; a row stops when its step
    is below ``4 eps ||x||`` (relative: a root near 1e-15 is polished to its own size),
    when ``f`` or ``J`` leaves the floats, or when LAPACK
    cannot take the pseudo-inverse (the row keeps its last finite point)."""
    X = X.copy()
    active = np.all(np.isfinite(X), axis=1)
    for _ in range(max_iter):
        if not active.any():
            break
        idx = np.flatnonzero(active)
        Xa = X[idx]
        with np.errstate(all="ignore"):
            F = system._values(Xa)
            J = system._jacobians(Xa)
            finite = np.all(np.isfinite(F), axis=1) & np.all(np.isfinite(J), axis=(1, 2))
            dX = np.full_like(Xa, np.nan)
            if finite.any():
                dX[finite] = _newton_steps(J[finite], F[finite])
            Xn = Xa + dX
            ok = np.all(np.isfinite(Xn), axis=1)
            small = np.linalg.norm(dX, axis=1) <= 4e-16 * np.linalg.norm(Xa, axis=1)
        X[idx[ok]] = Xn[ok]
        active[idx[~ok | small]] = False
    return X


def _newton_steps(J: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``-J^+ F`` per row (finite ``J``, ``F``); rows whose SVD does not converge get NaN.

    With several unknowns ``J`` is equilibrated first (each equation, then each unknown,
    divided by its largest entry): the pseudo-inverse drops singular values below
    ``1e-15`` of the largest, so ``x^2 = 1e-40, y = 1e-20 x`` (singular values 1 and
    2e-20) would get no step in ``x``."""
    cols = np.ones((J.shape[0], 1, J.shape[2]))
    if J.shape[2] > 1:
        with np.errstate(all="ignore"):
            rows = np.max(np.abs(J), axis=2, keepdims=True)
            rows[~(rows > 0.0) | ~np.isfinite(rows)] = 1.0
            J = J / rows
            F = F / rows[..., 0]
            cols = np.max(np.abs(J), axis=1, keepdims=True)
            cols[~(cols > 0.0) | ~np.isfinite(cols)] = 1.0
            J = J / cols
    try:
        out = -np.einsum("kij,kj->ki", np.linalg.pinv(J), F)
    except np.linalg.LinAlgError:
        out = np.full((J.shape[0], J.shape[2]), np.nan)
        for k in range(J.shape[0]):
            try:
                out[k] = -np.linalg.pinv(J[k]) @ F[k]
            except np.linalg.LinAlgError:
                pass
    with np.errstate(all="ignore"):
        return out / cols[:, 0, :]


def _singular_values(A: np.ndarray) -> np.ndarray:
    """Singular values of every matrix of the stack ``A`` (finite); NaN where LAPACK's SVD
    does not converge."""
    try:
        return np.linalg.svd(A, compute_uv=False)
    except np.linalg.LinAlgError:
        out = np.full(A.shape[:1] + (min(A.shape[1:]),), np.nan)
        for k in range(A.shape[0]):
            try:
                out[k] = np.linalg.svd(A[k], compute_uv=False)
            except np.linalg.LinAlgError:
                pass
        return out


def _certify(system: PolynomialSystem, X: np.ndarray):
    """Scaled residuals, residuals and scaled ``s_min`` of the Jacobian at the rows of ``X``."""
    with np.errstate(all="ignore"):
        F = system._values(X)
        scale = np.maximum(1.0, system._scales(X))
        res = np.max(np.abs(F) / scale, axis=1)
        absres = np.max(np.abs(F), axis=1)
        J = system._jacobians(X)
        Jabs = system._jacobians(X, absolute=True)
    smin = np.full(X.shape[0], np.nan)
    finite = np.all(np.isfinite(J), axis=(1, 2)) & np.all(np.isfinite(Jabs), axis=(1, 2))
    if finite.any():
        with np.errstate(all="ignore"):
            s = _singular_values(J[finite])[:, -1]
            nrm = _singular_values(Jabs[finite])[:, 0]
            smin[finite] = s / np.maximum(1.0, nrm)
    res[~np.isfinite(res)] = np.inf
    return res, absres, smin


#: ``(3 - sqrt 7) / 2``: no other root lies within ``(3 - sqrt 7) / (2 gamma)`` of a simple
#: root (Newton converges to it from that ball; Blum, Cucker, Shub, Smale, ch. 8, Thm 1).
_UNIQUE = (3.0 - np.sqrt(7.0)) / 2.0

#: Relative radius within which uncertified points where ``f`` vanishes to rounding are one
#: singular root (Newton on a root of multiplicity ``m`` stalls ``~eps^(1/m)`` away).
_SINGULAR_RADIUS = 1e-3

#: Several unknowns: an uncertified point is a singular root only if the scaled ``s_min``
#: of its Jacobian is at most this (a polished point near a simple root is certified).
_SINGULAR_SMIN = 1e-4

#: Smale's constant: alpha < (13 - 3 sqrt 17) / 4 certifies a simple root (alpha theory).
ALPHA_0 = (13.0 - 3.0 * np.sqrt(17.0)) / 4.0


def smale_alpha(system, x) -> float:
    r"""Smale's ``alpha = beta gamma`` of a square system at ``x`` (an upper bound).

    ``beta = || |J^{-1}| (|f(x)| + delta) ||_2`` bounds the Newton step, with ``delta``
    the rounding bound :meth:`PolynomialSystem.evaluation_error_bound`,
    ``(deg f_i + |T_i|) eps sum_t |c_t m_t(x)|``, of the computed ``f`` (without it a
    double root, where ``f`` rounds to exactly 0, would pass), and
    ``gamma = max_{k >= 2} ||J^{-1} D^k f(x) / k!||^{1/(k-1)}``.  ``D^k f(x) / k!`` is the
    degree-``k`` part of the Taylor expansion ``f(x + u) = sum_a g_a u^a``
    (:meth:`PolynomialSystem.taylor_coefficients`, exact for a polynomial); its norm is
    bounded by the Frobenius norm of the symmetric tensor,
    ``sqrt(sum_{|a| = k} ||J^{-1} g_a||^2 / multinomial(a))`` (equality for one unknown,
    where ``gamma = max_k |f^{(k)}(x) / (k! f'(x))|^{1/(k-1)}``), so the returned value is
    an upper bound of alpha.  ``alpha < ALPHA_0 ≈ 0.1577`` proves that Newton's method from
    ``x`` converges quadratically to a *simple* root within ``2 beta`` (Blum, Cucker, Shub,
    Smale, *Complexity and Real Computation*, ch. 8, Thm 2), i.e. a root with a
    non-singular Jacobian.

    Parameters
    ----------
    system : PolynomialSystem or LiftedSystem
        Square (as many equations as unknowns).
    x : array_like, shape (n,)
        One finite point.

    Returns
    -------
    float
        ``alpha`` (``inf`` when ``J(x)`` is singular or the evaluation overflows).

    Raises
    ------
    ModelError
        A non-square system, or ``x`` of the wrong shape or not finite.
    """
    system = _system_of(system)
    if not system.square:
        raise ModelError(f"alpha theory needs a square system; got {system.n_equations} "
                         f"equations in {system.n_variables} unknowns")
    return _alpha_gamma(system, system._point(x))[0]


def _alpha_gamma(system: PolynomialSystem, x: np.ndarray) -> tuple:
    """``(alpha, gamma)`` of :func:`smale_alpha` at a finite point of a square system
    (``(inf, inf)`` when ``J(x)`` is singular or the evaluation overflows)."""
    n = system.n_variables
    taylor = system._taylor(x)
    J = np.zeros((n, n))
    for j in range(n):
        unit = tuple(int(i == j) for i in range(n))
        if unit in taylor:
            J[:, j] = taylor[unit]
    with np.errstate(all="ignore"):  # overflow gives a non-finite alpha, reported as inf
        F = system._values(x)
        F_err = system._error_bounds(x)
        if not (np.all(np.isfinite(J)) and np.all(np.isfinite(F))):
            return float("inf"), float("inf")
        try:
            Jinv = np.linalg.inv(J)
        except np.linalg.LinAlgError:
            return float("inf"), float("inf")
        if not np.all(np.isfinite(Jinv)):
            return float("inf"), float("inf")
        by_degree: dict = {}
        for a, g in taylor.items():
            k = sum(a)
            if k >= 2:
                mult = factorial(k) / float(np.prod([factorial(v) for v in a]))
                by_degree[k] = by_degree.get(k, 0.0) + float(np.sum((Jinv @ g) ** 2)) / mult
        gamma = max((v ** 0.5) ** (1.0 / (k - 1))
                    for k, v in by_degree.items()) if by_degree else 0.0
        step = np.abs(Jinv) @ (np.abs(F) + F_err)
        top = float(np.max(step)) if step.size else 0.0  # scaled: tiny steps do not underflow
        beta = top * float(np.linalg.norm(step / top)) if top > 0 else top
        alpha = beta * gamma
    if not (np.isfinite(alpha) and np.isfinite(gamma)):
        return float("inf"), float("inf")
    return alpha, gamma


# ---------------------------------------------------------------------- univariate helpers
def _rational(v):
    """``v`` exactly as a sympy Rational (an exact sympy Rational is kept as it is)."""
    return v if isinstance(v, sympy.Rational) else sympy.Rational(float(v))


def _decimals(expr):
    """``expr`` with every number that is not a Rational (a decimal ``0.1``, a constant
    ``pi``, ``2**(1/2)``, largest such subexpression) read as the shortest decimal of its
    float (``1/10``); the rest of the tree is kept."""
    if expr.is_Rational:
        return expr
    if expr.is_number:
        return sympy.Rational(repr(float(expr)))
    if not expr.args:
        return expr
    return expr.func(*[_decimals(a) for a in expr.args])


def _exact_coefficients(system: PolynomialSystem) -> list:
    """Coefficients, highest degree first, of one equation in one unknown as exact
    rationals: those of the parsed expression when they are all rational (``1/3`` stays
    ``1/3`` instead of its float; a decimal ``0.1`` or a constant such as ``pi`` is read as
    the shortest decimal of its float, ``1/10``, before expanding, so that ``(x - pi)**2``
    keeps its double root), else the floats read as rationals."""
    try:
        expr = _decimals(system.equations[0])
        poly = sympy.Poly(sympy.expand(expr), *system.variables)
        exact = poly.all_coeffs()
    except Exception:  # an expression sympy cannot read back: use the floats
        exact = None
    if exact and all(isinstance(v, sympy.Rational) for v in exact) \
            and len(exact) == int(system.degrees[0]) + 1:
        return list(exact)
    return [_rational(v) for v in system.univariate_coefficients()]


def _sturm_count(coef) -> int:
    """Number of distinct real roots of the polynomial with these (float) coefficients,
    exactly: Sturm's theorem (``sympy.Poly.count_roots``) on the floats as rationals."""
    x = sympy.Dummy("x")
    return int(sympy.Poly([_rational(v) for v in coef], x).count_roots())


def _deflate(coef: np.ndarray, roots) -> np.ndarray:
    """``f / prod (x - r)`` (quotient only), smallest roots first (forward deflation)."""
    q = np.array(coef, dtype=float)
    for r in sorted(roots, key=abs):
        if q.size <= 1:
            break
        q = np.polydiv(q, [1.0, -float(r)])[0]
    return q


def _norm(v) -> float:
    """Euclidean norm without overflow in the squares (``hypot``)."""
    return float(np.hypot.reduce(np.abs(np.ravel(v)))) if np.size(v) else 0.0


def _square_free_factors(coef: np.ndarray):
    """``[(g_k, k)]`` with ``f = c prod_k g_k^k`` exactly (``sympy.sqf_list`` of the float
    coefficients read as rationals; ``g_k`` square-free and pairwise coprime, coefficients
    rounded to floats, highest degree first), or None when a factor's coefficients leave the
    floating-point range."""
    x = sympy.Dummy("x")
    _, parts = sympy.Poly([_rational(v) for v in coef], x).sqf_list()
    out = []
    for g, k in parts:
        if g.degree() < 1:
            continue
        try:
            c = np.array([float(v) for v in g.all_coeffs()])
        except OverflowError:
            return None
        if not np.all(np.isfinite(c)):
            return None
        out.append((c, int(k)))
    return out


def _interval_counter(coef: np.ndarray):
    """``count(x, r)``: the number of distinct real roots in ``(x - r, x + r]`` of the
    polynomial with these (float) coefficients read as rationals, exactly (Sturm's theorem:
    the drop in sign changes of the Sturm sequence, computed once)."""
    x = sympy.Dummy("x")
    seq = sympy.Poly([_rational(v) for v in coef], x).sturm()

    def changes(t) -> int:
        signs = [sympy.sign(p.eval(t)) for p in seq]
        signs = [v for v in signs if v != 0]
        return sum(1 for u, v in zip(signs, signs[1:]) if u != v)

    def count(center: float, radius: float) -> int:
        c, r = sympy.Rational(float(center)), sympy.Rational(float(radius))
        return changes(c - r) - changes(c + r)

    return count


def _same_root(count, x: float, beta: float, r: float, beta_r: float) -> bool:
    """One unknown: the certified points ``x`` and ``r`` converge to the same root when the
    hull of their alpha balls (radius ``2 beta``, each holding a root) holds exactly one
    distinct real root of ``f`` (Sturm).  Where ``f`` is computed with large cancellation
    (Wilkinson's polynomial) the balls are much wider than ``dedup_tol``."""
    if not (beta > 0.0 or beta_r > 0.0):
        return False
    lo = min(x - 2.0 * beta, r - 2.0 * beta_r)
    hi = max(x + 2.0 * beta, r + 2.0 * beta_r)
    half = 0.5 * (hi - lo) * (1.0 + 1e-9)
    return count(0.5 * (lo + hi), half) == 1


def _lift_univariate(variable, coef: np.ndarray) -> LiftedSystem:
    return _build(PolynomialSystem.from_coefficients(coef, variable))


def _halton(n0: int, k: int, seed, bounds: np.ndarray) -> np.ndarray:
    u = qmc.Halton(d=n0, scramble=True, seed=np.random.default_rng(seed)).random(k)
    return bounds[:, 0] + u * (bounds[:, 1] - bounds[:, 0])


# ---------------------------------------------------------------------- front door
def _positive_number(value, name: str, upper: float | None = None) -> float:
    """A finite real number ``0 < value (<= upper)``, or :class:`ModelError` naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer,
                                                                      np.floating)):
        raise ModelError(f"`{name}` must be a positive number; got {value!r}")
    v = float_or_inf(value)  # an int beyond float64 (10**400) is inf
    if not (np.isfinite(v) and v > 0.0) or (upper is not None and v > upper):
        bound = f" and at most {upper:.6g}" if upper is not None else ""
        raise ModelError(f"`{name}` must be finite, positive{bound}; got {value!r}")
    return v


def _count(value, name: str, minimum: int) -> int:
    """An integer ``>= minimum`` (not a bool, not a float), or :class:`ModelError`."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < minimum:
        raise ModelError(f"`{name}` must be an integer >= {minimum}; got {value!r}")
    return int(value)


def _start_bounds(box, n0: int) -> np.ndarray:
    bounds = real_array(box, "box")
    if bounds.ndim == 0:
        if not (np.isfinite(bounds) and bounds != 0.0):
            raise ModelError(f"`box` must be a finite non-zero radius or finite bounds of "
                             f"shape ({n0}, 2); got {box!r}")
        bounds = np.tile([-abs(float(bounds)), abs(float(bounds))], (n0, 1))
    if (bounds.shape != (n0, 2) or not np.all(np.isfinite(bounds))
            or not np.all(bounds[:, 1] > bounds[:, 0])):
        raise ModelError(f"`box` must be a positive radius or finite bounds of shape ({n0}, 2) "
                         f"with lower < upper; got {box!r}")
    return bounds


#: Keywords of :func:`pmuse_opt.solve` that :func:`real_roots` sets itself.
_RESERVED_SOLVE_OPTIONS = ("model", "x0", "method")

#: Keywords of :func:`pmuse_opt.solve` sized by one model's rows or unknowns: refused for one
#: equation in one unknown when :func:`real_roots` also solves the liftings of a deflated
#: polynomial or of the square-free factors, which have other rows and unknowns.
_SIZED_SOLVE_OPTIONS = ("weights", "b", "fixed", "plan")


def real_roots(equations=None, variables=None, *, starts=None, seed: int = 0,
               method: str = "curvilinear", box=None, tol: float = 1e-10,
               alpha_max: float = 0.1, jac_tol: float = 1e-10, dedup_tol: float = 1e-6,
               deflate: bool = True, max_rounds: int = 12, solve_options: dict | None = None,
               lifted: LiftedSystem | None = None) -> RootsResult:
    r"""Certified real roots of a polynomial system by multistart on its lifting.

    Parameters
    ----------
    equations, variables
        As for :func:`~pmuse_opt.lifting.lift` (a :class:`PolynomialSystem` or text/sympy
        with its variables); ignored when ``lifted`` is given.
    starts : int or array_like, optional
        Number of quasi-random starts of the first round (default ``d + 2`` for one
        equation of degree ``d`` in one unknown, then deflation rounds;
        ``max(32, 8 * Bezout number)`` otherwise; at most :data:`MAX_STARTS`), or explicit
        finite starts of shape
        ``(k, n_original)`` (new variables consistent) or ``(k, model.n)`` (full lifted
        states).
    seed : int
        Non-negative seed of the scrambled Halton sequences (the result is deterministic).
    method : str
        Solver of :func:`pmuse_opt.solve` for the lifted system (a key of
        :data:`pmuse_opt.solvers.METHODS`).
    box : float or array_like (n_original, 2), optional
        Start box: ``R`` for ``[-R, R]^n`` or explicit finite bounds; default
        :func:`root_box`.
    tol : float
        Certification bound (``> 0``) on the scaled residual.
    alpha_max : float
        Square systems: certification bound on Smale's alpha, ``0 < alpha_max <= ALPHA_0``
        (``alpha < ALPHA_0 ≈ 0.158`` proves a simple root nearby, hence a non-singular
        Jacobian; a larger bound would certify nothing).
    jac_tol : float
        Non-square (overdetermined) systems: certification bound (``> 0``) on the scaled
        smallest singular value of the original Jacobian.
    dedup_tol : float
        Relative distance (``> 0``) below which two certified points are the same root.
    deflate : bool
        One equation in one unknown only: after the first round, repeat the multistart on
        the lifting of the deflated polynomial ``g = f / prod (x - r)`` (roots found so
        far), polishing and certifying on ``f``, until Sturm's count of distinct real roots
        is reached or ``max_rounds`` rounds are spent (round ``r`` uses
        ``max(4, deg g) (1 + r // 4)`` starts in :func:`root_box` of ``g``).
    max_rounds : int
        At least 1.
    solve_options : dict, optional
        Extra keyword arguments of :func:`pmuse_opt.solve` (default ``max_iter=25``: the
        Newton polish finishes what the lifted solve starts); not ``model``, ``x0`` or
        ``method``, and for one equation in one unknown (with ``deflate`` or a multiple
        root) not ``weights``, ``b``, ``fixed`` or ``plan``, which are sized by one
        lifting.  :func:`pmuse_opt.solve` validates them at the first start.
    lifted : LiftedSystem, optional
        A lifting to reuse.

    Returns
    -------
    RootsResult

    Raises
    ------
    ModelError
        Bad input (see :func:`lift`), fewer equations than unknowns or a variable in no
        equation (roots not isolated), bad ``starts``, ``box``, ``seed``, tolerances,
        ``deflate``, ``max_rounds`` or ``solve_options``; all checked before any solve.
    SolverError
        An unknown ``method``, or an option that :func:`pmuse_opt.solve` refuses.
    """
    t0 = time.perf_counter()
    if not isinstance(method, str) or method not in METHODS:
        raise SolverError(f"`method` must be one of {sorted(METHODS)}; got {method!r}")
    seed = _count(seed, "seed", 0)
    tol = _positive_number(tol, "tol")
    alpha_max = _positive_number(alpha_max, "alpha_max", upper=ALPHA_0)
    jac_tol = _positive_number(jac_tol, "jac_tol")
    dedup_tol = _positive_number(dedup_tol, "dedup_tol")
    max_rounds = _count(max_rounds, "max_rounds", 1)
    deflate = check_flag(deflate, "deflate")
    if solve_options is None:
        solve_options = {}
    if not isinstance(solve_options, dict) or not all(isinstance(k, str) for k in solve_options):
        raise ModelError(f"`solve_options` must be a dict of keyword arguments of "
                         f"pmuse_opt.solve; got {solve_options!r}")
    reserved = sorted(set(solve_options) & set(_RESERVED_SOLVE_OPTIONS))
    if reserved:
        raise ModelError(f"`solve_options` must not set {reserved}: real_roots passes them "
                         "(use the `method` argument)")
    if lifted is None:
        lifted = _build(as_system(equations, variables))
    elif not isinstance(lifted, LiftedSystem):
        raise ModelError(f"`lifted` must be a LiftedSystem (from lift); got "
                         f"{type(lifted).__name__}")
    system = lifted.polynomials
    n0 = lifted.n_original
    if lifted.n_equations < n0:
        raise ModelError(f"real_roots needs at least as many equations as unknowns (isolated "
                         f"roots); got {lifted.n_equations} equation(s) in {n0} unknowns")
    absent = [str(v) for v, used in zip(lifted.variables, np.any(system.exponents > 0, axis=0))
              if not used]
    if absent and np.all(system.degrees > 0):  # a constant equation: no root at all
        raise ModelError(f"the variable(s) {absent} appear in no equation: the roots are not "
                         "isolated (a root holds for every value of them)")
    univariate = n0 == 1 and lifted.n_equations == 1
    if box is None:
        with np.errstate(over="ignore"):
            bounds = root_box(system)
        if not np.all(np.isfinite(bounds)):
            raise ModelError("the default start box (Fujiwara's bound) overflows: the "
                             "coefficients span more than the floating-point range; pass `box`")
    else:
        bounds = _start_bounds(box, n0)
    if starts is None:
        bezout = system.bezout_number()
        starts = bezout + 2 if univariate else max(32, 8 * bezout)
    if np.ndim(starts) == 0 and not isinstance(starts, str):
        k = _count(starts, "starts", 1)
        if k > MAX_STARTS:
            raise ModelError(f"`starts` must be at most {MAX_STARTS} (a start is one solve of "
                             f"the lifted system); got {k if k < 10**20 else str(k)[:20] + '...'}")
        X0 = _halton(n0, k, [seed, 0], bounds)
        Z0 = lifted.lift_point(X0)
    else:
        S = real_array(starts, "starts")
        if S.ndim == 1:
            S = S[None, :]
        if S.ndim != 2 or S.shape[0] == 0:
            raise ModelError(f"`starts` must be a number of starts or a non-empty 2-D array; "
                             f"got shape {S.shape}")
        if S.shape[1] == n0:
            X0, Z0 = S, lifted.lift_point(S)
        elif S.shape[1] == lifted.model.n:
            X0, Z0 = S[:, :n0], S
        else:
            raise ModelError(f"`starts` must have {n0} columns (original variables) or "
                             f"{lifted.model.n} (lifted state); got shape {S.shape}")
        if not np.all(np.isfinite(Z0)):
            raise ModelError("`starts` must be finite (with finite consistent new variables)")
    opts = {"max_iter": 25}
    opts.update(solve_options)
    square = system.square
    found: list[dict] = []      # distinct certified roots
    candidates: list[tuple] = []  # (start index, x, res, absres, smin): singular candidates
    all_starts, all_good, all_ok = [], [], []

    sturm: list = []

    def counter():
        if not sturm:
            sturm.append(_interval_counter(_exact_coefficients(system)))
        return sturm[0]

    def run_round(lifting: LiftedSystem, X0, Z0, cert: PolynomialSystem, multiplicity: int):
        """Solve the lifting from every start, polish and certify on ``cert`` (``f`` or its
        square-free factor of multiplicity ``multiplicity``), report residuals on ``f``."""
        first = sum(a.size for a in all_ok)
        ends = np.empty((Z0.shape[0], n0))
        ok = np.zeros(Z0.shape[0], dtype=bool)
        for s, z0 in enumerate(Z0):
            if not np.all(np.isfinite(z0)):  # the consistent new variables overflow
                ends[s] = X0[s]
                continue
            r = solve(lifting.model, z0, method=method, **opts)
            ends[s] = lifting.project(r.x)
            ok[s] = r.success
        X = _polish(cert, ends)
        res, absres, smin = _certify(system, X)
        res_c, _, smin_c = (res, absres, smin) if cert is system else _certify(cert, X)
        alpha = np.full(X.shape[0], np.nan)
        gamma = np.full(X.shape[0], np.nan)
        if square:
            for s in np.flatnonzero(res_c <= tol):
                alpha[s], gamma[s] = _alpha_gamma(cert, X[s])
            good = (res_c <= tol) & (alpha < alpha_max)
            if univariate:
                # alpha uses computed Taylor coefficients, which cancellation can spoil
                # (Wilkinson's polynomial); one unknown: check exactly (Sturm) that f has a
                # real root within the alpha ball of radius 2 beta
                for s in np.flatnonzero(good):
                    beta = alpha[s] / gamma[s] if gamma[s] > 0 else 0.0
                    radius = max(2.0 * beta, 8.0 * np.finfo(float).eps * max(1.0, abs(X[s, 0])))
                    good[s] = counter()(X[s, 0], radius) > 0
        else:
            good = (res_c <= tol) & (smin_c >= jac_tol)
        new = 0
        for s in np.flatnonzero(good)[np.argsort(res_c[good], kind="stable")]:
            x = X[s]
            beta = alpha[s] / gamma[s] if gamma[s] > 0 else 0.0
            for root in found:
                if root["mult"] != multiplicity:
                    continue  # roots of different square-free factors are distinct
                radius = dedup_tol * max(1.0, _norm(root["x"]))
                if square and root["gamma"] > 0:
                    # Smale: no other root within (3 - sqrt 7) / (2 gamma) of a simple root
                    radius = min(radius, _UNIQUE / root["gamma"] + 2.0 * (beta + root["beta"]))
                if _norm(x - root["x"]) <= radius or (univariate and _same_root(
                        counter(), x[0], beta, root["x"][0], root["beta"])):
                    root["hits"] += 1
                    break
            else:
                found.append(dict(x=x, res=res[s], abs=absres[s], smin=smin[s], alpha=alpha[s],
                                  gamma=gamma[s], beta=beta, hits=1, mult=multiplicity))
                new += 1
        for s in np.flatnonzero(~good & (res <= tol)):
            candidates.append((first + s, X[s], res[s], absres[s], smin[s]))
        all_starts.append(X0)
        all_good.append(good)
        all_ok.append(ok)
        return new

    def multistart(lifting, cert, multiplicity, X0, Z0, target):
        """The first round from ``X0``/``Z0``, then (one unknown, ``deflate``) rounds on
        the lifting of ``cert / prod (x - r)`` until ``target`` roots of ``cert`` are found."""
        before = len(found)
        run_round(lifting, X0, Z0, cert, multiplicity)
        rounds = 1
        if target is None:
            return rounds
        coef = cert.univariate_coefficients()
        while len(found) - before < target and rounds < max_rounds:
            g = _deflate(coef, [r["x"][0] for r in found[before:]])
            if g.size <= 1 or not np.all(np.isfinite(g)):
                break
            deflated = _lift_univariate(lifted.variables[0], g)
            k = max(4, g.size - 1) * (1 + rounds // 4)
            with np.errstate(over="ignore"):
                box_g = root_box(deflated)
            if not np.all(np.isfinite(box_g)):
                break
            Xr = _halton(1, k, [seed, rounds] if multiplicity == 1 else
                         [seed, rounds, multiplicity], box_g)
            run_round(deflated, Xr, deflated.lift_point(Xr), cert, multiplicity)
            rounds += 1
        return rounds

    expected, rounds = None, 0
    exact = _exact_coefficients(system) if univariate else None
    factors = _square_free_factors(exact) if univariate else None
    sized = sorted(set(solve_options) & set(_SIZED_SOLVE_OPTIONS))
    if sized and univariate and (deflate or any(k > 1 for _, k in factors or ())):
        raise ModelError(f"`solve_options` must not set {sized} for one equation in one "
                         "unknown: real_roots also solves the liftings of the deflated "
                         "polynomial and of the square-free factors, which have other rows "
                         "and unknowns (pass deflate=False when f has no multiple root)")
    if univariate and deflate:
        expected = _sturm_count(exact)
    if factors is None or all(k == 1 for _, k in factors):
        target = expected
        rounds += multistart(lifted, system, 1, X0, Z0, target)
    else:
        # f = c prod g_k^k exactly: the real roots of g_k are the roots of multiplicity k,
        # simple roots of g_k, found and certified on g_k
        for g, k in factors:
            cert = PolynomialSystem.from_coefficients(g, lifted.variables[0])
            lifting = _build(cert)
            target = _sturm_count(g) if deflate else None
            rounds += multistart(lifting, cert, k, X0, lifting.lift_point(X0), target)
    # singular candidates: f vanishes to rounding there but the root is not certified
    singular: list[dict] = []
    members: list[list] = []
    for idx, x, r, a, sm in sorted(candidates, key=lambda c: c[2]):
        scale = _SINGULAR_RADIUS * max(1.0, _norm(x))
        if any(_norm(x - root["x"]) <= scale for root in found):
            continue
        if not univariate and not sm <= _SINGULAR_SMIN:
            continue
        for root, group in zip(singular, members):
            if _norm(x - root["x"]) <= scale:
                root["hits"] += 1
                group.append(idx)
                break
        else:
            singular.append(dict(x=x, res=r, abs=a, smin=sm, alpha=np.inf, hits=1, mult=0))
            members.append([idx])
    if univariate and singular:
        # keep a cluster only if the exact polynomial has a real root there (Sturm)
        keep = [counter()(root["x"][0], _SINGULAR_RADIUS * max(1.0, abs(root["x"][0]))) > 0
                for root in singular]
        singular = [r for r, k in zip(singular, keep) if k]
        members = [m for m, k in zip(members, keep) if k]
    taken = {idx for group in members for idx in group}
    everything = found + singular
    roots_arr = np.array([r["x"] for r in everything]).reshape(-1, n0)
    # sort on rounded values: 2.9999999999999996 and 3.0 are the same first coordinate
    # (exact values break the ties: -1e-10 before 1e-10)
    keys = list(roots_arr.T[::-1]) + list(np.round(roots_arr, 8).T[::-1])
    order = np.lexsort(keys) if roots_arr.size else np.arange(0)

    def column(key, dtype=float):
        return np.array([r[key] for r in everything], dtype=dtype).reshape(-1)[order]

    good = np.concatenate(all_good)
    good[sorted(taken)] = True  # ended at a reported singular root: not a failed start
    mult = column("mult", int)
    return RootsResult(roots=roots_arr[order], residuals=column("res"),
                       abs_residuals=column("abs"), jacobian_smin=column("smin"),
                       alpha=column("alpha"), hits=column("hits", int),
                       starts=np.concatenate(all_starts), failed=np.flatnonzero(~good),
                       solver_success=np.concatenate(all_ok), lifted=lifted, box=bounds,
                       method=method, expected=expected, rounds=rounds,
                       seconds=time.perf_counter() - t0, multiplicity=mult,
                       singular=mult != 1, certified=mult > 0)
