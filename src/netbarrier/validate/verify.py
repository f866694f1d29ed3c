"""Independent validation of SOS certificates (SPEC section 5).

For every SOS condition ``p~ = sigma_0 + sum_k g~_k s_k`` the validator

1. rebuilds ``p`` from the decision values (or from the constraint's
   ``reference`` callable, an independent code path such as recomputing an
   expectation from the model) and rescales it with the polynomial layer;
2. rebuilds ``s_k = m_k^T Q_k m_k`` from the Gram matrices by polynomial
   multiplication, first shifting ``Q_k`` by ``eps_k I`` so it is PSD with margin (no shift
   when ``lambda_min(Q_k)`` is at least the bound on its floating-point error);
3. forms the residual ``r = p~ - sum_k g~_k s_k - m_0^T Q_0 m_0`` and requires
   every residual monomial to lie in the span of ``m_0 m_0^T``;
4. requires ``lambda_min(Q_0) >= n_0 * max|r| + fp`` (Löfberg 2009): then
   ``Q_0 + R`` with ``m_0^T R m_0 = r``, ``|R_ij| <= max|r|``, is PSD and the
   identity holds exactly with a PSD Gram matrix.  Monomials whose row of a Gram matrix is
   exactly zero are left out first (:func:`on_face`: ``m^T Q m`` is unchanged, and a
   certificate solved on a face of the PSD cone, :mod:`netbarrier.sos.face`, has its margin
   there);
5. runs a sampling falsifier that evaluates ``p`` on random and corner points of
   its set and fails on any value below ``-tolerance``.

Nothing here reads the compiled conic matrices.  A solve whose status is not
``optimal`` is never ``verified``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from ..enums import CertificateStatus
from ..math.memo import BoundedMemo
from ..math.monomials import locate_rows, parent_closure, unique_rows
from ..math.polynomial import Polynomial, merge_terms
from ..conic.contract import SolverStatus
from ..sos.program import SOSConstraint
from ..sos.result import SOSResult

EPS = np.finfo(float).eps


@dataclass(frozen=True)
class VerificationSettings:
    """Validator settings.

    Attributes
    ----------
    falsifier_samples : int
        Random points per condition for the sampling falsifier (default 2000).
    falsifier_tolerance : float
        Relative tolerance: a sample fails when ``p(z) < -tol * (1 + |p|(|z|))``
        (``|p|`` has absolute coefficients); default ``1e-9``.
    equality_tolerance : float
        Largest allowed coefficient of a user equality at the solution (default ``1e-7``).
    inequality_tolerance : float
        Largest allowed violation of a scalar inequality (default ``1e-9``).
    fp_factor : float
        Multiplier of machine epsilon in floating-point allowances (default ``1e3``).
    exact : bool
        When the floating-point test of a condition fails, re-check it exactly in
        rational arithmetic with facial reduction (:mod:`netbarrier.validate.exact`); default True.
    exact_max_order : int
        Largest main Gram order attempted exactly (default ``16``; rational arithmetic
        grows quickly with the order).
    exact_conditions : tuple of str or None
        Attempt the exact re-check only for these conditions (default None: for every one).
        Re-validating a cached certificate passes the conditions its first validation needed
        the exact re-check for: any other condition must pass in floating point, and when it
        does not the certificate is rejected (and solved again), never accepted.
    """

    falsifier_samples: int = 2000
    falsifier_tolerance: float = 1e-9
    equality_tolerance: float = 1e-7
    inequality_tolerance: float = 1e-9
    fp_factor: float = 1e3
    exact: bool = True
    exact_max_order: int = 16
    exact_conditions: tuple[str, ...] | None = None


@dataclass(frozen=True)
class GramCheck:
    """The eigenvalue check of one Gram block.

    Attributes
    ----------
    block : str
        The decision block's name.
    order : int
        The matrix order.
    min_eigenvalue : float
        Its smallest eigenvalue (after ``shift``).
    required : float
        What step 4 requires of it (``n_0 max|r| + fp`` for the main block, 0 for multipliers).
    shift : float
        The ``eps_k`` the multiplier was shifted by to be PSD (absorbed in the residual).
    """

    block: str
    order: int
    min_eigenvalue: float
    required: float
    shift: float = 0.0

    @property
    def margin(self) -> float:
        """``min_eigenvalue - required``: positive when the block passes."""
        return self.min_eigenvalue - self.required


@dataclass(frozen=True)
class ConstraintCheck:
    """The validator's verdict on one condition of the program.

    Attributes
    ----------
    name : str
        The condition's name.
    kind : {"sos", "equality", "inequality"}
        What kind of condition it is.
    passed : bool
        Whether it passed.
    reason : str
        Why it failed (or how it passed, e.g. by the exact re-check).
    residual : float
        The largest residual coefficient (sos, equality) or the value (inequality).
    grams : tuple of GramCheck
        The Gram blocks' checks (sos), the main block first.
    falsifier_min, falsifier_point : float or None, tuple or None
        The smallest sampled value of ``p`` and where it was found.
    exact_s : float
        Seconds spent in the exact rational re-check (0 when it did not run).
    """

    name: str
    kind: str
    passed: bool
    reason: str = ""
    residual: float = 0.0
    grams: tuple[GramCheck, ...] = ()
    falsifier_min: float | None = None
    falsifier_point: tuple[float, ...] | None = None
    exact_s: float = 0.0

    def to_dict(self) -> dict:
        """JSON-ready dictionary: name, kind, passed, reason, residual, the falsifier's minimum and every Gram check."""
        return {
            "name": self.name, "kind": self.kind, "passed": self.passed, "reason": self.reason,
            "residual": self.residual, "falsifier_min": self.falsifier_min,
            "grams": [{"block": g.block, "order": g.order, "min_eigenvalue": g.min_eigenvalue,
                       "required": g.required, "margin": g.margin, "shift": g.shift} for g in self.grams],
        }


