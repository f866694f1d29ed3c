"""Independent validation of a tube (SPEC 2.4): :func:`validate_tube`.

The bounds are recomputed in exact rationals and must lie inside the float ones; closed-loop
trajectories simulated with the model's own polynomials (vertices of ``I0``, random pairs with
truncated noise, and for affine loops the worst case of every bound) must stay inside.
"""

from __future__ import annotations

import math
import time
from fractions import Fraction

import numpy as np

from ...errors import ModelError
from ...models.systems import hat
from ...validate.verify import CertificateStatus
from .levels import validate_union
from .moments import check_moments
from .affine import affine_exact_bounds, affine_rows, affine_system
from .compute import tube_result
from .interval import CompiledIntervalPolynomial, error_coordinates, interval_cells_exact, interval_cells_float
from .loop import ClosedLoop
from .results import TubeResult, TubeSetup
from .truncation import NoiseComponent, noise_substitutions

__all__ = ["validate_tube"]


VALIDATORS: dict = {}
"""Validators of other tube kinds by truncation name, registered by their modules (:mod:`.nonlinear_validate`)."""

_SAMPLE_TOL = 1e-9       # relative tolerance of the sampling check (float simulation vs rigorous bounds)


def _sample_noise(c: NoiseComponent, rho_lo, rho_hi, shape, rng):
    extreme = rng.random(shape) < 0.5
    side = np.where(rng.random(shape) < 0.5, rho_lo, rho_hi)
    if c.gaussian:
        inner = np.clip(rng.standard_normal(shape) * c.scale, rho_lo, rho_hi)
    else:
        inner = rho_lo + (rho_hi - rho_lo) * rng.random(shape)
    return np.where(extreme, side, inner)


def _random_runs(cl: ClosedLoop, setup: TubeSetup, T, samples, rng):
    """Starts (the vertices of ``I0`` and ``samples`` random pairs) and disturbance sequences: ``w, wh``
    in ``W'`` and bounded noise in its support (half of the draws at the ends); Gaussian noise in
    ``[-r s, r s]`` (box mode, half at the ends) or, functional mode, ``scale_j * eta`` with the whole
    whitened sequence ``eta`` in the ball ``|eta|_2 <= c`` (half on its sphere), so every bound's noise
    part is within ``c s`` (Cauchy-Schwarz)."""
    pairs = cl.subsystem.initial_pairs
    if cl.exact_estimate:
        verts = pairs.state.corners()
        xs = pairs.state.sample(samples, rng)
        starts = np.concatenate([np.concatenate([verts, verts], axis=1), np.concatenate([xs, xs], axis=1)])
    else:
        verts = pairs.vertices(limit=256)
        x0, xh0 = pairs.sample((samples,), rng)
        starts = np.concatenate([verts, np.concatenate([np.stack(x0, 1), np.stack(xh0, 1)], axis=1)])
    M, p, dv = starts.shape[0], cl.p, setup.Vlo.size
    vseq = np.zeros((M, T + 1, dv))
    for j in range(dv):
        lo, hi = setup.Vlo[j], setup.Vhi[j]
        c = cl.components[j - 2 * p] if j >= 2 * p else NoiseComponent("w", "input", False, 0.0, lo, hi)
        vseq[:, :, j] = _sample_noise(c, lo, hi, (M, T + 1), rng)
    if setup.functional is not None:
        gj = [j for j, c in enumerate(cl.components) if c.gaussian]
        if gj:
            eta = rng.standard_normal((M, T * len(gj)))
            eta /= np.maximum(np.linalg.norm(eta, axis=1, keepdims=True), 1e-300)
            radius = setup.functional[0] * np.where(rng.random(M) < 0.5, 1.0,
                                                    rng.random(M) ** (1.0 / (T * len(gj))))
            eta *= radius[:, None] * (1.0 - 1e-12)
            scales = np.array([cl.components[j].scale for j in gj])
            vseq[:, :T, [2 * p + j for j in gj]] = eta.reshape(M, T, len(gj)) * scales
    return starts, vseq


