"""Certified real roots by multistart on the lifting (pmuse_opt.lifting.real_roots).

References
----------
* ``numpy.roots`` (companion-matrix eigenvalues) for 100 seeded random univariate
  polynomials of degree 3-8 with real roots separated by at least 1e-3.
* ``sympy.solve_poly_system`` for a circle and a parabola and for a 3-variable system.
* Chebyshev ``T_n``: roots ``cos((2k - 1) pi / (2n))``.
"""

from math import factorial

import numpy as np
import pytest
import sympy
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st

from pmuse_opt.errors import ModelError, SolverError
from pmuse_opt.lifting import (ALPHA_0, PolynomialSystem, lift, real_roots, root_box,
                               smale_alpha)

from .references import hundred_polynomials, real_roots_numpy

X = sympy.Symbol("x")


def as_expr(coef):
    d = len(coef) - 1
    return sum(float(c) * X ** (d - i) for i, c in enumerate(coef))


def test_hundred_random_polynomials_against_numpy_roots():
    """288 real roots in all, each found to 1e-8, none spurious (timings:
    ``benchmarks/lifting_roots.py``)."""
    n_roots = n_found = n_spurious = 0
    for coef in hundred_polynomials():
        ref = real_roots_numpy(coef)
        res = real_roots(as_expr(coef), X, seed=0)
        found = res.roots[:, 0]
        n_roots += ref.size
        n_found += sum(bool(found.size) and np.min(np.abs(found - r)) <= 1e-8 for r in ref)
        n_spurious += sum(not ref.size or np.min(np.abs(ref - r)) > 1e-8 for r in found)
        assert res.complete  # Sturm count met
        assert np.all(res.residuals <= 1e-10) and np.all(res.alpha < 0.1)
    assert n_roots == 288
    assert n_found == n_roots and n_spurious == 0, (n_found, n_roots, n_spurious)


def test_random_coefficients_filtered_by_separation():
    rng = np.random.default_rng(5)
    done = 0
    while done < 15:
        coef = rng.normal(size=int(rng.integers(4, 9)))
        ref = np.roots(coef)
        ref = np.sort(ref[np.abs(ref.imag) <= 1e-9].real)
        if ref.size >= 2 and np.min(np.diff(ref)) < 1e-3:
            continue
        res = real_roots(as_expr(coef), X, seed=1)
        np.testing.assert_allclose(res.roots[:, 0], ref, atol=1e-8)
        done += 1


@pytest.mark.parametrize("n", [2, 5, 8])
def test_chebyshev(n):
    res = real_roots(sympy.chebyshevt(n, X), X)
    ref = np.sort(np.cos((2 * np.arange(1, n + 1) - 1) * np.pi / (2 * n)))
    np.testing.assert_allclose(res.roots[:, 0], ref, atol=1e-12)
    assert res.expected == n


def test_circle_and_parabola_against_sympy():
    x, y = sympy.symbols("x y")
    eqs = [x**2 + y**2 - 4, y - x**2 + 1]
    ref = np.array(sorted((float(a), float(b)) for a, b in sympy.solve_poly_system(eqs, x, y)
                          if sympy.im(a) == 0 and sympy.im(b) == 0))
    res = real_roots(eqs, [x, y])
    np.testing.assert_allclose(res.roots, ref, atol=1e-10)
    assert res.roots.shape == (2, 2) and res.expected is None


def test_three_variables_against_sympy():
    x, y, z = sympy.symbols("x y z")
    # elementary symmetric polynomials of (1, 2, 3): the six permutations
    eqs = [x + y + z - 6, x * y + y * z + z * x - 11, x * y * z - 6]
    sols = sympy.solve_poly_system(eqs, x, y, z)
    ref = np.array(sorted(tuple(complex(v).real for v in s) for s in sols
                          if all(abs(complex(v).imag) < 1e-12 for v in s)))
    res = real_roots(eqs, [x, y, z], seed=3)
    assert res.lifted.n_new == 1  # x*y*z = x * (y z)
    assert ref.shape == (6, 3)
    np.testing.assert_allclose(res.roots, ref, atol=1e-9)


