"""Expression trees over named variables: the model grammar beyond polynomials (SPEC 2.5.3).

An :class:`Expression` is a tree of nested tuples (a *node*) over a variable tuple, built from

* ``("const", c)`` a float taken exactly, ``("rconst", q)`` an exact ``Fraction``, ``("var", j)``;
* ``("add", a, b)``, ``("mul", a, b)``, ``("div", a, b)``, ``("neg", a)``;
* ``("pow", a, k)`` an integer power ``k >= 0``, ``("rpow", a, p)`` a real power (``a >= 0``);
* ``("call", name, args)`` one of :data:`FUNCTIONS`: ``sin, cos, tan, exp, log, sqrt, tanh, atan,
  abs`` (one argument), ``min, max`` (two or more) and ``piecewise(c, a, b)`` (``a`` where
  ``c >= 0``, else ``b``).

Algorithms are functions or methods without hidden state: :meth:`Expression.evaluate` (floats,
vectorised over numpy arrays, for simulation), :meth:`Expression.compose`,
:meth:`Expression.diff` (almost everywhere; at a kink of ``abs``/``min``/``max``/``piecewise``
one side's derivative) and :func:`as_expression` (a :class:`Polynomial` as a tree).  Rigorous
enclosures over boxes are in :mod:`netbarrier.math.enclosure`.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from numbers import Real
from typing import Mapping

import numpy as np

from ..errors import PolynomialError
from .polynomial import Polynomial

__all__ = ["FUNCTIONS", "Expression", "as_expression", "is_expression", "used_indices", "const_node", "add", "mul",
           "neg", "call"]

FUNCTIONS = {"sin": (1, 1), "cos": (1, 1), "tan": (1, 1), "exp": (1, 1), "log": (1, 1), "sqrt": (1, 1),
             "tanh": (1, 1), "atan": (1, 1), "abs": (1, 1), "min": (2, None), "max": (2, None),
             "piecewise": (3, 3)}
"""The whitelisted functions and their ``(fewest, most)`` arguments (``None``: no upper limit)."""

ZERO, ONE = ("const", 0.0), ("const", 1.0)


def _const(value) -> tuple:
    if isinstance(value, Fraction):
        return ("const", float(value)) if Fraction(float(value)) == value else ("rconst", value)
    return ("const", float(value))


def _is_const(node) -> bool:
    return node[0] in ("const", "rconst")


def _exact(node) -> Fraction:
    return node[1] if node[0] == "rconst" else Fraction(node[1])


def add(a, b):
    """The node ``a + b`` (an exact zero is dropped)."""
    if _is_const(a) and _exact(a) == 0:
        return b
    if _is_const(b) and _exact(b) == 0:
        return a
    if _is_const(a) and _is_const(b):
        return _const(_exact(a) + _exact(b))
    return ("add", a, b)


def mul(a, b):
    """The node ``a * b`` (exact ones dropped, exact zeros absorb)."""
    for x, y in ((a, b), (b, a)):
        if _is_const(x) and _exact(x) == 1:
            return y
        if _is_const(x) and _exact(x) == 0:
            return ZERO
    if _is_const(a) and _is_const(b):
        return _const(_exact(a) * _exact(b))
    return ("mul", a, b)


def neg(a):
    """The node ``-a``."""
    return _const(-_exact(a)) if _is_const(a) else ("neg", a)


def call(name, *args):
    """The node ``name(args...)`` of a function of :data:`FUNCTIONS`."""
    return ("call", name, tuple(args))


def used_indices(node) -> set:
    """The variable indices that occur in the tree ``node``."""
    return _used(node, set())


def const_node(value) -> tuple:
    """The node of the number ``value``: ``("const", float)`` when it is a float exactly, else ``("rconst", q)``."""
    return _const(value)


def _poly_node(poly: Polynomial, index: Mapping[str, int]):
    total = ZERO
    for row, coef in zip(poly.exponents.tolist(), poly.coefficients.tolist()):
        term = _const(coef)
        for name, e in zip(poly.variables, row):
            if e:
                term = mul(term, ("var", index[name]) if e == 1 else ("pow", ("var", index[name]), int(e)))
        total = add(total, term)
    return total


def _reindex(node, mapping):
    """``node`` with every ``("var", j)`` replaced by ``mapping(j)`` (a node)."""
    op = node[0]
    if op == "var":
        return mapping(node[1])
    if op in ("const", "rconst"):
        return node
    if op in ("pow", "rpow"):
        return (op, _reindex(node[1], mapping), node[2])
    if op == "call":
        return ("call", node[1], tuple(_reindex(a, mapping) for a in node[2]))
    return (op,) + tuple(_reindex(a, mapping) for a in node[1:])


def _used(node, out: set):
    op = node[0]
    if op == "var":
        out.add(node[1])
    elif op == "call":
        for a in node[2]:
            _used(a, out)
    elif op in ("pow", "rpow"):
        _used(node[1], out)
    elif op not in ("const", "rconst"):
        for a in node[1:]:
            _used(a, out)
    return out


@dataclass(frozen=True, eq=False)
class Expression:
    """A non-polynomial expression over ``variables`` (see the module docstring for ``root``).

    Attributes
    ----------
    variables : tuple of str
        The variable names; ``("var", j)`` is ``variables[j]``.
    root : tuple
        The tree.
    """

    variables: tuple
    root: tuple

    is_polynomial = False
    __array_ufunc__ = None  # numpy scalars and arrays defer to the reflected operators below

    def __post_init__(self):
        object.__setattr__(self, "variables", tuple(self.variables))

    @property
    def degree(self) -> float:
        """``inf``: an expression is treated as of unbounded degree (it is not a polynomial)."""
        return float("inf")

    @property
    def nvars(self) -> int:
        """The number of variables."""
        return len(self.variables)

    def used_variables(self) -> tuple[str, ...]:
        """The variables that occur in the tree, in the order of ``variables``."""
        used = _used(self.root, set())
        return tuple(v for j, v in enumerate(self.variables) if j in used)

    def depends_on(self, name: str) -> bool:
        """Whether ``name`` occurs in the tree."""
        return name in self.used_variables()

    # ------------------------------------------------------------ structure
    def embed(self, variables) -> "Expression":
        """The same expression over ``variables`` (which must hold every used variable)."""
        variables = tuple(variables)
        missing = [v for v in self.used_variables() if v not in variables]
        if missing:
            raise PolynomialError(f"cannot embed into {list(variables)}: the expression uses {missing}")
        return Expression(variables, _reindex(self.root, lambda j: ("var", variables.index(self.variables[j]))))

    def compose(self, substitutes) -> "Expression":
        """Simultaneous substitution: ``substitutes`` maps every used variable's name (or gives, in order,
        one per variable) to a :class:`Polynomial`, an :class:`Expression` or a number, all over one
        variable tuple."""
        if not isinstance(substitutes, Mapping):
            substitutes = dict(zip(self.variables, substitutes))
        used = self.used_variables()
        missing = [v for v in used if v not in substitutes]
        if missing:
            raise PolynomialError(f"the substitution misses the variables {missing}")
        target = next((s.variables for s in substitutes.values() if isinstance(s, (Polynomial, Expression))), ())
        nodes = {}
        for name in used:
            s = substitutes[name]
            if isinstance(s, (Polynomial, Expression)) and tuple(s.variables) != tuple(target):
                raise PolynomialError("the substitutes of an expression must share one variable tuple")
            nodes[name] = as_expression(s, target).root
        return Expression(target, _reindex(self.root, lambda j: nodes[self.variables[j]]))

    def _lift(self, other):
        if isinstance(other, (Polynomial, Expression)):
            if tuple(other.variables) != self.variables:
                raise PolynomialError(f"cannot combine expressions over {list(self.variables)} and "
                                      f"{list(other.variables)}")
            return as_expression(other, self.variables).root
        if isinstance(other, (Real, np.ndarray)) and not isinstance(other, bool):
            return _const(float(other))
        return None

    def _binary(self, other, build, reflected=False):
        node = self._lift(other)
        if node is None:
            return NotImplemented
        return Expression(self.variables, build(node, self.root) if reflected else build(self.root, node))

    def __add__(self, other):
        return self._binary(other, add)

    def __radd__(self, other):
        return self._binary(other, add, True)

    def __sub__(self, other):
        return self._binary(other, lambda a, b: add(a, neg(b)))

    def __rsub__(self, other):
        return self._binary(other, lambda a, b: add(a, neg(b)), True)

    def __mul__(self, other):
        return self._binary(other, mul)

    def __rmul__(self, other):
        return self._binary(other, mul, True)

    def __neg__(self):
        return Expression(self.variables, neg(self.root))

    # ------------------------------------------------------------ floats
    def evaluate(self, points) -> np.ndarray:
        """Float values at many points: ``points`` of shape ``(k, nvars)`` (or ``(nvars,)``), or a mapping
        ``name -> array``.  Outside a function's domain the value is ``nan`` (``log`` of a negative ...)."""
        if isinstance(points, Mapping):
            arrays = np.broadcast_arrays(*[np.asarray(points[v], float) for v in self.variables])
            shape = arrays[0].shape if arrays else ()
            return np.broadcast_to(self.evaluate_arrays(arrays), shape).copy() if arrays else \
                self.evaluate_arrays([])
        pts = np.asarray(points, dtype=float)
        single = pts.ndim == 1
        pts = pts.reshape(1, -1) if single else pts
        if pts.ndim != 2 or pts.shape[1] != self.nvars:
            raise PolynomialError(f"points must have shape (k, {self.nvars}) for variables {list(self.variables)}")
        out = np.broadcast_to(self.evaluate_arrays([pts[:, j] for j in range(self.nvars)]), (pts.shape[0],))
        return float(out[0]) if single else np.array(out, dtype=float)

    __call__ = evaluate

    def evaluate_arrays(self, arrays):
        """Float values, ``arrays[j]`` holding the values of ``variables[j]`` (broadcast together)."""
        with np.errstate(all="ignore"):
            return np.asarray(_evaluate(self.root, arrays, {}), dtype=float)

    # ------------------------------------------------------------ calculus
    def diff(self, name: str) -> "Expression":
        """The partial derivative with respect to ``name`` (almost everywhere, see the module docstring)."""
        if name not in self.variables:
            raise PolynomialError(f"unknown variable {name!r}; expected one of {list(self.variables)}")
        return Expression(self.variables, _diff(self.root, self.variables.index(name)))

    def __str__(self) -> str:
        return _show(self.root, self.variables)

    def __repr__(self) -> str:
        return f"Expression({self.variables}, {self})"

    def to_json(self) -> dict:
        """A JSON image: the variables and the text of the tree (read back by the model grammar,
        :func:`netbarrier.interfaces.functions.expression_from_json`)."""
        return {"variables": list(self.variables), "expression": str(self)}

    def equals(self, other) -> bool:
        """Whether ``other`` is an expression over the same variables with the same printed tree."""
        return isinstance(other, Expression) and other.variables == self.variables and str(other) == str(self)


