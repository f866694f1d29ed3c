"""The affine tube (SPEC 2.4): support functions of ``R_k`` for affine closed loops.

The row recurrence ``omega A^k`` over the vertices of ``I0`` and each step's disturbance box, in
outward-rounded interval floats (:func:`affine_float_bounds`), its exact-rational recomputation
by a forward column recurrence over integers (:func:`affine_exact_bounds`, for validation), and
the worst-case trajectory that attains a bound (:func:`affine_witness`).  The row functionals
(:func:`affine_rows`) and the matrices ``A, B, c`` (:func:`affine_system`) are shared by them.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from ...math.intervals import (enclose_rationals, interval_add, interval_matmul, interval_multiply, interval_sum,
    round_down, round_up)
from .loop import ClosedLoop
from .results import TubeBounds

__all__ = ["affine_rows", "affine_system", "guaranteed_rows", "affine_float_bounds", "affine_exact_bounds",
           "affine_witness"]


def affine_rows(cl: ClosedLoop):
    """The affine row functionals of the closed loop ``cl``: ``(group, index, omega, direct, constant)`` each.

    ``group`` is ``"x"``, ``"xh"``, ``"y"``, ``"yh"`` or ``"u"``; a row's value is
    ``omega . z + direct . v + constant`` (exact rationals; ``z = (x, xh)``, ``v`` the disturbances).
    """
    n = cl.n
    nz = 2 * n
    out = []
    for group, polys in (("y", cl.outputs), ("yh", cl.est_outputs), ("u", cl.law)):
        for k, q in enumerate(polys):
            coef, const = q.linear()
            out.append((group, k, coef[:nz], coef[nz:], const))
    rows = [("x", k, [Fraction(int(j == k)) for j in range(nz)], [Fraction(0)] * cl.n_disturbances, Fraction(0))
            for k in range(n)]
    rows += [("xh", k, [Fraction(int(j == n + k)) for j in range(nz)], [Fraction(0)] * cl.n_disturbances,
              Fraction(0)) for k in range(n)]
    return rows + out


def affine_system(cl: ClosedLoop):
    """``(A, B, c)`` of the affine closed loop ``cl``: ``z+ = A z + B v + c`` (lists of exact rationals)."""
    nz = 2 * cl.n
    A, B, c = [], [], []
    for q in cl.true_next + cl.est_next:
        coef, const = q.linear()
        A.append(coef[:nz])
        B.append(coef[nz:])
        c.append(const)
    return A, B, c


def _split(cl, values_lo, values_hi, rows):
    lo, hi = {}, {}
    sizes = {"x": cl.n, "xh": cl.n, "y": len(cl.outputs), "yh": len(cl.est_outputs), "u": len(cl.law)}
    for g, size in sizes.items():
        idx = [r for r, row in enumerate(rows) if row[0] == g]
        lo[g] = values_lo[:, idx] if idx else np.zeros((values_lo.shape[0], 0))
        hi[g] = values_hi[:, idx] if idx else np.zeros((values_hi.shape[0], 0))
        assert len(idx) == size
    return lo, hi


def guaranteed_rows(cl: ClosedLoop, rows, input_bounds) -> list:
    """Indices into ``rows`` (:func:`affine_rows` of ``cl``) of the distinct row functionals whose bounds
    the certificate uses: x, xh, y, yh, and u when ``input_bounds``; each random variable counted once.

    Two rows are the same random variable when their ``omega`` agree; for a fully observed subsystem
    ``xh = x`` on every trajectory (``I0`` holds only pairs ``(x, x)`` and ``xh+ = x+``), so ``omega``
    is compared folded, ``omega_x + omega_xh``: the x and xh rows (and ``h1(x)``, ``h1(xh)``) are one
    event, not two.
    """
    groups = ("x", "xh", "y", "yh") + (("u",) if input_bounds else ())
    n = cl.n
    seen, out = set(), []
    for r, row in enumerate(rows):
        omega = row[2]
        key = tuple(a + b for a, b in zip(omega[:n], omega[n:])) if cl.exact_estimate else tuple(omega)
        if row[0] in groups and key not in seen:
            seen.add(key)
            out.append(r)
    return out


def affine_float_bounds(cl: ClosedLoop, polygons, Vlo, Vhi, T, functional=None) -> TubeBounds:
    """Rigorous (outward-rounded) bounds of every row over ``R_k``, by the row recurrence ``omega A^k``.

    ``cl`` is the affine closed loop, ``polygons`` the exact vertices of ``I0`` per state component,
    ``[Vlo, Vhi]`` the disturbance box and ``T`` the horizon.
    ``functional = (c, columns, scales, counted rows)``: the Gaussian columns are not boxed; each row
    gets ``± c * s_{omega,k}`` with ``s^2 = sum_{i<k} sum_j (omega A^i B)_j^2 scale_j^2`` (rounded up),
    and ``raw.events`` counts the one-sided events of the counted rows with ``s > 0``.
    """
    A, B, c = affine_system(cl)
    rows = affine_rows(cl)
    n = cl.n
    Alo, Ahi = enclose_rationals(A)
    Blo, Bhi = enclose_rationals(B) if cl.n_disturbances else (np.zeros((2 * n, 0)), np.zeros((2 * n, 0)))
    clo, chi = enclose_rationals(c)
    Wlo, Whi = enclose_rationals([r[2] for r in rows])
    dv = cl.n_disturbances
    Dlo, Dhi = enclose_rationals([r[3] for r in rows]) if dv else (np.zeros((len(rows), 0)), np.zeros((len(rows), 0)))
    k0lo, k0hi = enclose_rationals([r[4] for r in rows])
    plo, phi = interval_multiply(Dlo, Dhi, Vlo[None, :], Vhi[None, :])
    dlo, dhi = interval_sum(plo, phi, axis=1)
    direct_lo, direct_hi = interval_add(dlo, dhi, k0lo, k0hi)
    verts = [(enclose_rationals([v[0] for v in poly]), enclose_rationals([v[1] for v in poly])) for poly in polygons]
    q = len(rows)
    Slo, Shi = np.zeros(q), np.zeros(q)
    var = np.zeros(q)
    events = 0
    if functional is not None:
        fc, cols, scales, counted = functional
        scale2 = round_up(np.asarray(scales, float) ** 2)
        # structural zeros (exact): a row's noise part is identically 0 until omega A^i B_gauss != 0
        a_pat = np.array([[x != 0 for x in row] for row in A], dtype=bool).reshape(2 * n, 2 * n)
        b_pat = np.array([[row[j] != 0 for j in cols] for row in B], dtype=bool).reshape(2 * n, len(cols))
        w_pat = np.array([[x != 0 for x in r[2]] for r in rows], dtype=bool).reshape(q, 2 * n)
        noisy = np.zeros(q, dtype=bool)
    out_lo, out_hi = np.zeros((T + 1, q)), np.zeros((T + 1, q))
    for k in range(T + 1):
        hlo, hhi = np.zeros(q), np.zeros(q)
        for j, ((alo, ahi), (blo, bhi)) in enumerate(verts):
            ulo, uhi = interval_multiply(Wlo[:, j:j + 1], Whi[:, j:j + 1], alo[None, :], ahi[None, :])
            vlo, vhi = interval_multiply(Wlo[:, n + j:n + j + 1], Whi[:, n + j:n + j + 1], blo[None, :], bhi[None, :])
            slo, shi = interval_add(ulo, uhi, vlo, vhi)
            hlo, hhi = interval_add(hlo, hhi, slo.min(axis=1), shi.max(axis=1))
        tlo, thi = interval_add(hlo, hhi, Slo, Shi)
        out_lo[k], out_hi[k] = interval_add(tlo, thi, direct_lo, direct_hi)
        if functional is not None:
            spread = round_up(fc * round_up(np.sqrt(var)))
            out_lo[k], out_hi[k] = round_down(out_lo[k] - spread), round_up(out_hi[k] + spread)
            events += 2 * int(np.count_nonzero(noisy[counted]))
        if k == T:
            break
        if dv:
            glo, ghi = interval_matmul(Wlo, Whi, Blo, Bhi)
            plo, phi = interval_multiply(glo, ghi, Vlo[None, :], Vhi[None, :])
            splo, sphi = interval_sum(plo, phi, axis=1)
            Slo, Shi = interval_add(Slo, Shi, splo, sphi)
            if functional is not None and len(cols):
                live = (w_pat.astype(int) @ b_pat.astype(int)) > 0  # (q, gaussian columns)
                g2 = np.where(live, round_up(np.maximum(glo[:, cols] ** 2, ghi[:, cols] ** 2)), 0.0)
                _, add = interval_sum(np.zeros_like(g2), np.where(live, round_up(g2 * scale2[None, :]), 0.0), axis=1)
                var = np.where(live.any(axis=1), round_up(var + add), var)
                noisy |= live.any(axis=1)
        cclo, cchi = interval_matmul(Wlo, Whi, clo[:, None], chi[:, None])
        Slo, Shi = interval_add(Slo, Shi, cclo[:, 0], cchi[:, 0])
        Wlo, Whi = interval_matmul(Wlo, Whi, Alo, Ahi)
        if functional is not None:
            w_pat = (w_pat.astype(int) @ a_pat.astype(int)) > 0
    lo, hi = _split(cl, out_lo, out_hi, rows)
    raw = TubeBounds(lo, hi, "affine (exact support functions, outward-rounded floats)")
    raw.events = events
    return raw


def _scaled_ints(values) -> tuple[np.ndarray, int]:
    """Rationals as integers over one common denominator: ``values = ints / den`` (object array)."""
    arr = np.asarray(values, dtype=object)
    den = 1
    for q in arr.flat:
        den = math.lcm(den, Fraction(q).denominator)
    ints = np.empty(arr.shape, dtype=object)
    for idx, q in np.ndenumerate(arr):
        q = Fraction(q)
        ints[idx] = q.numerator * (den // q.denominator)
    return ints, den


def affine_exact_bounds(cl: ClosedLoop, polygons, Vq, T, cols=(), scales=()):
    """The bounds of :func:`affine_float_bounds` in exact rationals, by an independent forward (column)
    recurrence: ``Phi_{k+1} = A Phi_k``, ``Psi_{k} = A^k B``, ``d_{k+1} = A d_k + c``, midpoint-radius
    disturbances.  Also the exact variances ``sum_{i<k} sum_{j in cols} (omega Psi_i)_j^2 scale_j^2``
    (functional mode: ``cols`` the Gaussian columns of ``v``, ``scales`` their standard deviations).

    ``cl``, ``polygons`` and ``T`` as for :func:`affine_float_bounds`; ``Vq`` is the disturbance box
    as exact ``(lower, upper)`` pairs.  Returns ``(rows, lower, upper, variances)``, per step a list
    over the rows.  The matrix recurrences run on integers over a common denominator (no gcd per
    operation)."""
    A, B, c = affine_system(cl)
    rows = affine_rows(cl)
    m, n, q = 2 * cl.n, cl.n, len(rows)
    dv = cl.n_disturbances
    Ai, dA = _scaled_ints(A)
    Oi, dO = _scaled_ints([r[2] for r in rows])
    Di, dD = _scaled_ints([r[3] for r in rows]) if dv else (np.zeros((q, 0), dtype=object), 1)
    const = [r[4] for r in rows]
    verts = [_scaled_ints([[a, b] for a, b in poly]) for poly in polygons]
    mid_i, dM = _scaled_ints([[(a + b) / 2 for a, b in Vq]]) if dv else (np.zeros((1, 0), dtype=object), 1)
    rad_i, dR = _scaled_ints([[(b - a) / 2 for a, b in Vq]]) if dv else (np.zeros((1, 0), dtype=object), 1)
    mid_i, rad_i = mid_i[0], rad_i[0]
    sc2 = [Fraction(float(s)) ** 2 for s in scales]
    s2i, dS = _scaled_ints([sc2]) if sc2 else (np.zeros((1, 0), dtype=object), 1)
    s2i = s2i[0]
    Phi, dPhi = np.array([[int(i == j) for j in range(m)] for i in range(m)], dtype=object), 1
    if dv:
        Psi, dPsi = _scaled_ints(B)
    d = [Fraction(0)] * m
    # direct terms (same for every step): const + D mid ± |D| rad
    direct_c = [const[r] + Fraction(int(sum(Di[r, l] * mid_i[l] for l in range(dv))), dD * dM) for r in range(q)]
    direct_s = [Fraction(int(sum(abs(Di[r, l]) * rad_i[l] for l in range(dv))), dD * dR) for r in range(q)]
    gen_lo = [Fraction(0)] * q
    gen_hi = [Fraction(0)] * q
    var = [Fraction(0)] * q
    out_lo, out_hi, out_var = [], [], []
    for k in range(T + 1):
        rowphi = Oi.dot(Phi) if m else np.zeros((q, 0), dtype=object)  # over dO * dPhi
        sup = [0] * q
        inf = [0] * q
        scale_v = 1
        for vi, dV in verts:
            scale_v = math.lcm(scale_v, dV)
        for j, (vi, dV) in enumerate(verts):
            f = scale_v // dV
            for r in range(q):
                vals = [rowphi[r, j] * a * f + rowphi[r, n + j] * b * f for a, b in vi]
                sup[r] += max(vals)
                inf[r] += min(vals)
        den = dO * dPhi * scale_v
        lo_k, hi_k = [], []
        for r in range(q):
            centre = sum((Fraction(int(Oi[r, i]), dO) * d[i] for i in range(m) if Oi[r, i]), Fraction(0))
            centre += direct_c[r]
            lo_k.append(Fraction(int(inf[r]), den) + centre - direct_s[r] + gen_lo[r])
            hi_k.append(Fraction(int(sup[r]), den) + centre + direct_s[r] + gen_hi[r])
        out_lo.append(lo_k)
        out_hi.append(hi_k)
        out_var.append(list(var))
        if k == T:
            break
        if dv:
            g = Oi.dot(Psi)  # over dO * dPsi
            for r in range(q):
                ctr = sum(g[r, l] * mid_i[l] for l in range(dv))
                spr = sum(abs(g[r, l]) * rad_i[l] for l in range(dv))
                gen_lo[r] += Fraction(int(ctr), dO * dPsi * dM) - Fraction(int(spr), dO * dPsi * dR)
                gen_hi[r] += Fraction(int(ctr), dO * dPsi * dM) + Fraction(int(spr), dO * dPsi * dR)
                if len(cols):
                    v2 = sum(g[r, l] ** 2 * s2i[t] for t, l in enumerate(cols))
                    var[r] += Fraction(int(v2), (dO * dPsi) ** 2 * dS)
            Psi, dPsi = Ai.dot(Psi), dPsi * dA
        d = [sum((Fraction(int(Ai[i, j]), dA) * d[j] for j in range(m) if Ai[i, j]), Fraction(0)) + c[i]
             for i in range(m)]
        Phi, dPhi = Ai.dot(Phi), dPhi * dA
    return rows, out_lo, out_hi, out_var


def affine_witness(cl: ClosedLoop, polygons, Vlo, Vhi, group, index, step, upper) -> dict:
    """The initial pair (a vertex per component) and disturbance sequence that extremise one row at
    ``step`` (floats; an illustration of the failure, exact for an affine loop up to rounding).

    The row is ``(group, index)`` of :func:`affine_rows` of ``cl``, its upper bound when ``upper``
    (else its lower one); ``polygons`` are ``I0``'s vertices per component and ``[Vlo, Vhi]`` the
    disturbance box.  Returns ``{"state", "estimate", "disturbances", "disturbance_names"}``.
    """
    A, B, c = affine_system(cl)
    rows = affine_rows(cl)
    r = next(i for i, row in enumerate(rows) if row[0] == group and row[1] == index)
    A = np.array(A, dtype=float)
    B = np.array(B, dtype=float).reshape(2 * cl.n, cl.n_disturbances)
    sign = 1.0 if upper else -1.0
    omega = sign * np.array(rows[r][2], dtype=float)
    n = cl.n
    seq = []
    powers = [omega]
    for _ in range(step):
        powers.append(powers[-1] @ A)
    final = powers[step]
    x0, xh0 = [], []
    for j, poly in enumerate(polygons):
        vals = [final[j] * float(a) + final[n + j] * float(b) for a, b in poly]
        a, b = poly[int(np.argmax(vals))]
        x0.append(float(a))
        xh0.append(float(b))
    for t in range(step):  # v_t enters through omega A^(step-1-t) B
        g = powers[step - 1 - t] @ B
        seq.append(np.where(g >= 0, Vhi, Vlo).tolist())
    return {"state": x0, "estimate": xh0, "disturbances": seq, "disturbance_names": list(cl.names[2 * n:])}