def test_deterministic_and_reports_starts():
    a = real_roots("x**3 - 5*x", "x", seed=4)
    b = real_roots("x**3 - 5*x", "x", seed=4)
    np.testing.assert_array_equal(a.roots, b.roots)
    np.testing.assert_allclose(a.roots[:, 0], [-np.sqrt(5), 0, np.sqrt(5)], atol=1e-14)
    assert a.n_starts == a.starts.shape[0] == a.solver_success.size
    assert a.n_failed == a.failed.size <= a.n_starts
    assert a.hits.sum() + a.n_failed == a.n_starts
    assert np.all(a.alpha < ALPHA_0)


@pytest.mark.parametrize("expr", [
    X**2, (X - 1) ** 2, (X - 1) ** 3 * (X + 2), (X**2 - 2) ** 2 * (X - 3),
    (X + sympy.Rational(1, 2)) ** 4 * (X - 2) ** 2 * (X**2 + 1), 1000 * (X - 1) ** 2 * (X + 2),
])
def test_multiple_roots_are_reported_with_their_multiplicity(expr):
    """Reference: sympy.roots (exact roots with multiplicity) of the expanded polynomial."""
    ref = {complex(r): m for r, m in sympy.roots(sympy.Poly(sympy.expand(expr), X)).items()}
    ref = sorted((z.real, m) for z, m in ref.items() if z.imag == 0.0)
    res = real_roots(sympy.expand(expr), X)
    np.testing.assert_allclose(res.roots[:, 0], [r for r, _ in ref], atol=1e-12)
    assert res.multiplicity.tolist() == [m for _, m in ref]
    assert res.singular.tolist() == [m > 1 for _, m in ref]
    assert res.certified.all() and res.complete and res.expected == len(ref)
    assert np.all(res.residuals <= 1e-10) and np.all(res.alpha < 0.1)


def test_multiple_roots_from_strings_and_numpy():
    for text, roots, mult in [("x**2", [0.0], [1 * 2]), ("(x-1)**2", [1.0], [2]),
                              ("(x-1)**3*(x+2)", [-2.0, 1.0], [1, 3])]:
        res = real_roots(text, "x")
        np.testing.assert_allclose(res.roots[:, 0], roots, atol=1e-12)
        assert res.multiplicity.tolist() == mult
        # numpy.roots sees the same roots, as a cluster of size multiplicity
        z = np.roots(res.lifted.polynomials.univariate_coefficients())
        for r, m in zip(roots, mult):
            assert np.sum(np.abs(z - r) < 1e-4) == m


def test_roots_closer_than_the_dedup_tolerance_are_distinct():
    """x^2 - 1e-20: the closed form +-1e-10, simple roots 2e-10 apart."""
    res = real_roots("x**2 - 1e-20", "x")
    np.testing.assert_allclose(res.roots[:, 0], [-1e-10, 1e-10], rtol=1e-12)
    assert res.multiplicity.tolist() == [1, 1] and res.complete


def test_a_singular_root_of_a_system_is_flagged():
    """x^2 = 0, y = 1: the root (0, 1) has a singular Jacobian; it is reported, not certified."""
    res = real_roots(["x**2", "y - 1"], "x y")
    assert res.n_roots == 1 and res.n_singular == 1
    np.testing.assert_allclose(res.roots[0], [0.0, 1.0], atol=1e-6)
    assert res.multiplicity.tolist() == [0] and not res.certified[0]
    assert res.hits.sum() + res.n_failed == res.n_starts


def test_wilkinson_30_raises_no_numpy_error():
    """prod_{k=1}^{30} (x - k), exact integers evaluated in floats (coefficients up to 30!,
    rounded): ``expected`` is the Sturm count of the exact input (30), every certified root
    must contain an exact root (an integer), and lie within 1e-3 of one of numpy.roots'
    real roots or of an integer."""
    w = sympy.expand(sympy.Mul(*[X - k for k in range(1, 31)]))
    res = real_roots(w, X, starts=8, max_rounds=2)
    coef = res.lifted.polynomials.univariate_coefficients()
    P = sympy.Poly(w, X)
    assert res.expected == P.count_roots() == 30
    for r, ok in zip(res.roots[:, 0], res.certified):
        if ok:
            lo, hi = sympy.Rational(r) - sympy.Rational(1, 10**9), sympy.Rational(r) + sympy.Rational(1, 10**9)
            assert P.count_roots(lo, hi) >= 1
            assert abs(r - round(r)) < 1e-3 or np.min(np.abs(np.roots(coef) - r)) < 1e-3


