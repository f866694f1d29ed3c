"""Sparse multivariate polynomials with float coefficients over named variables.

A :class:`Polynomial` is an exponent matrix (canonical graded-lex order, no
duplicate rows) plus a coefficient vector with no zeros.  Arithmetic between two
polynomials requires the *same* variable tuple; use :meth:`Polynomial.embed` to
move one into a larger space.  This is deliberate: silently unioning variable
sets hides modelling mistakes.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Real
from typing import Mapping

import numpy as np

from ..errors import PolynomialError, PolynomialTypeError, VariableMismatchError
from .monomials import as_exponents, grlex_order, unique_rows


def check_variables(variables) -> tuple[str, ...]:
    """Validate ``variables`` (a name or a sequence of names): distinct, non-empty identifier strings; returns the tuple."""
    if isinstance(variables, str):
        variables = (variables,)
    out = tuple(variables)
    for name in out:
        if not isinstance(name, str) or not name:
            raise PolynomialError(f"variable names must be non-empty strings, got {name!r}")
    if len(set(out)) != len(out):
        dup = sorted({v for v in out if out.count(v) > 1})
        raise PolynomialError(f"variable names must be distinct, repeated: {dup}")
    return out


def require_same_variables(left, right) -> None:
    """Raise VariableMismatchError unless the variable tuples ``left`` and ``right`` are identical (same names, same order)."""
    if left != right:
        raise VariableMismatchError(
            f"polynomials over different variables {list(left)} and {list(right)}; "
            f"embed both into one space with .embed(...) first"
        )


def merge_terms(exponents: np.ndarray, coefficients: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum duplicate rows of ``exponents`` (with their ``coefficients``), sort canonically and drop zero coefficients."""
    uniq, inverse = unique_rows(exponents)
    summed = np.bincount(inverse, weights=coefficients, minlength=uniq.shape[0])
    keep = summed != 0.0
    return uniq[keep], summed[keep]


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False, repr=False)
class Polynomial:
    """``sum_t coefficients[t] * prod_j variables[j] ** exponents[t, j]``.

    Parameters
    ----------
    variables : tuple of str
        Names of the indeterminates, in column order of ``exponents``.
    exponents : array_like of int, shape (terms, len(variables))
        Non-negative multi-indices.  Duplicates are summed.
    coefficients : array_like of float, shape (terms,)
        Finite coefficients.  Zero terms are dropped.
    """

    variables: tuple[str, ...]
    exponents: np.ndarray
    coefficients: np.ndarray

    def __post_init__(self):
        variables = check_variables(self.variables)
        exps = as_exponents(self.exponents, len(variables))
        coefs = np.asarray(self.coefficients, dtype=float).reshape(-1)
        if coefs.shape[0] != exps.shape[0]:
            raise PolynomialError(
                f"{exps.shape[0]} exponent rows but {coefs.shape[0]} coefficients"
            )
        if not np.all(np.isfinite(coefs)):
            raise PolynomialError("polynomial coefficients must be finite (no NaN or inf)")
        exps, coefs = merge_terms(exps, coefs)
        object.__setattr__(self, "variables", variables)
        object.__setattr__(self, "exponents", _frozen(exps))
        object.__setattr__(self, "coefficients", _frozen(coefs))

    # ------------------------------------------------------------------ builders
    @classmethod
    def _canonical(cls, variables, exponents, coefficients) -> "Polynomial":
        """Build from data already canonical (internal fast path, no checks)."""
        obj = object.__new__(cls)
        object.__setattr__(obj, "variables", variables)
        object.__setattr__(obj, "exponents", _frozen(exponents))
        object.__setattr__(obj, "coefficients", _frozen(coefficients))
        return obj

    @classmethod
    def _merged(cls, variables, exponents, coefficients) -> "Polynomial":
        if not np.all(np.isfinite(coefficients)):
            raise PolynomialError("polynomial coefficients overflowed to inf or NaN")
        exps, coefs = merge_terms(exponents, coefficients)
        return cls._canonical(variables, exps, coefs)

    @classmethod
    def zero(cls, variables) -> "Polynomial":
        """The zero polynomial over ``variables`` (no terms)."""
        variables = check_variables(variables)
        return cls._canonical(variables, np.zeros((0, len(variables)), np.int64), np.zeros(0))

    @classmethod
    def constant(cls, value: float, variables) -> "Polynomial":
        """The constant polynomial ``value`` (finite) over ``variables``."""
        variables = check_variables(variables)
        if value == 0:
            return cls.zero(variables)
        value = float(value)
        if not np.isfinite(value):
            raise PolynomialError("polynomial coefficients must be finite (no NaN or inf)")
        return cls._canonical(variables, np.zeros((1, len(variables)), np.int64), np.array([value]))

    @classmethod
    def variable(cls, name: str, variables) -> "Polynomial":
        """The polynomial ``name`` inside the variable space ``variables``."""
        variables = check_variables(variables)
        if name not in variables:
            raise PolynomialError(f"unknown variable {name!r}; expected one of {list(variables)}")
        row = np.zeros((1, len(variables)), np.int64)
        row[0, variables.index(name)] = 1
        return cls._canonical(variables, row, np.array([1.0]))

    @classmethod
    def from_terms(cls, variables, terms: Mapping[tuple, float]) -> "Polynomial":
        """Build over ``variables`` from ``terms``, a mapping ``{exponent tuple: coefficient}``."""
        variables = check_variables(variables)
        if not terms:
            return cls.zero(variables)
        exps = [tuple(k) for k in terms]
        return cls(variables, np.array(exps).reshape(len(exps), len(variables)), list(terms.values()))

    # ---------------------------------------------------------------- properties
    @property
    def nvars(self) -> int:
        """The number of variables."""
        return len(self.variables)

    @property
    def nterms(self) -> int:
        """The number of (nonzero) terms."""
        return self.coefficients.shape[0]

    @property
    def degree(self) -> int:
        """Total degree (``-1`` for the zero polynomial)."""
        return int(self.exponents.sum(axis=1).max()) if self.nterms else -1

    def degree_in(self, name: str) -> int:
        """Degree in the variable ``name`` (``-1`` for the zero polynomial)."""
        j = self._index(name)
        return int(self.exponents[:, j].max()) if self.nterms else -1

    def is_zero(self) -> bool:
        """Whether the polynomial has no terms."""
        return self.nterms == 0

    def is_constant(self) -> bool:
        """Whether the polynomial is a constant (zero included)."""
        return self.nterms == 0 or (self.nterms == 1 and not self.exponents.any())

    def constant_term(self) -> float:
        """The coefficient of the monomial ``1`` (0.0 if absent)."""
        if self.nterms and not self.exponents[0].any():
            return float(self.coefficients[0])
        return 0.0

    def coefficient(self, exponent) -> float:
        """Coefficient of the monomial with multi-index ``exponent`` (one entry per variable; 0.0 if absent)."""
        row = as_exponents(np.asarray(exponent).reshape(1, -1), self.nvars)
        hits = np.nonzero(np.all(self.exponents == row, axis=1))[0]
        return float(self.coefficients[hits[0]]) if hits.size else 0.0

    def used_variables(self) -> tuple[str, ...]:
        """The variables that appear with a positive exponent, in order."""
        used = self.exponents.any(axis=0) if self.nterms else np.zeros(self.nvars, bool)
        return tuple(v for v, u in zip(self.variables, used) if u)

    def terms(self) -> dict[tuple, float]:
        """``{exponent tuple: coefficient}`` of every term (the inverse of :meth:`from_terms`)."""
        return {tuple(e): float(c) for e, c in zip(self.exponents.tolist(), self.coefficients)}

    def to_json(self) -> dict:
        """``{"variables", "exponents", "coefficients"}`` with full-precision floats (JSON round-trips exactly)."""
        return {"variables": list(self.variables), "exponents": self.exponents.tolist(),
                "coefficients": [float(c) for c in self.coefficients]}

    @classmethod
    def from_json(cls, data) -> "Polynomial":
        """The inverse of :meth:`to_json` (extra keys of ``data`` are ignored)."""
        return cls(tuple(data["variables"]), data["exponents"], data["coefficients"])

    def _index(self, name: str) -> int:
        try:
            return self.variables.index(name)
        except ValueError:
            raise PolynomialError(
                f"unknown variable {name!r}; expected one of {list(self.variables)}"
            ) from None

    # ---------------------------------------------------------------- arithmetic
    def _coerce(self, other) -> "Polynomial":
        if isinstance(other, Polynomial):
            require_same_variables(self.variables, other.variables)
            return other
        if isinstance(other, Real) and not isinstance(other, bool):
            return Polynomial.constant(float(other), self.variables)
        if isinstance(other, np.ndarray) and other.ndim == 0:
            return Polynomial.constant(float(other), self.variables)
        raise PolynomialTypeError(f"cannot combine a Polynomial with {type(other).__name__}")

    def __add__(self, other):
        if not isinstance(other, (Polynomial, Real, np.ndarray)):
            return NotImplemented  # e.g. a ParametricPolynomial: its reflected operator combines the two
        other = self._coerce(other)
        return Polynomial._merged(
            self.variables,
            np.vstack([self.exponents, other.exponents]),
            np.concatenate([self.coefficients, other.coefficients]),
        )

    __radd__ = __add__

    def __neg__(self):
        return Polynomial._canonical(self.variables, self.exponents, -self.coefficients)

    def __sub__(self, other):
        if not isinstance(other, (Polynomial, Real, np.ndarray)):
            return NotImplemented
        return self + (-self._coerce(other))

    def __rsub__(self, other):
        return self._coerce(other) - self

    def __mul__(self, other):
        if not isinstance(other, (Polynomial, Real, np.ndarray)):
            return NotImplemented
        if isinstance(other, Real) and not isinstance(other, bool):
            if other == 0:
                return Polynomial.zero(self.variables)
            if not np.isfinite(other):
                raise PolynomialError("cannot scale a polynomial by a non-finite number")
            return Polynomial._canonical(self.variables, self.exponents, self.coefficients * float(other))
        other = self._coerce(other)
        if self.nterms == 0 or other.nterms == 0:
            return Polynomial.zero(self.variables)
        exps = (self.exponents[:, None, :] + other.exponents[None, :, :]).reshape(-1, self.nvars)
        with np.errstate(over="ignore", invalid="ignore"):
            coefs = np.multiply.outer(self.coefficients, other.coefficients).reshape(-1)
        return Polynomial._merged(self.variables, exps, coefs)

    __rmul__ = __mul__

    def __truediv__(self, other):
        if isinstance(other, Real) and not isinstance(other, bool) and other != 0:
            return self * (1.0 / float(other))
        raise PolynomialTypeError("a polynomial can only be divided by a non-zero number")

    def __pow__(self, power):
        if isinstance(power, (bool, np.bool_)) or int(power) != power or power < 0:
            raise PolynomialError(f"polynomial powers must be non-negative integers, got {power!r}")
        power = int(power)
        result = Polynomial.constant(1.0, self.variables)
        base = self
        while power:
            if power & 1:
                result = result * base
            power >>= 1
            if power:
                base = base * base
        return result

    # ---------------------------------------------------------------- comparison
    def equals(self, other: "Polynomial", atol: float = 0.0, rtol: float = 0.0) -> bool:
        """Coefficient-wise comparison with ``other`` over the same variables.

        Equal when every coefficient of the difference is at most ``atol + rtol * scale`` in
        absolute value, ``scale`` being the largest coefficient of either (defaults 0: exact)."""
        diff = self - other
        if diff.nterms == 0:
            return True
        scale = max(np.abs(self.coefficients).max(initial=0.0), np.abs(other.coefficients).max(initial=0.0))
        return bool(np.abs(diff.coefficients).max() <= atol + rtol * scale)

    def max_abs_coefficient(self) -> float:
        """The largest absolute coefficient (0.0 for the zero polynomial)."""
        return float(np.abs(self.coefficients).max(initial=0.0))

    # --------------------------------------------------------------- evaluation
    def evaluate(self, points) -> np.ndarray:
        """Values at many points.

        ``points`` is an array of shape ``(k, nvars)`` (or ``(nvars,)`` for one
        point) or a mapping ``name -> array`` broadcast to a common shape.
        """
        if isinstance(points, Mapping):
            missing = [v for v in self.variables if v not in points]
            if missing:
                raise PolynomialError(f"evaluation is missing values for variables {missing}")
            arrays = np.broadcast_arrays(*[np.asarray(points[v], float) for v in self.variables])
            shape = arrays[0].shape if arrays else ()
            flat = np.stack([a.reshape(-1) for a in arrays], axis=1) if arrays else np.zeros((1, 0))
            return self.evaluate(flat).reshape(shape)
        pts = np.asarray(points, dtype=float)
        single = pts.ndim == 1
        pts = pts.reshape(1, -1) if single else pts
        if pts.ndim != 2 or pts.shape[1] != self.nvars:
            raise PolynomialError(
                f"points must have shape (k, {self.nvars}) for variables {list(self.variables)}, "
                f"got {np.asarray(points).shape}"
            )
        out = np.zeros(pts.shape[0])
        if self.nterms:
            chunk = max(1, 4_000_000 // max(1, self.nterms * max(1, self.nvars)))
            for start in range(0, pts.shape[0], chunk):
                block = pts[start : start + chunk]
                values = np.ones((block.shape[0], self.nterms))
                for j in range(self.nvars):
                    column = self.exponents[:, j]
                    top = int(column.max())
                    if top == 0:
                        continue
                    powers = block[:, j : j + 1] ** np.arange(top + 1)
                    values *= powers[:, column]
                out[start : start + chunk] = values @ self.coefficients
        return out[0] if single else out

    __call__ = evaluate

    # -------------------------------------------------------------- transforms
    def diff(self, name: str) -> "Polynomial":
        """Partial derivative with respect to ``name``."""
        j = self._index(name)
        keep = self.exponents[:, j] > 0
        exps = self.exponents[keep].copy()
        coefs = self.coefficients[keep] * exps[:, j]
        exps[:, j] -= 1
        return Polynomial._merged(self.variables, exps, coefs)

    def gradient(self) -> list["Polynomial"]:
        """The partial derivatives, one per variable in order (:meth:`diff`)."""
        return [self.diff(v) for v in self.variables]

    def rename(self, mapping: Mapping[str, str]) -> "Polynomial":
        """Rename variables by ``mapping`` (old name to new name; terms unchanged)."""
        for old in mapping:
            self._index(old)
        new = check_variables(tuple(mapping.get(v, v) for v in self.variables))
        return Polynomial._canonical(new, self.exponents, self.coefficients)

    def embed(self, variables) -> "Polynomial":
        """The same polynomial in a variable space containing all of its variables.

        Variables of ``self`` that do not occur in any term may be dropped.
        """
        variables = check_variables(variables)
        used = self.used_variables()
        missing = [v for v in used if v not in variables]
        if missing:
            raise VariableMismatchError(
                f"cannot embed into {list(variables)}: the polynomial uses {missing}"
            )
        exps = np.zeros((self.nterms, len(variables)), dtype=np.int64)
        for j, name in enumerate(self.variables):
            if name in variables:
                exps[:, variables.index(name)] = self.exponents[:, j]
        order = grlex_order(exps)
        return Polynomial._canonical(variables, exps[order], self.coefficients[order])

    def compose(self, substitutes) -> "Polynomial":
        """Simultaneous substitution ``p(q_1(z), ..., q_n(z))``.

        ``substitutes`` is a sequence of one polynomial per variable of ``self``
        (in order) or a mapping ``name -> polynomial`` covering every variable
        that occurs in ``self``; all substitutes must share one variable tuple.
        """
        from .compose import composed_coefficients

        subs = substitution_list(self.variables, self.used_variables(), substitutes)
        target = subs[0].variables if subs else ()
        if not self.nvars:
            return Polynomial.constant(self.constant_term(), target)
        renamed = _variable_map(self, subs)
        if renamed is not None:
            return renamed
        return Polynomial._merged(target, *composed_coefficients(self.exponents, self.coefficients, subs))

    def rescale(self, shift, scale) -> "Polynomial":
        """``p(shift + scale * t)`` coordinate-wise (same variable names), by binomial expansion."""
        from .compose import affine_scaling_matrix

        exps, matrix = affine_scaling_matrix(self.exponents, shift, scale)
        return Polynomial._merged(self.variables, exps, matrix @ self.coefficients)

    # ------------------------------------------------------------------ display
    def __repr__(self) -> str:
        return f"Polynomial({self.variables}, {self})"

    def __str__(self) -> str:
        if self.nterms == 0:
            return "0"
        parts = []
        for row, coef in zip(self.exponents[::-1].tolist(), self.coefficients[::-1]):
            mono = "*".join(
                name if e == 1 else f"{name}^{e}" for name, e in zip(self.variables, row) if e
            )
            text = repr(float(coef)) if not mono else (mono if coef == 1 else f"{float(coef)!r}*{mono}")
            parts.append(text)
        return " + ".join(parts).replace("+ -", "- ")


def _variable_map(poly: "Polynomial", subs) -> "Polynomial | None":
    """``compose`` when every substitute is a single variable or zero (a renaming); else None."""
    target = subs[0].variables
    columns = []
    for q in subs:
        if q.nterms == 0:
            columns.append(-1)
        elif q.nterms == 1 and q.coefficients[0] == 1.0 and q.exponents[0].sum() == 1 and q.exponents[0].max() == 1:
            columns.append(int(np.argmax(q.exponents[0])))
        else:
            return None
    columns = np.array(columns)
    zeroed = columns < 0
    keep = ~np.any(poly.exponents[:, zeroed] > 0, axis=1) if zeroed.any() else np.ones(poly.nterms, dtype=bool)
    exps = np.zeros((int(keep.sum()), len(target)), dtype=np.int64)
    for j in np.nonzero(~zeroed)[0]:
        exps[:, columns[j]] += poly.exponents[keep, j]
    return Polynomial._merged(target, exps, poly.coefficients[keep])


def substitution_list(variables, used, substitutes) -> list:
    """Normalise substitutes into one polynomial per variable, all over one space.

    ``substitutes`` is a sequence with one polynomial per name of ``variables``, or a mapping
    that must cover at least the ``used`` variables (the others become zero); every substitute
    must be a numeric Polynomial over one shared variable tuple."""
    if isinstance(substitutes, Mapping):
        missing = [v for v in used if v not in substitutes]
        if missing:
            raise PolynomialError(f"composition needs a substitute for variables {missing}")
        unknown = [k for k in substitutes if k not in variables]
        if unknown:
            raise PolynomialError(f"substitutes given for unknown variables {unknown}")
        provided = list(substitutes.values())
        if not provided:
            raise PolynomialError("composition needs at least one substitute polynomial")
        target = provided[0].variables
        subs = [substitutes.get(v, Polynomial.zero(target)) for v in variables]
    else:
        subs = list(substitutes)
        if len(subs) != len(variables):
            raise PolynomialError(
                f"composition needs {len(variables)} substitutes (one per variable "
                f"{list(variables)}), got {len(subs)}"
            )
    for s in subs:
        if not isinstance(s, Polynomial):
            raise PolynomialTypeError(f"substitutes must be Polynomial objects, got {type(s).__name__}")
    if subs:
        target = subs[0].variables
        for s in subs:
            if s.variables != target:
                raise VariableMismatchError(
                    f"all substitutes must share one variable tuple; got {list(target)} and {list(s.variables)}"
                )
    return subs


def variables(names, space=None) -> tuple[Polynomial, ...]:
    """The coordinate polynomials of ``space`` (default: ``names`` itself)."""
    names = check_variables(names)
    space = names if space is None else check_variables(space)
    return tuple(Polynomial.variable(n, space) for n in names)

def monomial_images(exponents: np.ndarray, substitutes) -> list:
    """``prod_j substitutes[j] ** exponents[t, j]`` for every row ``t``.

    Memoised on exponent tuples: each image costs one vectorised product of
    a previously computed image with one substitute.
    """
    n = exponents.shape[1]
    target_vars = substitutes[0].variables if n else ()
    one = Polynomial.constant(1.0, target_vars)
    cache: dict[tuple, Polynomial] = {(0,) * n: one}

    def image(row: tuple) -> Polynomial:
        found = cache.get(row)
        if found is not None:
            return found
        j = next(k for k, e in enumerate(row) if e)
        parent = list(row)
        parent[j] -= 1
        result = image(tuple(parent)) * substitutes[j]
        cache[row] = result
        return result

    return [image(tuple(row)) for row in exponents.tolist()]
