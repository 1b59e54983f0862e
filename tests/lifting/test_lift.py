"""Lifting of polynomial systems to quadratic forms (pmuse_opt.lifting.lift, eq. 9).

References
----------
* Eq. (9) of the paper: A_1, A_2, A_3 for x^3 - 5x over z = (x, y, 1), typed in from the
  printed matrices.
* Direct evaluation of the original polynomials (sympy ``lambdify``) against the lifted
  forms at ``lift_point(x)`` (property test).
"""

import numpy as np
import pytest
import sympy
from hypothesis import given, settings
from hypothesis import strategies as st

import pmuse_opt as po
from pmuse_opt.errors import ModelError
from pmuse_opt.lifting import LiftedSystem, lift
from pmuse_opt.lifting.monomials import choose_monomials, is_admissible

A1_PAPER = np.array([[1, 0, 0], [0, 0, -0.5], [0, -0.5, 0]])
A2_PAPER = np.array([[0, 0.5, -2.5], [0.5, 0, 0], [-2.5, 0, 0]])
A3_PAPER = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 1]])


@pytest.fixture(scope="module")
def cubic():
    return lift("x**3 - 5*x", "x")


def test_eq9_forms_equal_the_paper(cubic):
    assert cubic.new_monomials == (sympy.Symbol("x") ** 2,)
    assert cubic.minimal and cubic.strategy == "exact"
    assert cubic.n_new == 1 and cubic.model.n == 2 and cubic.model.m == 2
    A, c = cubic.dense_forms(homogenising=True)
    np.testing.assert_array_equal(A[0], A1_PAPER)   # x^2 - y = 0 (defining, first)
    np.testing.assert_array_equal(A[1], A2_PAPER)   # x y - 5 x = 0
    np.testing.assert_array_equal(A[2], A3_PAPER)   # z^T A_3 z = 1
    np.testing.assert_array_equal(c, [0, 0, 1])
    np.testing.assert_array_equal(cubic.model.dense_forms(), A[:2])


def test_repr_prints_the_quadratic_equations(cubic):
    text = repr(cubic)
    assert "y1 = x**2" in text
    assert "x**2 - y1 = 0" in text
    assert "x*y1 - 5*x = 0" in text
    assert "minimal" in text


def test_maps(cubic):
    z = cubic.lift_point([2.0])
    np.testing.assert_array_equal(z, [2.0, 4.0])
    np.testing.assert_array_equal(cubic.lift_point([2.0], homogenise=True), [2.0, 4.0, 1.0])
    np.testing.assert_array_equal(cubic.project([2.0, 4.0, 1.0]), [2.0])
    np.testing.assert_allclose(cubic.evaluate_original([2.0]), [-2.0])
    np.testing.assert_allclose(cubic.jacobian_original(np.array([2.0])), [[7.0]])
    batch = cubic.lift_point(np.array([[1.0], [3.0]]))
    np.testing.assert_array_equal(batch, [[1, 1], [3, 9]])


def test_constants_go_to_the_right_hand_side():
    ls = lift(["x^2 + y^2 = 4", sympy.Eq(sympy.Symbol("y"), sympy.Symbol("x") ** 2 - 1)],
              ["x", "y"])
    assert ls.n_new == 0
    np.testing.assert_array_equal(ls.model.b, [4.0, -1.0])
    np.testing.assert_allclose(ls.evaluate_original([1.0, 2.0]), [1.0, 2.0])


@pytest.mark.parametrize("method", sorted(po.METHODS))
def test_every_solver_runs_on_the_lifting(cubic, method):
    """pmuse_opt.solve on lifted.model from (x0, y0) (the 1 is never updated)."""
    res = po.solve(cubic.model, np.array([1.0, 5.0]), method=method)
    assert res.x.shape == (2,)
    assert np.all(np.isfinite(res.x))
    if method not in ("als",):  # ALS as published stalls (NOTES.md §3)
        assert res.success
        np.testing.assert_allclose(cubic.project(res.x), [np.sqrt(5)], atol=1e-8)
    res2 = cubic.solve([1.0], [5.0], method=method)
    np.testing.assert_array_equal(res2.x, res.x)


