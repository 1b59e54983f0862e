"""The whitelist parser of polynomial strings (pmuse_opt.lifting.parser).

References
----------
* sympy's own parser (``parse_expr`` with ``convert_xor``) on *trusted* literals generated
  here from the grammar: the parsed system must have the same terms.
* Side effects: strings that would create a file, print or import if they were
  evaluated; the file must not exist afterwards and nothing may be printed.
"""

import re

import numpy as np
import pytest
import sympy
from hypothesis import given, settings
from hypothesis import strategies as st
from sympy.parsing.sympy_parser import convert_xor, parse_expr, standard_transformations

from pmuse_opt.errors import ModelError
from pmuse_opt.lifting import PolynomialSystem, lift, real_roots

X, Y = sympy.symbols("x y")


# ---------------------------------------------------------------------- no evaluation
def _injections(path):
    p = str(path)
    return [
        f'__import__("os").system("touch {p}")',
        f"open({p!r}, 'w')",
        f"x + open({p!r}, 'w').close()",
        f"x*__import__('pathlib').Path({p!r}).touch()",
        f"().__class__.__base__.__subclasses__() or open({p!r}, 'w')",
        f"(lambda: open({p!r}, 'w'))()",
        f"x.__class__",
        f"x + [open({p!r}, 'w')][0]",
        f"exec(\"open({p!r}, 'w')\")",
        f"eval(\"open({p!r}, 'w')\")",
        f"x; open({p!r}, 'w')",
        f"x if open({p!r}, 'w') else x",
        "Symbol('x')**2",
        "x**2 # comment",
        "__builtins__",
    ]


@pytest.mark.parametrize("k", range(15))
def test_injection_strings_are_refused_without_side_effect(tmp_path, capfd, k):
    path = tmp_path / "created_if_evaluated"
    text = _injections(path)[k]
    for entry in (lambda: lift(text, "x"), lambda: real_roots(text, "x"),
                  lambda: PolynomialSystem.from_equations(["x - 1", text], "x")):
        with pytest.raises(ModelError, match=r"position \d+"):
            entry()
    assert not path.exists()
    out, err = capfd.readouterr()
    assert "INJECTED" not in out + err


def test_the_issue_string_prints_nothing(capfd):
    with pytest.raises(ModelError, match=r"`__import__\(` at position 0 is a function call"):
        lift('__import__("os").system("echo INJECTED")', "x")
    out, err = capfd.readouterr()
    assert "INJECTED" not in out + err


@pytest.mark.parametrize("text, fragment", [
    ("x.__class__", "unexpected character `.` at position 1"),
    ("().__class__", "unexpected `)` at position 1"),
    ("lambda: x", "the name `lambda` at position 0 is not in `variables`"),
    ("open('f')", "`open(` at position 0 is a function call"),
    ("x + 'a'", "unexpected character `'` at position 4"),
    ("x, 1", "unexpected character `,` at position 1"),
    ("x[0]", "unexpected character `[` at position 1"),
    ("x - \u0663", "unexpected character `\u0663` at position 4"),   # Arabic-Indic three
    ("x - \uff13", "unexpected character `\uff13` at position 4"),   # fullwidth three
    ("_x + 1", "the name `_x` at position 0 is not in `variables`"),
    ("2x", "malformed number `2x` at position 0"),
    ("2 x", "unexpected `x` at position 2"),
    ("1e309*x", "the number `1e309` at position 0 is outside the floating-point range"),
    ("x + 1e", "malformed number `1e` at position 4"),
    ("x + 1.2.3", "malformed number `1.2.3` at position 4"),
    ("x + 0x10", "malformed number `0x10` at position 4"),
    ("x + 1_000", "malformed number `1_000` at position 4"),
    ("x**-1", "is not a non-negative integer"),
    ("x**0.5", "is not a non-negative integer"),
    ("x**(1/2)", "is not a non-negative integer"),
    ("x**2.0", "is not a non-negative integer"),
    ("2**x", "contains a variable"),
    ("1/(x + 1)", "division by `x + 1`"),
    ("x/0", "division by zero at position 1"),
    ("x + 0**-1", "zero to the negative power"),
    ("x + (1", "never closed"),
    ("x +", "ends early"),
    ("x = 1 == 2", "a second `==` at position 6"),
    ("x**2 ** 9**9**9", "floating-point range"),
    ("(" * 300 + "x" + ")" * 300, "nesting deeper than"),
    ("-" * 300 + "x", "signs in a row"),
    ("x!", "unexpected character `!`"),
    ("x % 2", "unexpected character `%`"),
    ("x // 2", "unexpected `/` at position 3"),
    ("1j*x", "malformed number `1j`"),
])
def test_tokens_outside_the_grammar_are_named_with_their_position(text, fragment):
    with pytest.raises(ModelError, match=re.escape(fragment)) as info:
        PolynomialSystem.from_equations(text, "x")
    assert "equation 0" in str(info.value)