def _witness_runs(cl: ClosedLoop, setup: TubeSetup, T):
    """Affine loops: for every row, side and step ``k >= 1`` the initial pair (a vertex per component)
    and disturbances that attain the bound (functional mode: the worst noise direction in the ball)."""
    A, B, _ = affine_system(cl)
    rows = affine_rows(cl)
    n = cl.n
    A = np.array(A, dtype=float).reshape(2 * n, 2 * n)
    B = np.array(B, dtype=float).reshape(2 * n, cl.n_disturbances)
    gcols = list(setup.functional[1]) if setup.functional is not None else []
    scales = np.array(setup.functional[2]) if setup.functional is not None else np.zeros(0)
    verts = [np.array([[float(a), float(b)] for a, b in poly]) for poly in setup.polygons]
    starts, vseqs, labels = [], [], []
    for group, index, omega, direct, _ in rows:
        P = np.zeros((T + 1, 2 * n))
        P[0] = np.array(omega, dtype=float)
        for k in range(T):
            P[k + 1] = P[k] @ A
        PB = P @ B  # (T+1, dv): v_t enters omega z_k through P[k-1-t] B
        direct = np.array(direct, dtype=float)
        for sign in (1.0, -1.0):
            pick = []
            for j, V in enumerate(verts):
                vals = sign * (P[:, j, None] * V[None, :, 0] + P[:, n + j, None] * V[None, :, 1])
                pick.append(V[np.argmax(vals, axis=1)])  # (T+1, 2)
            for k in range(1, T + 1):
                if group == "u" and k == T:
                    continue
                v = np.tile(setup.Vlo, (T + 1, 1))
                g = sign * PB[k - 1::-1][:k]  # row t: P[k-1-t] B
                v[:k] = np.where(g >= 0, setup.Vhi, setup.Vlo)
                g_now = sign * direct
                v[k] = np.where(g_now > 0, setup.Vhi, np.where(g_now < 0, setup.Vlo, v[k]))
                if gcols:
                    G = g[:, gcols] * scales
                    norm = np.linalg.norm(G)
                    if norm > 0:
                        v[:k, gcols] = setup.functional[0] * G / norm * scales * (1.0 - 1e-12)
                starts.append([pk[k, 0] for pk in pick] + [pk[k, 1] for pk in pick])
                vseqs.append(v)
                labels.append((group, index, k, sign > 0))
    return np.array(starts), np.array(vseqs), labels


def _evaluate(poly, pts):
    """A model polynomial at many points, term by term over the variables it uses (its own exponents
    and coefficients; independent of the composed closed loop)."""
    out = np.zeros(pts.shape[0])
    for row, c in zip(poly.exponents, poly.coefficients):
        term = np.full(pts.shape[0], float(c))
        for j in np.flatnonzero(row):
            term = term * pts[:, j] ** int(row[j])
        out += term
    return out