def test_methods_and_explicit_starts():
    res = real_roots("x**3 - 5*x", "x", method="paper", starts=[[1.0, 3.5], [1.0, 2.5]],
                     solve_options={"max_iter": 5000})
    np.testing.assert_allclose(res.roots[:, 0], [-np.sqrt(5), 0, np.sqrt(5)], atol=1e-12)
    res = real_roots("x**3 - 5*x", "x", method="gauss-newton", deflate=False, starts=5)
    assert res.n_starts == 5 and res.rounds == 1


def test_close_pair_among_large_coefficients_is_certified():
    """A simple pair 1e-3 apart among clustered roots (coefficients up to 3.2e4): its scaled
    s_min (2.1e-9, ``benchmarks/lifting_roots.py``) is below a polished double root's, yet
    alpha certifies both roots of the pair."""
    roots = [2.9, 2.901, -2.9, -2.85, -2.8, -2.75, 2.8, 2.75, 2.85, -2.7]
    res = real_roots(PolynomialSystem.from_coefficients(np.poly(roots)))
    np.testing.assert_allclose(res.roots[:, 0], np.sort(roots), atol=1e-9)
    assert res.complete and np.all(res.alpha < ALPHA_0)


def test_polynomial_system_and_lifted_inputs_agree():
    ps = PolynomialSystem.from_equations("x**3 - 5*x", "x")
    a = real_roots(ps)
    b = real_roots(lifted=lift(ps))
    np.testing.assert_allclose(a.roots[:, 0], [-np.sqrt(5), 0.0, np.sqrt(5)], atol=1e-14)
    np.testing.assert_array_equal(a.roots, b.roots)


def test_errors():
    with pytest.raises(ModelError, match="at least as many equations"):
        real_roots("x**2 + y**2 - 1", "x y")
    with pytest.raises(ModelError, match="`starts`"):
        real_roots("x**2 - 1", "x", starts=0)
    with pytest.raises(ModelError, match="`box`"):
        real_roots("x**2 - 1", "x", box=[[1, 0]])
    with pytest.raises(ModelError, match="overflows"):  # Fujiwara: 2 (1e600 / 2)^(1/2)
        real_roots("1e-300*x**2 - 1e300", "x")


@pytest.mark.parametrize("options, fragment", [
    ({"starts": 2.5}, "`starts`"),
    ({"starts": True}, "`starts`"),
    ({"starts": "4"}, "`starts`"),
    ({"starts": [[np.nan]]}, "`starts` must be finite"),
    ({"starts": [[1.0, 2.0, 3.0]]}, "`starts` must have 1 columns"),
    ({"starts": [1.0, 2.0, 3.0]}, "`starts` must have 1 columns"),
    ({"starts": np.zeros((0, 1))}, "`starts`"),
    ({"starts": [[1e200]]}, "`starts` must be finite"),
    ({"seed": -1}, "`seed`"),
    ({"seed": 1.5}, "`seed`"),
    ({"seed": None}, "`seed`"),
    ({"box": np.inf}, "`box`"),
    ({"box": [[-np.inf, 1.0]]}, "`box`"),
    ({"box": "wide"}, "`box`"),
    ({"box": 1j}, "`box`"),
    ({"box": 0.0}, "`box`"),
    ({"tol": 0.0}, "`tol`"),
    ({"tol": np.nan}, "`tol`"),
    ({"tol": "1e-10"}, "`tol`"),
    ({"alpha_max": 0.2}, "`alpha_max`"),
    ({"alpha_max": -0.1}, "`alpha_max`"),
    ({"jac_tol": -1.0}, "`jac_tol`"),
    ({"dedup_tol": np.inf}, "`dedup_tol`"),
    ({"deflate": "yes"}, "`deflate`"),
    ({"max_rounds": 0}, "`max_rounds`"),
    ({"max_rounds": 2.0}, "`max_rounds`"),
    ({"solve_options": [("max_iter", 3)]}, "`solve_options`"),
    ({"solve_options": {1: 2}}, "`solve_options`"),
    ({"solve_options": {"method": "lm"}}, "must not set"),
    ({"lifted": "x**2 - 1"}, "`lifted`"),
])
def test_bad_options_name_the_option(options, fragment):
    with pytest.raises(ModelError, match=fragment):
        real_roots("x**3 - 2*x", "x", **options)


