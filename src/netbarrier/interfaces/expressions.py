"""A whitelisted grammar from text to polynomials (never ``eval``).

::

    expr   := term (("+" | "-") term)*
    term   := unary (("*" | "/") unary)*        "/" only by a constant
    unary  := ("+" | "-") unary | power
    power  := atom (("^" | "**") exponent)?     exponent: a non-negative integer literal
    atom   := NUMBER | NAME | "(" expr ")"

``NAME`` must be a declared variable or parameter; anything else (functions,
undeclared names, ``/`` by a variable, non-integer powers) is an
:class:`ExpressionError` that points at the offending position.  Model files are read through
:func:`netbarrier.interfaces.functions.parse_expression`, which sends every polynomial text here
and builds an expression tree (SPEC 2.5.3) for the others.

Limits (README "Limits"), checked *before* any work that could exhaust memory or time:
at most :data:`MAX_LENGTH` characters, :data:`MAX_DEPTH` nested parentheses and unary
signs, literals and expanded coefficients of magnitude at most :data:`MAX_MAGNITUDE`,
exponents at most :data:`MAX_EXPONENT`, total degree at most :data:`MAX_DEGREE`.  A product
or power is estimated first (a product of ``a`` and ``b`` terms has at most ``a b`` terms and
at most ``C(n + d, d)``, the number of monomials of degree ``<= d`` in its ``n`` variables);
one above :data:`MAX_TERMS` terms, a product needing more than :data:`MAX_PRODUCT` term
products, or an expression needing more than :data:`MAX_WORK` in all, is refused.
"""

from __future__ import annotations

import math
import re
from functools import lru_cache
from typing import Mapping

import numpy as np

from ..errors import ModelError, PolynomialError
from ..math import Polynomial

_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
                    r"|(?P<op>\*\*|[-+*/^()]))")


class ExpressionError(ModelError):
    """An expression is not a polynomial in the declared variables."""


MAX_LENGTH = 10_000       # characters of one expression
MAX_DEPTH = 64            # nested parentheses and unary signs
MAX_EXPONENT = 64         # largest literal exponent
MAX_DEGREE = 64           # total degree of the expression and of every sub-expression
MAX_MAGNITUDE = 1e12      # largest |literal| and |coefficient| of the expansion
MAX_TERMS = 10_000        # terms of the expansion and of every sub-expression (estimated before expanding)
MAX_PRODUCT = 1_000_000   # term products of one multiplication
MAX_WORK = 10_000_000     # term products and sums of one whole expression


class TokenStream:
    """The tokens of one expression text and the reading position, shared by both grammars (this module's
    polynomials and :mod:`~netbarrier.interfaces.functions`' trees): the length limit, the tokenizer (the
    class's ``TOKEN`` pattern), positioned errors, :meth:`peek` and :meth:`take`.

    Parameters
    ----------
    text : str
        The expression (at most :data:`MAX_LENGTH` characters).
    """

    TOKEN = _TOKEN

    def __init__(self, text: str):
        self.text = text
        if len(text) > MAX_LENGTH:
            raise ExpressionError(f"the expression has {len(text)} characters (limit {MAX_LENGTH}): "
                                  f"{text[:40]!r}...")
        self.pos, self.depth = 0, 0
        self.tokens = self._tokenize(text)

    def _tokenize(self, text):
        tokens, i, end = [], 0, len(text.rstrip())
        while i < end:
            m = self.TOKEN.match(text, i)
            if not m or m.end() == i:
                raise self.error(f"unexpected character {text[i:].lstrip()[:1]!r}", i)
            kind = m.lastgroup
            tokens.append((kind, m.group(kind), m.start(kind)))
            i = m.end()
        tokens.append(("end", "", len(text)))
        return tokens

    def error(self, message, position=None) -> ExpressionError:
        """An :class:`ExpressionError` with ``message`` at ``position`` (default: the current token's)."""
        position = self.tokens[self.pos][2] if position is None else position
        shown = self.text if len(self.text) <= 200 else self.text[:200] + "..."
        return ExpressionError(f"{message} at position {position} in {shown!r}")

    def peek(self):
        """The current token ``(kind, text, position)``."""
        return self.tokens[self.pos]

    def take(self):
        """The current token, moving past it (the end token stays)."""
        tok = self.tokens[self.pos]
        if tok[0] != "end":
            self.pos += 1
        return tok