def is_expression(obj) -> bool:
    """Whether ``obj`` is a non-polynomial :class:`Expression`."""
    return isinstance(obj, Expression)


def as_expression(obj, variables) -> Expression:
    """``obj`` (an :class:`Expression`, a :class:`Polynomial` or a number) as an expression over ``variables``."""
    variables = tuple(variables)
    if isinstance(obj, Expression):
        return obj if obj.variables == variables else obj.embed(variables)
    if isinstance(obj, Polynomial):
        return Expression(variables, _poly_node(obj, {v: j for j, v in enumerate(variables)}))
    return Expression(variables, _const(obj))


_FLOAT = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log, "sqrt": np.sqrt,
          "tanh": np.tanh, "atan": np.arctan, "abs": np.abs}


def _evaluate(node, arrays, memo):
    key = id(node)
    if key in memo:
        return memo[key][1]
    op = node[0]
    if op == "const":
        value = node[1]
    elif op == "rconst":
        value = float(node[1])
    elif op == "var":
        value = arrays[node[1]]
    elif op == "add":
        value = _evaluate(node[1], arrays, memo) + _evaluate(node[2], arrays, memo)
    elif op == "mul":
        value = _evaluate(node[1], arrays, memo) * _evaluate(node[2], arrays, memo)
    elif op == "div":
        value = np.divide(_evaluate(node[1], arrays, memo), _evaluate(node[2], arrays, memo))
    elif op == "neg":
        value = -_evaluate(node[1], arrays, memo)
    elif op == "pow":
        value = np.power(_evaluate(node[1], arrays, memo), node[2]) if node[2] else 1.0
    elif op == "rpow":
        base = np.asarray(_evaluate(node[1], arrays, memo), float)
        value = np.where(base >= 0, np.power(np.abs(base), node[2]), np.nan)
    else:
        name, args = node[1], [_evaluate(a, arrays, memo) for a in node[2]]
        if name in _FLOAT:
            value = _FLOAT[name](args[0])
        elif name == "min":
            value = args[0]
            for a in args[1:]:
                value = np.minimum(value, a)
        elif name == "max":
            value = args[0]
            for a in args[1:]:
                value = np.maximum(value, a)
        else:
            value = np.where(np.asarray(args[0]) >= 0, args[1], args[2])
    memo[key] = (node, value)  # the node is kept so that its id stays unique during the evaluation
    return value


