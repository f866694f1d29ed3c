"""Sampled validation of the network tube (SPEC 2.4, item 7 of issue 21): trajectories of a cone.

The cone of an instance is simulated with the model's own polynomials (``f``, ``fh``, ``l``,
``h1``, ``h2`` of every instance, not the assembled affine system), from random vertices of each
instance's ``I0`` and with noise drawn on the event the certificate conditions on: the whitened
Gaussian samples of the whole cone and horizon in the ball of radius ``c_min`` (then every row's
noise part ``g . xi`` has ``|g . xi| <= c_min s``, by Cauchy-Schwarz), half of the draws on its
sphere, bounded noise uniform with half of the draws at its ends.  The representative's rows
must stay inside ``[mean_lo - c_min s, mean_hi + c_min s]``: a check of the assembly (the wiring,
the substitutions, the impulse responses) independent of it.
"""

from __future__ import annotations

import numpy as np

from ...models.systems import hat
from .truncation import noise_substitutions
from .validate import _evaluate

__all__ = ["sample_cone"]

_TOL = 1e-9


_SUBS = {}


def _noise_values(sub, comps_used, v, kind):
    key = (id(sub), kind)
    if key not in _SUBS or _SUBS[key][0] is not sub:
        _SUBS[key] = (sub, noise_substitutions(sub, kind))
    comps, subs = _SUBS[key][1]
    used = {(c.kind, c.name): j for j, c in enumerate(comps_used)}
    out = []
    for mu, terms in subs:
        val = np.full(v.shape[0], float(mu))
        for kk, coef in terms.items():
            key = (comps[kk].kind, comps[kk].name)
            if key in used:
                val = val + float(coef) * v[:, used[key]]
        out.append(val)
    return out


def _draw(asm, T, M, c_min, rng):
    """Per node ``(M, T, components)`` noise samples on the truncation event."""
    gauss = [(t, i) for t, td in enumerate(asm.tds) for i, c in enumerate(td.cl.components) if c.gaussian]
    dim = T * len(gauss)
    eta = rng.standard_normal((M, max(dim, 1)))
    eta /= np.maximum(np.linalg.norm(eta, axis=1, keepdims=True), 1e-300)
    radius = c_min * np.where(rng.random(M) < 0.5, 1.0, rng.random(M) ** (1.0 / max(dim, 1))) * (1 - 1e-12)
    eta *= radius[:, None]
    out = []
    for t, td in enumerate(asm.tds):
        comps = td.cl.components
        v = np.zeros((M, T, len(comps)))
        for i, c in enumerate(comps):
            if c.gaussian:
                g = gauss.index((t, i))
                v[:, :, i] = eta[:, g::len(gauss)][:, :T] * c.scale
            else:
                u = rng.uniform(c.lower, c.upper, (M, T))
                ends = rng.random((M, T)) < 0.5
                v[:, :, i] = np.where(ends, np.where(rng.random((M, T)) < 0.5, c.lower, c.upper), u)
        out.append(v)
    return out


def _starts(asm, M, rng):
    out = []
    for td in asm.tds:
        x, xh = np.zeros((M, td.cl.n)), np.zeros((M, td.cl.n))
        for j, verts in enumerate(td.polygons):
            pick = rng.integers(len(verts), size=M)
            arr = np.array([[float(a), float(b)] for a, b in verts])
            x[:, j], xh[:, j] = arr[pick, 0], arr[pick, 1]
        out.append((x, xh))
    return out


def _feeds(asm, states, t, M):
    """``(w, wh)`` of node ``t``: its sources' ``h1`` of the state and of the estimate, or the unfed value."""
    inst = asm.network.instances[asm.order[t]]
    sub = inst.subsystem
    p = len(sub.internal_inputs)
    w, wh = np.zeros((M, p)), np.zeros((M, p))
    for j in range(p):
        kind = asm.sig[t][1][j]
        if kind[0] == "fed":
            src, o = kind[1], kind[2]
            ssub = asm.network.instances[asm.order[src]].subsystem
            for arr, vals in ((w, states[src][0]), (wh, states[src][1])):
                pts = np.zeros((M, len(ssub.space)))
                pts[:, :ssub.n_states] = vals
                arr[:, j] = _evaluate(ssub.internal_output[o], pts)
        else:  # unfed (its value) or cut (its coefficient in the representative's rows is exactly zero)
            w[:, j] = wh[:, j] = float(sub.unfed_values[j])
    return w, wh