@dataclass(frozen=True)
class Verification:
    """Outcome of :func:`verify_certificate`: a status, the reason and every check.

    ``checks`` holds one :class:`ConstraintCheck` per condition and ``decisions`` the decision
    vector that was validated (None when there was no point)."""

    status: CertificateStatus
    reason: str
    checks: tuple[ConstraintCheck, ...] = field(default=())
    decisions: np.ndarray | None = None

    @property
    def verified(self) -> bool:
        """Whether the status is ``VERIFIED``."""
        return self.status is CertificateStatus.VERIFIED

    def check(self, name: str) -> ConstraintCheck:
        """The check of the condition called ``name`` (KeyError if absent)."""
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def exact_conditions(self) -> tuple[str, ...]:
        """The conditions that passed only by the exact rational re-check."""
        return tuple(c.name for c in self.checks if c.passed and c.reason.startswith("exact"))

    def min_margin(self) -> float:
        """The smallest Gram margin over the SOS conditions (NaN without any)."""
        margins = [g.margin for c in self.checks for g in c.grams if c.kind == "sos"]
        return min(margins, default=float("nan"))

    def exact_seconds(self) -> float:
        """Seconds spent in the exact rational re-checks, over every condition."""
        return sum(c.exact_s for c in self.checks)

    def to_dict(self) -> dict:
        """JSON-ready dictionary: status, reason and every check (the decisions are left out)."""
        return {"status": self.status.value, "reason": self.reason, "checks": [c.to_dict() for c in self.checks]}


def _fp_allowance(matrix: np.ndarray, settings: VerificationSettings) -> float:
    return settings.fp_factor * EPS * matrix.shape[0] * float(np.abs(matrix).max(initial=0.0))


def on_face(gram: np.ndarray, basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Q_KK, m_K)``: the Gram matrix ``gram`` and its ``basis`` without the monomials whose row of ``Q`` is exactly 0.

    ``m^T Q m = m_K^T Q_KK m_K`` exactly and ``Q >= 0`` iff ``Q_KK >= 0``, so the margin tests
    run on the face (:mod:`netbarrier.sos.face`), where a certificate solved on it has its margin.
    A matrix with no nonzero row is returned whole."""
    active = np.any(gram != 0.0, axis=1)
    if active.all() or not active.any():
        return gram, basis
    return gram[np.ix_(active, active)], basis[active]


def _projected_decisions(result: SOSResult) -> tuple[np.ndarray, float]:
    """Decision values with nonnegative scalars' tiny negative values set to 0 (recorded)."""
    d = result.decisions.copy()
    clipped = 0.0
    for blk in result.compiled.blocks:
        if blk.kind == "nonnegative":
            part = d[blk.columns]
            clipped = max(clipped, float(-part.min(initial=0.0)))
            d[blk.columns] = np.maximum(part, 0.0)
    return d, clipped