def _diff(node, j):
    op = node[0]
    if op in ("const", "rconst"):
        return ZERO
    if op == "var":
        return ONE if node[1] == j else ZERO
    if op == "add":
        return add(_diff(node[1], j), _diff(node[2], j))
    if op == "neg":
        return neg(_diff(node[1], j))
    if op == "mul":
        a, b = node[1], node[2]
        return add(mul(_diff(a, j), b), mul(a, _diff(b, j)))
    if op == "div":
        a, b = node[1], node[2]
        return ("div", add(mul(_diff(a, j), b), neg(mul(a, _diff(b, j)))), ("pow", b, 2))
    if op == "pow":
        a, k = node[1], node[2]
        if k == 0:
            return ZERO
        return mul(mul(_const(k), ("pow", a, k - 1) if k > 1 else ONE), _diff(node[1], j))
    if op == "rpow":
        a, p = node[1], node[2]
        return mul(mul(_const(p), ("rpow", a, p - 1)), _diff(a, j))
    name, args = node[1], node[2]
    if name in ("min", "max"):
        first, rest = args[0], (args[1] if len(args) == 2 else ("call", name, args[1:]))
        gap = add(rest, neg(first)) if name == "min" else add(first, neg(rest))
        return call("piecewise", gap, _diff(first, j), _diff(rest, j))
    if name == "piecewise":
        return call("piecewise", args[0], _diff(args[1], j), _diff(args[2], j))
    a = args[0]
    da = _diff(a, j)
    if da == ZERO:
        return ZERO
    outer = {"sin": lambda: call("cos", a), "cos": lambda: neg(call("sin", a)),
             "tan": lambda: add(ONE, ("pow", call("tan", a), 2)), "exp": lambda: call("exp", a),
             "log": lambda: ("div", ONE, a), "sqrt": lambda: ("div", _const(0.5), call("sqrt", a)),
             "tanh": lambda: add(ONE, neg(("pow", call("tanh", a), 2))),
             "atan": lambda: ("div", ONE, add(ONE, ("pow", a, 2))),
             "abs": lambda: call("piecewise", a, ONE, _const(-1.0))}[name]()
    return mul(outer, da)