def test_bad_method_and_solver_option():
    with pytest.raises(SolverError, match="`method`"):
        real_roots("x**2 - 1", "x", method="newton")
    with pytest.raises(SolverError, match="does not take"):
        real_roots("x**2 - 1", "x", solve_options={"damping": 2.0})


# ---------------------------------------------------------------------- root_box
@st.composite
def polynomials_from_roots(draw, min_sep: float = 0.0, span: float = 50.0, max_real: int = 6,
                           max_quadratics: int = 2, min_imag: float = 0.1):
    """(coefficients, real roots): chosen real roots in [-span, span] (zero or |r| >= 1e-3,
    pairwise >= min_sep apart) times irreducible quadratics (complex roots c +- i d,
    d >= min_imag), random leading coefficient."""
    nreal = draw(st.integers(1, max_real))
    root = st.one_of(st.just(0.0), st.floats(1e-3, span), st.floats(-span, -1e-3))
    roots = np.sort(draw(st.lists(root, min_size=nreal, max_size=nreal)))
    assume(nreal < 2 or np.min(np.diff(roots)) >= max(min_sep, 1e-6))
    coef = np.array([draw(st.floats(0.01, 100)) * draw(st.sampled_from([-1.0, 1.0]))])
    for r in roots:
        coef = np.polymul(coef, [1.0, -r])
    for _ in range(draw(st.integers(0, max_quadratics))):
        c, d = draw(st.floats(-span, span)), draw(st.floats(min_imag, span))
        coef = np.polymul(coef, [1.0, -2 * c, c * c + d * d])
    return coef, roots


def fujiwara(coef) -> float:
    """Fujiwara's bound 2 max(|a_{d-1}/a_d|, ..., |a_1/a_d|^{1/(d-1)}, |a_0/(2 a_d)|^{1/d})
    on the moduli of all roots, written from the formula."""
    a = np.asarray(coef, dtype=float)
    d = a.size - 1
    ratios = [abs(a[k] / a[0]) ** (1.0 / k) for k in range(1, d)]
    ratios.append(abs(a[d] / (2.0 * a[0])) ** (1.0 / d))
    return 2.0 * max(ratios)


@settings(max_examples=80)
@given(polynomials_from_roots())
def test_root_box_contains_every_root(data):
    coef, roots = data
    system = PolynomialSystem.from_coefficients(coef)
    box = root_box(system)
    assert box.shape == (1, 2) and box[0, 0] == -box[0, 1]
    R = box[0, 1] / 1.05
    np.testing.assert_allclose(R, max(fujiwara(coef), 1e-3), rtol=1e-12)
    # every chosen real root strictly inside, every complex root (numpy.roots) within R
    assert np.all(np.abs(roots) < box[0, 1])
    assert np.max(np.abs(np.roots(coef))) <= R * (1 + 1e-9)


def test_root_box_takes_the_largest_equation_bound():
    box = root_box(lift(["x**2 - 4", "y**3 - 27*x"], "x y"))
    # x^2 - 4: 2 (4 / 2)^(1/2) = 2.83 (constant term halved); y^3 - 27 x: 2 * 27^(1/2) = 10.4
    np.testing.assert_allclose(box, [[-1.05 * 2 * np.sqrt(27), 1.05 * 2 * np.sqrt(27)]] * 2)


# ---------------------------------------------------------------------- smale_alpha
def alpha_univariate(coef, x: float) -> float:
    """alpha = beta gamma from numpy.polyder: beta = (|f| + delta) / |f'|, delta = (d + T)
    eps sum_k |a_k x^k| (T non-zero coefficients), gamma = max_k |f^(k) / (k! f')|^{1/(k-1)}."""
    coef = np.asarray(coef, dtype=float)
    d = coef.size - 1
    T = int(np.count_nonzero(coef))
    delta = (d + T) * np.finfo(float).eps * float(np.sum(np.abs(coef * x ** np.arange(d, -1, -1))))
    f, df = np.polyval(coef, x), np.polyval(np.polyder(coef), x)
    gamma = max(abs(np.polyval(np.polyder(coef, k), x) / (factorial(k) * df)) ** (1.0 / (k - 1))
                for k in range(2, d + 1))
    return (abs(f) + delta) / abs(df) * gamma


