"""Exact rational re-check of an SOS certificate (SPEC section 5, optional step).

Floating-point validation cannot accept a Gram matrix that is singular, and
every Gram matrix of a polynomial with a real zero ``z0`` is singular
(``m(z0)`` lies in its kernel).  This module decides such cases exactly:

=====================================  ===============================================
step                                   identity / check (all in ``fractions.Fraction``)
=====================================  ===============================================
target                                 ``t = p~ - sum_k g~_k m_k^T Q_k m_k`` with every
                                       float datum read as the rational it is
multipliers                            ``Q_k`` (shifted) PSD by exact ``LDL^T``
facial reduction                       rational zeros ``z_i`` with ``t(z_i) = 0``, found by
                                       local minimisation and rounding, checked exactly;
                                       ``N`` = rational basis of ``{m(z_i)}^perp``
projection (Peyrl-Parrilo)             ``Q' <- Q' + L^T y`` with ``L L^T y = t - L(Q')``,
                                       ``L(Q') = coefficients of (N^T m)^T Q' (N^T m)``
decision                               ``t == L(Q')`` exactly and ``Q' >= 0`` by ``LDL^T``
=====================================  ===============================================

Then ``t = m^T (N Q' N^T) m`` with ``N Q' N^T >= 0`` holds exactly.  Only
sizes of a few hundred unknowns are practical.
"""

from __future__ import annotations

from fractions import Fraction
from math import comb

import numpy as np

ExactPoly = dict  # exponent tuple -> Fraction


def exact(value) -> Fraction:
    """The float ``value`` as the rational number it is exactly (no rounding: ``Fraction(float(value))``)."""
    return Fraction(float(value))


def from_arrays(exponents, coefficients) -> ExactPoly:
    """An exact polynomial from an ``exponents`` array (one row per term) and its ``coefficients`` (floats read exactly, or Fractions); zero terms dropped."""
    out: ExactPoly = {}
    for row, c in zip(np.asarray(exponents).tolist(), coefficients):
        if c != 0:
            key = tuple(row)
            out[key] = out.get(key, Fraction(0)) + (c if isinstance(c, Fraction) else exact(c))
    return {k: v for k, v in out.items() if v != 0}


def add(p: ExactPoly, q: ExactPoly, sign: int = 1) -> ExactPoly:
    """``p + sign * q`` for exact polynomials ``p`` and ``q`` (``sign`` is 1 or -1); zero terms dropped."""
    out = dict(p)
    for k, v in q.items():
        out[k] = out.get(k, Fraction(0)) + sign * v
    return {k: v for k, v in out.items() if v != 0}


def mul(p: ExactPoly, q: ExactPoly) -> ExactPoly:
    """The product ``p * q`` of two exact polynomials (dicts exponent tuple -> Fraction)."""
    out: ExactPoly = {}
    for a, ca in p.items():
        for b, cb in q.items():
            key = tuple(x + y for x, y in zip(a, b))
            out[key] = out.get(key, Fraction(0)) + ca * cb
    return {k: v for k, v in out.items() if v != 0}


def rescale(p: ExactPoly, shift, scale) -> ExactPoly:
    """``p(shift + scale * t)`` exactly, by binomial expansion per coordinate."""
    shift = [exact(s) for s in shift]
    scale = [exact(h) for h in scale]
    out: ExactPoly = {}
    for row, c in p.items():
        partial = {tuple(0 for _ in row): c}
        for j, e in enumerate(row):
            if e == 0:
                continue
            nxt: ExactPoly = {}
            for key, val in partial.items():
                for k in range(e + 1):
                    factor = comb(e, k) * shift[j] ** (e - k) * scale[j] ** k
                    if factor == 0:
                        continue
                    new = list(key)
                    new[j] += k
                    new = tuple(new)
                    nxt[new] = nxt.get(new, Fraction(0)) + val * factor
            partial = nxt
        out = add(out, partial)
    return out