def _certificate_polynomial(con: SOSConstraint, decisions: np.ndarray) -> Polynomial:
    poly = con.reference(decisions) if con.reference is not None else con.expression.with_decisions(decisions)
    if not isinstance(poly, Polynomial) or poly.variables != con.expression.variables:
        raise TypeError(f"reference of constraint {con.name!r} must return a Polynomial over the program variables")
    return poly


def check_identity(con: SOSConstraint, result: SOSResult, decisions: np.ndarray,
                   settings: VerificationSettings, rng=None, poly: Polynomial | None = None) -> ConstraintCheck:
    """Steps 1-4 of the module doc, then the exact re-check when they fail (only then).

    ``con`` is the condition of ``result``'s program, ``decisions`` the point, ``settings`` the
    :class:`VerificationSettings`, ``rng`` the seed of the exact re-check's zero search and
    ``poly`` the certificate polynomial when the caller already rebuilt it."""
    check = float_identity_check(con, result, decisions, settings, poly)
    if check.passed or not settings.exact or result.status is not SolverStatus.OPTIMAL:
        return check
    if settings.exact_conditions is not None and con.name not in settings.exact_conditions:
        return replace(check, reason=check.reason + "; no exact re-check (not asked for this condition)")
    if con.blocks[0].order > settings.exact_max_order:
        return replace(check, reason=check.reason + f"; exact re-check skipped (Gram order > "
                                                    f"{settings.exact_max_order})")
    started = time.perf_counter()
    ok, why = exact_identity_check(con, result, decisions, check, np.random.default_rng(rng))
    return replace(check, passed=ok, reason=why if ok else f"{check.reason}; exact re-check: {why}",
                   exact_s=time.perf_counter() - started)


def exact_weights(con: SOSConstraint, space) -> list:
    """The rescaled inequalities ``g~_k`` exactly, in the order of ``con.weights``, over the variables ``space``."""
    from . import exact

    shift, scale = con.rescaling.coefficients(space) if con.rescaling else (np.zeros(len(space)), np.ones(len(space)))
    out = []
    for g in con.domain.inequalities:
        out.append(exact.rescale(exact.from_arrays(g.exponents, g.coefficients), shift, scale))
    for box in con.domain.boxes:
        for ineq, name in zip(box.inequalities(space), box.variables):
            h = exact.exact(scale[space.index(name)])
            g = exact.rescale(exact.from_arrays(ineq.exponents, ineq.coefficients), shift, scale)
            out.append({k: v / (h * h) for k, v in g.items()})
    return out


def exact_identity_check(con, result, decisions, check, rng) -> tuple[bool, str]:
    """Rational re-check of one condition (see :mod:`netbarrier.validate.exact`).

    ``con`` is the condition of ``result``'s program, ``decisions`` the point, ``check`` the failed
    floating-point check and ``rng`` the seed of the zero search.  Returns ``(passed, reason)``."""
    from . import exact

    space = result.program.variables
    if con.reference is not None:
        poly = _certificate_polynomial(con, decisions)
        target = exact.from_arrays(poly.exponents, poly.coefficients)
    else:
        expr = con.expression
        lin = expr.linear.tocsr()
        values = [exact.exact(v) for v in decisions]
        coefs = []
        for t in range(expr.nterms):
            c = exact.exact(expr.constant[t])
            for k, v in zip(lin.indices[lin.indptr[t]:lin.indptr[t + 1]], lin.data[lin.indptr[t]:lin.indptr[t + 1]]):
                c += exact.exact(v) * values[k]
            coefs.append(c)
        target = exact.from_arrays(expr.exponents, coefs)
    if con.rescaling is not None:
        target = exact.rescale(target, *con.rescaling.coefficients(space))
    weights = exact_weights(con, space) if con.domain is not None else []
    for weight, block, gram_check in zip(weights, con.blocks[1:], check.grams[1:]):
        q, basis = on_face(result.gram(block), block.basis)
        shift = max(gram_check.shift, 1e-300)
        for _ in range(8):
            shifted = [[exact.exact(q[i, j]) + (exact.exact(shift) if i == j else 0) for j in range(q.shape[0])]
                       for i in range(q.shape[0])]
            if exact.is_psd(shifted):
                break
            shift *= 4
        else:
            return False, f"multiplier {block.name!r} could not be made exactly PSD"
        target = exact.add(target, exact.mul(weight, exact.gram(shifted, basis)), sign=-1)
    q0, main_basis = on_face(result.gram(con.blocks[0]), con.blocks[0].basis)
    return exact.certify_gram(target, main_basis, q0, rng)