@settings(max_examples=80)
@given(polynomials_from_roots(min_sep=0.1), st.integers(0, 5), st.floats(-0.3, 0.3))
def test_alpha_of_a_univariate_polynomial_equals_the_direct_formula(data, which, offset):
    coef, roots = data
    assume(coef.size >= 3)
    x = float(roots[which % roots.size] + offset)
    f = np.polyval(coef, x)
    delta = 1e-15 * float(np.sum(np.abs(coef * x ** np.arange(coef.size - 1, -1, -1))))
    assume(abs(f) > 1e8 * delta)  # away from the rounding level, both evaluations agree
    got = smale_alpha(PolynomialSystem.from_coefficients(coef), [x])
    np.testing.assert_allclose(got, alpha_univariate(coef, x), rtol=1e-6)


def newton_univariate(coef, x: float, steps: int) -> list:
    out = [x]
    for _ in range(steps):
        x = x - np.polyval(coef, x) / np.polyval(np.polyder(coef), x)
        out.append(x)
    return out


@settings(max_examples=80)
@given(polynomials_from_roots(min_sep=0.05), st.integers(0, 5), st.floats(-1.0, 1.0))
def test_alpha_below_alpha0_gives_an_approximate_zero(data, which, log_offset):
    """Alpha theory (BCSS ch. 8, Thm 2): alpha(x) < ALPHA_0 implies that Newton's iterates
    converge to a root zeta with |x - zeta| <= 2 beta and |x_k - zeta| <= 2^(1 - 2^k) |x - zeta|."""
    coef, roots = data
    assume(coef.size >= 3)
    root = float(roots[which % roots.size])
    x = root + np.sign(log_offset) * 10.0 ** (-12 * abs(log_offset)) * max(1.0, abs(root))
    alpha = smale_alpha(PolynomialSystem.from_coefficients(coef), [x])
    if not alpha < ALPHA_0:
        event("alpha >= ALPHA_0: nothing to check")
        return
    event("alpha < ALPHA_0")
    iterates = newton_univariate(coef, x, 60)
    zeta = iterates[-1]
    assert np.min(np.abs(roots - zeta)) <= 1e-9 * max(1.0, abs(zeta))  # a true root
    beta = abs(np.polyval(coef, x) / np.polyval(np.polyder(coef), x))
    slack = 1e-12 * max(1.0, abs(zeta))  # the floating-point limit of the iterates
    assert abs(x - zeta) <= 2 * beta + slack
    for k in range(1, 4):
        assert abs(iterates[k] - zeta) <= 2.0 ** (1 - 2 ** k) * abs(x - zeta) + slack


@settings(max_examples=60)
@given(polynomials_from_roots(min_sep=0.2, span=3.0, max_real=4, max_quadratics=1, min_imag=0.5),
       st.integers(0, 5), st.floats(-1e-9, 1e-9))
def test_alpha_is_small_near_a_well_separated_simple_root(data, which, h):
    """Real roots >= 0.2 apart in [-3, 3], complex ones >= 0.5 off the axis, degree <= 6:
    alpha within 1e-9 of a root is below 1e-3 (far below ALPHA_0)."""
    coef, roots = data
    assume(coef.size >= 3)
    root = float(roots[which % roots.size])
    alpha = smale_alpha(PolynomialSystem.from_coefficients(coef), [root + h])
    assert alpha < 1e-3


def test_alpha_rejects_a_double_root():
    coef = 1000.0 * np.polymul([1, -2, 1], [1, 2])  # 1000 (x - 1)^2 (x + 2)
    ps = PolynomialSystem.from_coefficients(coef)
    assert smale_alpha(ps, [1.0]) == np.inf  # f'(1) = 0 exactly
    for x in (1.0 + 1e-8, 1.0 - 6e-9, 1.0 + 1e-5):
        assert smale_alpha(ps, [x]) > ALPHA_0


