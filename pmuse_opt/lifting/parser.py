r"""A whitelist parser of polynomial equations given as text; nothing is ever evaluated.

The text is split into tokens and read by recursive descent; the sympy expression is built
from the tokens with ``sympy.Integer``/``sympy.Float``/``sympy.Symbol`` and sympy
arithmetic, never by handing a string to ``eval``, ``sympify`` or ``parse_expr``.

Grammar (``x`` a declared variable, ``number`` a decimal literal)::

    equation := expr [("=" | "==") expr]         # "a = b" means a - b = 0
    expr     := term (("+" | "-") term)*
    term     := unary (("*" | "/") unary)*
    unary    := ("+" | "-")* power
    power    := atom [("**" | "^") unary]        # right-associative, binds tighter than
                                                 # unary minus: -x**2 = -(x**2)
    atom     := number | x | "pi" | "E" | "(" expr ")"
    number   := digits ["." digits] [("e" | "E") ["+" | "-"] digits]   (or ".5", "1.")

This is the grammar that ``sympy.parse_expr`` with ``convert_xor`` accepted for
polynomials before (same precedence and the same sympy numbers: an integer literal is a
``sympy.Integer``, a literal with a point or an exponent a ``sympy.Float`` of its text,
``3/7`` the ``Rational``), without implicit multiplication (``2x`` was and is refused).
Refused, with :class:`~pmuse_opt.errors.ModelError` naming the token and its 0-based
position in the text: any other character (``. , [ ] { } ' " ! < > % @ : ; # ...``), a name
that is not a declared variable (``pi``/``E`` excepted; ``I``, ``oo``, ``nan``, ``zoo`` with
the reason), a name followed by ``(`` (a call), a malformed number, a second ``=``, a
variable in an exponent or a denominator, a power of a variable that is not an integer in
``0 .. MAX_DEGREE``, a numeric power outside the floating-point range (``9**9**9``, checked
before sympy computes it), a literal outside the floating-point range (``1e309``), a
division by zero and nesting deeper than :data:`MAX_NESTING`.
"""

from __future__ import annotations

import math
import re

import sympy

from ..errors import ModelError

__all__ = ["parse_polynomial", "MAX_NESTING"]

#: Deepest nesting of parentheses, unary signs and powers accepted (a recursion guard).
MAX_NESTING = 64

#: ``|log|value||`` above which a numeric power is refused (a float is ``< e^709.8`` and
#: ``> e^-745``; ``9**9**9`` would take sympy minutes to compute exactly).
LOG_RANGE = 745.0

_NUMBER = re.compile(r"(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")  # ASCII digits only
_NAME = re.compile(r"[^\W\d]\w*")
_OPERATORS = ("**", "==", "+", "-", "*", "/", "^", "(", ")", "=")
_CONSTANTS = {"pi": sympy.pi, "E": sympy.E}
_REFUSED_NAMES = {
    "I": "the imaginary unit: complex coefficients are not supported",
    "oo": "infinity: a non-finite coefficient",
    "nan": "not a number: a non-finite coefficient",
    "zoo": "complex infinity: not a finite real coefficient",
}


def _tokens(text: str):
    """``[(kind, value, position)]`` with kind ``num``, ``name``, ``op``, ``end`` or ``bad``
    (a character outside the grammar or a malformed number, refused when the parser reaches
    it, so that ``sin(x, y)`` is reported as a call, not as a comma)."""
    out, i, n = [], 0, len(text)
    while i < n:
        ch = text[i]
        if ch.isspace():
            i += 1
            continue
        m = _NUMBER.match(text, i)
        if m and (ch in "0123456789" or ch == "."):
            j = m.end()
            if j < n and (text[j].isalnum() or text[j] in "_."):
                k = j
                while k < n and (text[k].isalnum() or text[k] in "_."):
                    k += 1
                out.append(("bad", f"malformed number `{text[i:k]}` at position {i}", i))
                i = k
                continue
            out.append(("num", m.group(), i))
            i = j
            continue
        m = _NAME.match(text, i)
        if m:
            out.append(("name", m.group(), i))
            i = m.end()
            continue
        for op in _OPERATORS:
            if text.startswith(op, i):
                out.append(("op", op, i))
                i += len(op)
                break
        else:
            out.append(("bad", f"unexpected character `{ch}` at position {i}", i))
            i += 1
    out.append(("end", "", n))
    return out


