"""A whitelisted grammar from text to polynomials (never ``eval``).

::

    expr   := term (("+" | "-") term)*
    term   := unary (("*" | "/") unary)*        "/" only by a constant
    unary  := ("+" | "-") unary | power
    power  := atom (("^" | "**") exponent)?     exponent: a non-negative integer literal
    atom   := NUMBER | NAME | "(" expr ")"

``NAME`` must be a declared variable or parameter; anything else (functions,
undeclared names, ``/`` by a variable, non-integer powers) is an
:class:`ExpressionError` that points at the offending position.
"""

from __future__ import annotations

import re
from functools import lru_cache
from typing import Mapping

import numpy as np

from ..errors import ModelError, PolynomialError
from ..poly import Polynomial

_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
                    r"|(?P<op>\*\*|[-+*/^()]))")


class ExpressionError(ModelError):
    """An expression is not a polynomial in the declared variables."""


class _Parser:
    def __init__(self, text: str, variables, parameters: Mapping[str, float]):
        self.text, self.variables, self.parameters = text, tuple(variables), dict(parameters)
        self.tokens = self._tokenize(text)
        self.pos = 0

    def _tokenize(self, text):
        tokens, i = [], 0
        while i < len(text):
            if text[i:].strip() == "":
                break
            m = _TOKEN.match(text, i)
            if not m or m.end() == i:
                raise self.error(f"unexpected character {text[i:].lstrip()[:1]!r}", i)
            kind = m.lastgroup
            tokens.append((kind, m.group(kind), m.start(kind)))
            i = m.end()
        tokens.append(("end", "", len(text)))
        return tokens

    def error(self, message, position=None):
        position = self.tokens[self.pos][2] if position is None else position
        return ExpressionError(f"{message} at position {position} in {self.text!r}")

    def peek(self):
        return self.tokens[self.pos]

    def take(self):
        tok = self.tokens[self.pos]
        if tok[0] != "end":
            self.pos += 1
        return tok

    def parse(self) -> Polynomial:
        if self.peek()[0] == "end":
            raise self.error("empty expression")
        value = self.expr()
        if self.peek()[0] != "end":
            raise self.error(f"unexpected {self.peek()[1]!r}")
        return value

    def expr(self):
        value = self.term()
        while self.peek()[1] in ("+", "-") and self.peek()[0] == "op":
            op = self.take()[1]
            rhs = self.term()
            value = value + rhs if op == "+" else value - rhs
        return value

    def term(self):
        value = self.unary()
        while self.peek()[0] == "op" and self.peek()[1] in ("*", "/"):
            _, op, where = self.take()
            rhs = self.unary()
            if op == "*":
                value = value * rhs
            else:
                if not rhs.is_constant():
                    raise self.error("division by a non-constant expression is not a polynomial", where)
                if rhs.constant_term() == 0:
                    raise self.error("division by zero", where)
                value = value * (1.0 / rhs.constant_term())
        return value

    def unary(self):
        if self.peek()[0] == "op" and self.peek()[1] in ("+", "-"):
            op = self.take()[1]
            value = self.unary()
            return -value if op == "-" else value
        return self.power()

    def power(self):
        base = self.atom()
        if self.peek()[0] == "op" and self.peek()[1] in ("^", "**"):
            self.take()
            kind, text, where = self.take()
            if kind != "num" or not re.fullmatch(r"\d+", text):
                raise self.error("exponents must be non-negative integer literals", where)
            if int(text) > MAX_EXPONENT:
                raise self.error(f"exponent {text} exceeds the limit {MAX_EXPONENT}", where)
            return base ** int(text)
        return base

    def atom(self):
        kind, text, where = self.take()
        if kind == "num":
            return Polynomial.constant(float(text), self.variables)
        if kind == "name":
            if self.peek()[1] == "(":
                raise self.error(f"function calls such as {text}(...) are not allowed", where)
            if text in self.variables:
                return Polynomial.variable(text, self.variables)
            if text in self.parameters:
                return Polynomial.constant(float(self.parameters[text]), self.variables)
            known = sorted(set(self.variables) | set(self.parameters))
            raise self.error(f"unknown name {text!r} (declared: {', '.join(known)})", where)
        if text == "(":
            value = self.expr()
            if self.peek()[1] != ")":
                raise self.error("missing ')'")
            self.take()
            return value
        raise self.error(f"unexpected {text!r}" if text else "unexpected end of expression", where)


MAX_EXPONENT = 64


def parse_polynomial(text: str, variables, parameters: Mapping[str, float] | None = None) -> Polynomial:
    """Parse ``text`` into a polynomial over ``variables`` (see module doc)."""
    if not isinstance(text, str):
        raise ExpressionError(f"an expression must be a string, got {type(text).__name__}")
    params = dict(parameters or {})
    if params:  # parse once per text with the parameters as symbols, then bind their values
        names = tuple(sorted(params))
        symbolic = _parse_symbolic(text, tuple(variables), names)
        if symbolic is not None:
            return _bind(symbolic, len(tuple(variables)), np.array([params[n] for n in names], dtype=float))
    try:
        return _Parser(text, variables, params).parse()
    except PolynomialError as exc:
        raise ExpressionError(f"{exc} in {text!r}") from None


@lru_cache(maxsize=4096)
def _parse_symbolic(text: str, variables: tuple, names: tuple) -> Polynomial | None:
    """``text`` over ``variables + names``, or None (a parameter divides, or any error: parse numerically)."""
    try:
        return _Parser(text, variables + names, {}).parse()
    except (ModelError, PolynomialError):
        return None


def _bind(poly: Polynomial, n_variables: int, values: np.ndarray) -> Polynomial:
    """Substitute the values of the trailing parameter columns."""
    exps = poly.exponents
    factors = np.prod(values[None, :] ** exps[:, n_variables:], axis=1) if values.size else 1.0
    return Polynomial(poly.variables[:n_variables], exps[:, :n_variables], poly.coefficients * factors)