def evaluate(p: ExactPoly, point) -> Fraction:
    """The exact value of polynomial ``p`` at a rational ``point`` (one coordinate per variable)."""
    total = Fraction(0)
    for row, c in p.items():
        term = c
        for z, e in zip(point, row):
            term *= z**e
        total += term
    return total


def gram(q, basis) -> ExactPoly:
    """``m^T Q m`` for a rational (or float) matrix ``q`` over the monomial ``basis`` (rows of exponents)"""
    out: ExactPoly = {}
    rows = [tuple(r) for r in np.asarray(basis).tolist()]
    for i, a in enumerate(rows):
        for j, b in enumerate(rows):
            v = q[i][j] if isinstance(q[i][j], Fraction) else exact(q[i][j])
            if v:
                key = tuple(x + y for x, y in zip(a, b))
                out[key] = out.get(key, Fraction(0)) + v
    return {k: v for k, v in out.items() if v != 0}


def is_psd(q) -> bool:
    """Whether the rational symmetric matrix ``q`` is PSD, by an exact ``LDL^T``: every pivot >= 0, and a zero pivot has a zero column."""
    a = [list(row) for row in q]
    n = len(a)
    for k in range(n):
        pivot = a[k][k]
        if pivot < 0:
            return False
        if pivot == 0:
            if any(a[i][k] != 0 for i in range(k + 1, n)):
                return False
            continue
        _eliminate_below(a, k)
    return True


def is_positive_definite(q) -> bool:
    """Whether the rational symmetric matrix ``q`` is positive definite, by an exact ``LDL^T`` without
    pivoting (Sylvester: every leading pivot, a ratio of leading principal minors, is ``> 0``).

    Every entry of ``q`` is read as the rational it is (floats exactly); a matrix that is not
    symmetric exactly is refused (False)."""
    a = [[v if isinstance(v, Fraction) else exact(v) for v in row] for row in q]
    n = len(a)
    if any(len(row) != n for row in a) or any(a[i][j] != a[j][i] for i in range(n) for j in range(i)):
        return False
    for k in range(n):
        if a[k][k] <= 0:
            return False
        _eliminate_below(a, k)
    return True


def _eliminate_below(a: list, k: int) -> None:
    """One exact Gaussian elimination step: subtract multiples of row ``k`` (pivot ``a[k][k] != 0``) from the
    rows below it, on the columns right of ``k`` (the trailing Schur complement), in place."""
    pivot = a[k][k]
    for i in range(k + 1, len(a)):
        f = a[i][k] / pivot
        if f:
            for j in range(k + 1, len(a)):
                a[i][j] -= f * a[k][j]


def _rref(rows: list[list[Fraction]], ncols: int):
    """Reduced row echelon form over the first ``ncols`` columns: (rows, pivot columns)."""
    a = [list(r) for r in rows]
    pivots, r = [], 0
    for c in range(ncols):
        p = next((i for i in range(r, len(a)) if a[i][c] != 0), None)
        if p is None:
            continue
        a[r], a[p] = a[p], a[r]
        inv = 1 / a[r][c]
        a[r] = [v * inv for v in a[r]]
        for i in range(len(a)):
            if i != r and a[i][c] != 0:
                f = a[i][c]
                a[i] = [vi - f * vr for vi, vr in zip(a[i], a[r])]
        pivots.append(c)
        r += 1
    return a, pivots


def nullspace(rows: list[list[Fraction]], ncols: int) -> list[list[Fraction]]:
    """Rational basis of ``{x : rows @ x = 0}`` for ``x`` with ``ncols`` entries (by exact row reduction)."""
    a, pivots = _rref(rows, ncols)
    basis = []
    for f in (c for c in range(ncols) if c not in pivots):
        x = [Fraction(0)] * ncols
        x[f] = Fraction(1)
        for i, c in enumerate(pivots):
            x[c] = -a[i][f]
        basis.append(x)
    return basis


