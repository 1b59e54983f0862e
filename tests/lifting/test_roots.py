"""Certified real roots by multistart on the lifting (pmuse_opt.lifting.real_roots).

References
----------
* ``numpy.roots`` (companion-matrix eigenvalues) for 100 seeded random univariate
  polynomials of degree 3-8 with real roots separated by at least 1e-3.
* ``sympy.solve_poly_system`` for a circle and a parabola and for a 3-variable system.
* Chebyshev ``T_n``: roots ``cos((2k - 1) pi / (2n))``.
"""

import time

import numpy as np
import pytest
import sympy

from pmuse_opt.errors import ModelError
from pmuse_opt.lifting import real_roots
from pmuse_opt.lifting.roots import ALPHA_0

X = sympy.Symbol("x")


def random_polynomial(rng, deg):
    """Chosen real roots (half the time with a close pair 1e-3..1e-2 apart) times random
    irreducible quadratics and a random leading coefficient."""
    while True:
        nreal = int(rng.integers(deg % 2, deg + 1))
        if (deg - nreal) % 2:
            continue
        roots = rng.uniform(-3, 3, nreal)
        if nreal >= 2 and rng.random() < 0.5:
            roots[1] = roots[0] + rng.choice([-1, 1]) * rng.uniform(1e-3, 1e-2)
        roots = np.sort(roots)
        if nreal >= 2 and np.min(np.diff(roots)) < 1e-3:
            continue
        coef = np.array([rng.uniform(0.5, 2.0) * rng.choice([-1, 1])])
        for r in roots:
            coef = np.polymul(coef, [1.0, -r])
        for _ in range((deg - nreal) // 2):
            c, d = rng.uniform(-2, 2), rng.uniform(0.1, 2)
            coef = np.polymul(coef, [1.0, -2 * c, c * c + d * d])
        return coef


def as_expr(coef):
    d = len(coef) - 1
    return sum(float(c) * X ** (d - i) for i, c in enumerate(coef))


def test_hundred_random_polynomials_against_numpy_roots():
    rng = np.random.default_rng(2024)
    t0 = time.perf_counter()
    n_roots = n_found = n_spurious = 0
    for _ in range(100):
        coef = random_polynomial(rng, int(rng.integers(3, 9)))
        ref = np.roots(coef)
        ref = np.sort(ref[np.abs(ref.imag) <= 1e-7 * np.maximum(1, np.abs(ref))].real)
        res = real_roots(as_expr(coef), X, seed=0)
        found = res.roots[:, 0]
        n_roots += ref.size
        n_found += sum(bool(found.size) and np.min(np.abs(found - r)) <= 1e-8 for r in ref)
        n_spurious += sum(not ref.size or np.min(np.abs(ref - r)) > 1e-8 for r in found)
        assert res.complete  # Sturm count met
        assert np.all(res.residuals <= 1e-10) and np.all(res.alpha < 0.1)
    seconds = time.perf_counter() - t0
    assert n_found == n_roots and n_spurious == 0, (n_found, n_roots, n_spurious)
    assert seconds < 30.0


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


def test_multiple_root_is_not_certified():
    """(x - 1)^2 (x + 2): the double root has a singular Jacobian and is not reported."""
    res = real_roots(sympy.expand((X - 1) ** 2 * (X + 2)), X)
    np.testing.assert_allclose(res.roots[:, 0], [-2.0], atol=1e-12)
    assert res.expected == 2 and res.complete is False


def test_methods_and_explicit_starts():
    res = real_roots("x**3 - 5*x", "x", method="paper", starts=[[1.0, 3.5], [1.0, 2.5]],
                     solve_options={"max_iter": 5000})
    np.testing.assert_allclose(res.roots[:, 0], [-np.sqrt(5), 0, np.sqrt(5)], atol=1e-12)
    res = real_roots("x**3 - 5*x", "x", method="gauss-newton", deflate=False, starts=5)
    assert res.n_starts == 5 and res.rounds == 1


def test_errors():
    with pytest.raises(ModelError, match="at least as many equations"):
        real_roots("x**2 + y**2 - 1", "x y")
    with pytest.raises(ModelError, match="`starts`"):
        real_roots("x**2 - 1", "x", starts=0)
    with pytest.raises(ModelError, match="`box`"):
        real_roots("x**2 - 1", "x", box=[[1, 0]])
