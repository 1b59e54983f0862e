r"""A polynomial system ``f_i(x) = sum_t c_{it} x^{e_{it}} = 0`` as exponents and coefficients.

:class:`PolynomialSystem` is the one representation of the *original* system used by
:func:`~pmuse_opt.lifting.lift` (the monomials to lift), :class:`~pmuse_opt.lifting.LiftedSystem`
(``evaluate_original``) and :func:`~pmuse_opt.lifting.real_roots` (Newton polish,
certification, Smale's alpha, the start box).  Equation ``i`` has the terms
``t = offsets[i] .. offsets[i + 1] - 1``: row ``t`` of ``exponents`` (``e_t``, one
non-negative integer per variable) and ``coefficients[t]`` (``c_t``, a finite non-zero
float), in the term order of :meth:`sympy.Poly.terms`.  Every quantity is computed from
these arrays with numpy; ``sympy`` is used only to parse and validate the input (a
``lambdify``-ed function would evaluate the same sums, in an order that depends on the
expression tree, and could not give the term scales and Taylor coefficients).

Input grammar (strings)
-----------------------
Strings are read by the whitelist parser :mod:`pmuse_opt.lifting.parser` (never
evaluated, no ``eval``/``sympify``/``parse_expr``): numbers (``2``, ``0.5``, ``1e-3``), the
declared variables, ``+ - * /``, unary signs, parentheses, powers ``**`` or ``^`` and one
``=`` or ``==`` (``"a = b"`` means ``a - b = 0``); the constants ``pi`` and ``E`` are
numbers.  Any other token -- a function call (``sin(x)``), an undeclared name, ``.``,
``,``, brackets, quotes -- is refused with :class:`~pmuse_opt.errors.ModelError` naming
the token and its position.  A power of a variable that is not an integer in
``0 .. MAX_DEGREE``, a total degree above :data:`MAX_DEGREE`, a numeric power outside
the floating-point range (``9**9**9``) and an expression whose expansion would generate
more than :data:`MAX_EXPANSION` terms (``((x+y+1)**10+1)**10``) are refused before sympy
expands them.  A non-zero coefficient
whose float underflows to 0 (``x**2 + 1e-400``) is refused too, not dropped.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property
from math import comb

import numpy as np
import sympy

from ..errors import ModelError
from .parser import parse_polynomial

__all__ = ["PolynomialSystem", "MAX_DEGREE", "MAX_EXPANSION"]

#: Largest total degree (and largest power of a variable) accepted: sympy expands the
#: input densely, and the monomial search of :func:`~pmuse_opt.lifting.lift` enumerates the
#: divisors of every monomial, so both grow without bound in the degree.
MAX_DEGREE = 100

#: Most terms ``sympy.expand`` may generate for one equation, bounded from the expression
#: tree before expanding (:func:`_expansion_work`): a power ``(a_1 + .. + a_t)^k`` generates
#: ``binom(t + k - 1, k)`` terms and a product of two sums ``|A| |B|`` (before like terms
#: are collected), at 0.1-0.7 ms each (at most about 15 s at this bound).  Within
#: :data:`MAX_DEGREE`, the 19 characters ``((x+y+1)**10+1)**10`` would generate
#: ``binom(75, 10) = 8e11`` terms (8 GB within a minute) and ``(x+y+z+w+v+1)**30`` 3e5
#: (more than a minute).
MAX_EXPANSION = 20_000

# ---------------------------------------------------------------------- validation helpers
def real_array(value, name: str) -> np.ndarray:
    """``value`` as a float ndarray, or :class:`ModelError` naming ``name`` (complex, text,
    boolean, ragged or otherwise non-real input; non-finite entries are kept)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"`{name}` must be an array of real numbers; got {value!r} "
                         f"({exc})") from None
    if arr.dtype.kind == "c":
        raise ModelError(f"`{name}` must be real; got complex values {value!r}")
    if arr.dtype.kind in "USVb":
        raise ModelError(f"`{name}` must be an array of real numbers, not text or booleans; "
                         f"got {value!r}")
    if arr.dtype.kind not in "iuf":
        try:
            arr = arr.astype(float)
        except (TypeError, ValueError, OverflowError):
            raise ModelError(f"`{name}` must be an array of real numbers; got {value!r} "
                             f"(dtype {arr.dtype})") from None
    return arr.astype(float)


