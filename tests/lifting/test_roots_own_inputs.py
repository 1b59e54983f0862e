"""real_roots on a researcher's own inputs: options and systems refused before any solve.

References
----------
* The docstring of :func:`~pmuse_opt.lifting.real_roots`: bad ``solve_options`` and
  systems whose roots are not isolated are refused before any solve (counted by wrapping
  the ``solve`` that :mod:`pmuse_opt.lifting.roots` calls).
* ``numpy.roots`` for the cases that are still accepted.
"""

import numpy as np
import pytest
import sympy

from pmuse_opt.errors import ModelError
from pmuse_opt.lifting import lift, real_roots
from pmuse_opt.lifting import roots as roots_module


@pytest.fixture
def solves(monkeypatch):
    """The number of lifted solves real_roots starts."""
    calls = []
    inner = roots_module.solve

    def counted(*args, **kwargs):
        calls.append(1)
        return inner(*args, **kwargs)

    monkeypatch.setattr(roots_module, "solve", counted)
    return calls


@pytest.mark.parametrize("eq", [
    "x**7 - 3*x**5 + x - 0.5",      # a deflation round solves the lifting of f / prod(x - r)
    "(x - 1)**2*(x**5 + x + 3)",    # the square-free factors have their own liftings
])
@pytest.mark.parametrize("option", ["weights", "b"])
def test_sized_solve_options_are_refused_before_any_solve(solves, eq, option):
    """Sized for the lifting of f, as a user would size them, the option used to be
    refused by pmuse_opt.solve only on another lifting (after the first round), with
    "must have one entry per measurement (3)" for the 4 rows the user had passed."""
    m = lift(eq, "x").model.m
    with pytest.raises(ModelError, match=rf"must not set \['{option}'\]"):
        real_roots(eq, "x", solve_options={option: np.ones(m)})
    assert not solves


def test_sized_solve_options_kept_when_only_f_is_lifted():
    """Without deflation and without a multiple root only f's lifting is solved."""
    eq = "x**3 - 5*x"
    w = np.ones(lift(eq, "x").model.m)
    res = real_roots(eq, "x", deflate=False, solve_options={"weights": w})
    ref = np.sort(np.roots([1.0, 0.0, -5.0, 0.0]).real)
    np.testing.assert_allclose(res.roots[:, 0], ref, atol=1e-12)


@pytest.mark.parametrize("equations, variables, absent", [
    (["x**2 - 1", "x - 1"], "x y", "y"),     # x = 1 and every y: a line of roots
    (["x*y - 2", "x - y", "x + y - 2"], "x y z", "z"),
])
def test_a_variable_in_no_equation_is_refused(solves, equations, variables, absent):
    """Used to report 32 "distinct" uncertified roots along the line x = 1."""
    with pytest.raises(ModelError, match=rf"\['{absent}'\] appear in no equation"):
        real_roots(equations, variables)
    assert not solves


@pytest.mark.parametrize("equations, variables", [("3", "x"), (["x - 1", "5"], "x y")])
def test_a_constant_equation_still_has_no_root(equations, variables):
    """``5 = 0`` has no solution, so no root is left to be non-isolated."""
    res = real_roots(equations, variables)
    assert res.n_roots == 0


@pytest.mark.parametrize("equations, variables", [
    ("x**3 + 1e154*x**2 - 1", "x"),           # Fujiwara's box 2.1e154: x**2 overflows
    (["x - 1e80", "x**3*y**3 - 1"], "x y"),   # box 1.05e80: x**2*y**2 overflows
])
def test_starts_whose_lifting_overflows_do_not_escape(equations, variables):
    """The consistent new variables of a quasi-random start in the default box overflow;
    pmuse_opt.solve used to raise "`x0` must be finite; entry 1 is inf" out of real_roots.
    Now such a start is only polished, and the result says what was not found."""
    res = real_roots(equations, variables)
    Z0 = res.lifted.lift_point(res.starts)
    overflow = np.flatnonzero(~np.all(np.isfinite(Z0), axis=1))
    assert overflow.size > 0
    assert np.isin(overflow, res.failed).all() and not res.solver_success[overflow].any()
    if isinstance(equations, str):  # Sturm's count against sympy's real roots
        x = sympy.Symbol("x")
        # x**3 + 10**154 x**2 - 1, its exact coefficients (no string evaluated)
        ref = sympy.real_roots(sympy.Poly([1, 10**154, 0, -1], x))
        assert res.expected == len(ref) == 3
        assert res.complete is False
    for root in res.roots[res.certified]:    # none is spurious
        assert np.all(np.abs(res.lifted.evaluate_original(root)) <= 1e-10 * np.maximum(
            1.0, res.lifted.term_scale(root)))
