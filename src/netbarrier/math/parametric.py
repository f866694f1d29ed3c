"""Polynomials whose coefficients are affine in decision variables.

A :class:`ParametricPolynomial` over variables ``z`` is

.. math::  p(z; d) = \\sum_t \\big(c_t + L_{t,:} d\\big) z^{E_t}

with a constant vector ``c`` and a sparse matrix ``L`` (terms x decision
variables).  Decision variables are plain column indices; an SOS program hands
them out.  The class is closed under addition, multiplication by numeric
polynomials and composition ``B(F(z))`` with numeric ``F``; the product of two
parametric polynomials is not affine and is refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Real
from typing import Mapping

import numpy as np
import scipy.sparse as sp

from ..errors import PolynomialError, PolynomialTypeError, VariableMismatchError
from .monomials import as_exponents, grlex_order, unique_rows
from .polynomial import Polynomial, check_variables, require_same_variables, substitution_list


def _aggregate(exponents, constant, linear):
    """Merge duplicate monomials, sort canonically, drop identically-zero terms."""
    uniq, inverse = unique_rows(exponents)
    m = exponents.shape[0]
    linear = linear.tocsr()
    if uniq.shape[0] == m and np.all(inverse == np.arange(m)):
        return _drop_zero_terms(uniq, constant, linear)
    const = np.bincount(inverse, weights=constant, minlength=uniq.shape[0])
    entry_rows = inverse[np.repeat(np.arange(m), np.diff(linear.indptr))]
    lin = sp.csr_matrix((linear.data, (entry_rows, linear.indices)), shape=(uniq.shape[0], linear.shape[1]))
    return _drop_zero_terms(uniq, const, lin)


def _drop_zero_terms(exponents, constant, linear):
    """Drop the terms whose constant and decision coefficients are all zero (rows already distinct and canonical)."""
    linear.eliminate_zeros()
    keep = (constant != 0.0) | (np.diff(linear.indptr) > 0)
    if not keep.all():
        exponents, constant, linear = exponents[keep], constant[keep], linear[keep]
    return exponents, np.asarray(constant, dtype=float), linear


@dataclass(frozen=True, eq=False, repr=False)
class ParametricPolynomial:
    """``sum_t (constant[t] + linear[t, :] @ d) z^exponents[t]``.

    Parameters
    ----------
    variables : tuple of str
        Indeterminates ``z``.
    exponents : array_like of int, shape (terms, nvars)
    constant : array_like of float, shape (terms,)
    linear : sparse matrix, shape (terms, decision variables)
        Column ``k`` holds the coefficients of decision variable ``k``.
    """

    variables: tuple[str, ...]
    exponents: np.ndarray
    constant: np.ndarray
    linear: sp.csr_matrix

    def __post_init__(self):
        variables = check_variables(self.variables)
        exps = as_exponents(self.exponents, len(variables))
        const = np.asarray(self.constant, dtype=float).reshape(-1)
        lin = sp.csr_matrix(self.linear, dtype=float)
        if const.shape[0] != exps.shape[0] or lin.shape[0] != exps.shape[0]:
            raise PolynomialError(
                f"parametric polynomial has {exps.shape[0]} exponent rows, {const.shape[0]} "
                f"constants and {lin.shape[0]} linear rows; they must agree"
            )
        if not (np.all(np.isfinite(const)) and np.all(np.isfinite(lin.data))):
            raise PolynomialError("parametric polynomial coefficients must be finite")
        exps, const, lin = _aggregate(exps, const, lin)
        object.__setattr__(self, "variables", variables)
        object.__setattr__(self, "exponents", exps)
        object.__setattr__(self, "constant", const)
        object.__setattr__(self, "linear", lin)

    @classmethod
    def _make(cls, variables, exponents, constant, linear) -> "ParametricPolynomial":
        return cls._assemble(variables, *_aggregate(exponents, constant, linear))

    @classmethod
    def _assemble(cls, variables, exponents, constant, linear) -> "ParametricPolynomial":
        """From distinct, canonically ordered terms with no zero term (no checks)."""
        obj = object.__new__(cls)
        for name, value in (("variables", variables), ("exponents", exponents), ("constant", constant),
                            ("linear", linear)):
            object.__setattr__(obj, name, value)
        return obj

    @classmethod
    def sum(cls, terms, signs=None) -> "ParametricPolynomial":
        """``sum_k signs[k] * terms[k]`` with one aggregation (all terms over one variable tuple).

        The terms' coefficient matrices are concatenated as triplets and built once, with
        equal monomials merged in the same pass."""
        terms = list(terms)
        if not terms:
            raise PolynomialError("sum() needs at least one parametric polynomial")
        signs = [1.0] * len(terms) if signs is None else [float(v) for v in signs]
        for t in terms[1:]:
            require_same_variables(terms[0].variables, t.variables)
        width = max(t.width for t in terms)
        exponents = np.vstack([t.exponents for t in terms])
        constant = np.concatenate([sg * t.constant for sg, t in zip(signs, terms)])
        offsets = np.cumsum([0] + [t.nterms for t in terms])
        rows = np.concatenate([off + np.repeat(np.arange(t.nterms), np.diff(t.linear.indptr))
                               for off, t in zip(offsets, terms)])
        columns = np.concatenate([t.linear.indices for t in terms])
        data = np.concatenate([sg * t.linear.data for sg, t in zip(signs, terms)])
        uniq, inverse = unique_rows(exponents)
        const = np.bincount(inverse, weights=constant, minlength=uniq.shape[0])
        lin = sp.csr_matrix((data, (inverse[rows], columns)), shape=(uniq.shape[0], width))
        return cls._assemble(terms[0].variables, *_drop_zero_terms(uniq, const, lin))

    @classmethod
    def from_polynomial(cls, poly: Polynomial, width: int = 0) -> "ParametricPolynomial":
        """The numeric ``poly`` as a parametric polynomial with no decision dependence (``width`` decision columns, all zero)."""
        return cls._make(
            poly.variables, poly.exponents, poly.coefficients.copy(), sp.csr_matrix((poly.nterms, width))
        )

    @classmethod
    def decision_combination(cls, basis: np.ndarray, variables, first_column: int) -> "ParametricPolynomial":
        """``sum_t d[first_column + t] * z^basis[t]``: a decision polynomial over ``variables``.

        ``basis`` holds its monomials (rows of exponents), each with its own decision column."""
        basis = as_exponents(basis, len(variables))
        m = basis.shape[0]
        lin = sp.csr_matrix(
            (np.ones(m), (np.arange(m), first_column + np.arange(m))), shape=(m, first_column + m)
        )
        return cls._make(check_variables(variables), basis, np.zeros(m), lin)

    # ---------------------------------------------------------------- properties
    @property
    def nvars(self) -> int:
        """The number of variables ``z``."""
        return len(self.variables)

    @property
    def nterms(self) -> int:
        """The number of stored monomials."""
        return self.exponents.shape[0]

    @property
    def width(self) -> int:
        """Number of decision columns (highest decision index + 1, or more)."""
        return self.linear.shape[1]

    @property
    def degree(self) -> int:
        """The total degree (-1 for the zero polynomial)."""
        return int(self.exponents.sum(axis=1).max()) if self.nterms else -1

    def decision_indices(self) -> np.ndarray:
        """Decision variables that occur in some coefficient."""
        return np.unique(self.linear.indices)

    def used_variables(self) -> tuple[str, ...]:
        """The variables that appear with a positive exponent, in order."""
        used = self.exponents.any(axis=0) if self.nterms else np.zeros(self.nvars, bool)
        return tuple(v for v, u in zip(self.variables, used) if u)

    def is_constant(self) -> bool:
        """Whether no monomial other than ``1`` is present (the decisions may still enter the constant)."""
        return self.nterms == 0 or (self.nterms == 1 and not self.exponents.any())

    # ---------------------------------------------------------------- arithmetic
    def _coerce(self, other) -> "ParametricPolynomial":
        if isinstance(other, ParametricPolynomial):
            require_same_variables(self.variables, other.variables)
            return other
        if isinstance(other, Polynomial):
            require_same_variables(self.variables, other.variables)
            return ParametricPolynomial.from_polynomial(other)
        if isinstance(other, Real) and not isinstance(other, bool):
            return ParametricPolynomial.from_polynomial(Polynomial.constant(float(other), self.variables))
        raise PolynomialTypeError(f"cannot combine a ParametricPolynomial with {type(other).__name__}")

    def __add__(self, other):
        return ParametricPolynomial.sum([self, self._coerce(other)])

    __radd__ = __add__

    def __neg__(self):
        return ParametricPolynomial._make(self.variables, self.exponents, -self.constant, -self.linear)

    def __sub__(self, other):
        return ParametricPolynomial.sum([self, self._coerce(other)], [1.0, -1.0])

    def __rsub__(self, other):
        return self._coerce(other) - self

    def __mul__(self, other):
        if isinstance(other, ParametricPolynomial):
            raise PolynomialTypeError(
                "the product of two parametric polynomials is not affine in the decision variables"
            )
        if isinstance(other, Real) and not isinstance(other, bool):
            if not np.isfinite(other):
                raise PolynomialError("cannot scale a polynomial by a non-finite number")
            return ParametricPolynomial._make(
                self.variables, self.exponents, self.constant * float(other), self.linear * float(other)
            )
        if not isinstance(other, Polynomial):
            raise PolynomialTypeError(f"cannot multiply a ParametricPolynomial by {type(other).__name__}")
        require_same_variables(self.variables, other.variables)
        m1, m2 = self.nterms, other.nterms
        if m1 == 0 or m2 == 0:
            return ParametricPolynomial._make(
                self.variables, np.zeros((0, self.nvars), np.int64), np.zeros(0), sp.csr_matrix((0, self.width))
            )
        exps = (self.exponents[:, None, :] + other.exponents[None, :, :]).reshape(-1, self.nvars)
        owner = np.repeat(np.arange(m1), m2)
        scale = np.tile(other.coefficients, m1)
        const = self.constant[owner] * scale
        lin = self.linear[owner]
        lin.data = lin.data * np.repeat(scale, np.diff(lin.indptr))
        return ParametricPolynomial._make(self.variables, exps, const, lin)

    __rmul__ = __mul__

    def __truediv__(self, other):
        if isinstance(other, Real) and not isinstance(other, bool) and other != 0:
            return self * (1.0 / float(other))
        raise PolynomialTypeError("a parametric polynomial can only be divided by a non-zero number")

    # -------------------------------------------------------------- transforms
    def compose(self, substitutes) -> "ParametricPolynomial":
        """``p(F(z); d)`` for numeric substitutes ``F`` (see :meth:`Polynomial.compose`)."""
        from .compose import composition_matrix

        subs = substitution_list(self.variables, self.used_variables(), substitutes)
        target = subs[0].variables if subs else ()
        exps, matrix = composition_matrix(self.exponents, subs)
        return ParametricPolynomial._make(target, exps, matrix @ self.constant, matrix @ self.linear)

    def rescale(self, shift, scale) -> "ParametricPolynomial":
        """``p(shift + scale * t; d)`` coordinate-wise (see :meth:`Polynomial.rescale`)."""
        from .compose import affine_scaling_matrix

        exps, matrix = affine_scaling_matrix(self.exponents, shift, scale)
        return ParametricPolynomial._make(self.variables, exps, matrix @ self.constant, matrix @ self.linear)

    def embed(self, variables) -> "ParametricPolynomial":
        """The same polynomial over ``variables``, a superset of the used variables, in any order (VariableMismatchError otherwise)."""
        variables = check_variables(variables)
        missing = [v for v in self.used_variables() if v not in variables]
        if missing:
            raise VariableMismatchError(f"cannot embed into {list(variables)}: the polynomial uses {missing}")
        exps = np.zeros((self.nterms, len(variables)), dtype=np.int64)
        for j, name in enumerate(self.variables):
            if name in variables:
                exps[:, variables.index(name)] = self.exponents[:, j]
        order = grlex_order(exps)
        return ParametricPolynomial._make(variables, exps[order], self.constant[order], self.linear[order])

    def rename(self, mapping: Mapping[str, str]) -> "ParametricPolynomial":
        """Rename variables by ``mapping`` (old name to new name); unknown names are a PolynomialError."""
        for old in mapping:
            if old not in self.variables:
                raise PolynomialError(f"unknown variable {old!r}; expected one of {list(self.variables)}")
        new = check_variables(tuple(mapping.get(v, v) for v in self.variables))
        return ParametricPolynomial._make(new, self.exponents, self.constant, self.linear)

    def with_decisions(self, values) -> Polynomial:
        """The numeric polynomial obtained by fixing the decision variables to ``values`` (a vector of at least the used decision columns)."""
        values = np.asarray(values, dtype=float).reshape(-1)
        if values.shape[0] < self.width:
            used = self.decision_indices()
            if used.size and used.max() >= values.shape[0]:
                raise PolynomialError(
                    f"decision vector has {values.shape[0]} entries but the polynomial uses index {used.max()}"
                )
            values = np.concatenate([values, np.zeros(self.width - values.shape[0])])
        coefs = self.constant + self.linear @ values[: self.width]
        return Polynomial._merged(self.variables, self.exponents, coefs)

    def __repr__(self) -> str:
        return (
            f"ParametricPolynomial(variables={self.variables}, terms={self.nterms}, "
            f"decisions={self.decision_indices().size}, degree={self.degree})"
        )