def _step(asm, t, x, xh, w, wh, v):
    """One step of node ``t`` with the model's polynomials: ``(u, x+, xh+)``."""
    inst = asm.network.instances[asm.order[t]]
    sub, est, ctrl = inst.subsystem, inst.estimator, inst.controller
    M, n, p = x.shape[0], sub.n_states, len(sub.internal_inputs)
    comps = asm.tds[t].cl.components
    ep = np.zeros((M, len(est.space)))
    for i, s in enumerate(sub.states):
        ep[:, est.space.index(hat(s))] = xh[:, i]
    for i, name in enumerate(sub.internal_inputs):
        ep[:, est.space.index(hat(name))] = wh[:, i]
    u = np.stack([_evaluate(q, ep) for q in ctrl.law], axis=1) if ctrl is not None and ctrl.law else np.zeros((M, 0))
    if v is None:
        return u, None, None
    s1, s2 = _noise_values(sub, comps, v, "process"), _noise_values(sub, comps, v, "measurement")
    pts = np.zeros((M, len(sub.space)))
    pts[:, :n] = x
    pts[:, n:n + len(sub.inputs)] = u
    pts[:, n + len(sub.inputs):n + len(sub.inputs) + p] = w
    for i, val in enumerate(s1 + s2):
        pts[:, n + len(sub.inputs) + p + i] = val
    x_next = np.stack([_evaluate(f, pts) for f in sub.dynamics], axis=1)
    if asm.tds[t].cl.exact_estimate:
        return u, x_next, x_next.copy()
    y2 = np.stack([_evaluate(h, pts) for h in sub.measurement], axis=1)
    ep[:, [est.space.index(name) for name in sub.inputs]] = u
    for i, name in enumerate(est.measurements):
        ep[:, est.space.index(name)] = y2[:, i]
    return u, x_next, np.stack([_evaluate(f, ep) for f in est.dynamics], axis=1)


def sample_cone(asm, rows, mom, c_min, T, samples=200, rng=0) -> tuple[int, str | None]:
    """Simulate ``samples`` runs of the cone ``asm`` (a ``whole._Assembly``) on the truncation event of
    level ``c_min`` and count the runs whose representative's ``rows`` leave
    ``[mean_lo - c_min s, mean_hi + c_min s]`` of the moments ``mom`` over ``T`` steps (tolerance 1e-9
    relative); ``rng`` seeds the draws.

    Returns ``(escapes, first escape in words or None)``.
    """
    rng = np.random.default_rng(rng)
    M = int(samples)
    c = 0.0 if not np.isfinite(c_min) else float(c_min)
    s = np.sqrt(mom.var_hi)
    lo, hi = mom.mean_lo - c * s, mom.mean_hi + c * s
    noise = _draw(asm, T, M, c, rng)
    states = _starts(asm, M, rng)
    bad = np.zeros(M, dtype=bool)
    first = None
    for k in range(T + 1):
        feeds = [_feeds(asm, states, t, M) for t in range(len(asm.tds))]
        nxt = []
        for t in range(len(asm.tds)):
            x, xh = states[t]
            u, x1, xh1 = _step(asm, t, x, xh, *feeds[t], None if k == T else noise[t][:, k])
            if t == 0:
                vals = {"x": x, "xh": xh, "u": u}
                for r, row in enumerate(rows):
                    if row[0] == "u" and k == T:
                        continue
                    val = vals[row[0]][:, row[1]]
                    tol = _TOL * (1 + max(abs(lo[k, r]), abs(hi[k, r])))
                    out = (val < lo[k, r] - tol) | (val > hi[k, r] + tol)
                    if out.any() and first is None:
                        first = (f"{row[0]}[{row[1]}] = {val[out][0]:.12g} at step {k} outside "
                                 f"[{lo[k, r]:.12g}, {hi[k, r]:.12g}]")
                    bad |= out
            nxt.append((x1, xh1))
        if k < T:
            states = nxt
    return int(bad.sum()), first