def solve_consistent(a: list[list[Fraction]], b: list[Fraction]) -> list[Fraction] | None:
    """A solution of ``a y = b`` (free variables 0), or None if inconsistent."""
    n = len(a[0]) if a else 0
    aug, pivots = _rref([list(row) + [rhs] for row, rhs in zip(a, b)], n)
    if any(row[-1] != 0 for row in aug[len(pivots):]):
        return None
    y = [Fraction(0)] * n
    for i, c in enumerate(pivots):
        y[c] = aug[i][-1]
    return y


def rational_zeros(target: ExactPoly, nvars: int, rng, starts: int = 64, max_denominator: int = 1000) -> list:
    """Rational points where the (nonnegative) polynomial ``target`` vanishes exactly.

    ``nvars`` is its number of variables.  From ``starts`` random starts drawn from the Generator
    ``rng``, BFGS finds near-zeros; each is rounded to rationals of denominator at most
    ``max_denominator`` and kept only if ``target`` is exactly 0 there.
    """
    from scipy.optimize import minimize

    exps = np.array(list(target.keys()), dtype=np.int64).reshape(-1, nvars)
    coefs = np.array([float(v) for v in target.values()])

    def value_and_gradient(z):
        powers = z[None, :] ** exps
        terms = np.prod(powers, axis=1)
        gradient = np.empty(nvars)
        for i in range(nvars):  # d/dz_i of z^e is e_i z^(e - e_i)
            lowered = powers.copy()
            lowered[:, i] = np.where(exps[:, i] > 0, z[i] ** np.maximum(exps[:, i] - 1, 0), 0.0)
            gradient[i] = (np.prod(lowered, axis=1) * exps[:, i]) @ coefs
        return float(terms @ coefs), gradient

    found: list[tuple] = []
    for _ in range(starts):
        res = minimize(value_and_gradient, rng.normal(scale=1.5, size=nvars), jac=True, method="BFGS",
                       options={"gtol": 1e-12})
        if res.fun > 1e-8:
            continue
        z = tuple(Fraction(float(v)).limit_denominator(max_denominator) for v in res.x)
        if z not in found and evaluate(target, z) == 0:
            found.append(z)
    return found


def monomial_values(point, rows) -> list[Fraction]:
    """The exact values at ``point`` of the monomials ``rows`` (exponent tuples), in order."""
    out = []
    for row in rows:
        v = Fraction(1)
        for z, e in zip(point, row):
            v *= z**e
        out.append(v)
    return out


def _pair_coefficients(face, rows, a, b) -> ExactPoly:
    """Coefficients of ``m^T N U_ab N^T m`` with ``U_ab = E_ab + E_ba`` (``E_aa`` if a == b)."""
    out: ExactPoly = {}
    na, nb = face[a], face[b]
    for i, ri in enumerate(rows):
        for j, rj in enumerate(rows):
            v = na[i] * nb[j] + (nb[i] * na[j] if a != b else 0)
            if v:
                key = tuple(x + y for x, y in zip(ri, rj))
                out[key] = out.get(key, Fraction(0)) + v
    return {k: v for k, v in out.items() if v != 0}


def certify_gram(target: ExactPoly, basis: np.ndarray, q_float: np.ndarray, rng) -> tuple[bool, str]:
    """Find an exact PSD Gram matrix for ``target`` over ``basis`` near ``q_float`` (see module doc).

    The plain exact projection (the whole basis, no facial reduction) is tried first; only when
    it fails and ``q_float`` is numerically singular are rational zeros searched (the 64-start
    BFGS search of :func:`rational_zeros`, the expensive part, drawing its starts from the
    Generator ``rng``) and the projection repeated on the face they define.
    """
    rows = [tuple(r) for r in basis.tolist()]
    n = len(rows)
    identity = [[Fraction(int(i == j)) for i in range(n)] for j in range(n)]
    ok, why = _project_on_face(target, rows, identity, q_float)
    if ok:
        return True, f"exact rational certificate (face dimension {n} of {n}, 0 rational zeros)"
    eigen = np.linalg.eigvalsh(q_float)
    if not eigen[0] < 1e-7 * max(1.0, eigen[-1]):
        return False, why
    if _gram_is_unique(rows):
        return False, why + " (the Gram matrix is unique on this basis: no face can hold another)"
    zeros = rational_zeros(target, basis.shape[1], rng)
    if not zeros:
        return False, why
    face = nullspace([monomial_values(z, rows) for z in zeros], n)  # columns of N
    if len(face) == 0:
        return False, "facial reduction left an empty face"
    ok, why = _project_on_face(target, rows, face, q_float)
    if not ok:
        return False, why
    return True, f"exact rational certificate (face dimension {len(face)} of {n}, {len(zeros)} rational zeros)"