def _affine_substitute(exponents: np.ndarray, coefficients: np.ndarray, shift: np.ndarray,
                       scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Terms of ``p(shift + scale * t)``, expanded one variable at a time (merged, canonical).

    An independent code path from the program's rescaling (which expands all variables at
    once through :func:`netbarrier.math.compose.affine_scaling_matrix`): for variable ``j``
    every term ``c z_j^e`` becomes ``sum_k C(e, k) shift_j^(e-k) scale_j^k c t_j^k``.
    """
    exps, coefs = exponents, coefficients
    for j in range(exps.shape[1]):
        if shift[j] == 0.0 and scale[j] == 1.0:
            continue
        e = exps[:, j]
        top = int(e.max(initial=0))
        if top == 0:
            continue
        owner = np.repeat(np.arange(e.size), e + 1)                 # one row per (term, k <= e)
        k = np.arange(owner.size) - np.repeat(np.cumsum(e + 1) - (e + 1), e + 1)
        binom = _binomials(top)[e[owner], k]
        factor = binom * np.float_power(shift[j], e[owner] - k) * np.float_power(scale[j], k)
        new = exps[owner].copy()
        new[:, j] = k
        exps, coefs = merge_terms(new, coefs[owner] * factor)
    if exps is exponents:
        exps, coefs = merge_terms(exps, coefs)
    return exps, coefs


@lru_cache(maxsize=64)
def _binomials(top: int) -> np.ndarray:
    """``C(a, b)`` for ``0 <= a, b <= top`` as floats (0 above the diagonal), read-only."""
    from math import comb

    table = np.array([[comb(a, b) for b in range(top + 1)] for a in range(top + 1)], dtype=float)
    table.setflags(write=False)
    return table


def _gram_terms(gram: np.ndarray, basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unmerged terms of ``m^T Q m`` from the upper triangle (off-diagonal entries twice)."""
    i, j, weights = _triangle(basis.shape[0])
    return basis[i] + basis[j], weights * gram[i, j]