@st.composite
def square_systems(draw):
    """f(x) = P g(x) with g_j = (x_j - a_j)(x_j - b_j) (+ the coupling x_1 g_2 in f_1),
    P invertible: the real roots are the 2^n corners x_j in {a_j, b_j}."""
    n = draw(st.integers(2, 3))
    syms = sympy.symbols(f"x0:{n}")
    a = [draw(st.integers(-3, 3)) for _ in range(n)]
    b = [a_j + draw(st.integers(1, 3)) for a_j in a]
    g = [(s - a_j) * (s - b_j) for s, a_j, b_j in zip(syms, a, b)]
    P = np.eye(n) + np.triu(np.array([[draw(st.integers(-2, 2)) for _ in range(n)]
                                      for _ in range(n)]), 1)
    f = [sympy.expand(sum(int(P[i, j]) * g[j] for j in range(n))) for i in range(n)]
    f[0] = sympy.expand(f[0] + syms[1] * g[1])
    corners = np.array(list(np.broadcast(*np.meshgrid(*[[a_j, b_j] for a_j, b_j in zip(a, b)],
                                                      indexing="ij"))), dtype=float)
    point = np.array([draw(st.floats(-4, 7)) for _ in range(n)])
    return f, syms, corners, point


@settings(max_examples=60)
@given(square_systems(), st.integers(0, 7), st.floats(0.0, 1.0))
def test_multivariate_alpha_below_alpha0_gives_an_approximate_zero(system, which, t):
    """The same theorem for square systems: when alpha < ALPHA_0, Newton (numpy on sympy's
    Jacobian) converges to one of the known roots within 2 beta, beta = ||J^-1 f||."""
    f, syms, corners, point = system
    x = corners[which % len(corners)] + t ** 4 * (point - corners[which % len(corners)])
    alpha = smale_alpha(PolynomialSystem.from_equations(f, syms), x)
    if not alpha < ALPHA_0:
        event("alpha >= ALPHA_0: nothing to check")
        return
    event("alpha < ALPHA_0")
    F = sympy.lambdify(syms, f, "numpy")
    J = sympy.lambdify(syms, sympy.Matrix(f).jacobian(syms), "numpy")

    def step(z):
        return np.linalg.solve(np.array(J(*z), dtype=float), np.array(F(*z), dtype=float))

    beta = float(np.linalg.norm(step(x)))
    z = x.copy()
    for _ in range(60):
        z = z - step(z)
    assert np.min(np.linalg.norm(corners - z, axis=1)) <= 1e-9
    assert np.linalg.norm(x - z) <= 2 * beta + 1e-12


def test_alpha_needs_a_square_system_and_a_finite_point():
    with pytest.raises(ModelError, match="square"):
        smale_alpha(lift(["x - 1", "x + 1"], "x"), [1.0])
    with pytest.raises(ModelError, match="finite"):
        smale_alpha(lift("x**2 - 2", "x"), [np.nan])
    with pytest.raises(ModelError, match="PolynomialSystem or a LiftedSystem"):
        smale_alpha("x**2 - 2", [1.0])
    with pytest.raises(ModelError, match="PolynomialSystem or a LiftedSystem"):
        root_box(None)


_R = sympy.Rational


@pytest.mark.parametrize("text, reference, roots, mult", [
    ("(x-1/3)**2", (X - _R(1, 3)) ** 2, [1 / 3], [2]),
    ("x**2 - 2/3*x + 1/9", X ** 2 - _R(2, 3) * X + _R(1, 9), [1 / 3], [2]),
    ("(x-1/7)**2*(x+1)", (X - _R(1, 7)) ** 2 * (X + 1), [-1.0, 1 / 7], [1, 2]),
    ("(x-1/5)**2*(x-2)**2", (X - _R(1, 5)) ** 2 * (X - 2) ** 2, [0.2, 2.0], [2, 2]),
])
def test_exact_rational_multiple_roots_are_not_lost_to_float_rounding(text, reference, roots,
                                                                       mult):
    """(x - 1/3)^2 is parsed exactly (Rational 1/3); its floats 1, -0.666..., 0.111... read
    as rationals have no real root, so Sturm and the square-free factorisation must use
    the exact coefficients (sympy.real_roots of the same polynomial built from sympy
    objects, not from the text: 1/3 twice)."""
    exact = sympy.Poly(reference, X)
    assert sorted(set(float(r) for r in sympy.real_roots(exact))) == pytest.approx(roots)
    res = real_roots(text, "x")
    np.testing.assert_allclose(res.roots[:, 0], roots, rtol=1e-12)
    assert res.multiplicity.tolist() == mult and res.certified.all() and res.complete


