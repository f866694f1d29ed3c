"""Independent validation of the nonlinear tube (:mod:`.nonlinear`) and its cap search.

:func:`validate_nonlinear_tube` re-derives, in exact rationals, from the closed loop and the
reported tube boxes (not from the float path's intermediate numbers):

1. every remainder enclosure ``Q_k``: ``F0(zbar + Δ, dbar + Δd) - A_k (zbar + Δ)`` expanded by the
   binomial theorem term by term and evaluated in exact interval arithmetic (each result rounded
   outward to multiples of ``2^-400``) on the same sub-boxes of the *reported* box ``Z_k``; it must
   lie inside the float ``Q_k``;
2. the covariance ``P_k`` of the linear Gaussian part, exactly from the ``A_k``, below ``s_k^2``;
3. the mean's exact support functions over ``I0``'s box and the exact ``Q_k``; the reported box must
   contain them widened by ``t_k sqrt(P_k)`` (a forged, too narrow tube fails here);
4. the rows ``h1(x)``, ``h1(xh)``, ``l(xh, wh)`` over the reported boxes, exactly;
5. the tail from the levels;

and simulates trajectories with the model's own polynomials whose noise is drawn Gaussian and
scaled into the truncation event ``E`` (half of them onto its boundary), which must stay inside.

.. math::  E = \\{|n_{k,i}| \\le t_k \\bar s_{k,i}\\},\\qquad n_{k+1} = A_k n_k + G \\xi_k
"""

from __future__ import annotations

import math
import time
from fractions import Fraction
from math import comb

import numpy as np

from ...validate.verify import CertificateStatus
from .compute import tube_result
from .nonlinear import NonlinearLoop, _subdivide, nonlinear_loop, nonlinear_tail, pieces_for
from .results import TubeResult
from .validate import VALIDATORS, _escapes, _random_runs, _simulate

__all__ = ["validate_nonlinear_tube"]

_GRID = 2 ** 400


def _dn(q):
    return Fraction(math.floor(q * _GRID), _GRID)


def _up(q):
    return Fraction(math.ceil(q * _GRID), _GRID)


def _expand(q, ref):
    """``q(ref + Δ)`` by the binomial theorem, term by term: ``{exponents: Fraction}`` (independent of
    :meth:`RationalPolynomial.compose`)."""
    out = {}
    for k, c in q.terms.items():
        terms = {tuple([0] * len(k)): c}
        for j, e in enumerate(k):
            if not e:
                continue
            new = {}
            for key, val in terms.items():
                for i in range(e + 1):
                    nk = list(key)
                    nk[j] += i
                    nk = tuple(nk)
                    new[nk] = new.get(nk, Fraction(0)) + val * comb(e, i) * ref[j] ** (e - i)
            terms = new
        for key, val in terms.items():
            out[key] = out.get(key, Fraction(0)) + val
    return {k: v for k, v in out.items() if v != 0}


def _exact_range(terms, cells):
    """The exact interval extension of ``terms`` over each cell (list of ``[(lo, hi), ...]``), hulled."""
    lo_all = hi_all = None
    for box in cells:
        tlo = thi = Fraction(0)
        for k, c in terms.items():
            mlo = mhi = c
            for j, e in enumerate(k):
                if not e:
                    continue
                a, b = box[j]
                cands = [a ** e, b ** e]
                if e % 2 == 0 and a < 0 < b:
                    cands.append(Fraction(0))
                plo, phi = min(cands), max(cands)
                prods = [mlo * plo, mlo * phi, mhi * plo, mhi * phi]
                mlo, mhi = _dn(min(prods)), _up(max(prods))
            tlo, thi = tlo + mlo, thi + mhi
        lo_all = tlo if lo_all is None else min(lo_all, tlo)
        hi_all = thi if hi_all is None else max(hi_all, thi)
    return lo_all, hi_all


def _cells(lo, hi, split, pieces):
    clo, chi = _subdivide(np.asarray(lo, float), np.asarray(hi, float), split, pieces)
    return [[(Fraction(float(a)), Fraction(float(b))) for a, b in zip(rl, rh)] for rl, rh in zip(clo, chi)]


def _reported_box(nl: NonlinearLoop, raw, k):
    n = nl.cl.n
    lo, hi = raw.lo["x"][k], raw.hi["x"][k]
    if nl.nz > n:
        lo, hi = np.concatenate([lo, raw.lo["xh"][k]]), np.concatenate([hi, raw.hi["xh"][k]])
    return lo, hi


