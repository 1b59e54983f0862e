r"""Lifting of a polynomial system to quadratic forms ``z^T A_i z = c_i`` (eq. 9).

The paper (Sec. IV.E) lifts ``x^3 - 5x = 0`` to ``x^2 - y = 0, x y - 5 x = 0`` over
``z = (x, y, 1)`` and adds the homogenising constraint ``z^T A_3 z = 1``.  :func:`lift`
does the same for any polynomial system (parsed and validated into a
:class:`~pmuse_opt.lifting.PolynomialSystem`, kept as ``LiftedSystem.polynomials``):

* the monomial set ``S = {1, x_1..x_n} ∪ T`` is chosen by
  :func:`~pmuse_opt.lifting.monomials.choose_monomials` (minimal by exact search for small
  systems, greedy beyond; ``LiftedSystem.strategy`` / ``.minimal`` say which);
* ``z = (x_1..x_n, y_1..y_k, 1)``: the original variables, the new variables ``y_j``
  (one per element of ``T``, in graded order: degree, then descending lexicographic), the
  homogenising 1 — the layout of :class:`~pmuse_opt.quadratic.QuadraticModel`;
* **equation order** (as in eq. 9): first the ``k`` defining equations
  ``a_j b_j - y_j = 0`` (``a_j, b_j ∈ S`` of degree ``>= 1``, ``a_j b_j`` the monomial of
  ``y_j``), in the order of the ``y_j``; then the original equations in input order;
* in an original equation every monomial ``m`` is written ``z_a z_b`` with
  ``a * b = m``, ``a, b ∈ S``, taking the most balanced factorization (largest
  ``min(deg a, deg b)``, then the first in graded order): ``x^3 = x y``, ``5 x = 5 x 1``,
  ``x^2 = x x``; the constant term moves to the right-hand side, ``c_i = -f_i(0)``;
* the homogenising constraint ``z^T A_{m+1} z = 1`` is not a row of the model: every
  solver keeps the last entry of ``z`` at 1.  Freeing it breaks Algorithm I: with the 1
  replaced by an unknown ``w`` and the row ``w^2 = 1`` added, Algorithm I from
  ``(x, y, w) = (1, 10, 1)`` stops at ``w = 0``, which solves nothing
  (``tests/lifting/test_lift.py::test_freeing_the_homogenising_one_breaks_algorithm_one``).
  :meth:`LiftedSystem.dense_forms` can append the constraint to reproduce eq. (9) literally.

At ``z = lift_point(x, homogenise=True)`` the defining rows are exactly zero and the remaining rows equal
the original polynomials (``model.evaluate(z) - model.b == (0, f(x))``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import sympy

from ..errors import ModelError, SolverError
from ..quadratic import QuadraticModel
from ..solvers import METHODS, solve
from .monomials import (DEFAULT_MAX_SEARCH, check_search_options, choose_monomials, degree,
                        divides, order_key, quotient)
from .polynomial import PolynomialSystem, check_flag, real_array

__all__ = ["LiftedSystem", "lift", "parse_system", "as_system"]


# ---------------------------------------------------------------------- parsing
def parse_system(equations, variables):
    """Validate and parse a polynomial system into its pieces.

    The same validation as :meth:`PolynomialSystem.from_equations
    <pmuse_opt.lifting.PolynomialSystem.from_equations>`, whose result this unpacks.

    Parameters
    ----------
    equations : str, sympy expression or equation, or a sequence of them
        ``"x**3 - 5*x"``, ``"x^2 + y^2 = 4"``, ``sympy.Eq(...)``; each means ``f_i = 0``.
    variables : str, sympy Symbol or sequence of them

    Returns
    -------
    variables : tuple of Symbol
    exprs : tuple of sympy.Expr
        ``f_i`` (``lhs - rhs`` for equations).
    polys : tuple of sympy.Poly
    terms : tuple of tuple of (exponent tuple, float coefficient)

    Raises
    ------
    ModelError
        Empty system, unknown symbols, non-polynomial or complex input, naming the equation.
    """
    system = PolynomialSystem.from_equations(equations, variables)
    polys = tuple(sympy.Poly(sympy.expand(e), *system.variables) for e in system.equations)
    return system.variables, system.equations, polys, system.terms


def _balanced_factorization(m, S_index, allow_one: bool):
    """``(a, b)`` indices with ``a * b = m`` in ``S`` (most balanced, first in order)."""
    best, best_key = None, None
    for a, ia in S_index.items():
        da = degree(a)
        if (da == 0 and not allow_one) or not divides(a, m):
            continue
        b = quotient(m, a)
        ib = S_index.get(b)
        if ib is None or (degree(b) == 0 and not allow_one) or order_key(a) > order_key(b):
            continue
        key = (-min(da, degree(b)), order_key(a))
        if best_key is None or key < best_key:
            best, best_key = (ia, ib), key
    return best


# ---------------------------------------------------------------------- the result
@dataclass(frozen=True, eq=False)
class LiftedSystem:
    r"""A polynomial system lifted to the quadratic model ``z^T M_i z = c_i`` (eq. 9).

    Attributes
    ----------
    polynomials : PolynomialSystem
        The original system (``variables``, ``equations``, exponents and coefficients).
    model : QuadraticModel
        Forms over ``z = (x, y, 1)`` with ``n = n_original + n_new`` unknowns; rows are the
        ``n_new`` defining equations then the original equations; ``model.b`` holds ``c_i``.
    new_variables : tuple of sympy.Symbol
        Names of the new variables (``y1, y2, ...``, renamed if they clash).
    new_monomials : tuple of sympy.Expr
        The monomial each new variable stands for (``y1 = x**2``).
    monomials : tuple of exponent tuples
        ``S`` in the order of ``z``: variables, new variables, then ``1``.
    definitions : tuple of (int, int)
        ``(a, b)``: new variable ``j`` is ``z_a z_b`` (its defining row ``j``).
    strategy : str
        ``"exact"`` (``S`` proven minimal by exhaustive search) or ``"greedy"``.
    """

    polynomials: PolynomialSystem = field(repr=False)
    model: QuadraticModel
    new_variables: tuple
    new_monomials: tuple
    monomials: tuple
    definitions: tuple
    strategy: str

    # ------------------------------------------------------------------ sizes
    @property
    def variables(self) -> tuple:
        """The original unknowns ``x`` (sympy Symbols, the first entries of ``z``)."""
        return self.polynomials.variables

    @property
    def equations(self) -> tuple:
        """The original polynomials ``f_i`` (sympy expressions, each means ``f_i = 0``)."""
        return self.polynomials.equations

    @property
    def minimal(self) -> bool:
        """True when the number of new variables is proven minimal (exact search)."""
        return self.strategy == "exact"

    @property
    def n_original(self) -> int:
        return len(self.variables)

    @property
    def n_new(self) -> int:
        return len(self.new_variables)

    @property
    def n_equations(self) -> int:
        """Number of original equations (the model has ``n_new`` more rows)."""
        return len(self.equations)

    @property
    def z_symbols(self) -> tuple:
        """Symbols of ``z`` without the homogenising 1."""
        return tuple(self.variables) + tuple(self.new_variables)

    # ------------------------------------------------------------------ maps
    def _check_x(self, x) -> np.ndarray:
        return self.polynomials._points(x)

    def lift_point(self, x, *, homogenise: bool = False) -> np.ndarray:
        """The lifted state ``(x, y)`` with consistent new variables ``y_j = z_a z_b``.

        Parameters
        ----------
        x : array_like, shape (n_original,) or (k, n_original)
            Real; non-finite entries propagate.
        homogenise : bool
            Append the homogenising 1 (``z`` of length ``model.n + 1``).

        Returns
        -------
        ndarray, shape (model.n,) or (model.n + 1,) (a leading batch axis is kept)
        """
        homogenise = check_flag(homogenise, "homogenise")
        x = self._check_x(x)
        z = np.zeros(x.shape[:-1] + (self.model.n + 1,))
        z[..., : self.n_original] = x
        z[..., -1] = 1.0
        with np.errstate(over="ignore", invalid="ignore"):  # inf / nan propagate
            for j, (a, b) in enumerate(self.definitions):
                z[..., self.n_original + j] = z[..., a] * z[..., b]
        return z if homogenise else z[..., :-1]

    def project(self, z) -> np.ndarray:
        """The original variables ``x`` of a lifted state ``(x, y)`` or ``(x, y, 1)``."""
        z = real_array(z, "z")
        if z.shape[-1:] not in ((self.model.n,), (self.model.n + 1,)):
            raise ModelError(f"`z` must have {self.model.n} (or {self.model.n + 1}, with the "
                             f"homogenising 1) entries; got shape {z.shape}")
        return z[..., : self.n_original].copy()

    def evaluate_original(self, x) -> np.ndarray:
        """The original polynomials ``f_i(x)`` (shape ``(n_equations,)``, batch allowed):
        :meth:`PolynomialSystem.evaluate`."""
        return self.polynomials.evaluate(x)

    def term_scale(self, x) -> np.ndarray:
        """``sum_j |c_j m_j(x)|`` per equation: the size of the terms that cancel at a root
        (:meth:`PolynomialSystem.term_scale`)."""
        return self.polynomials.term_scale(x)

    def jacobian_original(self, x, *, absolute: bool = False) -> np.ndarray:
        """``df_i/dx_j`` of the original system at one point ``x`` (dense,
        ``n_equations x n_original``): :meth:`PolynomialSystem.jacobian`."""
        x = self._check_x(x)
        if x.ndim != 1:
            raise ModelError(f"`x` must be one point of shape ({self.n_original},); got {x.shape}")
        return self.polynomials.jacobian(x, absolute=absolute)

    # ------------------------------------------------------------------ forms
    def dense_forms(self, *, homogenising: bool = False):
        r"""The symmetric forms and right-hand sides ``(A, c)`` of ``z^T A_i z = c_i``.

        With ``homogenising=True`` the form ``A_{m+1} = e_{n+1} e_{n+1}^T`` with
        ``c_{m+1} = 1`` is appended, which is eq. (9) as printed (``A_1, A_2, A_3``).
        """
        homogenising = check_flag(homogenising, "homogenising")
        A = self.model.dense_forms()
        c = self.model.b.copy()
        if homogenising:
            H = np.zeros((1,) + A.shape[1:])
            H[0, -1, -1] = 1.0
            A, c = np.concatenate([A, H]), np.append(c, 1.0)
        return A, c

    def quadratic_equations(self) -> list[str]:
        """The rows of the model as text ``sum_{a<=b} (2 - [a=b]) M_ab z_a z_b = c_i``.

        Terms appear in the order of ``z`` (``x``, then ``y``, then the 1), so the text of
        eq. (9) reads ``x**2 - y1 = 0`` and ``x*y1 - 5*x = 0``.
        """
        names = [str(s) for s in self.z_symbols]
        A, c = self.dense_forms()
        out = []
        for i in range(A.shape[0]):
            parts = []
            for a, b in zip(*np.nonzero(np.triu(A[i]))):
                v = A[i, a, b] * (1.0 if a == b else 2.0)
                if a == b == self.model.n:
                    mono = ""
                elif b == self.model.n:
                    mono = names[a]
                elif a == b:
                    mono = f"{names[a]}**2"
                else:
                    mono = f"{names[a]}*{names[b]}"
                parts.append((v, mono))
            out.append(f"{_format_terms(parts)} = {_format_number(c[i])}")
        return out

    def __repr__(self) -> str:
        zs = ", ".join(str(s) for s in self.z_symbols) + ", 1"
        how = "minimal, exact search" if self.minimal else "greedy heuristic, not proven minimal"
        lines = [f"LiftedSystem: {self.n_equations} polynomial equation(s) in "
                 f"{', '.join(str(v) for v in self.variables)} -> {self.model.m} quadratic "
                 f"equation(s) over z = ({zs}); {self.n_new} new variable(s) ({how})"]
        for y, mono in zip(self.new_variables, self.new_monomials):
            lines.append(f"  {y} = {mono}")
        eqs = self.quadratic_equations()
        width = max(len(q) for q in eqs)
        for i, q in enumerate(eqs):
            src = (f"defines {self.new_variables[i]}" if i < self.n_new
                   else f"{self.equations[i - self.n_new]} = 0")
            lines.append(f"  [{i}] {q:<{width}}   # {src}")
        return "\n".join(lines)

    # ------------------------------------------------------------------ solving
    def start(self, x0, y0=None) -> np.ndarray:
        """Starting state ``(x0, y0)`` for the solvers; ``y0`` defaults to the consistent
        values ``lift_point(x0)``.

        Raises
        ------
        ModelError
            ``x0`` without ``n_original`` real finite entries, ``y0`` without ``n_new``.
        """
        x0 = self._check_start(x0, "x0", self.n_original,
                               f"one per variable {[str(v) for v in self.variables]}")
        z0 = self.lift_point(x0)
        if y0 is not None:
            names = [str(y) for y in self.new_variables]
            z0[self.n_original:] = self._check_start(y0, "y0", self.n_new,
                                                     f"one per new variable {names}")
        if not np.all(np.isfinite(z0)):
            raise ModelError(f"`x0` = {x0.tolist()} overflows the consistent new variables "
                             f"{[str(m) for m in self.new_monomials]}; pass a smaller start")
        return z0

    @staticmethod
    def _check_start(value, name: str, size: int, what: str) -> np.ndarray:
        arr = np.atleast_1d(real_array(value, name))
        if arr.shape != (size,):
            raise ModelError(f"`{name}` must have {size} entries ({what}); got shape {arr.shape}")
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise ModelError(f"`{name}` must be finite; entry {int(bad[0])} is {arr[bad[0]]}")
        return arr

    def solve(self, x0, y0=None, *, method: str = "curvilinear", **kwargs):
        """Solve the lifted system with :func:`pmuse_opt.solve` (the homogenising 1 fixed).

        Parameters
        ----------
        x0 : array_like, shape (n_original,)
        y0 : array_like, shape (n_new,), optional
            Starts of the new variables; default ``lift_point(x0)`` (consistent).
        method : str
            Any method of :data:`pmuse_opt.solvers.METHODS`; ``"paper"`` is Algorithm I.
        **kwargs
            Passed to :func:`pmuse_opt.solve` (``weights``, ``max_iter``, ``tol``, ...).

        Returns
        -------
        SolveResult
            ``result.x`` is the lifted state ``(x, y)``; ``project(result.x)`` gives ``x``.

        Raises
        ------
        ModelError
            A start of the wrong length, complex, non-numeric or non-finite (checked before
            any work).
        SolverError
            An unknown ``method`` or a bad option (from :func:`pmuse_opt.solve`).
        """
        if not isinstance(method, str) or method not in METHODS:
            raise SolverError(f"`method` must be one of {sorted(METHODS)}; got {method!r}")
        return solve(self.model, self.start(x0, y0), method=method, **kwargs)


def _format_number(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:.12g}"


def _format_terms(parts) -> str:
    if not parts:
        return "0"
    text = ""
    for k, (v, mono) in enumerate(parts):
        sign = "-" if v < 0 else "+"
        mag = abs(v)
        if mono and mag == 1.0:
            body = mono
        elif mono:
            body = f"{_format_number(mag)}*{mono}"
        else:
            body = _format_number(mag)
        text += (("-" if sign == "-" else "") + body) if k == 0 else f" {sign} {body}"
    return text


# ---------------------------------------------------------------------- the front door
def _new_names(variables, k: int) -> tuple:
    taken = {str(v) for v in variables}
    names, j = [], 1
    while len(names) < k:
        cand = f"y{j}"
        while cand in taken:
            cand = "_" + cand
        names.append(sympy.Symbol(cand))
        taken.add(cand)
        j += 1
    return tuple(names)


def lift(equations, variables=None, *, strategy: str = "auto",
         max_search: int = DEFAULT_MAX_SEARCH) -> LiftedSystem:
    r"""Lift a polynomial system to quadratic equations ``z^T A_i z = c_i`` (eq. 9).

    Parameters
    ----------
    equations : PolynomialSystem, or str, sympy expression/equation, or a sequence of them
        Each ``f_i`` means ``f_i = 0`` (``"a = b"`` means ``a - b = 0``); integer, rational
        or real coefficients (:meth:`PolynomialSystem.from_equations` says what is accepted).
    variables : str, sympy Symbol or sequence of them
        Required unless ``equations`` is a :class:`PolynomialSystem` (then it must be None).
    strategy : {"auto", "exact", "greedy"}
        Choice of the new variables (see :mod:`pmuse_opt.lifting.monomials`): ``"auto"``
        runs the exact search for a minimal set and falls back to the greedy set once it
        has expanded ``max_search`` search nodes; ``"exact"`` searches without limit.
    max_search : int
        Non-negative budget of the ``"auto"`` search.

    Returns
    -------
    LiftedSystem

    Raises
    ------
    ModelError
        Empty system, unknown symbols, non-polynomial, complex or non-finite input, bad
        ``strategy`` or ``max_search``.

    Examples
    --------
    >>> ls = lift("x**3 - 5*x", "x")      # eq. (9): y1 = x**2
    >>> ls.new_monomials
    (x**2,)
    """
    check_search_options(strategy, max_search)
    return _build(as_system(equations, variables), strategy=strategy, max_search=int(max_search))


def as_system(equations, variables) -> PolynomialSystem:
    """``equations`` if it is a :class:`PolynomialSystem` (``variables`` must be None), else
    :meth:`PolynomialSystem.from_equations`."""
    if isinstance(equations, PolynomialSystem):
        if variables is not None:
            raise ModelError("`variables` must be None when `equations` is a PolynomialSystem "
                             f"(its variables are {[str(v) for v in equations.variables]}); "
                             f"got {variables!r}")
        return equations
    if variables is None:
        raise ModelError("`variables` is required unless `equations` is a PolynomialSystem")
    return PolynomialSystem.from_equations(equations, variables)


def _build(system: PolynomialSystem, *, strategy="auto",
           max_search=DEFAULT_MAX_SEARCH) -> LiftedSystem:
    """The :class:`LiftedSystem` of a validated system (no sympy work but the names)."""
    variables, terms = system.variables, system.terms
    n0 = len(variables)
    names0 = [str(v) for v in variables]
    chosen = choose_monomials(system.monomials, n0, strategy=strategy, max_search=max_search)
    unit = [tuple(int(i == j) for j in range(n0)) for i in range(n0)]
    S = tuple(unit) + tuple(chosen.new) + ((0,) * n0,)
    S_index = {e: i for i, e in enumerate(S)}
    k = len(chosen.new)
    n = n0 + k
    names = _new_names(variables, k)
    rows, ia, ib, vals, labels, target = [], [], [], [], [], []
    definitions = []
    for j, e in enumerate(chosen.new):
        a, b = _balanced_factorization(e, S_index, allow_one=False)
        definitions.append((a, b))
        # a_j b_j - y_j = 0, the sign of eq. (9): x^2 - y = 0
        rows += [j, j]
        ia += [a, n0 + j]
        ib += [b, n]
        vals += [1.0, -1.0]
        labels.append(f"{names[j]} = {_monomial_text(e, names0)}")
        target.append(0.0)
    for i, ts in enumerate(terms):
        r = k + i
        c_i = 0.0
        for e, c in ts:
            if degree(e) == 0:
                c_i -= c
                continue
            a, b = _balanced_factorization(e, S_index, allow_one=True)
            rows.append(r)
            ia.append(a)
            ib.append(b)
            vals.append(c)
        labels.append(f"equation {i}")
        target.append(c_i)
    model = QuadraticModel.from_triplets(n, k + len(terms), rows, ia, ib, vals,
                                         labels=labels, target=target)
    return LiftedSystem(polynomials=system, model=model, new_variables=names,
                        new_monomials=tuple(sympy.Mul(*[v ** p for v, p in zip(variables, e)])
                                            for e in chosen.new),
                        monomials=S, definitions=tuple(definitions), strategy=chosen.strategy)


def _monomial_text(e, names) -> str:
    return "*".join(nm if p == 1 else f"{nm}**{p}" for nm, p in zip(names, e) if p) or "1"