def test_solve_defaults_to_consistent_start(cubic):
    res = cubic.solve([2.0])
    np.testing.assert_allclose(res.x, [np.sqrt(5), 5.0], atol=1e-10)


@pytest.mark.parametrize("eq, variables, fragment", [
    ("sin(x)", "x", "not a polynomial"),
    ("1/x + 1", "x", "not a polynomial"),
    ("x**2 - a", "x", "not in `variables`"),
    ("x**0.5", "x", "not a polynomial"),
    ("I*x + 1", "x", "complex"),
    ("x - x", "x", "identically zero"),
    ("x +* 2", "x", "could not be parsed"),
])
def test_bad_equations_name_the_equation(eq, variables, fragment):
    with pytest.raises(ModelError, match=fragment) as info:
        lift(["x - 1", eq], variables)
    assert "equation 1" in str(info.value)


def test_bad_systems():
    with pytest.raises(ModelError, match="empty"):
        lift([], "x")
    with pytest.raises(ModelError, match="distinct"):
        lift("x", ["x", "x"])
    with pytest.raises(ModelError, match="at least one variable"):
        lift("1", [])
    with pytest.raises(ValueError):  # ModelError is a ValueError
        lift("x**2 + z", "x")


def test_larger_systems_use_the_documented_heuristic():
    ls = lift(["x**3*y**2*z - x*y*z**2 + x**4", "y**3 - z**3*x", "x*y*z - 1"], "x y z",
              strategy="greedy")
    assert ls.strategy == "greedy" and not ls.minimal
    exact = lift(["x**3*y**2*z - x*y*z**2 + x**4", "y**3 - z**3*x", "x*y*z - 1"], "x y z")
    assert exact.minimal and exact.n_new <= ls.n_new


# ---------------------------------------------------------------------- property test
@st.composite
def systems(draw):
    n = draw(st.integers(1, 3))
    names = ["x", "y", "z"][:n]
    syms = sympy.symbols(names)
    eqs = []
    for _ in range(draw(st.integers(1, 3))):
        expr = sympy.Integer(0)
        for _ in range(draw(st.integers(1, 4))):
            c = draw(st.integers(-9, 9).filter(bool))
            e = draw(st.lists(st.integers(0, 5 if n == 1 else 2), min_size=n, max_size=n))
            expr += c * sympy.Mul(*[s ** p for s, p in zip(syms, e)])
        if expr == 0:
            expr = syms[0] + 1
        eqs.append(expr)
    point = draw(st.lists(st.floats(-2, 2, allow_nan=False), min_size=n, max_size=n))
    return eqs, names, np.array(point)


@settings(max_examples=40, deadline=None)
@given(systems())
def test_lifted_equations_equal_the_original_at_lift_point(system):
    eqs, names, x = system
    ls = lift(eqs, names)
    f = sympy.lambdify(sympy.symbols(names), eqs, "numpy")
    ref = np.array(f(*x), dtype=float)
    z = ls.lift_point(x, homogenise=True)
    lifted = ls.model.evaluate(z) - ls.model.b
    scale = 1.0 + float(ls.term_scale(x).max())
    np.testing.assert_allclose(lifted[: ls.n_new], 0.0, atol=1e-12 * scale)
    np.testing.assert_allclose(lifted[ls.n_new:], ref, rtol=1e-12, atol=1e-10 * scale)
    np.testing.assert_allclose(ls.evaluate_original(x), ref, rtol=1e-12, atol=1e-10 * scale)
    # the documented number of new variables and layout
    needed = {tuple(int(v) for v in m)
              for e in eqs for m in sympy.Poly(e, *sympy.symbols(names)).monoms()}
    chosen = choose_monomials(needed, len(names))
    assert ls.n_new == len(chosen.new) and ls.strategy == chosen.strategy
    assert is_admissible(needed, [m for m in ls.monomials if sum(m) >= 2], len(names))
    assert ls.model.n == len(names) + ls.n_new
    assert ls.model.m == ls.n_new + len(eqs)
    np.testing.assert_array_equal(ls.project(z), x)
    assert isinstance(ls, LiftedSystem)