class _Parser(TokenStream):
    def __init__(self, text: str, variables, parameters: Mapping[str, float]):
        self.variables, self.parameters = tuple(variables), dict(parameters)
        self.work = 0
        super().__init__(text)

    def enter(self, where):
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise self.error(f"parentheses and unary signs are nested more than {MAX_DEPTH} deep", where)

    # --------------------------------------------------- sized arithmetic (estimated before expanding)
    def spend(self, amount, where):
        self.work += amount
        if self.work > MAX_WORK:
            raise self.error(f"expanding the expression needs more than {MAX_WORK:.0e} term operations "
                             f"(limit {MAX_WORK:.0e})", where)

    def add(self, a, b, where):
        self.spend(a.nterms + b.nterms, where)
        return a + b

    def sub(self, a, b, where):
        self.spend(a.nterms + b.nterms, where)
        return a - b

    def mul(self, a, b, where):
        if a.is_zero() or b.is_zero():
            return a * b
        degree = a.degree + b.degree
        if degree > MAX_DEGREE:
            raise self.error(f"the product has degree {degree} (limit {MAX_DEGREE})", where)
        pairs = a.nterms * b.nterms
        used = int(np.count_nonzero(a.exponents.any(axis=0) | b.exponents.any(axis=0)))
        estimate = min(pairs, math.comb(used + degree, degree))
        if estimate > MAX_TERMS:
            raise self.error(f"the product would have up to {estimate} terms (limit {MAX_TERMS})", where)
        if pairs > MAX_PRODUCT:
            raise self.error(f"the product needs {pairs} term products (limit {MAX_PRODUCT})", where)
        self.spend(pairs, where)
        return a * b

    def pow(self, base, k, where):
        if k == 0 or base.is_zero() or base.nterms == 1 and k == 1:
            return base ** k
        degree = base.degree * k
        if degree > MAX_DEGREE:
            raise self.error(f"the power has degree {degree} (limit {MAX_DEGREE})", where)
        used = int(np.count_nonzero(base.exponents.any(axis=0)))
        estimate = min(math.comb(used + degree, degree), math.comb(base.nterms + k - 1, k))
        if estimate > MAX_TERMS:
            raise self.error(f"the power would have up to {estimate} terms (limit {MAX_TERMS})", where)
        if base.nterms == 1:  # a monomial: no expansion
            return base ** k
        result = base
        for _ in range(k - 1):  # one factor at a time: each step needs (terms so far) x (terms of base)
            result = self.mul(result, base, where)
        return result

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
            _, op, where = self.take()
            rhs = self.term()
            value = self.add(value, rhs, where) if op == "+" else self.sub(value, rhs, where)
        return value

    def term(self):
        value = self.unary()
        while self.peek()[0] == "op" and self.peek()[1] in ("*", "/"):
            _, op, where = self.take()
            rhs = self.unary()
            if op == "*":
                value = self.mul(value, rhs, where)
            else:
                if not rhs.is_constant():
                    raise self.error("division by a non-constant expression is not a polynomial", where)
                if rhs.constant_term() == 0:
                    raise self.error("division by zero", where)
                value = value * (1.0 / rhs.constant_term())
        return value

    def unary(self):
        if self.peek()[0] == "op" and self.peek()[1] in ("+", "-"):
            _, op, where = self.take()
            self.enter(where)
            value = self.unary()
            self.depth -= 1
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
            return self.pow(base, int(text), where)
        return base

    def atom(self):
        kind, text, where = self.take()
        if kind == "num":
            value = float(text)
            if not abs(value) <= MAX_MAGNITUDE:
                raise self.error(f"the number {text} is larger in magnitude than {MAX_MAGNITUDE:g}", where)
            return Polynomial.constant(value, self.variables)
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
            self.enter(where)
            value = self.expr()
            if self.peek()[1] != ")":
                raise self.error("missing ')'")
            self.take()
            self.depth -= 1
            return value
        raise self.error(f"unexpected {text!r}" if text else "unexpected end of expression", where)


def parse_polynomial(text: str, variables, parameters: Mapping[str, float] | None = None) -> Polynomial:
    """Parse ``text`` into a polynomial over ``variables`` (see module doc).

    ``parameters`` maps names to numbers bound as constants (a type's ``[types.X.parameters]``);
    a name that is neither a variable nor a parameter is an :class:`ExpressionError`."""
    if not isinstance(text, str):
        raise ExpressionError(f"an expression must be a string, got {type(text).__name__}")
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is detected and reported, never warned
        return _parse(text, variables, parameters)


def _parse(text: str, variables, parameters) -> Polynomial:
    params = dict(parameters or {})
    poly = None
    if params:  # parse once per text with the parameters as symbols, then bind their values
        names = tuple(sorted(params))
        symbolic = _parse_symbolic(text, tuple(variables), names)
        if symbolic is not None:
            try:
                poly = _bind(symbolic, len(tuple(variables)), np.array([params[n] for n in names], dtype=float))
            except (PolynomialError, FloatingPointError):
                poly = None  # overflow: the numeric parse below says where
    if poly is None:
        try:
            poly = _Parser(text, variables, params).parse()
        except PolynomialError as exc:
            raise ExpressionError(f"{exc} in {_shown(text)}") from None
    if poly.nterms:
        largest = float(np.max(np.abs(poly.coefficients)))
        if not largest <= MAX_MAGNITUDE:
            raise ExpressionError(f"the expansion has a coefficient of magnitude {largest:.3g} (limit "
                                  f"{MAX_MAGNITUDE:g}) in {_shown(text)}")
    return poly


def _shown(text: str) -> str:
    return repr(text if len(text) <= 200 else text[:200] + "...")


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
    with np.errstate(over="raise", invalid="raise"):
        factors = np.prod(values[None, :] ** exps[:, n_variables:], axis=1) if values.size else 1.0
    return Polynomial(poly.variables[:n_variables], exps[:, :n_variables], poly.coefficients * factors)
