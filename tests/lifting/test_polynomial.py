"""The original polynomial system (pmuse_opt.lifting.PolynomialSystem).

References
----------
* sympy: ``lambdify`` of the expressions, of their Jacobian (``Matrix.jacobian``) and of
  their Hessians (``sympy.hessian``); the exact expansion of ``f(x + u)`` in ``u`` at the
  rational value of the float point for the Taylor coefficients; exact rational evaluation
  for the term scales and the rounding-error bound.
* numpy: ``numpy.polyval`` for univariate coefficients, ``numpy.poly`` for polynomials
  built from known roots.
"""

import numpy as np
import pytest
import sympy
from hypothesis import given, settings

from pmuse_opt.errors import ModelError
from pmuse_opt.lifting import MAX_DEGREE, PolynomialSystem
from pmuse_opt.lifting.parser import parse_polynomial

from .references import polynomial_systems

X, Y, Z = sympy.symbols("x y z")


@settings(max_examples=25)
@given(polynomial_systems())
def test_values_and_derivatives_equal_sympy(system):
    eqs, names, x = system
    syms = sympy.symbols(names)
    ps = PolynomialSystem.from_equations(eqs, syms)
    assert ps.n_equations == len(eqs) and ps.n_variables == len(syms)
    scale = 1.0 + float(ps.term_scale(x).max())
    f = sympy.lambdify(syms, eqs, "numpy")
    np.testing.assert_allclose(ps.evaluate(x), np.array(f(*x), dtype=float), rtol=1e-12,
                               atol=1e-12 * scale)
    J = sympy.lambdify(syms, sympy.Matrix(eqs).jacobian(syms), "numpy")
    np.testing.assert_allclose(ps.jacobian(x), np.array(J(*x), dtype=float), rtol=1e-12,
                               atol=1e-11 * scale)
    H = np.array([np.array(sympy.lambdify(syms, sympy.hessian(e, syms), "numpy")(*x), dtype=float)
                  for e in eqs])
    np.testing.assert_allclose(ps.hessian(x), H, rtol=1e-12, atol=1e-10 * scale)
    # Taylor coefficients: the coefficients of f(x + u) in u, expanded exactly by sympy
    taylor = ps.taylor_coefficients(x)
    u = sympy.symbols(f"u0:{len(syms)}")
    shift = {s: sympy.Rational(float(v)) + ui for s, v, ui in zip(syms, x, u)}
    ref: dict = {}
    for i, e in enumerate(eqs):
        for a, g in sympy.Poly(sympy.expand(e.subs(shift, simultaneous=True)), *u).terms():
            if sum(a):
                ref.setdefault(a, np.zeros(len(eqs)))[i] = float(g)
    assert set(ref) <= set(taylor)
    for a, g in taylor.items():
        np.testing.assert_allclose(g, ref.get(a, 0.0), rtol=1e-12, atol=1e-12 * scale)


@settings(max_examples=30)
@given(polynomial_systems())
def test_term_scale_and_error_bound_against_exact_arithmetic(system):
    eqs, names, x = system
    syms = sympy.symbols(names)
    ps = PolynomialSystem.from_equations(eqs, syms)
    exact_point = {s: sympy.Rational(float(v)) for s, v in zip(syms, x)}
    got = ps.evaluate(x)
    bound = ps.evaluation_error_bound(x)
    for i, e in enumerate(eqs):
        values = [sympy.Rational(int(c)) * sympy.Mul(*[exact_point[s] ** k
                                                       for s, k in zip(syms, m)])
                  for m, c in sympy.Poly(e, *syms).terms()]
        exact, abs_sum = sum(values), sum(abs(v) for v in values)
        np.testing.assert_allclose(ps.term_scale(x)[i], float(abs_sum), rtol=1e-13)
        # the computed value is within the documented rounding bound of the exact value
        assert abs(sympy.Rational(float(got[i])) - exact) <= sympy.Rational(float(bound[i]))


def test_batches_keep_their_shape():
    ps = PolynomialSystem.from_equations(["x**2 + y - 3", "x*y - 2"], "x y")
    pts = np.array([[[1.0, 2.0], [2.0, 1.0], [0.0, 0.0]]])  # shape (1, 3, 2)
    np.testing.assert_array_equal(ps.evaluate(pts), [[[0, 0], [2, 0], [-3, -2]]])
    J = ps.jacobian(pts)
    assert J.shape == (1, 3, 2, 2)
    np.testing.assert_array_equal(J[0, 0], [[2, 1], [2, 1]])  # (2x, 1; y, x) at (1, 2)