def _simulate(cl: ClosedLoop, T, starts, vseq):
    """Closed-loop trajectories from ``starts`` (rows ``[x, xh]``) under the disturbance sequences
    ``vseq`` (runs x (T+1) x ``[w, wh, noise components]``), evaluated with the model's own
    polynomials (not the composed closed loop)."""
    sub, est, ctrl = cl.subsystem, cl.estimator, cl.controller
    M, n, p = starts.shape[0], cl.n, cl.p
    x, xh = starts[:, :n].copy(), starts[:, n:].copy()
    # noise substitution s = mu + L xi, as floats, for the model's polynomials
    comps_p, subs_p = noise_substitutions(sub, "process")
    comps_m, subs_m = noise_substitutions(sub, "measurement")
    used = {(c.kind, c.name): j for j, c in enumerate(cl.components)}
    base = 2 * p
    traj = {"x": [x], "xh": [xh], "u": [], "y": [], "yh": []}
    h1 = list(sub.internal_output)

    def outputs(states):
        pts = np.zeros((M, len(sub.space)))
        pts[:, :n] = states
        return np.stack([_evaluate(h, pts) for h in h1], axis=1) if h1 else np.zeros((M, 0))

    def noise_values(comps, subs, v):
        out = []
        for mu, terms in subs:
            val = np.full(M, float(mu))
            for kk, coef in terms.items():
                key = (comps[kk].kind, comps[kk].name)
                if key in used:
                    val = val + float(coef) * v[:, base + used[key]]
            out.append(val)
        return out

    for k in range(T + 1):
        traj["y"].append(outputs(x))
        traj["yh"].append(outputs(xh))
        v = vseq[:, k]
        w, wh = v[:, :p], v[:, p:2 * p]
        est_pts = np.zeros((M, len(est.space)))
        for i, s in enumerate(sub.states):
            est_pts[:, est.space.index(hat(s))] = xh[:, i]
        for i, name in enumerate(sub.internal_inputs):
            est_pts[:, est.space.index(hat(name))] = wh[:, i]
        u = np.stack([_evaluate(l, est_pts) for l in ctrl.law], axis=1) if ctrl is not None and ctrl.law \
            else np.zeros((M, 0))
        traj["u"].append(u)
        if k == T:
            break
        s1, s2 = noise_values(comps_p, subs_p, v), noise_values(comps_m, subs_m, v)
        pts = np.zeros((M, len(sub.space)))
        pts[:, :n] = x
        off = n
        pts[:, off:off + len(sub.inputs)] = u
        off += len(sub.inputs)
        pts[:, off:off + p] = w
        off += p
        for i, val in enumerate(s1 + s2):
            pts[:, off + i] = val
        x_next = np.stack([_evaluate(f, pts) for f in sub.dynamics], axis=1)
        if cl.exact_estimate:
            xh_next = x_next.copy()
        else:
            y2 = np.stack([_evaluate(h, pts) for h in sub.measurement], axis=1)
            est_pts[:, [est.space.index(name) for name in sub.inputs]] = u
            for i, name in enumerate(est.measurements):
                est_pts[:, est.space.index(name)] = y2[:, i]
            xh_next = np.stack([_evaluate(f, est_pts) for f in est.dynamics], axis=1)
        x, xh = x_next, xh_next
        traj["x"].append(x)
        traj["xh"].append(xh)
    return {g: np.stack(v, axis=1) for g, v in traj.items()}


def _escapes(raw, traj, T):
    """Runs leaving the bounds (relative tolerance ``_SAMPLE_TOL``) and the first one, in words."""
    bad = np.zeros(traj["x"].shape[0], dtype=bool)
    first = None
    for g in ("x", "xh", "y", "yh", "u"):
        vals = traj[g][:, :T + 1] if g != "u" else traj[g][:, :T]
        steps = vals.shape[1]
        lo, hi = raw.lo[g][:steps], raw.hi[g][:steps]
        tol = _SAMPLE_TOL * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
        out = (vals < lo[None] - tol[None]) | (vals > hi[None] + tol[None])
        if out.any():
            bad |= out.any(axis=(1, 2))
            run, k, i = np.argwhere(out)[0]
            first = first or (f"{g}[{i}] = {vals[run, k, i]:.12g} at step {k} outside "
                              f"[{lo[k, i]:.12g}, {hi[k, i]:.12g}]")
    return bad, first


