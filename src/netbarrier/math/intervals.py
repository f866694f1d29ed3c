"""Exact rational polynomials and outward-rounded interval floats for the tube (SPEC 2.4).

:class:`_Q` holds the closed loop's polynomials with ``fractions.Fraction`` coefficients (no
rounding); the interval helpers (``_iadd``, ``_imul``, ``_isum``, ``_imatmul``) round every float
operation outward with ``np.nextafter``, and ``_q2f``/``_qarray`` enclose rationals in floats.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from ..errors import ModelError


class _Q:
    """A polynomial with exact rational coefficients over ``nv`` positional variables."""

    __slots__ = ("nv", "terms")

    def __init__(self, nv: int, terms=None):
        self.nv = nv
        self.terms = {k: v for k, v in (terms or {}).items() if v != 0}

    @staticmethod
    def const(nv, value) -> "_Q":
        value = Fraction(value)
        return _Q(nv, {(0,) * nv: value} if value else {})

    @staticmethod
    def var(nv, index) -> "_Q":
        e = [0] * nv
        e[index] = 1
        return _Q(nv, {tuple(e): Fraction(1)})

    def _lift(self, other) -> "_Q":
        return other if isinstance(other, _Q) else _Q.const(self.nv, other)

    def __add__(self, other):
        other = self._lift(other)
        out = dict(self.terms)
        for k, v in other.terms.items():
            out[k] = out.get(k, 0) + v
        return _Q(self.nv, out)

    __radd__ = __add__

    def __neg__(self):
        return _Q(self.nv, {k: -v for k, v in self.terms.items()})

    def __sub__(self, other):
        return self + (-self._lift(other))

    def __mul__(self, other):
        if not isinstance(other, _Q):
            c = Fraction(other)
            return _Q(self.nv, {k: v * c for k, v in self.terms.items()})
        out = {}
        for k1, v1 in self.terms.items():
            for k2, v2 in other.terms.items():
                k = tuple(a + b for a, b in zip(k1, k2))
                out[k] = out.get(k, 0) + v1 * v2
        return _Q(self.nv, out)

    __rmul__ = __mul__

    @property
    def degree(self) -> int:
        return max((sum(k) for k in self.terms), default=0)

    def depends_on(self, index: int) -> bool:
        return any(k[index] for k in self.terms)

    def linear(self) -> tuple[list, Fraction]:
        """Coefficients of an affine polynomial and its constant (degree <= 1 only)."""
        coef = [Fraction(0)] * self.nv
        const = Fraction(0)
        for k, v in self.terms.items():
            s = sum(k)
            if s == 0:
                const = v
            else:
                coef[k.index(1)] = v
        return coef, const

    def compose(self, subs: list["_Q"]) -> "_Q":
        """``p(subs[0], ..., subs[nv-1])`` (all substitutes over one space)."""
        nv = subs[0].nv if subs else 0
        total = _Q(nv)
        cache = {}
        for k, v in self.terms.items():
            term = _Q.const(nv, v)
            for j, e in enumerate(k):
                if e:
                    if (j, e) not in cache:
                        cache[(j, e)] = _power(subs[j], e)
                    term = term * cache[(j, e)]
            total = total + term
        return total


def _power(q: _Q, e: int) -> _Q:
    out = _Q.const(q.nv, 1)
    for _ in range(e):
        out = out * q
    return out


def _from_poly(poly, subs: dict, nv: int) -> _Q:
    """A model polynomial (float coefficients, taken exactly) with each used variable substituted."""
    total = _Q(nv)
    cache = {}
    for row, c in zip(poly.exponents.tolist(), poly.coefficients.tolist()):
        term = _Q.const(nv, Fraction(c))
        for j, e in enumerate(row):
            if e:
                name = poly.variables[j]
                if name not in subs:
                    raise ModelError(f"internal error: no substitute for variable {name!r}")
                if (name, e) not in cache:
                    cache[(name, e)] = _power(subs[name], e)
                term = term * cache[(name, e)]
        total = total + term
    return total


def _dn(a):
    return np.nextafter(a, -np.inf)


def _up(a):
    return np.nextafter(a, np.inf)


def _iadd(alo, ahi, blo, bhi):
    return _dn(alo + blo), _up(ahi + bhi)


def _imul(alo, ahi, blo, bhi):
    p1, p2, p3, p4 = alo * blo, alo * bhi, ahi * blo, ahi * bhi
    return (_dn(np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))),
            _up(np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))))


def _isum(lo, hi, axis=-1):
    """Outward-rounded sum along ``axis`` (sequential, one rounding step per addition)."""
    lo, hi = np.moveaxis(np.asarray(lo, float), axis, 0), np.moveaxis(np.asarray(hi, float), axis, 0)
    slo, shi = np.zeros(lo.shape[1:]), np.zeros(hi.shape[1:])
    for k in range(lo.shape[0]):
        slo, shi = _iadd(slo, shi, lo[k], hi[k])
    return slo, shi


def _imatmul(alo, ahi, blo, bhi):
    """Interval matrix product ``[A] [B]`` (outward rounded)."""
    out_lo = np.zeros((alo.shape[0], blo.shape[1]))
    out_hi = np.zeros_like(out_lo)
    for l in range(alo.shape[1]):
        plo, phi = _imul(alo[:, l:l + 1], ahi[:, l:l + 1], blo[l:l + 1, :], bhi[l:l + 1, :])
        out_lo, out_hi = _iadd(out_lo, out_hi, plo, phi)
    return out_lo, out_hi


def _q2f(q: Fraction) -> tuple[float, float]:
    """The tightest float interval around an exact rational."""
    f = float(q)
    fq = Fraction(f)
    lo = f if fq <= q else float(np.nextafter(f, -np.inf))
    hi = f if fq >= q else float(np.nextafter(f, np.inf))
    return lo, hi


def _qarray(values) -> tuple[np.ndarray, np.ndarray]:
    arr = np.asarray(values, dtype=object)
    lo, hi = np.empty(arr.shape), np.empty(arr.shape)
    for idx, q in np.ndenumerate(arr):
        lo[idx], hi[idx] = _q2f(Fraction(q))
    return lo, hi