def _as_list(value, name: str, what: str) -> list:
    """``list(value)`` for a sequence (not text, bytes, a dict or None), else ModelError."""
    if isinstance(value, (str, bytes, dict)) or value is None:
        raise ModelError(f"`{name}` must be {what}; got {value!r}")
    try:
        return list(value)
    except TypeError:
        raise ModelError(f"`{name}` must be {what}; got {value!r}") from None


def check_flag(value, name: str) -> bool:
    """``value`` as a bool (``True``/``False`` or numpy bools only), or :class:`ModelError`."""
    if not isinstance(value, (bool, np.bool_)):
        raise ModelError(f"`{name}` must be True or False; got {value!r}")
    return bool(value)


def parse_variables(variables) -> tuple:
    """Validate ``variables`` (``"x y"``, ``"x, y"``, a Symbol or a sequence of names or
    Symbols) into a tuple of distinct :class:`sympy.Symbol`."""
    if isinstance(variables, str):
        names = variables.replace(",", " ").split()
        for name in names:
            if not name.isidentifier():
                raise ModelError(f"`variables` {variables!r}: {name!r} is not a valid name "
                                 "(letters, digits and '_', not starting with a digit)")
        variables = tuple(sympy.Symbol(name) for name in names)
    if isinstance(variables, sympy.Symbol):
        variables = (variables,)
    if not isinstance(variables, tuple):
        variables = _as_list(variables, "variables", "a sequence of names or sympy Symbols")
    out = []
    for k, v in enumerate(variables):
        if isinstance(v, str):
            if not v.strip().isidentifier():
                raise ModelError(f"`variables` entry {k} ({v!r}) is not a valid name "
                                 "(letters, digits and '_', not starting with a digit)")
            v = sympy.Symbol(v.strip())
        if not isinstance(v, sympy.Symbol):
            raise ModelError(f"`variables` must be names or sympy Symbols; entry {k} is "
                             f"{v!r} ({type(v).__name__})")
        out.append(v)
    if not out:
        raise ModelError("`variables` must name at least one variable; got none")
    names = [str(v) for v in out]
    dup = sorted({s for s in names if names.count(s) > 1})
    if dup:
        raise ModelError(f"`variables` must be distinct; {dup} appear more than once")
    return tuple(out)


def _degree_bound(expr, variables: frozenset) -> float:
    """An upper bound of the total degree of a polynomial expression, without expanding it."""
    if not (expr.free_symbols & variables):
        return 0
    if isinstance(expr, sympy.Symbol):
        return 1
    if isinstance(expr, sympy.Add):
        return max(_degree_bound(a, variables) for a in expr.args)
    if isinstance(expr, sympy.Mul):
        return sum(_degree_bound(a, variables) for a in expr.args)
    if isinstance(expr, sympy.Pow) and expr.exp.is_Integer and expr.exp >= 0:
        return int(expr.exp) * _degree_bound(expr.base, variables)
    return math.inf