def validate_tube(result: TubeResult, samples: int = 400, rng=0, validate_cells: int = 64) -> TubeResult:
    """Independent validation of the tube ``result`` from :func:`compute_tube` (SPEC 2.4); verified only if it passes.

    1. Recompute the bounds in exact rational arithmetic (affine: a forward recurrence with
       midpoint-radius disturbances; interval: exact interval arithmetic on up to
       ``validate_cells`` cells) and require the float bounds to contain them.
    2. Simulate closed-loop trajectories (seeded ``rng``) from the vertices of ``I0`` and ``samples``
       random points, with ``w, wh`` in ``W'`` (half of the draws at its ends) and truncated noise
       (half at ``±r``), using the model's own polynomials; every state, estimate, output and input
       must stay inside its bounds (relative tolerance 1e-9 for the float simulation).
    """
    if not hasattr(result, "_raw"):
        raise ModelError("validate_tube needs a result of compute_tube")
    cl, setup, raw = result._raw
    if not result.passed:
        return result
    if setup.truncation in VALIDATORS:  # the nonlinear tube (issue 21 item 6): its own recomputation and sampling
        return VALIDATORS[setup.truncation](result, samples, rng)
    T = result.horizon
    start = time.perf_counter()
    rng = np.random.default_rng(rng)
    Vq = [(Fraction(float(a)), Fraction(float(b))) for a, b in zip(setup.Vlo, setup.Vhi)]
    problems = []
    slack = 0.0
    if raw.cell_boxes is None:
        fun = setup.functional
        cols, scales = (fun[1], fun[2]) if fun is not None else ((), ())
        rows, ex_lo, ex_hi, ex_var = affine_exact_bounds(cl, setup.polygons, Vq, T, cols, scales)
        c2 = Fraction(fun[0]) ** 2 if fun is not None else Fraction(0)
        per_row = raw.levels[1] if raw.levels is not None else None  # (lower, upper) level per step and row
        idx = {}
        for r, row in enumerate(rows):
            idx.setdefault(row[0], []).append(r)
        for g, rs in idx.items():
            for col, r in enumerate(rs):
                for k in range(T + 1):
                    flo, fhi = raw.lo[g][k, col], raw.hi[g][k, col]
                    up_gap = Fraction(float(fhi)) - ex_hi[k][r]   # must cover c * s_{omega,k} (0 in box mode)
                    dn_gap = ex_lo[k][r] - Fraction(float(flo))
                    need = c2 * ex_var[k][r]
                    need_dn = need_up = need
                    if per_row is not None:
                        need_dn = Fraction(float(max(per_row[0][k, r], 0.0))) ** 2 * ex_var[k][r]
                        need_up = Fraction(float(max(per_row[1][k, r], 0.0))) ** 2 * ex_var[k][r]
                        need = max(need_dn, need_up)
                    if up_gap < 0 or dn_gap < 0 or up_gap ** 2 < need_up or dn_gap ** 2 < need_dn:
                        problems.append(f"rational recomputation: row {g}[{col}] at step {k} is "
                                        f"[{float(ex_lo[k][r])}, {float(ex_hi[k][r])}] ± {math.sqrt(need):.6g}, "
                                        f"outside the float bounds [{flo}, {fhi}]")
                    spread = math.sqrt(float(need))
                    slack = max(slack, float(dn_gap) - spread, float(up_gap) - spread)
        checked = "all rows"
    else:
        blo, bhi = raw.cell_boxes
        polys = error_coordinates(cl)
        C = blo.shape[0]
        pick = np.unique(np.linspace(0, C - 1, min(C, validate_cells)).round().astype(int))
        comp = {g: [CompiledIntervalPolynomial(q) for q in qs] for g, qs in polys.items()}
        flo_all, fhi_all, _, _ = interval_cells_float(comp, blo[pick, 0], bhi[pick, 0], setup.Vlo, setup.Vhi,
                                                       T, cl.n)
        for ci, c in enumerate(pick):
            ex = interval_cells_exact(polys, blo[c, 0], bhi[c, 0], Vq, T, cl.n)
            for g in ("xh", "y", "yh", "u"):
                for k in range(T + 1):
                    for i, (a, b) in enumerate(ex[g][k]):
                        flo, fhi = flo_all[g][ci, k, i], fhi_all[g][ci, k, i]
                        if Fraction(float(flo)) > a or Fraction(float(fhi)) < b:
                            problems.append(f"rational recomputation: cell {c}, {g}[{i}] at step {k}")
                        slack = max(slack, float(a - Fraction(float(flo))), float(Fraction(float(fhi)) - b))
            for k in range(T + 1):
                for i, (a, b) in enumerate(ex["x"][k]):
                    if Fraction(float(blo[c, k, i])) > a or Fraction(float(bhi[c, k, i])) < b:
                        problems.append(f"rational recomputation: cell {c}, x[{i}] at step {k}")
        checked = f"{pick.size} of {C} cells"
    if raw.levels is not None:
        ev, ev_rows, mom, plain = raw.levels[2], raw.levels[3], raw.levels[4], raw.levels[6]
        from .local_levels import local_model

        problems += ["rational recomputation: " + p for p in check_moments(local_model(cl, setup), mom, T)]
        problems += ["tails: " + p for p in validate_union(ev, ev_rows, mom, plain)]
    starts, vseq = _random_runs(cl, setup, T, samples, rng)
    traj = _simulate(cl, T, starts, vseq)
    bad, first = _escapes(raw, traj, T)
    escapes = int(bad.sum())
    attained = None
    if raw.cell_boxes is None:
        wstarts, wseq, labels = _witness_runs(cl, setup, T)
        wtraj = _simulate(cl, T, wstarts, wseq)
        wbad, wfirst = _escapes(raw, wtraj, T)
        if wbad.any():
            escapes += int(wbad.sum())
            first = first or wfirst
        gap = 0.0
        for run, (g, i, k, upper) in enumerate(labels):
            bound = raw.hi[g][k, i] if upper else raw.lo[g][k, i]
            gap = max(gap, abs(bound - wtraj[g][run, k, i]))
        attained = gap
    if raw.cell_boxes is not None:
        blo, bhi = raw.cell_boxes
        z = np.concatenate([traj["x"], traj["xh"] - traj["x"]], axis=2)  # (M, T+1, 2n) in (x, e)
        inside0 = np.all((z[:, None, 0] >= blo[None, :, 0] - 1e-12) & (z[:, None, 0] <= bhi[None, :, 0] + 1e-12),
                         axis=2)
        cell = np.where(inside0.any(axis=1), inside0.argmax(axis=1), -1)
        for run in np.flatnonzero(cell >= 0):
            c = cell[run]
            tol = _SAMPLE_TOL * (1.0 + np.maximum(np.abs(blo[c]), np.abs(bhi[c])))
            bad = (z[run] < blo[c] - tol) | (z[run] > bhi[c] + tol)
            if bad.any():
                escapes += 1
                k, i = np.argwhere(bad)[0]
                first = first or f"a sampled trajectory leaves its cell's tube at step {k} (coordinate {i})"
        if (cell < 0).any():
            problems.append(f"{int((cell < 0).sum())} sampled initial pairs lie in no cell of I0")
    if escapes:
        problems.append(f"{escapes} sampled trajectories leave the tube; first: {first}")
    validation = {"rational": not any(p.startswith("rational") for p in problems), "rational_checked": checked,
                  "max_rounding_slack": slack, "samples": int(starts.shape[0]), "sample_escapes": escapes,
                  "worst_case_runs": 0 if attained is None else len(labels),
                  "max_attainment_gap": None if attained is None else float(attained)}
    timings = dict(result.timings)
    timings["validation"] = time.perf_counter() - start
    if problems:
        status, reason = CertificateStatus.UNVERIFIED, "validation failed (a bug): " + "; ".join(problems[:3])
    else:
        status = CertificateStatus.VERIFIED
        if setup.radii is None:
            r = "no truncation (bounded noise)"
        elif setup.truncation == "levels":
            r = (f"per-row levels ({raw.events} one-sided events, fed rows at most {setup.radii and max(setup.radii.values()):.4g})"
                 if setup.radii else "per-row levels")
        elif setup.truncation == "functional":
            r = f"functional truncation c = {setup.functional[0]:.4g} ({raw.events} one-sided bound events)"
        else:
            r = "r = " + ", ".join(f"{v:.4g} ({k})" for k, v in setup.radii.items()) + " standard deviations"
        reason = (f"tube ({raw.method}) passes every check for T = {T} with {r}; smallest margin "
                  f"{result.margin:.4g}; exact recomputation contained ({checked}), {starts.shape[0]} "
                  f"sampled trajectories inside" + ("" if attained is None else
                                                    f", {len(labels)} worst-case trajectories attain the bounds "
                                                    f"(within {attained:.2g})"))
    return tube_result(cl, setup, raw, T, result.domain, result.input_bounds, result.margins, result.margin,
                       result.failure_step, result.failure, status, reason, validation, timings)