def _check_exact(nl: NonlinearLoop, setup, raw, rec, T) -> list:
    """Steps 1-5 of the module doc; the problems found."""
    from .nonlinear import _initial_box

    nz, nd = nl.nz, nl.nd
    problems = []
    cols = list(nl.d_columns)
    Dlo, Dhi = setup.Vlo[cols], setup.Vhi[cols]
    dref = [Fraction(float(v)) for v in rec.dref]
    z0lo, z0hi = _initial_box(nl.cl, setup, nz)
    zbox0 = [(Fraction(float(a)), Fraction(float(b))) for a, b in zip(z0lo, z0hi)]
    As = [[[Fraction(float(v)) for v in row] for row in A] for A in rec.A]
    GDG = [[sum(nl.G[i][g] * nl.G[j][g] * nl.variances[g] for g in range(len(nl.variances))) for j in range(nz)]
           for i in range(nz)]
    P = [[Fraction(0)] * nz for _ in range(nz)]
    Qs = []
    pieces = pieces_for(nz)
    for k in range(T + 1):
        zlo, zhi = _reported_box(nl, raw, k)
        if not (np.all(np.isfinite(zlo)) and np.all(np.isfinite(zhi))):
            return [f"step {k}: the reported tube is not finite"]
        # 2: covariance against s_k
        for i in range(nz):
            if Fraction(float(rec.s[k, i])) ** 2 < P[i][i]:
                problems.append(f"step {k}: s[{i}] = {rec.s[k, i]:.6g} is below the exact standard deviation "
                                f"{math.sqrt(float(P[i][i])):.6g}")
        # 3: the mean's support functions, widened by t_k sqrt(P_ii), inside the reported box
        t = Fraction(float(rec.levels[k]))
        for i in range(nz):
            mlo, mhi = _support(i, k, As, Qs, zbox0)
            for gap, side in ((mlo - Fraction(float(zlo[i])), "lower"), (Fraction(float(zhi[i])) - mhi, "upper")):
                if gap < 0 or gap ** 2 < t ** 2 * P[i][i]:
                    problems.append(f"step {k}: the reported tube's {side} end of coordinate {i} does not contain "
                                    f"the exact mean range widened by t_k s_k (a tube too narrow)")
        # 4: the rows over the reported box
        box_lo, box_hi = np.concatenate([zlo, Dlo]), np.concatenate([zhi, Dhi])
        mid = (box_lo + box_hi) / 2
        for g in ("y", "yh", "u"):
            if g == "u" and k == T:
                continue
            for i, q in enumerate(nl.rows[g]):
                a, b = _exact_range(_expand(q, [Fraction(float(v)) for v in mid]),
                                    _shifted_cells(box_lo, box_hi, mid, nz, pieces_for(nz, 64)))
                if Fraction(float(raw.lo[g][k, i])) > a or Fraction(float(raw.hi[g][k, i])) < b:
                    problems.append(f"step {k}: row {g}[{i}] exceeds its reported range")
        if k == T or problems:
            break
        # 1: the remainder enclosure over the reported box
        cells = _shifted_cells(np.concatenate([zlo, Dlo]), np.concatenate([zhi, Dhi]),
                               np.concatenate([rec.refs[k], rec.dref]), nz, pieces)
        zref = [Fraction(float(v)) for v in rec.refs[k]]
        q_exact = []
        for i, q in enumerate(nl.next):
            terms = _expand(q, zref + dref)
            for j in range(nz):
                a = As[k][i][j]
                if a:
                    key = tuple(int(t_ == j) for t_ in range(nz + nd))
                    terms[key] = terms.get(key, Fraction(0)) - a
                    zero = (0,) * (nz + nd)
                    terms[zero] = terms.get(zero, Fraction(0)) - a * zref[j]
            a, b = _exact_range(terms, cells)
            if Fraction(float(rec.Qlo[k, i])) > a or Fraction(float(rec.Qhi[k, i])) < b:
                problems.append(f"step {k}: the remainder enclosure Q[{i}] = [{rec.Qlo[k, i]:.6g}, {rec.Qhi[k, i]:.6g}] "
                                f"does not contain the exact one [{float(a):.6g}, {float(b):.6g}]")
            q_exact.append((a, b))
        Qs.append(q_exact)
        A = As[k]
        AP = [[sum(A[i][l] * P[l][j] for l in range(nz)) for j in range(nz)] for i in range(nz)]
        P = [[sum(AP[i][l] * A[j][l] for l in range(nz)) + GDG[i][j] for j in range(nz)] for i in range(nz)]
    if abs(nonlinear_tail(rec.levels, rec.s) - rec.tail) > 0:
        problems.append("the tail does not follow from the levels")
    return problems


def _shifted_cells(box_lo, box_hi, ref, split, pieces):
    """Exact sub-boxes covering ``[box_lo, box_hi] - ref`` (``ref`` floats), cut as the float path cuts them;
    each cell end is checked to cover the exact difference."""
    lo = np.nextafter(np.asarray(box_lo, float) - ref, -np.inf)
    hi = np.nextafter(np.asarray(box_hi, float) - ref, np.inf)
    for a, b, r, l_, h_ in zip(box_lo, box_hi, ref, lo, hi):
        if Fraction(float(l_)) > Fraction(float(a)) - Fraction(float(r)) or \
                Fraction(float(h_)) < Fraction(float(b)) - Fraction(float(r)):
            raise ArithmeticError("a shifted box end does not cover its exact value")
    return _cells(lo, hi, split, pieces)


