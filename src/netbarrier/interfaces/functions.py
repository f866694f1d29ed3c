"""The model grammar with functions (SPEC 2.5.3): text to a polynomial or an expression tree, never ``eval``.

::

    expr   := term (("+" | "-") term)*
    term   := unary (("*" | "/") unary)*
    unary  := ("+" | "-") unary | power
    power  := atom (("^" | "**") exponent)?      exponent: a non-negative number literal
    atom   := NUMBER | NAME | FUNCTION "(" expr ("," expr)* ")" | "(" expr ")"

``FUNCTION`` is one of ``sin cos tan exp log sqrt tanh atan abs`` (one argument), ``min max``
(two or more) and ``piecewise(c, a, b)``: ``a`` where ``c >= 0``, else ``b``.  A text without
a function, a division by a non-constant or a non-integer power is a polynomial and goes through
:func:`netbarrier.interfaces.expressions.parse_polynomial` unchanged (its limits, its
result); any other becomes a :class:`~netbarrier.math.expression.Expression`, whose tree is
limited to :data:`MAX_NODES` nodes, parentheses and calls nested at most ``MAX_DEPTH`` deep and
:data:`MAX_TREE_DEPTH` levels (long sums and products are built balanced).  An unknown function, a
wrong number of arguments, an undeclared name: :class:`ExpressionError` naming the position.
Domain checks over the model's sets are :func:`check_domain`'s.
"""

from __future__ import annotations

import re
from functools import lru_cache
from typing import Mapping

import numpy as np

from ..math import Polynomial
from ..math.enclosure import domain_violation
from ..math.expression import FUNCTIONS, Expression, add, as_expression, call, mul, neg, used_indices
from .expressions import (MAX_DEPTH, MAX_EXPONENT, MAX_MAGNITUDE, ExpressionError, TokenStream,
                          parse_polynomial)

__all__ = ["MAX_NODES", "MAX_TREE_DEPTH", "parse_expression", "check_domain", "expression_from_json"]

MAX_NODES = 20_000
"""Largest number of nodes of one expression tree."""
MAX_TREE_DEPTH = 60
"""Deepest expression tree (sums and products are balanced; the closed loop nests a few, far below Python's
recursion limit)."""

_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
                    r"|(?P<op>\*\*|[-+*/^(),]))")


class _TreeParser(TokenStream):
    TOKEN = _TOKEN

    def __init__(self, text: str, variables, parameters: Mapping[str, float]):
        self.variables, self.parameters = tuple(variables), dict(parameters)
        self.nodes, self.polynomial = 0, True
        super().__init__(text)

    def node(self, value, where):
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise self.error(f"the expression has more than {MAX_NODES} nodes", where)
        return value

    def enter(self, where):
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise self.error(f"parentheses, calls and unary signs are nested more than {MAX_DEPTH} deep", where)

    def is_op(self, *ops):
        return self.peek()[0] == "op" and self.peek()[1] in ops

    def parse(self):
        if self.peek()[0] == "end":
            raise self.error("empty expression")
        value = self.expr()
        if self.peek()[0] != "end":
            raise self.error(f"unexpected {self.peek()[1]!r}")
        return value

    def balanced(self, items, build, where):
        """``items`` combined by ``build`` as a balanced tree (a long sum stays shallow)."""
        while len(items) > 1:
            items = [self.node(build(items[k], items[k + 1]), where) if k + 1 < len(items) else items[k]
                     for k in range(0, len(items), 2)]
        return items[0]

    def expr(self):
        start = self.peek()[2]
        terms = [self.term()]
        while self.is_op("+", "-"):
            _, op, where = self.take()
            rhs = self.term()
            terms.append(rhs if op == "+" else self.node(neg(rhs), where))
        return self.balanced(terms, add, start)

    def term(self):
        start = self.peek()[2]
        factors = [self.unary()]
        while self.is_op("*", "/"):
            _, op, where = self.take()
            rhs = self.unary()
            if op == "*":
                factors.append(rhs)
            else:
                if rhs[0] == "const" and rhs[1] == 0:
                    raise self.error("division by zero", where)
                if used_indices(rhs):  # a constant divisor (``x/(2/3)``, ``x/2^2``) keeps it a polynomial
                    self.polynomial = False
                factors = [self.node(("div", self.balanced(factors, mul, start), rhs), where)]
        return self.balanced(factors, mul, start)

    def unary(self):
        if self.is_op("+", "-"):
            _, op, where = self.take()
            self.enter(where)
            value = self.unary()
            self.depth -= 1
            return self.node(neg(value), where) if op == "-" else value
        return self.power()

    def power(self):
        base = self.atom()
        if self.is_op("^", "**"):
            self.take()
            kind, text, where = self.take()
            if kind != "num":
                raise self.error("exponents must be non-negative number literals", where)
            value = float(text)
            if value > MAX_EXPONENT:
                raise self.error(f"exponent {text} exceeds the limit {MAX_EXPONENT}", where)
            if value == int(value) and re.fullmatch(r"\d+", text):
                return self.node(("pow", base, int(value)), where)
            self.polynomial = False
            return self.node(("rpow", base, value), where)
        return base

    def atom(self):
        kind, text, where = self.take()
        if kind == "num":
            value = float(text)
            if not abs(value) <= MAX_MAGNITUDE:
                raise self.error(f"the number {text} is larger in magnitude than {MAX_MAGNITUDE:g}", where)
            return self.node(("const", value), where)
        if kind == "name":
            if self.is_op("("):
                return self.function(text, where)
            if text in self.variables:
                return self.node(("var", self.variables.index(text)), where)
            if text in self.parameters:
                return self.node(("const", float(self.parameters[text])), where)
            known = sorted(set(self.variables) | set(self.parameters))
            raise self.error(f"unknown name {text!r} (declared: {', '.join(known)})", where)
        if text == "(":
            self.enter(where)
            value = self.expr()
            if not self.is_op(")"):
                raise self.error("missing ')'")
            self.take()
            self.depth -= 1
            return value
        raise self.error(f"unexpected {text!r}" if text else "unexpected end of expression", where)

    def function(self, name, where):
        if name not in FUNCTIONS:
            raise self.error(f"unknown function {name!r} (allowed: {', '.join(FUNCTIONS)})", where)
        self.take()  # "("
        self.enter(where)
        args = [self.expr()]
        while self.is_op(","):
            self.take()
            args.append(self.expr())
        if not self.is_op(")"):
            raise self.error("missing ')' after the arguments of " + name)
        self.take()
        self.depth -= 1
        fewest, most = FUNCTIONS[name]
        if len(args) < fewest or (most is not None and len(args) > most):
            wanted = f"{fewest}" if fewest == most else f"at least {fewest}"
            raise self.error(f"{name} takes {wanted} argument{'s' if fewest != 1 or most != 1 else ''}, "
                             f"got {len(args)}", where)
        self.polynomial = False
        return self.node(call(name, *args), where)