_PREC = {"add": 1, "neg": 2, "mul": 2, "div": 2, "pow": 3, "rpow": 3}


def _show(node, variables, parent=0):
    op = node[0]
    if op == "const":
        return repr(node[1]) if node[1] >= 0 or parent == 0 else f"({node[1]!r})"
    if op == "rconst":
        text = f"{node[1].numerator}/{node[1].denominator}" if node[1].denominator != 1 else str(node[1].numerator)
        return f"({text})"
    if op == "var":
        return variables[node[1]]
    if op == "call":
        return f"{node[1]}({', '.join(_show(a, variables) for a in node[2])})"
    mine = _PREC[op]
    if op == "add":
        right = node[2]
        if right[0] == "neg":
            text = f"{_show(node[1], variables, 1)} - {_show(right[1], variables, 2)}"
        elif right[0] == "const" and right[1] < 0:
            text = f"{_show(node[1], variables, 1)} - {-right[1]!r}"
        else:
            text = f"{_show(node[1], variables, 1)} + {_show(right, variables, 1)}"
    elif op == "neg":
        text = f"-{_show(node[1], variables, 3)}"
    elif op in ("mul", "div"):
        sign = "*" if op == "mul" else "/"
        text = f"{_show(node[1], variables, 2)}{sign}{_show(node[2], variables, 3)}"
    else:
        text = f"{_show(node[1], variables, 4)}^{node[2]!r}"
    return f"({text})" if mine < parent or (op == "neg" and parent >= 2) else text