@pytest.mark.parametrize("text, roots, mult", [
    ("(x-0.1)**2", [0.1], [2]),
    ("(x-0.1)**2*(x-0.2)**2", [0.1, 0.2], [2, 2]),
    ("x**2 - 0.2*x + 0.01", [0.1], [2]),
    ("(x-0.3)**2*(x+1)", [-1.0, 0.3], [1, 2]),
    ("(x-1e-1)**3", [0.1], [3]),
])
def test_decimal_multiple_roots_are_not_lost_to_float_rounding(text, roots, mult):
    """(x - 0.1)^2 is a double root at 1/10 (closed form); expanded in floats its
    constant 0.1**2 = 0.010000000000000002 > 0.01, so the floats read as rationals have
    no real root and the root was dropped with ``complete`` True.  numpy.roots of the
    float coefficients gives a pair within sqrt(eps) of the real axis (a double real root
    to rounding)."""
    coef = PolynomialSystem.from_equations([text], ["x"]).univariate_coefficients()
    z = np.roots(coef)
    for r, m in zip(roots, mult):
        near = z[np.abs(z - r) < 1e-4]
        assert near.size == m and np.all(np.abs(near.imag) < 1e-4)
    res = real_roots(text, "x")
    np.testing.assert_allclose(res.roots[:, 0], roots, rtol=1e-12)
    assert res.multiplicity.tolist() == mult and res.certified.all() and res.complete


@pytest.mark.parametrize("text, roots, mult", [
    ("(x-1)**2*(x-10000001/10000000)", [1.0, 1.0000001], [2, 1]),
    ("(x-1)**2*(x-1.0000001)", [1.0, 1.0000001], [2, 1]),
    ("(x-2)**3*(x-2-1/10**7)", [2.0, 2.0000001], [3, 1]),
])
def test_roots_of_different_multiplicity_closer_than_dedup_tol_are_both_kept(text, roots,
                                                                              mult):
    """A double root at 1 and a simple root 1e-7 away (closed form; sympy.sqf_list
    separates them exactly): the simple root of one square-free factor must not absorb
    the double root of the other (dedup_tol 1e-6 merged them, ``complete`` False)."""
    res = real_roots(text, "x")
    np.testing.assert_allclose(res.roots[:, 0], roots, rtol=1e-12)
    assert res.multiplicity.tolist() == mult and res.certified.all() and res.complete


def test_wilkinson_20_reports_each_root_once():
    """prod_{k=1}^{20} (x - k) from float coefficients: near 20 the computed f is rounding
    noise over a width ~0.025 (beta), so polished points scatter there; every alpha ball
    holds the same single root (Sturm), so they are one root, not up to nine "distinct"
    certified roots 2e-5 apart.  The exact real roots of the float polynomial lie within
    1e-3 of the integers 1..20 (mpmath.polyroots at 80 digits), so the certified roots
    must round to distinct integers."""
    res = real_roots(PolynomialSystem.from_coefficients(np.poly(np.arange(1, 21)), "x"))
    r = res.roots[res.certified, 0]
    assert r.size >= 1
    nearest = np.round(r).astype(int)
    assert np.all(np.abs(r - nearest) < 1e-3)
    assert len(set(nearest.tolist())) == r.size