def parse_expression(text: str, variables, parameters: Mapping[str, float] | None = None):
    """``text`` as a :class:`Polynomial` over ``variables`` when it is one (exactly as
    :func:`~netbarrier.interfaces.expressions.parse_polynomial` parses it), else as an
    :class:`Expression` (see the module docstring); ``parameters`` binds names to numbers."""
    if not isinstance(text, str):
        raise ExpressionError(f"an expression must be a string, got {type(text).__name__}")
    if _polynomial_text(text, tuple(variables), tuple(sorted(parameters or {}))):
        return parse_polynomial(text, variables, parameters)
    parser = _TreeParser(text, variables, parameters or {})
    root = parser.parse()
    if parser.polynomial:
        return parse_polynomial(text, variables, parameters)
    depth = _depth(root)
    if depth > MAX_TREE_DEPTH:
        raise ExpressionError(f"the expression tree is {depth} levels deep (limit {MAX_TREE_DEPTH}) in "
                              f"{text[:200]!r}")
    return Expression(tuple(variables), root)


def _depth(node) -> int:
    op = node[0]
    if op in ("const", "rconst", "var"):
        return 1
    children = node[2] if op == "call" else node[1:2] if op in ("pow", "rpow") else node[1:]
    return 1 + max((_depth(c) for c in children), default=0)


@lru_cache(maxsize=4096)
def _polynomial_text(text: str, variables: tuple, names: tuple) -> bool:
    """Whether ``text`` parses as a polynomial in ``variables`` with the parameters ``names`` (their values do
    not matter); False also when it does not parse (the caller's own parse then says why)."""
    try:
        parser = _TreeParser(text, variables, dict.fromkeys(names, 1.0))
        parser.parse()
    except ExpressionError:
        return False
    return parser.polynomial


def check_domain(expr, boxes: Mapping[str, tuple]) -> str | None:
    """Where ``expr`` (a :class:`Polynomial`: never) leaves a function's domain on the product of
    ``boxes`` (``name -> (lower, upper)`` for every variable it uses): the offending sub-expression and
    the reason, or None."""
    if isinstance(expr, Polynomial):
        return None
    lo = np.array([boxes[v][0] if v in boxes else -np.inf for v in expr.variables], float)
    hi = np.array([boxes[v][1] if v in boxes else np.inf for v in expr.variables], float)
    return domain_violation(expr, lo, hi)


def expression_from_json(data):
    """The law ``data`` saved by ``to_json``: a :class:`Polynomial` (exponents and coefficients) or an
    :class:`Expression` (its text, parsed again by this grammar)."""
    if isinstance(data, dict) and "expression" in data:
        result = parse_expression(str(data["expression"]), tuple(data["variables"]))
        return result if isinstance(result, Expression) else as_expression(result, tuple(data["variables"]))
    return Polynomial.from_json(data)