def test_non_string_objects_are_not_read_from_their_text(tmp_path):
    path = tmp_path / "created_if_evaluated"

    class Sneaky:
        def __str__(self):
            return f"open({str(path)!r}, 'w')"

        __repr__ = __str__

    with pytest.raises(ModelError, match="equation 0"):
        PolynomialSystem.from_equations([Sneaky()], "x")
    assert not path.exists()
    # numbers and sympy expressions are accepted as they are
    ps = PolynomialSystem.from_equations([X**2 - 2, np.float64(0.5) * 0 + X - 1], "x")
    assert ps.terms == ((((2,), 1.0), ((0,), -2.0)), (((1,), 1.0), ((0,), -1.0)))
    assert PolynomialSystem.from_equations(3, "x").terms == ((((0,), 3.0),),)
    assert PolynomialSystem.from_equations(np.int64(-2), "x").terms == ((((0,), -2.0),),)


def test_variable_lists_are_not_parsed_by_sympy():
    with pytest.raises(ModelError, match="not a valid name"):
        PolynomialSystem.from_equations("x0", "x:2")
    with pytest.raises(ModelError, match="not a valid name"):
        PolynomialSystem.from_equations("x", "x (y)")
    ps = PolynomialSystem.from_equations("x*y - 1", " x ,y ")
    assert [str(v) for v in ps.variables] == ["x", "y"]


def test_declared_names_take_precedence_over_constants():
    ps = PolynomialSystem.from_equations("E*pi - 2", "E pi")
    assert ps.terms == ((((1, 1), 1.0), ((0, 0), -2.0)),)
    ps = PolynomialSystem.from_equations("x - pi*E", "x")
    np.testing.assert_allclose(ps.coefficients, [1.0, -np.pi * np.e], rtol=1e-15)


# ---------------------------------------------------------------------- same as sympy
_NUMBERS = st.one_of(st.integers(0, 40).map(str),
                     st.sampled_from(["0.5", "2.25", "1e-3", "3.5E2", ".75", "4.", "1e+2"]))


@st.composite
def _expressions(draw, depth=0):
    """A string of the grammar (numbers, x, y, + - * / ** ^, unary minus, parentheses)
    whose powers of variables stay small and whose divisions are by non-zero numbers."""
    if depth >= 3 or draw(st.booleans()):
        return draw(st.one_of(_NUMBERS, st.sampled_from(["x", "y", "pi", "E"])))
    kind = draw(st.sampled_from(["+", "-", "*", "/", "**", "^", "neg", "paren"]))
    a = draw(_expressions(depth + 1))
    if kind == "neg":
        return f"-{a}"
    if kind == "paren":
        return f"({a})"
    if kind in ("**", "^"):
        return f"({a}){kind}{draw(st.integers(0, 3))}"
    if kind == "/":
        return f"({a}) / {draw(st.integers(1, 9))}"
    b = draw(_expressions(depth + 1))
    return f"{a} {kind} {b}"


@settings(max_examples=100, deadline=None)
@given(_expressions(), _expressions(), st.sampled_from(["", "=", "=="]))
def test_the_parse_equals_sympys_parse_of_the_trusted_literal(lhs, rhs, eq):
    text = lhs if not eq else f"{lhs} {eq} {rhs}"
    # the reference: sympy's parser on a literal generated above (trusted)
    trusted = lhs if not eq else f"({lhs}) - ({rhs})"
    ref = parse_expr(trusted, local_dict={"x": X, "y": Y},
                     transformations=standard_transformations + (convert_xor,))
    ref_poly = sympy.Poly(sympy.expand(ref), X, Y)
    ref_terms = {e: float(c) for e, c in ref_poly.terms() if float(c) != 0.0}
    if not ref_terms:
        with pytest.raises(ModelError, match="identically zero"):
            PolynomialSystem.from_equations(text, "x y")
        return
    ps = PolynomialSystem.from_equations(text, "x y")
    got = dict(ps.terms[0])
    assert set(got) == set(ref_terms)
    scale = max(abs(v) for v in ref_terms.values())
    for e, c in ref_terms.items():
        np.testing.assert_allclose(got[e], c, rtol=1e-12, atol=1e-14 * scale)


@pytest.mark.parametrize("text, terms", [
    ("x^2 + y^2 = 4", {(2, 0): 1.0, (0, 2): 1.0, (0, 0): -4.0}),
    ("-x**2", {(2, 0): -1.0}),
    ("2**-1*x", {(1, 0): 0.5}),
    ("2**3**2 - x", {(0, 0): 512.0, (1, 0): -1.0}),  # right-associative: 2**(3**2)
    ("(x + y)**2 - x*x", {(1, 1): 2.0, (0, 2): 1.0}),
    ("3/7*x", {(1, 0): 3 / 7}),
    ("x - --+-y", {(1, 0): 1.0, (0, 1): 1.0}),
    ("1.5e2*x\t+\ny", {(1, 0): 150.0, (0, 1): 1.0}),
    ("0**0*x", {(1, 0): 1.0}),
])
def test_closed_forms(text, terms):
    ps = PolynomialSystem.from_equations(text, "x y")
    assert dict(ps.terms[0]) == pytest.approx(terms, rel=1e-15)