@pytest.mark.parametrize("text, roots, mult", [
    ("(x-pi)**2", [np.pi], [2]),
    ("(x-E)**2", [np.e], [2]),
    ("(x-2**(1/2))**2", [np.sqrt(2.0)], [2]),
    ("(x-pi)**3", [np.pi], [3]),
    ("(x-pi)**2*(x-1)", [1.0, np.pi], [1, 2]),
    ("(x-3**(1/2))**2*(x+1)", [-1.0, np.sqrt(3.0)], [1, 2]),
    ("(pi*x-1)**2", [1 / np.pi], [2]),
])
def test_multiple_roots_at_constants_are_not_lost_to_float_rounding(text, roots, mult):
    """(x - pi)^2 has the double root pi (closed form).  Its float coefficients 1,
    -6.283185307179586, 9.869604401089358 read as rationals have no real root, so the
    root was dropped with ``complete`` True; numpy.roots of the same floats gives a pair
    within sqrt(eps) of the real axis at pi (a double real root to rounding)."""
    coef = PolynomialSystem.from_equations([text], ["x"]).univariate_coefficients()
    z = np.roots(coef)
    for r, m in zip(roots, mult):
        near = z[np.abs(z - r) < 1e-4]
        assert near.size == m and np.all(np.abs(near.imag) < 1e-4)
    res = real_roots(text, "x")
    np.testing.assert_allclose(res.roots[:, 0], roots, rtol=1e-12)
    assert res.multiplicity.tolist() == mult and res.certified.all() and res.complete


def _float_polynomial_roots(text):
    """Real roots of the float coefficients of ``text`` by mpmath.polyroots at 60 digits
    (the roots of the polynomial the floats define, independent of the code under test)."""
    import mpmath
    coef = PolynomialSystem.from_equations([text], ["x"]).univariate_coefficients()
    with mpmath.workdps(60):
        z = mpmath.polyroots([mpmath.mpf(float(c)) for c in coef], maxsteps=200, extraprec=200)
        return sorted(float(mpmath.re(r)) for r in z
                      if abs(mpmath.im(r)) <= mpmath.mpf(10) ** -40 * max(1, abs(r)))


@pytest.mark.parametrize("text, roots", [
    ("x**2 - 1e-60", [-1e-30, 1e-30]),
    ("1e30*x**2 - 1e-30", [-1e-30, 1e-30]),
    ("x**3 - 1e-45*x", [-np.sqrt(1e-45), 0.0, np.sqrt(1e-45)]),
    ("(x-2)*(x-1e-14)*(x+1e-15)", [-1e-15, 1e-14, 2.0]),
    ("x**3 - 2*x**2 + 3e-25*x", [0.0, 1.5e-25, 2.0 - 1.5e-25]),
])
def test_tiny_roots_are_found_and_polished_to_their_own_size(text, roots):
    """Roots near 1e-30 (closed forms; mpmath.polyroots of the floats agrees): the start
    box was floored at 1e-3, from where Newton halves its way down too slowly (x**2 - 1e-60
    gave no root and an uncertified "root" at 0), and the polish stopped at a step below
    4 eps absolute, so -1e-15 came back certified as -1.0013e-15."""
    np.testing.assert_allclose(_float_polynomial_roots(text), roots, rtol=1e-12, atol=0)
    res = real_roots(text, "x")
    np.testing.assert_allclose(res.roots[:, 0], roots, rtol=1e-12, atol=0)
    assert res.certified.all() and res.complete


def test_a_small_circle_and_a_line_polished_to_their_own_size():
    """x^2 + y^2 = 1e-30 and x = y meet at +-(sqrt(5e-31), sqrt(5e-31)) (closed form);
    the absolute stop of the polish reported +-7.10e-16 (0.4 % off) as certified."""
    r = np.sqrt(5e-31)
    res = real_roots(["x**2 + y**2 - 1e-30", "x - y"], "x y")
    np.testing.assert_allclose(res.roots, [[-r, -r], [r, r]], rtol=1e-12, atol=0)
    assert res.certified.all()


def test_newton_polish_of_a_badly_scaled_jacobian():
    """x^2 = 1e-40, y = 1e-20 x: the roots are (+-1e-20, +-1e-40) (closed form).  The
    Jacobian [[2x, 0], [-1e-20, 1]] has singular values 1 and 2e-20, below the 1e-15
    cut-off of the pseudo-inverse, so the polish took no step in x and -9.6e-21 came back
    certified (4 % off)."""
    res = real_roots(["x**2 - 1e-40", "y - 1e-20*x"], "x y")
    np.testing.assert_allclose(res.roots, [[-1e-20, -1e-40], [1e-20, 1e-40]], rtol=1e-12,
                               atol=0)
    assert res.certified.all()