def _log_abs(value) -> float:
    """``log |value|`` of a sympy number without computing huge values (``-inf`` at 0)."""
    if isinstance(value, sympy.Integer):
        v = abs(int(value))
        return math.log(v) if v else -math.inf
    if isinstance(value, sympy.Rational):
        return math.log(abs(int(value.p))) - math.log(int(value.q))
    v = abs(complex(value.evalf()))
    return math.log(v) if v else -math.inf


class _Parser:
    def __init__(self, k: int, text: str, variables: tuple, max_degree: int):
        self.k, self.text, self.max_degree = k, text, max_degree
        self.names = {str(v): v for v in variables}
        self.varset = frozenset(variables)
        self.toks = _tokens(text)
        self.pos = 0
        self.depth = 0

    # ---------------------------------------------------------------- errors
    def fail(self, what: str, parse: bool = False, polynomial: bool = False):
        head = (f"equation {self.k} ({self.text!r}) could not be parsed as a polynomial: "
                if parse else f"equation {self.k} ({self.text!r}) is not a polynomial: "
                if polynomial else f"equation {self.k} ({self.text!r}): ")
        raise ModelError(head + what + " (accepted: numbers, the variables "
                         f"{sorted(self.names)}, pi, E, + - * / ** ^, parentheses and one =)")

    def unexpected(self, tok):
        kind, value, where = tok
        if kind == "end":
            self.fail(f"the text ends early (position {where})", parse=True)
        if kind == "bad":
            self.fail(value, parse=True)
        self.fail(f"unexpected `{value}` at position {where}", parse=True)

    # ---------------------------------------------------------------- helpers
    def peek(self):
        return self.toks[self.pos]

    def take(self):
        tok = self.toks[self.pos]
        self.pos += 1
        return tok

    def is_op(self, *ops) -> bool:
        kind, value, _ = self.peek()
        return kind == "op" and value in ops

    def enter(self, where: int):
        self.depth += 1
        if self.depth > MAX_NESTING:
            self.fail(f"nesting deeper than {MAX_NESTING} levels at position {where}",
                      parse=True)

    def has_variables(self, expr) -> bool:
        return bool(expr.free_symbols & self.varset)

    # ---------------------------------------------------------------- grammar
    def equation(self):
        lhs = self.expr()
        if self.is_op("=", "=="):
            self.take()
            rhs = self.expr()
            if self.is_op("=", "=="):
                kind, value, where = self.peek()
                self.fail(f"a second `{value}` at position {where} (one equation per "
                          "string)", parse=True)
            lhs = lhs - rhs
        if self.peek()[0] != "end":
            self.unexpected(self.peek())
        return lhs

    def expr(self):
        out = self.term()
        while self.is_op("+", "-"):
            op = self.take()[1]
            rhs = self.term()
            out = out + rhs if op == "+" else out - rhs
        return out

    def term(self):
        out = self.unary()
        while self.is_op("*", "/"):
            _, op, where = self.take()
            rhs = self.unary()
            if op == "*":
                out = out * rhs
                continue
            if self.has_variables(rhs):
                self.fail(f"division by `{rhs}` (an expression in the variables) at position "
                          f"{where}", polynomial=True)
            if rhs.is_zero:
                self.fail(f"division by zero at position {where}")
            out = out / rhs
        return out

    def unary(self):
        sign, count = 1, 0
        while self.is_op("+", "-"):
            _, op, where = self.take()
            count += 1
            if count > MAX_NESTING:
                self.fail(f"more than {MAX_NESTING} signs in a row at position {where}",
                          parse=True)
            if op == "-":
                sign = -sign
        out = self.power()
        return -out if sign < 0 else out

    def power(self):
        base = self.atom()
        if not self.is_op("**", "^"):
            return base
        _, op, where = self.take()
        self.enter(where)
        expo = self.unary()
        self.depth -= 1
        return self.raise_to(base, expo, op, where)

    def raise_to(self, base, expo, op, where):
        if self.has_variables(expo):
            self.fail(f"the exponent `{expo}` of `{op}` at position {where} contains a "
                      "variable", polynomial=True)
        if self.has_variables(base):
            if not isinstance(expo, sympy.Integer) or expo < 0:
                self.fail(f"the power `{op} {expo}` at position {where} is not a "
                          "non-negative integer", polynomial=True)
            if int(expo) > self.max_degree:
                self.fail(f"the power `{op} {expo}` at position {where} has degree {expo}; "
                          f"at most MAX_DEGREE = {self.max_degree} is accepted")
            return base ** expo
        # a number to a numeric power: refuse before sympy computes a huge value
        if expo.is_real is False or base.is_real is False:
            return base ** expo  # complex: refused as a complex coefficient later
        if base.is_zero:
            if expo.is_negative:
                self.fail(f"zero to the negative power {expo} at position {where} (a "
                          "division by zero)")
            return base ** expo
        try:
            size = float(abs(expo)) * _log_abs(base)
        except (TypeError, ValueError, OverflowError):
            size = math.inf
        if math.isnan(size) or abs(size) > LOG_RANGE:
            self.fail(f"the number `({base}){op}({expo})` at position {where} is outside the "
                      "floating-point range (a non-finite coefficient)")
        return base ** expo

    def atom(self):
        kind, value, where = tok = self.take()
        if kind == "num":
            if any(c in value for c in ".eE"):
                try:
                    finite = math.isfinite(float(value))
                except OverflowError:
                    finite = False
                if not finite:
                    self.fail(f"the number `{value}` at position {where} is outside the "
                              "floating-point range (a non-finite coefficient)")
                return sympy.Float(value)
            if len(value) > 400:  # 10**400 > the largest float
                self.fail(f"the integer at position {where} ({len(value)} digits) is outside "
                          "the floating-point range (a non-finite coefficient)")
            return sympy.Integer(int(value))
        if kind == "name":
            if self.is_op("("):
                self.fail(f"`{value}(` at position {where} is a function call (a name "
                          "followed by `(`)", polynomial=True)
            if value in self.names:
                return self.names[value]
            if value in _CONSTANTS:
                return _CONSTANTS[value]
            if value in _REFUSED_NAMES:
                self.fail(f"`{value}` at position {where} is {_REFUSED_NAMES[value]}")
            self.fail(f"the name `{value}` at position {where} is not in `variables` "
                      f"{sorted(self.names)}")
        if kind == "op" and value == "(":
            self.enter(where)
            inner = self.expr()
            if not self.is_op(")"):
                tok2 = self.peek()
                if tok2[0] == "end":
                    self.fail(f"the `(` at position {where} is never closed", parse=True)
                self.unexpected(tok2)
            self.take()
            self.depth -= 1
            return inner
        self.unexpected(tok)


def parse_polynomial(k: int, text: str, variables: tuple, max_degree: int):
    """The sympy expression ``lhs - rhs`` of equation ``k`` given as ``text``.

    Parameters
    ----------
    k : int
        Index of the equation (named in every message).
    text : str
        The equation (grammar in the module docstring).
    variables : tuple of sympy.Symbol
        The declared unknowns; their names are the only names accepted besides ``pi`` and
        ``E`` (a variable named ``pi`` or ``E`` takes precedence).
    max_degree : int
        Largest power of an expression in the variables.

    Returns
    -------
    sympy.Expr
        Built by sympy arithmetic on ``Integer``, ``Float``, ``Symbol``, ``pi`` and ``E``.

    Raises
    ------
    ModelError
        Anything outside the grammar, naming the token and its 0-based position.
    """
    return _Parser(k, text, variables, max_degree).equation()