def _support(i, k, As, Qs, zbox0):
    """Exact ``[min, max]`` of coordinate ``i`` of ``m_k = Phi(k,0) m_0 + sum_t Phi(k,t+1) q_t``."""
    nz = len(zbox0)
    r = [Fraction(int(j == i)) for j in range(nz)]
    lo = hi = Fraction(0)
    for t in range(k - 1, -1, -1):
        for j in range(nz):
            a, b = Qs[t][j]
            lo += min(r[j] * a, r[j] * b)
            hi += max(r[j] * a, r[j] * b)
        r = [sum(r[l] * As[t][l][j] for l in range(nz)) for j in range(nz)]
    for j in range(nz):
        a, b = zbox0[j]
        lo += min(r[j] * a, r[j] * b)
        hi += max(r[j] * a, r[j] * b)
    return lo, hi


def _event_noise(nl: NonlinearLoop, rec, vseq, rng):
    """Gaussian noise scaled into the truncation event (half of the runs onto its boundary), in ``vseq``."""
    cl = nl.cl
    gauss = [j for j, c in enumerate(cl.components) if c.gaussian]
    if not gauss:
        return vseq
    M, T = vseq.shape[0], rec.A.shape[0]
    scales = np.array([cl.components[j].scale for j in gauss])
    xi = rng.standard_normal((M, T, len(gauss))) * scales
    G = np.array([[float(v) for v in row] for row in nl.G]).reshape(nl.nz, len(gauss))
    n = np.zeros((M, nl.nz))
    ratio = np.zeros(M)
    for k in range(T):
        n = n @ rec.A[k].T + xi[:, k] @ G.T
        lim = rec.levels[k + 1] * rec.s[k + 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(lim > 0, np.abs(n) / np.where(lim > 0, lim, 1.0), 0.0)
        ratio = np.maximum(ratio, r.max(axis=1) if r.size else 0.0)
    boundary = rng.random(M) < 0.5
    factor = np.where(boundary | (ratio > 1), (1.0 - 1e-9) / np.maximum(ratio, 1e-300), 1.0)
    out = vseq.copy()
    out[:, :T, [2 * cl.p + j for j in gauss]] = xi * factor[:, None, None]
    return out


def validate_nonlinear_tube(result: TubeResult, samples: int = 400, rng=0) -> TubeResult:
    """Independent validation of a nonlinear tube ``result`` (module doc); verified only if it passes.

    Parameters
    ----------
    result : TubeResult
        A result of :func:`~netbarrier.certificates.tube.compute_tube` with ``truncation="nonlinear"``.
    samples : int
        Random starts of the sampling check (besides the vertices of ``I0``).
    rng : int or Generator
        Seed of the sampling check.

    .. math::  Q_k^{\\mathrm{exact}} \\subseteq Q_k,\\quad \\bar s_{k,i}^2 \\ge (P_k)_{ii},\\quad
               \\mathrm{hull}(m_k) \\pm t_k \\sqrt{(P_k)_{ii}} \\subseteq Z_k
    """
    cl, setup, raw = result._raw
    if not result.passed:
        return result
    T = result.horizon
    start = time.perf_counter()
    rng = np.random.default_rng(rng)
    nl = nonlinear_loop(cl)
    rec = raw.nonlinear
    problems = ["rational recomputation: " + p for p in _check_exact(nl, setup, raw, rec, T)]
    starts, vseq = _random_runs(cl, setup, T, samples, rng)
    vseq = _event_noise(nl, rec, vseq, rng)
    traj = _simulate(cl, T, starts, vseq)
    bad, first = _escapes(raw, traj, T)
    escapes = int(bad.sum())
    if escapes:
        problems.append(f"{escapes} sampled trajectories leave the tube; first: {first}")
    validation = {"rational": not any(p.startswith("rational") for p in problems), "rational_checked": "all steps",
                  "samples": int(starts.shape[0]), "sample_escapes": escapes,
                  "remainder_width": rec.remainder_width}
    timings = dict(result.timings)
    timings["validation"] = time.perf_counter() - start
    if problems:
        status, reason = CertificateStatus.UNVERIFIED, "validation failed: " + "; ".join(problems[:3])
    else:
        status = CertificateStatus.VERIFIED
        reason = (f"tube ({raw.method}) passes every check for T = {T} ({raw.events} one-sided events, levels "
                  f"{float(np.min(rec.levels[1:])) if T else 0:.4g} to {float(np.max(rec.levels)):.4g}); smallest "
                  f"margin {result.margin:.4g}; remainder at most {rec.remainder_width:.3g} of the tube box; exact "
                  f"recomputation contained, {starts.shape[0]} sampled trajectories with truncated noise inside")
    return tube_result(cl, setup, raw, T, result.domain, result.input_bounds, result.margins, result.margin,
                       result.failure_step, result.failure, status, reason, validation, timings)


VALIDATORS["nonlinear"] = validate_nonlinear_tube