def _expansion_work(expr, variables: frozenset, limit: int) -> int:
    """An upper bound (clamped to ``limit + 1``) of the number of terms ``sympy.expand``
    generates for a polynomial expression, without expanding it: per subexpression a term
    count ``t`` (capped by the number of monomials of its degree), ``binom(t + k - 1, k)``
    terms generated by a power ``k`` of a sum of ``t`` terms, ``|A| |B|`` by a product of
    two sums (sympy multiplies a product of sums out in halves)."""
    n, big = len(variables), limit + 1

    def cap(deg):  # monomials of total degree <= deg in n variables
        return comb(n + deg, n)

    def halves(items):  # sympy's Mul._expandsums: ((terms, degree), work)
        if len(items) == 1:
            return items[0], 0
        (ta, da), wa = halves(items[: len(items) // 2])
        (tb, db), wb = halves(items[len(items) // 2:])
        return (min(ta * tb, cap(da + db), big), da + db), min(wa + wb + ta * tb, big)

    def walk(e):  # (terms, work, degree bound)
        if not (e.free_symbols & variables):
            return 1, 0, 0
        if isinstance(e, sympy.Symbol):
            return 1, 0, 1
        if isinstance(e, sympy.Add):
            parts = [walk(a) for a in e.args]
            terms, work, deg = (sum(p[0] for p in parts), sum(p[1] for p in parts),
                                max(p[2] for p in parts))
        elif isinstance(e, sympy.Mul):
            parts = [walk(a) for a in e.args]
            work, deg = sum(p[1] for p in parts), sum(p[2] for p in parts)
            sums = [(p[0], p[2]) for p in parts if p[0] > 1]
            (terms, _), w = halves(sums) if sums else ((1, deg), 0)
            work += w
        elif isinstance(e, sympy.Pow) and e.exp.is_Integer and e.exp >= 0:
            t, work, d = walk(e.base)
            k = int(e.exp)
            deg = d * k
            terms = comb(t + k - 1, k) if t > 1 else 1
            work += terms if t > 1 else 0
        else:  # not a polynomial: refused before
            return 1, 0, 0
        return min(terms, cap(deg), big), min(work, big), deg

    return walk(expr)[1]


def _parse_equation(k: int, eq, variables: tuple):
    """``(expr, terms)`` of one equation: ``terms`` is a list of (exponent tuple, float)."""
    text = eq
    if isinstance(eq, str):
        eq = parse_polynomial(k, eq, variables, MAX_DEGREE)
    elif isinstance(eq, (int, np.integer)) and not isinstance(eq, (bool, np.bool_)):
        eq = sympy.Integer(int(eq))
    elif isinstance(eq, (float, np.floating)):
        eq = sympy.Float(float(eq))
    if isinstance(eq, sympy.Equality):
        eq = eq.lhs - eq.rhs
    if not isinstance(eq, sympy.Expr):
        raise ModelError(f"equation {k} ({text!r}) must be a polynomial given as a string, "
                         f"a sympy expression or sympy.Eq; got {type(eq).__name__}")
    varset = frozenset(variables)
    unknown = sorted(str(s) for s in eq.free_symbols - varset)
    if unknown:
        same = sorted(set(unknown) & {str(v) for v in variables})
        hint = (f" (a Symbol named {same} with other assumptions than the declared one, e.g. "
                "real=True: pass the Symbols of the equations as `variables`)" if same else "")
        raise ModelError(f"equation {k} ({text!r}) uses symbol(s) {unknown} that are not in "
                         f"`variables` {[str(v) for v in variables]}{hint}")
    try:
        polynomial = eq.is_polynomial(*variables)
    except Exception as exc:  # sympy's assumption system on exotic input
        raise ModelError(f"equation {k} ({text!r}) could not be read as a polynomial: "
                         f"{type(exc).__name__}: {exc}") from None
    if not polynomial:
        raise ModelError(f"equation {k} ({text!r}) is not a polynomial in "
                         f"{[str(v) for v in variables]}")
    degree = _degree_bound(eq, varset)
    if degree > MAX_DEGREE:
        raise ModelError(f"equation {k} ({text!r}) has degree up to {degree}; at most "
                         f"MAX_DEGREE = {MAX_DEGREE} is accepted")
    if _expansion_work(eq, varset, MAX_EXPANSION) > MAX_EXPANSION:
        raise ModelError(f"equation {k} ({text!r}) would generate more than "
                         f"MAX_EXPANSION = {MAX_EXPANSION} terms when expanded (bounded "
                         "before expanding); expand it in parts or give its terms")
    try:
        poly = sympy.Poly(sympy.expand(eq), *variables)
        raw_terms = poly.terms()
    except Exception as exc:  # PolynomialError, CoercionFailed, NaN comparisons, ...
        raise ModelError(f"equation {k} ({text!r}) could not be read as a polynomial: "
                         f"{type(exc).__name__}: {exc}") from None
    terms = []
    for exps, coef in raw_terms:
        try:
            if coef.is_Rational:  # rounded once (N rounds a big integer to 15 digits first)
                try:
                    c = complex(float(Fraction(int(coef.p), int(coef.q))))
                except OverflowError:
                    c = complex(math.inf)
            else:
                c = complex(sympy.N(coef, 30))
        except (TypeError, ValueError, OverflowError):
            raise ModelError(f"equation {k} ({text!r}) has a coefficient {coef} that is not "
                             "a finite real number") from None
        if not (np.isfinite(c.real) and np.isfinite(c.imag)):
            raise ModelError(f"equation {k} ({text!r}) has a non-finite coefficient {coef}")
        if c.imag != 0.0:
            raise ModelError(f"equation {k} ({text!r}) has a complex coefficient {coef} "
                             "(only real coefficients are supported)")
        if c.real == 0.0 and coef.is_zero:  # the zero polynomial's only term
            continue
        if c.real == 0.0:  # a non-zero exact coefficient whose float underflowed
            raise ModelError(f"equation {k} ({text!r}) has a coefficient {coef} that is "
                             "outside the floating-point range (it rounds to 0; rescale "
                             "the equation)")
        terms.append((tuple(int(e) for e in exps), float(c.real)))
    if not terms:
        raise ModelError(f"equation {k} ({text!r}) is identically zero")
    return eq, terms


def _as_equation_list(equations) -> list:
    if isinstance(equations, (str, sympy.Basic, int, float, np.integer, np.floating)):
        return [equations]
    out = _as_list(equations, "equations", "a polynomial or a sequence of them")
    if not out:
        raise ModelError("`equations` is empty: the system needs at least one equation")
    return out


def _monomial_expr(e, variables):
    return sympy.Mul(*[v ** int(p) for v, p in zip(variables, e)])


def _number(c: float):
    return sympy.Integer(int(c)) if float(c).is_integer() else sympy.Float(c)


# ---------------------------------------------------------------------- the system
@dataclass(frozen=True, eq=False)
class PolynomialSystem:
    r"""The system ``f_i(x) = sum_{t in T_i} c_t x^{e_t} = 0``, ``i = 0 .. m-1``.

    Build it with :meth:`from_equations` (strings or sympy), :meth:`from_terms` or
    :meth:`from_coefficients`; the constructor checks that the arrays are consistent.

    Attributes
    ----------
    variables : tuple of sympy.Symbol
        ``x_1 .. x_n``.
    equations : tuple of sympy.Expr
        ``f_i`` (each means ``f_i = 0``).
    exponents : ndarray of int, shape (T, n)
        ``e_t`` for all terms, equation by equation (read-only).
    coefficients : ndarray, shape (T,)
        ``c_t``, finite and non-zero (read-only).
    offsets : ndarray of int, shape (m + 1,)
        Equation ``i`` owns the terms ``offsets[i] <= t < offsets[i + 1]``.
    """

    variables: tuple
    equations: tuple
    exponents: np.ndarray
    coefficients: np.ndarray
    offsets: np.ndarray

    def __post_init__(self):
        E = np.array(self.exponents, dtype=np.int64).reshape(-1, len(self.variables))
        c = np.array(self.coefficients, dtype=float).reshape(-1)
        off = np.array(self.offsets, dtype=np.int64).reshape(-1)
        m = len(self.equations)
        if (off.shape != (m + 1,) or off[0] != 0 or off[-1] != E.shape[0]
                or c.shape[0] != E.shape[0] or np.any(np.diff(off) < 1)):
            raise ModelError(f"inconsistent PolynomialSystem: {E.shape[0]} exponent rows, "
                             f"{c.shape[0]} coefficients, offsets {off.tolist()} for {m} "
                             "equations (each needs at least one term)")
        if np.any(E < 0) or not np.all(np.isfinite(c)) or np.any(c == 0.0):
            raise ModelError("a PolynomialSystem needs non-negative exponents and finite, "
                             "non-zero coefficients")
        for name, arr in (("exponents", E), ("coefficients", c), ("offsets", off)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "variables", tuple(self.variables))
        object.__setattr__(self, "equations", tuple(self.equations))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_equations(cls, equations, variables) -> "PolynomialSystem":
        """Parse and validate a system given as text or sympy.

        Parameters
        ----------
        equations : str, sympy expression or equation, number, or a sequence of them
            ``"x**3 - 5*x"``, ``"x^2 + y^2 = 4"``, ``sympy.Eq(...)``; each means
            ``f_i = 0``.  Integer, rational or real coefficients (see the module docstring
            for the grammar of strings).
        variables : str, sympy Symbol or sequence of them
            ``"x y"``, ``"x, y"``, ``["x", "y"]`` or Symbols; distinct.

        Raises
        ------
        ModelError
            Empty system or variables, unknown symbols, a non-polynomial, complex,
            non-finite or identically zero equation, a degree above :data:`MAX_DEGREE`,
            an expansion above :data:`MAX_EXPANSION` terms; the message names the equation.
        """
        variables = parse_variables(variables)
        parsed = [_parse_equation(k, eq, variables)
                  for k, eq in enumerate(_as_equation_list(equations))]
        exprs = tuple(expr for expr, _ in parsed)
        return cls._from_checked_terms(variables, [t for _, t in parsed], exprs)

    @classmethod
    def from_terms(cls, terms, variables) -> "PolynomialSystem":
        """A system from its terms: ``terms[i]`` is a sequence of ``(exponents, coefficient)``.

        Repeated exponents in one equation are summed (exactly, rounded once);
        zero coefficients are dropped.

        Raises
        ------
        ModelError
            Exponents not ``n`` non-negative integers, non-finite or non-real coefficients,
            an equation without non-zero terms, no equations.
        """
        variables = parse_variables(variables)
        n = len(variables)
        what = "a sequence (one entry per equation) of (exponents, coefficient) pairs"
        terms = [_as_list(t, f"terms[{i}]", what)
                 for i, t in enumerate(_as_list(terms, "terms", what))]
        if not terms:
            raise ModelError("`terms` is empty: the system needs at least one equation")
        checked = []
        for i, eq_terms in enumerate(terms):
            merged: dict = {}
            for t, pair in enumerate(eq_terms):
                try:
                    e, c = pair
                    e = tuple(e)
                except (TypeError, ValueError):
                    raise ModelError(f"term {t} of equation {i} must be a pair (exponents, "
                                     f"coefficient); got {pair!r}") from None
                if len(e) != n or not all(isinstance(v, (int, np.integer))
                                          and not isinstance(v, bool) and v >= 0 for v in e):
                    raise ModelError(f"term {t} of equation {i}: exponents must be {n} "
                                     f"non-negative integers; got {e!r}")
                if sum(int(v) for v in e) > MAX_DEGREE:
                    raise ModelError(f"term {t} of equation {i} has degree {sum(e)}; at most "
                                     f"MAX_DEGREE = {MAX_DEGREE} is accepted")
                c = real_array(c, f"coefficient of term {t} of equation {i}")
                if c.shape != () or not np.isfinite(c):
                    raise ModelError(f"term {t} of equation {i}: the coefficient must be "
                                     f"one finite real number; got {pair[1]!r}")
                key = tuple(int(v) for v in e)
                merged.setdefault(key, []).append(float(c))
            kept = []
            for e, cs in merged.items():
                try:  # the exact sum rounded once: 1e16 + 1 - 1e16 is 1 (0 left to right),
                    # 1e308 + 1e308 - 1e308 is 1e308 (inf left to right; math.fsum refuses it)
                    c = cs[0] if len(cs) == 1 else float(sum(map(Fraction, cs)))
                except OverflowError:
                    raise ModelError(f"equation {i}: the coefficients of the exponents {e} "
                                     "overflow the floating-point range when summed") from None
                if c != 0.0:
                    kept.append((e, c))
            if not kept:
                raise ModelError(f"equation {i} has no non-zero term")
            checked.append(kept)
        exprs = tuple(sympy.Add(*[_number(c) * _monomial_expr(e, variables) for e, c in ts])
                      for ts in checked)
        return cls._from_checked_terms(variables, checked, exprs)

    @classmethod
    def from_coefficients(cls, coefficients, variable="x") -> "PolynomialSystem":
        """One univariate polynomial from its coefficients, highest degree first
        (the convention of :func:`numpy.polyval`); leading zeros are dropped."""
        c = real_array(coefficients, "coefficients")
        if c.ndim != 1 or c.size == 0 or not np.all(np.isfinite(c)):
            raise ModelError(f"`coefficients` must be a non-empty 1-D array of finite numbers; "
                             f"got {coefficients!r}")
        d = c.size - 1
        return cls.from_terms([[((d - i,), float(v)) for i, v in enumerate(c) if v != 0.0]],
                              [variable])

    @classmethod
    def _from_checked_terms(cls, variables, terms, exprs) -> "PolynomialSystem":
        E = np.array([e for ts in terms for e, _ in ts], dtype=np.int64).reshape(-1, len(variables))
        c = np.array([c for ts in terms for _, c in ts], dtype=float)
        offsets = np.concatenate([[0], np.cumsum([len(ts) for ts in terms])])
        return cls(variables=tuple(variables), equations=tuple(exprs), exponents=E,
                   coefficients=c, offsets=offsets)

    # ------------------------------------------------------------------ sizes and structure
    @property
    def n_variables(self) -> int:
        return len(self.variables)

    @property
    def n_equations(self) -> int:
        return len(self.equations)

    @property
    def square(self) -> bool:
        """As many equations as unknowns."""
        return self.n_equations == self.n_variables

    @cached_property
    def degrees(self) -> np.ndarray:
        """Total degree of every equation, shape ``(m,)``."""
        d = self.exponents.sum(axis=1)
        return np.array([int(d[s:e].max()) for s, e in self._slices])

    @cached_property
    def terms(self) -> tuple:
        """Per equation, the tuple of ``(exponent tuple, coefficient)`` pairs."""
        return tuple(tuple((tuple(int(v) for v in self.exponents[t]), float(self.coefficients[t]))
                           for t in range(s, e)) for s, e in self._slices)

    @property
    def monomials(self) -> frozenset:
        """Every exponent tuple that occurs in the system."""
        return frozenset(tuple(int(v) for v in row) for row in self.exponents)

    def bezout_number(self) -> int:
        """Product of the ``n`` largest equation degrees (Bezout's bound on the number of
        isolated complex roots of a square system; degree-0 equations count 1)."""
        degs = sorted(self.degrees.tolist(), reverse=True)
        out = 1
        for d in degs[: self.n_variables]:
            out *= max(int(d), 1)
        return out

    def univariate_coefficients(self) -> np.ndarray:
        """Dense coefficients, highest degree first, of a single equation in one unknown."""
        if self.n_variables != 1 or self.n_equations != 1:
            raise ModelError(f"univariate coefficients need one equation in one unknown; "
                             f"this system has {self.n_equations} in {self.n_variables}")
        d = int(self.degrees[0])
        out = np.zeros(d + 1)
        for e, c in zip(self.exponents[:, 0], self.coefficients):
            out[d - int(e)] += c
        return out

    # ------------------------------------------------------------------ evaluation
    def _points(self, x) -> np.ndarray:
        X = real_array(x, "x")
        if X.shape[-1:] != (self.n_variables,):
            raise ModelError(f"`x` must have {self.n_variables} entries per point (the "
                             f"variables {[str(v) for v in self.variables]}); got shape {X.shape}")
        return X

    def evaluate(self, x) -> np.ndarray:
        r"""``f_i(x) = sum_{t in T_i} c_t prod_j x_j^{e_{tj}}``.

        Parameters
        ----------
        x : array_like, shape (..., n)
            One point or a batch; non-finite entries give non-finite values.

        Returns
        -------
        ndarray, shape (..., m)
        """
        return self._values(self._points(x))

    def term_scale(self, x) -> np.ndarray:
        r"""``sum_{t in T_i} |c_t x^{e_t}|``: the size of the terms that cancel at a root,
        i.e. the scale of the rounding error of the computed ``f_i(x)``; shape (..., m)."""
        return self._scales(self._points(x))

    def evaluation_error_bound(self, x) -> np.ndarray:
        r"""``delta_i = (deg f_i + |T_i|) eps sum_{t in T_i} |c_t x^{e_t}|``, a bound of the
        rounding error of :meth:`evaluate` (``deg`` products and ``|T_i|`` additions per
        term, each with relative error ``eps``, to first order and without underflow);
        shape (..., m)."""
        return self._error_bounds(self._points(x))

    def jacobian(self, x, *, absolute: bool = False) -> np.ndarray:
        r"""``J_ij = df_i/dx_j = sum_{t in T_i} c_t e_{tj} x^{e_t - u_j}`` (``u_j`` the unit
        exponent of ``x_j``), shape (..., m, n).

        With ``absolute=True`` every term enters with its absolute value,
        ``sum_t |c_t e_{tj} x^{e_t - u_j}|`` (the scale of the singularity test of
        :func:`~pmuse_opt.lifting.real_roots`).
        """
        return self._jacobians(self._points(x), absolute=check_flag(absolute, "absolute"))

    def taylor_coefficients(self, x) -> dict:
        r"""The Taylor expansion ``f(x + u) = f(x) + sum_{1 <= |a| <= d} g_a u^a`` at one point.

        ``g_a = D^a f(x) / a!``, computed exactly term by term:
        ``c_t x^{e_t}`` contributes ``c_t prod_j binom(e_{tj}, a_j) x_j^{e_{tj} - a_j}``
        to ``g_a`` for every ``a <= e_t``.

        Parameters
        ----------
        x : array_like, shape (n,)
            One finite point.

        Returns
        -------
        dict
            Multi-index tuple ``a`` (``|a| >= 1``) -> ndarray of shape (m,).
        """
        x = self._point(x)
        return self._taylor(x)

    def hessian(self, x) -> np.ndarray:
        r"""``H_ijk = d^2 f_i / dx_j dx_k`` at one point, shape (m, n, n), from
        :meth:`taylor_coefficients` (``H_ijk = g_{u_j + u_k}`` for ``j != k``,
        ``2 g_{2 u_j}`` on the diagonal)."""
        g = self.taylor_coefficients(x)
        n = self.n_variables
        H = np.zeros((self.n_equations, n, n))
        for j in range(n):
            for k in range(n):
                a = tuple(int(i == j) + int(i == k) for i in range(n))
                if a in g:
                    H[:, j, k] = g[a] * (2.0 if j == k else 1.0)
        return H

    def _point(self, x) -> np.ndarray:
        x = self._points(x)
        if x.ndim != 1:
            raise ModelError(f"`x` must be one point of shape ({self.n_variables},); got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ModelError(f"`x` must be finite; got {x.tolist()}")
        return x

    def __repr__(self) -> str:
        eqs = "; ".join(f"{e} = 0" for e in self.equations)
        return (f"PolynomialSystem({self.n_equations} equation(s) in "
                f"{', '.join(str(v) for v in self.variables)}: {eqs})")

    # ------------------------------------------------------------------ kernels (no checks)
    @cached_property
    def _slices(self) -> tuple:
        return tuple(zip(self.offsets[:-1].tolist(), self.offsets[1:].tolist()))

    @cached_property
    def _float_exponents(self) -> np.ndarray:
        return self.exponents.astype(float)

    @cached_property
    def _derivative_tables(self) -> tuple:
        """Per variable ``j``: (exponents ``e_t - u_j``, coefficients ``c_t e_tj``, slices
        per equation) of the terms with ``e_tj > 0``."""
        E, c = self._float_exponents, self.coefficients
        out = []
        for j in range(self.n_variables):
            parts = []
            for i, (s, e) in enumerate(self._slices):
                mask = E[s:e, j] > 0
                if mask.any():
                    Ed = E[s:e][mask].copy()
                    Ed[:, j] -= 1.0
                    parts.append((i, Ed, c[s:e][mask] * E[s:e][mask, j]))
            out.append(parts)
        return tuple(out)

    def _monomial_values(self, X: np.ndarray, E: np.ndarray) -> np.ndarray:
        return np.prod(X[..., None, :] ** E, axis=-1)

    def _values(self, X: np.ndarray) -> np.ndarray:
        M = self._monomial_values(X, self._float_exponents)
        c = self.coefficients
        return np.stack([M[..., s:e] @ c[s:e] for s, e in self._slices], axis=-1)

    def _scales(self, X: np.ndarray) -> np.ndarray:
        M = np.abs(self._monomial_values(X, self._float_exponents))
        c = np.abs(self.coefficients)
        return np.stack([M[..., s:e] @ c[s:e] for s, e in self._slices], axis=-1)

    def _error_bounds(self, X: np.ndarray) -> np.ndarray:
        counts = np.diff(self.offsets)
        return (self.degrees + counts) * np.finfo(float).eps * self._scales(X)

    def _jacobians(self, X: np.ndarray, absolute: bool = False) -> np.ndarray:
        J = np.zeros(X.shape[:-1] + (self.n_equations, self.n_variables))
        for j, parts in enumerate(self._derivative_tables):
            for i, Ed, coef in parts:
                M = self._monomial_values(X, Ed)
                J[..., i, j] = (np.abs(M) @ np.abs(coef)) if absolute else M @ coef
        return J

    def _taylor(self, x: np.ndarray) -> dict:
        taylor: dict = {}
        for i, ts in enumerate(self.terms):
            for e, c in ts:
                for a in itertools.product(*(range(v + 1) for v in e)):
                    if sum(a) == 0:
                        continue
                    w = c * float(np.prod([comb(ej, aj) * xj ** (ej - aj)
                                           for ej, aj, xj in zip(e, a, x)]))
                    taylor.setdefault(a, np.zeros(self.n_equations))[i] += w
        return taylor