def _gram_is_unique(rows: list) -> bool:
    """Whether ``m^T Q m`` determines the symmetric ``Q`` over the basis ``rows`` (no two pairs
    ``m_a m_b`` share a monomial, e.g. the basis ``[1, x_1, ..., x_n]`` of a quadratic).

    Then the identity projection already found the only Gram matrix, and a face ``N`` can only
    hold it again (``N R N^T`` is a Gram matrix): the zero search cannot change the verdict.
    """
    products = {tuple(x + y for x, y in zip(ri, rj)) for i, ri in enumerate(rows) for rj in rows[i:]}
    return len(products) == len(rows) * (len(rows) + 1) // 2


def _project_on_face(target: ExactPoly, rows: list, face: list, q_float: np.ndarray) -> tuple[bool, str]:
    """The exact projection (Peyrl-Parrilo) of ``q_float`` onto the identity on the face ``N`` (columns
    ``face``) and the exact PSD test of the result; ``(passed, why not)``."""
    k, n = len(face), len(rows)
    nmat = np.array([[float(v) for v in col] for col in face]).T  # n x k
    pinv = np.linalg.pinv(nmat)
    start = pinv @ q_float @ pinv.T
    pairs = [(a, b) for b in range(k) for a in range(b + 1)]
    columns = [_pair_coefficients(face, rows, a, b) for a, b in pairs]
    index: dict[tuple, int] = {}
    for coeffs in columns:
        for key in coeffs:
            index.setdefault(key, len(index))
    if any(key not in index for key in target):
        return False, "the target has a monomial outside the span of the reduced Gram basis"
    x = [Fraction(float(start[a, b])) for a, b in pairs]
    current: ExactPoly = {}
    for coeffs, xc in zip(columns, x):
        for key, v in coeffs.items():
            current[key] = current.get(key, Fraction(0)) + v * xc
    residual = {key: target.get(key, Fraction(0)) - current.get(key, Fraction(0)) for key in index}
    if all(len(c) == 1 for c in columns):  # identity face: L L^T is diagonal (Peyrl-Parrilo)
        weight: dict[tuple, Fraction] = {}
        for coeffs in columns:
            (key, v), = coeffs.items()
            weight[key] = weight.get(key, Fraction(0)) + v * v
        for c, coeffs in enumerate(columns):
            (key, v), = coeffs.items()
            x[c] += v * residual[key] / weight[key]
    else:
        keys = list(index)
        lmat = [[columns[c].get(key, Fraction(0)) for c in range(len(pairs))] for key in keys]
        llt = [[sum(ri[c] * rj[c] for c in range(len(pairs)) if ri[c] and rj[c]) for rj in lmat] for ri in lmat]
        y = solve_consistent(llt, [residual[key] for key in keys])
        if y is None:
            return False, "the Gram identity has no exact solution on the reduced face"
        for c in range(len(pairs)):
            x[c] += sum(lmat[u][c] * y[u] for u in range(len(keys)) if lmat[u][c])
    qred = [[Fraction(0)] * k for _ in range(k)]
    for (a, b), v in zip(pairs, x):
        qred[a][b] = qred[b][a] = v
    if not is_psd(qred):
        return False, f"the exactly projected Gram matrix (face dimension {k} of {n}) is not PSD"
    return True, ""