@lru_cache(maxsize=256)
def _triangle(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``np.triu_indices(n)`` and the weight of each entry (1 on the diagonal, 2 off it), read-only."""
    i, j = np.triu_indices(n)
    weights = np.where(i == j, 1.0, 2.0)
    for array in (i, j, weights):
        array.setflags(write=False)
    return i, j, weights


def float_identity_check(con: SOSConstraint, result: SOSResult, decisions: np.ndarray,
                         settings: VerificationSettings, poly: Polynomial | None = None) -> ConstraintCheck:
    """Steps 1-4 of the module doc for one SOS condition ``con`` (floating point).

    ``result`` is the solved program, ``decisions`` the point and ``settings`` the
    :class:`VerificationSettings`.

    Vectorised: the rescaled polynomial, every ``g~_k s_k`` and ``m_0^T Q_0 m_0`` are laid out
    as one array of terms and merged once; ``poly`` is the certificate polynomial when the
    caller already rebuilt it.
    """
    space = result.program.variables
    poly = _certificate_polynomial(con, decisions) if poly is None else poly
    if con.rescaling is not None:
        exps, coefs = _affine_substitute(poly.exponents, poly.coefficients, *con.rescaling.coefficients(space))
    else:
        exps, coefs = poly.exponents, poly.coefficients
    if not np.all(np.isfinite(coefs)):
        return ConstraintCheck(con.name, "sos", False, "the rescaled polynomial overflowed")
    scale = float(np.abs(coefs).max(initial=0.0))
    term_exps, term_coefs, grams = [exps], [coefs], []
    for weight, block in zip(con.weights[1:], con.blocks[1:]):
        q, basis = on_face(result.gram(block), block.basis)
        lam = float(np.linalg.eigvalsh(q)[0]) if q.size else 0.0
        allowance = _fp_allowance(q, settings)  # bounds the error of the computed lambda_min
        # PSD for sure when lambda_min >= its error bound: no shift (a shift would add terms
        # g_k * shift * |m_k|^2 to the residual, which may lie outside a face's span)
        shift = 0.0 if lam >= allowance else max(0.0, -lam) + allowance
        shifted = q + shift * np.eye(q.shape[0])
        grams.append(GramCheck(block.name, q.shape[0], lam, 0.0, shift))
        s_exps, s_coefs = merge_terms(*_gram_terms(shifted, basis))
        w = np.abs(weight.coefficients).sum()
        scale = max(scale, float(np.abs(s_coefs).max(initial=0.0)) * w)
        term_exps.append((s_exps[:, None, :] + weight.exponents[None, :, :]).reshape(-1, len(space)))
        term_coefs.append(-np.multiply.outer(s_coefs, weight.coefficients).reshape(-1))
    main = con.blocks[0]
    q0, main_basis = on_face(result.gram(main), main.basis)
    main_exps, main_coefs = _gram_terms(q0, main_basis)
    term_exps.append(main_exps)
    term_coefs.append(-main_coefs)
    res_exps, res_coefs = merge_terms(np.vstack(term_exps), np.concatenate(term_coefs))
    scale = max(scale, float(np.abs(q0).max(initial=0.0)) * q0.shape[0])
    r = float(np.abs(res_coefs).max(initial=0.0)) + settings.fp_factor * EPS * scale
    n0 = q0.shape[0]
    lam0 = float(np.linalg.eigvalsh(q0)[0])
    required = n0 * r + _fp_allowance(q0, settings)
    grams.insert(0, GramCheck(main.name, n0, lam0, required))
    if res_coefs.size:
        sums, _ = unique_rows(main_exps)
        outside = locate_rows(sums, res_exps) < 0
        if outside.any():
            worst = float(np.abs(res_coefs[outside]).max())
            return ConstraintCheck(con.name, "sos", False,
                                   f"residual term of size {worst:.3g} lies outside the Gram basis span",
                                   residual=r, grams=tuple(grams))
    if lam0 < required:
        return ConstraintCheck(con.name, "sos", False,
                               f"Gram matrix {main.name!r}: lambda_min {lam0:.3g} < required {required:.3g} "
                               f"(order {n0} x residual {r:.3g})", residual=r, grams=tuple(grams))
    return ConstraintCheck(con.name, "sos", True, "", residual=r, grams=tuple(grams))


def _sample_points(con: SOSConstraint, space, count: int, rng) -> np.ndarray:
    n = len(space)
    if con.domain is None:
        scales = np.repeat([0.1, 1.0, 10.0], -(-count // 3))[:count, None]
        return rng.standard_normal((count, n)) * scales
    box = con.domain.bounding_box()
    if box is None:
        # unbounded coordinates: draw from the boxes where given, a normal elsewhere
        pts = rng.standard_normal((count, n)) * 3.0
        for b in con.domain.boxes:
            idx = [space.index(v) for v in b.variables]
            pts[:, idx] = b.sample(count, rng)
        corners = np.zeros((0, n))
    else:
        pts = box.sample(count, rng)
        corners = np.vstack([box.corners(), box.center[None, :]])
    pts = np.vstack([corners, pts])
    return pts[_inside(con.domain, space, pts)]


def _inside(domain, space, pts: np.ndarray) -> np.ndarray:
    """``domain.contains(pts)``: box bounds compared directly, the other inequalities evaluated at once."""
    inside = np.ones(pts.shape[0], dtype=bool)
    for box in domain.boxes:
        idx = [space.index(v) for v in box.variables]
        inside &= np.all((pts[:, idx] >= box.lower) & (pts[:, idx] <= box.upper), axis=1)
    for g in domain.inequalities:
        if inside.any():
            inside[inside] = _values_and_magnitudes(g, pts[inside], magnitudes=False)[0] >= 0
    return inside


_TABLE_PLANS = BoundedMemo(64 * 2**20)  # per process: 64 MB of falsifier table plans


def _table_plan(exponents: np.ndarray) -> tuple:
    """The integer part of :func:`_monomial_table` for one exponent matrix.

    Returns ``(size, constant_rows, levels, take)``: the table's number of rows, its rows of
    degree 0, one ``(rows, parents, coordinate)`` per degree ``d >= 1`` (the slice of the
    table rows of degree ``d``, their parents' rows and the coordinate each multiplies by)
    and the rows of the requested exponents."""
    table_exps = parent_closure(exponents)
    degree = table_exps.sum(axis=1)
    levels = []
    for d in range(1, int(degree.max(initial=0)) + 1):
        rows = np.nonzero(degree == d)[0]  # contiguous: the canonical order is graded
        parents = table_exps[rows].copy()
        first = np.argmax(parents > 0, axis=1)
        parents[np.arange(rows.size), first] -= 1
        levels.append((slice(int(rows[0]), int(rows[-1]) + 1), locate_rows(table_exps, parents), first))
    constant_rows, take = np.nonzero(degree == 0)[0], locate_rows(table_exps, exponents)
    for array in (constant_rows, take, *(a for level in levels for a in level[1:])):
        array.setflags(write=False)  # shared by every caller of the memo
    return table_exps.shape[0], constant_rows, tuple(levels), take


def _monomial_table(exponents: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``z^a`` for every exponent row ``a`` (rows) at every point (columns).

    Built degree by degree over the exponents' closure under "lower the first nonzero
    exponent by one": each monomial is its parent times one coordinate, one vectorised
    product per degree (the plan of products depends only on ``exponents`` and is memoised,
    at most 64 MB per process).
    """
    exponents = np.ascontiguousarray(exponents, dtype=np.int64)
    plan = _TABLE_PLANS.get((exponents.shape, exponents.tobytes()), lambda: _table_plan(exponents))
    size, constant_rows, levels, take = plan
    table = np.empty((size, pts.shape[0]))
    table[constant_rows] = 1.0
    columns = np.ascontiguousarray(pts.T)
    for rows, parents, coordinate in levels:
        table[rows] = table[parents] * columns[coordinate]
    return table[take]


_TABLES = BoundedMemo(64 * 2**20)  # per process: 64 MB of falsifier tables


def monomial_table(exponents: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``z^a`` for every exponent row ``a`` (rows) at every point of ``pts`` (columns), read-only.

    Memoised (at most 64 MB per process) by the bytes of both arrays: the falsifier draws the
    same points for every certificate of a program's shape (its seed is fixed), so the many
    same-shaped problems of a network share their tables.  A hit is the same computation on
    the same bits, so the values are the ones computed afresh.

    Parameters
    ----------
    exponents : ndarray of int, shape (terms, variables)
        The monomials.
    pts : ndarray of float, shape (points, variables)
        The points.
    """
    exponents = np.ascontiguousarray(exponents, dtype=np.int64)
    pts = np.ascontiguousarray(pts, dtype=float)
    key = (exponents.shape, exponents.tobytes(), pts.shape, pts.tobytes())

    def build():
        table = _monomial_table(exponents, pts)
        table.setflags(write=False)
        return table

    return _TABLES.get(key, build)


def _values_and_magnitudes(poly: Polynomial, pts: np.ndarray, magnitudes: bool = True):
    """``p(z)`` and ``|p|(|z|)`` (absolute coefficients) at every point, from one table of monomials.

    With ``magnitudes=False`` the second array is None (one table pass less)."""
    values = np.zeros(pts.shape[0])
    magnitude = np.zeros(pts.shape[0]) if magnitudes else None
    if not poly.nterms:
        return values, magnitude
    chunk = max(1, 4_000_000 // poly.nterms)
    abs_coefs = np.abs(poly.coefficients)
    for start in range(0, pts.shape[0], chunk):
        table = monomial_table(poly.exponents, pts[start:start + chunk])
        values[start:start + chunk] = poly.coefficients @ table
        if magnitudes:
            magnitude[start:start + chunk] = abs_coefs @ np.abs(table)  # |z^a| = |z|^a
    return values, magnitude


def falsify(con: SOSConstraint, result: SOSResult, decisions: np.ndarray, settings: VerificationSettings,
            rng, poly: Polynomial | None = None) -> tuple[float | None, tuple | None, bool]:
    """Evaluate ``p`` on samples of its set; returns (min value, its point, passed).

    ``p`` is the polynomial of ``con`` at ``decisions`` (or ``poly`` when given); ``result`` gives the
    program's variables, ``settings`` the number of samples and the tolerance, and ``rng`` draws
    the samples.  A sample fails when

    .. math::  p(z) < -\\mathrm{tol}\\,(1 + |p|(|z|)),

    so with ``tol >= 0`` only the samples where ``p(z) < 0`` (or is NaN) can fail, and
    ``|p|(|z|)`` is evaluated there only."""
    space = result.program.variables
    poly = _certificate_polynomial(con, decisions) if poly is None else poly
    pts = _sample_points(con, space, settings.falsifier_samples, rng)
    if pts.shape[0] == 0:
        return None, None, True
    tol = settings.falsifier_tolerance
    values, _ = _values_and_magnitudes(poly, pts, magnitudes=False)
    suspects = ~(values >= 0) if tol >= 0 else np.ones(values.shape, dtype=bool)  # NaN is a suspect
    passed = True
    if suspects.any():
        _, magnitude = _values_and_magnitudes(poly, pts[suspects])
        passed = bool((values[suspects] + tol * (1.0 + magnitude)).min() >= 0)
    k = int(np.argmin(values))
    return float(values[k]), tuple(float(v) for v in pts[k]), passed


def verify_certificate(result: SOSResult, settings: VerificationSettings | None = None,
                       rng=0) -> Verification:
    """Decide whether a solved SOS program is a certificate (see module doc).

    Parameters
    ----------
    result : SOSResult
    settings : VerificationSettings, optional
    rng : numpy Generator or int seed
        Randomness of the sampling falsifier (default seed 0).
    """
    settings = settings or VerificationSettings()
    status = result.status
    if status is SolverStatus.INFEASIBLE:
        return Verification(CertificateStatus.INFEASIBLE, f"solver reports infeasible ({result.output.raw_status})")
    if not status.has_solution or result.output.x is None:
        return Verification(CertificateStatus.SOLVER_FAILURE,
                            f"solver returned {status.value} ({result.output.raw_status})")
    rng = np.random.default_rng(rng)
    decisions, clipped = _projected_decisions(result)
    checks: list[ConstraintCheck] = []
    for con in result.program.sos_constraints:
        poly = _certificate_polynomial(con, decisions)  # rebuilt once, for the identity and the falsifier
        check = check_identity(con, result, decisions, settings, rng, poly)
        fmin, fpoint, fpassed = falsify(con, result, decisions, settings, rng, poly)
        if check.passed and not fpassed:
            check = ConstraintCheck(con.name, "sos", False, f"falsifier found p = {fmin:.3g} < 0 at {fpoint}",
                                    check.residual, check.grams, fmin, fpoint, check.exact_s)
        else:
            check = ConstraintCheck(check.name, check.kind, check.passed, check.reason, check.residual,
                                    check.grams, fmin, fpoint, check.exact_s)
        checks.append(check)
    for eq in result.program.equalities:
        if eq.certificate is not None:
            continue
        size = eq.expression.with_decisions(decisions).max_abs_coefficient()
        ok = size <= settings.equality_tolerance
        checks.append(ConstraintCheck(eq.name, "equality", ok, "" if ok else f"coefficient {size:.3g} != 0", size))
    for ineq in result.program.inequalities:
        value = ineq.expression.with_decisions(decisions).constant_term()
        ok = value >= -settings.inequality_tolerance
        checks.append(ConstraintCheck(ineq.name, "inequality", ok, "" if ok else f"value {value:.3g} < 0", value))
    failed = [c for c in checks if not c.passed]
    if status is not SolverStatus.OPTIMAL:
        reason = f"solver status is {status.value}, not optimal"
        return Verification(CertificateStatus.UNVERIFIED, reason, tuple(checks), decisions)
    if failed:
        reason = "; ".join(f"{c.name}: {c.reason}" for c in failed)
        return Verification(CertificateStatus.UNVERIFIED, reason, tuple(checks), decisions)
    note = f" (nonnegative scalars projected by {clipped:.1e})" if clipped else ""
    exact_names = [c.name for c in checks if c.reason.startswith("exact")]
    if exact_names:
        note += f"; exactly in rational arithmetic: {', '.join(exact_names)}"
    return Verification(CertificateStatus.VERIFIED, "all identities, margins and samples passed" + note,
                        tuple(checks), decisions)