def test_from_coefficients_matches_polyval():
    rng = np.random.default_rng(3)
    for deg in range(0, 9):
        c = rng.normal(size=deg + 1)
        ps = PolynomialSystem.from_coefficients(c)
        x = rng.uniform(-2, 2, 7)
        np.testing.assert_allclose(ps.evaluate(x[:, None])[:, 0], np.polyval(c, x), rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(ps.jacobian(x[:, None])[:, 0, 0],
                                   np.polyval(np.polyder(c), x) if deg else 0.0,
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(ps.univariate_coefficients(), c)


def test_known_roots_structure():
    roots = [1.0, -2.0, 0.5]
    ps = PolynomialSystem.from_equations(sympy.expand(sympy.Mul(*[X - sympy.Rational(r)
                                                                  for r in roots])), X)
    np.testing.assert_allclose(ps.univariate_coefficients(), np.poly(roots), atol=1e-15)
    np.testing.assert_allclose(ps.evaluate(np.array(roots)[:, None])[:, 0], 0.0, atol=1e-15)
    three = PolynomialSystem.from_equations(["x*y*z - 6", "x**2 + y - 1", "z**4 - x"], "x y z")
    assert three.degrees.tolist() == [3, 2, 4]
    assert three.bezout_number() == 24  # 3 * 2 * 4
    assert three.monomials == {(1, 1, 1), (0, 0, 0), (2, 0, 0), (0, 1, 0), (0, 0, 4), (1, 0, 0)}


def test_from_terms_merges_and_drops():
    ps = PolynomialSystem.from_terms([[((2,), 1.0), ((2,), 2.0), ((0,), -3.0), ((1,), 0.0)]], "x")
    assert ps.terms == ((((2,), 3.0), ((0,), -3.0)),)
    np.testing.assert_allclose(ps.evaluate([[1.0], [2.0]])[:, 0], [0.0, 9.0])
    assert sympy.simplify(ps.equations[0] - (3 * X**2 - 3)) == 0


@pytest.mark.parametrize("coefs", [
    [1e16, 1.0, -1e16],         # summed left to right: 1e16 + 1 rounds to 1e16, the 1 is lost
    [0.1, 0.2, -0.3],           # left to right 5.55e-17, twice the sum of the three floats
    [1e-3] * 10 + [-1e-2],
])
def test_from_terms_sums_repeated_exponents_exactly_rounded(coefs):
    """The coefficient of repeated exponents is the sum of the given floats, correctly
    rounded (reference: exact rational arithmetic with fractions.Fraction), and the system
    is the same as its text: 1e16*x**2 + x**2 - 1e16*x**2 + x - 1 has the roots
    (-1 +- sqrt 5) / 2, not +-1."""
    from fractions import Fraction
    exact = float(sum(Fraction(c) for c in coefs))
    ps = PolynomialSystem.from_terms([[((2,), c) for c in coefs] + [((1,), 1.0), ((0,), -1.0)]], "x")
    assert dict(ps.terms[0]).get((2,), 0.0) == exact
    if coefs[0] == 1e16:
        roots = np.sort(np.roots(ps.univariate_coefficients()))
        np.testing.assert_allclose(roots, [(-1 - 5 ** 0.5) / 2, (-1 + 5 ** 0.5) / 2], rtol=1e-14)
        text = PolynomialSystem.from_equations("1e16*x**2 + x**2 - 1e16*x**2 + x - 1",
                                                "x")
        assert text.terms == ps.terms


def test_from_terms_names_the_equation_whose_sum_overflows():
    with pytest.raises(ModelError, match="equation 1: the coefficients of the exponents "
                                         r"\(1,\) overflow"):
        PolynomialSystem.from_terms([[((1,), 1.0)], [((1,), 1e308), ((1,), 1e308)]], "x")


def test_a_symbol_with_other_assumptions_is_named_as_such():
    """sympy.Symbol('x', real=True) is not sympy.Symbol('x'): the message says so instead
    of "symbol(s) ['x'] not in `variables` ['x']"; the same Symbols as variables work."""
    xr = sympy.Symbol("x", real=True)
    with pytest.raises(ModelError, match="other assumptions"):
        PolynomialSystem.from_equations(xr**2 - 2, "x")
    ps = PolynomialSystem.from_equations(xr**2 - 2, [xr])
    np.testing.assert_allclose(ps.evaluate([2 ** 0.5]), [0.0], atol=1e-15)


def test_arrays_are_read_only():
    ps = PolynomialSystem.from_equations("x**3 - 5*x", "x")
    with pytest.raises(ValueError):
        ps.coefficients[0] = 2.0
    with pytest.raises(ModelError, match="inconsistent"):
        PolynomialSystem(variables=(X,), equations=(X,), exponents=[[1]], coefficients=[1.0],
                         offsets=[0, 2])


def test_strings_and_sympy_give_the_same_system():
    a = PolynomialSystem.from_equations(["x^2 + y^2 = 4", "y = x**2 - 1"], "x, y")
    b = PolynomialSystem.from_equations([X**2 + Y**2 - 4, sympy.Eq(Y, X**2 - 1)], [X, Y])
    c = PolynomialSystem.from_equations(["x**2 + y**2 == 4", "y - (x**2 - 1)"], ["x", "y"])
    assert a.terms == b.terms == c.terms
    np.testing.assert_array_equal(a.exponents, b.exponents)


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize("eq, fragment", [
    ("sin(x)", "not a polynomial"),
    ("exp(1)*x", "not a polynomial"),
    ("factorial(9**9)", "not a polynomial"),
    ("1/x + 1", "not a polynomial"),
    ("x**0.5", "not a polynomial"),
    ("x**y", "not in `variables`"),
    ("x**2 - a", "not in `variables`"),
    ("I*x + 1", "complex"),
    ("x + oo", "non-finite"),
    ("nan*x", "non-finite"),
    ("zoo*x", "coefficient"),
    ("1e400*x", "non-finite"),
    ("x - 9**9**9", "floating-point range"),
    ("x**1000 - 1", "MAX_DEGREE"),
    (f"(x + 1)**{MAX_DEGREE // 2 + 1} * (x - 1)**{MAX_DEGREE // 2 + 1}", "MAX_DEGREE"),
    ("x - x", "identically zero"),
    ("x +* 2", "could not be parsed"),
    ("x = 1 = 2", "could not be parsed"),
    ("x < 1", "polynomial"),
    ("Integral(x, x)", "not a polynomial"),
])
def test_bad_equations_name_the_equation(eq, fragment):
    with pytest.raises(ModelError, match=fragment) as info:
        PolynomialSystem.from_equations(["x - 1", eq], "x")
    assert "equation 1" in str(info.value)


@pytest.mark.parametrize("equations, variables, fragment", [
    ([], "x", "empty"),
    (None, "x", "`equations`"),
    (b"x", "x", "`equations`"),
    ({"x": 1}, "x", "`equations`"),
    ([object()], "x", "equation 0"),
    ([True], "x", "equation 0"),
    ("x", ["x", "x"], "distinct"),
    ("1", [], "at least one variable"),
    ("x", None, "`variables`"),
    ("x", [1], "entry 0"),
    ("x", ["x y"], "not a valid name"),
    ("x", ["2x"], "not a valid name"),
    ("x", 3, "`variables`"),
])
def test_bad_systems(equations, variables, fragment):
    with pytest.raises(ModelError, match=fragment):
        PolynomialSystem.from_equations(equations, variables)


@pytest.mark.parametrize("terms, fragment", [
    ([], "empty"),
    ("x", "`terms`"),
    ([[((1,), float("nan"))]], "finite"),
    ([[((1,), 1j)]], "real"),
    ([[((1,), "a")]], "real"),
    ([[((-1,), 1.0)]], "non-negative integers"),
    ([[((1.5,), 1.0)]], "non-negative integers"),
    ([[((1, 2), 1.0)]], "non-negative integers"),
    ([[((1,), 1.0, 2.0)]], "pair"),
    ([[((1,), 0.0)]], "no non-zero term"),
    ([[((MAX_DEGREE + 1,), 1.0)]], "MAX_DEGREE"),
])
def test_bad_terms(terms, fragment):
    with pytest.raises(ModelError, match=fragment):
        PolynomialSystem.from_terms(terms, "x")


@pytest.mark.parametrize("x, fragment", [
    ([1.0], "2 entries"),
    ([[1.0, 2.0, 3.0]], "2 entries"),
    (["a", "b"], "real numbers"),
    ([1 + 1j, 2.0], "complex"),
    ([[1.0, 2.0], [1.0]], "real numbers"),
])
def test_bad_points(x, fragment):
    ps = PolynomialSystem.from_equations(["x*y - 1", "x - y"], "x y")
    for method in (ps.evaluate, ps.jacobian, ps.term_scale, ps.taylor_coefficients):
        with pytest.raises(ModelError, match=fragment):
            method(x)


def test_single_point_methods_need_one_finite_point():
    ps = PolynomialSystem.from_equations(["x*y - 1", "x - y"], "x y")
    with pytest.raises(ModelError, match="finite"):
        ps.taylor_coefficients([np.nan, 1.0])
    with pytest.raises(ModelError, match="one point"):
        ps.hessian([[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(ModelError, match="True or False"):
        ps.jacobian([1.0, 2.0], absolute="yes")
    with pytest.raises(ModelError, match="one equation in one unknown"):
        ps.univariate_coefficients()
    with pytest.raises(ModelError, match="finite numbers"):
        PolynomialSystem.from_coefficients([1.0, np.inf])


@pytest.mark.parametrize("text", ["x**2 + 1e-400", "x**2 + 1e-200*1e-200", "x*1e-400"])
def test_a_coefficient_that_underflows_is_refused_not_dropped(text):
    """x^2 + 1e-400 has no real root (1e-400 > 0); dropping the constant because its float
    is 0 would give the double root 0.  Like 1e309, it is outside the floating-point range."""
    with pytest.raises(ModelError, match="outside the floating-point range"):
        PolynomialSystem.from_equations(text, "x")
    assert PolynomialSystem.from_equations("x**2 + 1e-320", "x").terms[0][-1] == ((0,), 1e-320)


def test_from_terms_sums_a_finite_total_through_an_intermediate_overflow():
    """1e308 + 1e308 - 1e308 is 1e308 (reference: exact rational arithmetic with
    fractions.Fraction), although the partial sums overflow (left to right and inside
    math.fsum, which raises "intermediate overflow"): 1e308 x**2 - 1e308 = 0 is a system
    with the roots +-1, not an overflow."""
    from fractions import Fraction
    coefs = [1e308, 1e308, -1e308]
    exact = float(sum(Fraction(c) for c in coefs))
    ps = PolynomialSystem.from_terms([[((2,), c) for c in coefs] + [((0,), -1e308)]], "x")
    assert dict(ps.terms[0])[(2,)] == exact == 1e308
    np.testing.assert_allclose(np.sort(np.roots(ps.univariate_coefficients())), [-1.0, 1.0],
                               rtol=1e-14)


# ---------------------------------------------------------------------- expansion size
@pytest.mark.parametrize("eq, names", [
    ("((x+y+1)**10+1)**10", "x y"),     # 19 characters: binom(75, 10) = 8e11 terms, 8 GB in 60 s
    ("(x+y+z+w+v+1)**30", "x y z w v"),  # 3.2e5 terms (was > 60 s and 0.5 GB)
    ("(x+y+1)**50*(x+y+2)**50", "x y"),  # 1326 * 1326 products (was 115 s)
    ("((x+1)**10+y)**10 = 1", "x y"),    # an equation (was 38 s)
])
def test_an_expansion_beyond_max_expansion_is_refused_before_sympy_expands(monkeypatch, eq,
                                                                            names):
    """Within MAX_DEGREE, each of these once hung in sympy.expand; refused, never expanded."""
    import pmuse_opt.lifting.polynomial as polynomial

    def no_expand(*args, **kwargs):
        raise AssertionError("sympy.expand was called")

    monkeypatch.setattr(polynomial.sympy, "expand", no_expand)
    with pytest.raises(ModelError, match=r"equation 0 .*MAX_EXPANSION = 20000") as info:
        PolynomialSystem.from_equations([eq], names)
    assert repr(eq) in str(info.value)
    with pytest.raises(ModelError, match="MAX_EXPANSION"):  # the same for sympy input
        PolynomialSystem.from_equations(
            [parse_polynomial(0, eq, sympy.symbols(names), MAX_DEGREE)], names)


def test_expansions_within_the_bound_keep_their_exact_coefficients():
    """Multinomial and binomial coefficients (math.comb, exact integers) of accepted powers
    and products near the bound; exact coefficients rounded once (sympy.N rounded the
    integers of prod (x - k) to 15 digits first: 4 of 101 were 1 ulp off)."""
    from math import comb

    ps = PolynomialSystem.from_equations(["(x+y+1)**30", "(x+1)**20*(y-1)**20"], "x y")
    t0, t1 = ps.terms
    assert dict(t0) == {(i, j): float(comb(30, i) * comb(30 - i, j))
                        for i in range(31) for j in range(31 - i)}
    assert dict(t1) == {(i, j): float(comb(20, i) * comb(20, j) * (-1) ** (20 - j))
                        for i in range(21) for j in range(21)}
    roots = "*".join(f"(x - {k})" for k in range(1, 101))  # 100 linear factors
    c = PolynomialSystem.from_equations(roots, "x").univariate_coefficients()
    ref = sympy.Poly.from_list([1], X)
    for k in range(1, 101):
        ref = ref * sympy.Poly.from_list([1, -k], X)
    np.testing.assert_array_equal(c, [float(v) for v in ref.all_coeffs()])


@pytest.mark.parametrize("text, value", [
    # a coefficient of prod_{k<=100} (x - k): sympy.N gave 7.161918985579388e+24, 1 ulp low
    ("7161918985579388799843690*x + 1", sympy.Integer(7161918985579388799843690)),
    ("391029673031959532967/408284*x - 1", sympy.Rational(391029673031959532967, 408284)),
    ("x/3 - 1", sympy.Rational(1, 3)),
    ("(2/3)**5*x - 1", sympy.Rational(32, 243)),
])
def test_an_exact_coefficient_is_rounded_once(text, value):
    from fractions import Fraction

    c = PolynomialSystem.from_equations(text, "x").coefficients[0]
    assert c == float(Fraction(int(value.p), int(value.q)))
