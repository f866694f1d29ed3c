"""The local tubes of a network: the W' fixed point (batched per structure) and the choice of the best tube.

**network** (formerly ``network.py``).  The network's tube certificates (SPEC 2.4): the ``W'`` fixed point, :func:`certify_network_tubes`.

``W'_i`` contains every source's ``h1`` over its tube (true and estimated, ``k < T``) and every
unfed ``w0``; the tubes and the ``W'`` are iterated to a fixed point (induction over time).

**batch** (formerly ``batch.py``).  The local tubes of many groups at once (issue 28 item 3): the per-row levels truncation stacked across groups.

:class:`LevelsBatch` evaluates :func:`~netbarrier.certificates.tube.levels.local_level_bounds` and the
checks of :func:`~netbarrier.certificates.tube.local.compute_tube` for every group of a network that
shares one structure (the same rows, sets and noise columns; the closed-loop numbers may differ) in
one stacked numpy computation: the moments that do not depend on ``W'`` are computed once per group,
the mean ranges, row limits, levels, Hunter-Worsley forests and condition checks for a whole stack of
``W'`` boxes.  The arithmetic is the per-group one, operation for operation (elementwise, or reductions
over the same axis), so the numbers are the per-group ones.

It only *guides* the ``W'`` fixed point and the feed-level search of
:func:`~netbarrier.certificates.tube.network.certify_network_tubes`: the certificate is always recomputed
per group by :func:`~netbarrier.certificates.tube.local.compute_tube` at the chosen radius and boxes,
checked to be a fixed point again, and validated by
:func:`~netbarrier.certificates.tube.validate.validate_tube`.

**best** (formerly ``best.py``).  The automatic tube of a network (SPEC 2.4): the local tubes with their ``W'`` fixed point and the
network tube (the whole network as one affine system), the smaller validated bound wins.

**nonlinear_search** (formerly ``nonlinear_search.py``).  The choice between a network's box tube and its nonlinear tube (:mod:`.nonlinear`): :func:`better_tube`.
"""

from __future__ import annotations

import time

import numpy as np

from ...enums import CertificateStatus, DomainMode
from ...errors import ModelError
from ...math.intervals import round_down, round_up
from ...math.sets import Box
from ...validate.verify import CertificateStatus
from .bounds import affine_rows, MAX_CELLS
from .closed_loop import closed_loop, component_radii
from .conditions import condition_margins, format_number
from .levels import (_counted_columns, _keys, chain_union, forest_edges, local_model, MAX_LEVEL, orthant_lower,
    PAIR_FLOOR, row_levels, upper_tail)
from .local import _setup, check_tube_arguments, compute_tube
from .moments import fixed_moment_parts, mean_ranges
from .results import NetworkTubeResult
from .validate import bisect_largest_passing, gaussian_names, search_radii, validate_tube
from .whole import certify_whole_network_tube

__all__ = ["certify_network_tubes", "unavailable_network_tube", "LevelsBatch", "batch_signature", "best_network_tube",
           "estimated_seconds", "better_tube"]


def _groups(network):
    keys, members = [], []
    for inst in network.instances:
        key = (id(inst.subsystem), id(inst.estimator), id(inst.controller))
        if key in keys:
            members[keys.index(key)].append(inst)
        else:
            keys.append(key)
            members.append([inst])
    return members


def _feeds(network, groups, group_of):
    """Per group, per internal input: the distinct feeds of its members, ``("source", group, output)`` or
    ``("value", w0)`` (identical instances share a group, so a long chain has a handful of feeds)."""
    incoming = network.incoming()
    out = []
    for members in groups:
        sub = members[0].subsystem
        per_input = [set() for _ in sub.internal_inputs]
        for inst in members:
            fed = {e.input: e for e in incoming[inst.name]}
            for j, feeds in enumerate(per_input):
                if j in fed:
                    feeds.add(("source", group_of[fed[j].source], fed[j].output))
                else:
                    feeds.add(("value", float(sub.unfed_values[j])))
        out.append([sorted(f) for f in per_input])
    return out


def _needed(feeds, tubes, T, at_zero=False):
    """Per group, per internal input: the hull of every feed (sources' h1 over steps 0..T-1, true and
    estimated; unfed values).  ``at_zero``: only the outputs over I0 (the initial guess)."""
    steps = 1 if at_zero else T
    out = []
    for per_input in feeds:
        p = len(per_input)
        lo, hi = [np.inf] * p, [-np.inf] * p
        for j, sources in enumerate(per_input):
            for feed in sources:
                if feed[0] == "value":
                    lo[j], hi[j] = min(lo[j], feed[1]), max(hi[j], feed[1])
                    continue
                src = tubes[feed[1]]
                for ranges in (src.output_ranges, src.estimate_output_ranges):
                    lo[j] = min(lo[j], float(ranges[:steps, feed[2], 0].min()))
                    hi[j] = max(hi[j], float(ranges[:steps, feed[2], 1].max()))
        out.append((np.array(lo), np.array(hi)) if p else None)
    return out


class _NetworkProblem:
    """The groups of a network and one tube evaluation per (radius, W') for the fixed point."""

    def __init__(self, network, T, domain, input_bounds, method, max_cells, truncation, max_iterations):
        self.network, self.T, self.domain, self.input_bounds = network, T, domain, input_bounds
        self.method, self.max_cells, self.truncation, self.max_iterations = method, max_cells, truncation, \
            max_iterations
        self.groups = _groups(network)
        self.group_of = {inst.name: gi for gi, g in enumerate(self.groups) for inst in g}
        self.feeds = _feeds(network, self.groups, self.group_of)
        self.closed = [closed_loop(g[0].subsystem, g[0].estimator, g[0].controller) for g in self.groups]
        names = {}
        for cl in self.closed:
            for c in cl.components:
                names.setdefault(c.name, c)
        self.components = list(names.values())  # one entry per component name (radii are shared by name)
        self.batched, self._batch_cache, self._memo = True, {}, {}

    def one(self, gi, radius, box, T=None):
        """The tube of group ``gi`` by :func:`compute_tube` (the per-group path, what is certified)."""
        g = self.groups[gi]
        names = {c.name for c in self.closed[gi].components}
        r = {k: v for k, v in radius.items() if k in names} if isinstance(radius, dict) else radius
        return compute_tube(g[0].subsystem, g[0].estimator, g[0].controller, T or self.T, r, box, self.domain,
                            self.input_bounds, self.method, self.max_cells, self.closed[gi], self.truncation)

    def _level(self, radius):
        """The common feed level of a levels-truncation radius, or None where the batch does not apply."""
        if not self.batched or self.truncation != "levels" or self.method == "interval":
            return None
        values = set(radius.values()) if isinstance(radius, dict) else {radius}
        if len(values) != 1:
            return None
        c = values.pop()
        try:
            return float(c)
        except (TypeError, ValueError):
            return None

    def _batches(self, T):
        """The :class:`LevelsBatch` es of the groups for horizon ``T`` (None: some group is not batchable)."""
        if T not in self._batch_cache:
            sigs = {}
            for gi, cl in enumerate(self.closed):
                sig = batch_signature(cl, self.domain, self.input_bounds)
                if sig is None:
                    self._batch_cache[T] = None
                    return None
                sigs.setdefault(sig, []).append(gi)
            self._batch_cache[T] = [(np.array(gis), LevelsBatch([self.closed[g] for g in gis], T, self.domain,
                                                                self.input_bounds)) for gis in sigs.values()]
        return self._batch_cache[T]

    def tubes(self, radius, boxes, T=None, full=False):
        """Every group's tube at ``radius`` and ``W'`` ``boxes``: by :func:`compute_tube`, or (the search of the
        levels truncation, not ``full``) stacked and memoised (:class:`_Light`, the numbers the search uses)."""
        T = T or self.T
        c = None if full else self._level(radius)
        batches = None if c is None else self._batches(T)
        if batches is None:
            return [self.one(gi, radius, boxes[gi], T) for gi in range(len(self.groups))]
        out = [None] * len(self.groups)
        for gis, batch in batches:
            if batch.p:
                W = [boxes[gi] if boxes[gi] is not None else self.groups[gi][0].subsystem.internal_input_set
                     for gi in gis]
                wlo = np.array([np.asarray(w.lower, float) for w in W]).reshape(len(gis), -1)
                whi = np.array([np.asarray(w.upper, float) for w in W]).reshape(len(gis), -1)
            else:
                wlo = whi = np.zeros((len(gis), 0))
            keys = [(T, c, wlo[t].tobytes(), whi[t].tobytes()) for t in range(len(gis))]
            todo = [t for t in range(len(gis)) if (gis[t], keys[t]) not in self._memo]
            if todo:
                for t, res in zip(todo, batch.evaluate(wlo[todo], whi[todo], c, members=todo)):
                    self._memo[(gis[t], keys[t])] = res
            for t, gi in enumerate(gis):
                out[gi] = _Light(self, gi, radius, boxes[gi], T, *self._memo[(gi, keys[t])])
        return out

    def needed(self, tubes, at_zero=False):
        return _needed(self.feeds, tubes, self.T, at_zero)

    def fixed_point(self, radius, start_boxes):
        """Grow ``W'`` to the hull of what its feeds need until it contains it (overshooting the growth by
        half, then by a tenth, then not at all after a failure that an overshoot may have caused)."""
        for overshoot in (0.5, 0.1, 0.0):
            boxes = list(start_boxes)
            overshot = False
            for it in range(1, self.max_iterations + 1):
                tubes = self.tubes(radius, boxes)
                bad = [gi for gi, t in enumerate(tubes) if not t.passed]
                if bad:
                    gi = bad[0]
                    head = self.groups[gi][0]
                    why = f"group {head.name!r} ({head.subsystem.name}): {tubes[gi].failure}"
                    result = (False, why, tubes, boxes, None, it)
                    break
                needed = self.needed(tubes)
                grow, exceeded = False, None
                for gi, need in enumerate(needed):
                    if need is None:
                        continue
                    sub = self.groups[gi][0].subsystem
                    W = sub.internal_input_set
                    nlo, nhi = need
                    if np.any(nlo < W.lower) or np.any(nhi > W.upper):
                        j = int(np.flatnonzero((nlo < W.lower) | (nhi > W.upper))[0])
                        exceeded = (f"group {self.groups[gi][0].name!r}: internal input {sub.internal_inputs[j]!r} "
                                    f"needs [{format_number(nlo[j])}, {format_number(nhi[j])}] (its feeds over "
                                    f"their tubes), which is not inside W = [{format_number(W.lower[j])}, "
                                    f"{format_number(W.upper[j])}]")
                        break
                    cur = boxes[gi]
                    if np.any(nlo < cur.lower) or np.any(nhi > cur.upper):
                        grow = True
                        lo = np.where(nlo < cur.lower, nlo - overshoot * (cur.lower - nlo)
                                      - 1e-12 * (1 + np.abs(nlo)), cur.lower)
                        hi = np.where(nhi > cur.upper, nhi + overshoot * (nhi - cur.upper)
                                      + 1e-12 * (1 + np.abs(nhi)), cur.upper)
                        overshot |= overshoot > 0
                        boxes[gi] = Box(sub.internal_inputs, np.maximum(lo, W.lower), np.minimum(hi, W.upper))
                if exceeded:
                    result = (False, exceeded, tubes, boxes, needed, it)
                    break
                if not grow:
                    return True, "fixed point", tubes, boxes, needed, it
            else:
                result = (False, f"no W' fixed point within max_iterations = {self.max_iterations}", tubes, boxes,
                          None, self.max_iterations)
            if not overshot:
                return result
        return result

    def tighten(self, radius, boxes, needed, tubes, rounds=3):
        """``W'' = needed(W')`` is again a post-fixed point (monotonicity); keep it while it checks."""
        for _ in range(rounds):
            cand = [None if nd is None else Box(self.groups[gi][0].subsystem.internal_inputs, nd[0], nd[1])
                    for gi, nd in enumerate(needed)]
            cand_tubes = self.tubes(radius, cand)
            if not all(t.passed for t in cand_tubes):
                break
            cand_needed = self.needed(cand_tubes)
            if not all(nd is None or (np.all(nd[0] >= c.lower) and np.all(nd[1] <= c.upper))
                       for nd, c in zip(cand_needed, cand)):
                break
            boxes, needed, tubes = cand, cand_needed, cand_tubes
        return boxes, needed, tubes


class _Light:
    """What the ``W'`` search reads of one group's tube (from :class:`LevelsBatch`): ``passed``, ``_tail``, the
    output ranges; ``failure`` is recomputed per group on demand (only the first failing group's is read)."""

    def __init__(self, prob, gi, radius, box, T, passed, tail, y, yh):
        self._args = (prob, gi, radius, box, T)
        self.passed, self._tail, self.output_ranges, self.estimate_output_ranges = passed, tail, y, yh

    @property
    def failure(self):
        prob, gi, radius, box, T = self._args
        return prob.one(gi, radius, box, T).failure


def _best_feed_level(attempt, as_dict, groups):
    """The common level ``c_W`` of the fed rows minimising the network's tail sum: below the largest that
    passes, larger ``c_W`` lowers the fed rows' tails but widens the neighbours' ``W'`` (and so raises
    every other row's tail); candidates up to the largest passing one, step 1 (from 1/2 up to 10), then
    step 1/4 and 1/16 around the best so far (any passing ``c_W`` is sound; the smallest total wins)."""
    top, _ = bisect_largest_passing(lambda c: attempt(as_dict(c))[0], tol=1e-2)
    if top is None:
        return 0.0
    best = None

    def consider(c):
        nonlocal best
        ok, _, tubes, _, _, _ = attempt(as_dict(float(c)))
        if ok:
            total = sum(len(g) * t._tail for g, t in zip(groups, tubes))
            if best is None or total < best[0]:
                best = (total, float(c))

    for c in sorted({top, 0.5} | set(np.arange(1.0, min(top, 10.0), 1.0).tolist())):
        if c <= top:
            consider(c)
    for step in (0.25, 1 / 16):
        if best is None:
            break
        for c in best[1] + step * np.array([-3, -2, -1, 1, 2, 3]):
            if 0 < c <= top:
                consider(c)
    return top if best is None else best[1]


def certify_network_tubes(network, horizon: int, domain: str = "strict", input_bounds: bool = False,
                          initial_guess=None, max_iterations: int = 20, rng=0, *, radius=None,
                          radii: str = "common", method: str = "auto", max_cells: int = MAX_CELLS,
                          truncation: str = "box", samples: int = 400, grid: int = 7) -> NetworkTubeResult:
    """Tube certificates for every group of identical instances, with a ``W'`` fixed point.

    Groups are instances sharing the same (subsystem, estimator, controller) objects.  For a
    radius, ``W'_g`` starts from ``initial_guess`` (default: the feeds' outputs over ``I0`` and the
    unfed values, widened by 1 %) and grows to the hull of what the feeds need (every source's
    ``h1`` over its tube, true and estimated, at steps ``0..T-1``, and every unfed value ``w0``)
    until it contains it.  Needing more than ``W`` ends the search (unverified).  The fixed point
    is then tightened (``W'' = needed(W')`` is again one).  Soundness is by induction over time
    (SPEC 2.4):

    .. math::  \\forall g:\\ W'_g \\supseteq \\bigcup_{j \\to g} \\bigcup_{k<T} h_1(R^{(j)}_k)
               \\cup h_1(\\hat R^{(j)}_k) \\cup \\{w_0\\}

    Parameters
    ----------
    network : Network
        The closed-loop network (a controller on every instance with inputs).
    horizon : int
        ``T``.
    domain, input_bounds, method, max_cells, truncation
        As for :func:`compute_tube`.
    initial_guess : Box or dict, optional
        One Box for every group, or ``{subsystem name or instance name: Box}``.
    max_iterations : int
        Fixed-point iterations per radius.
    rng : seed
        For the sampling validation.
    radius : float, pair or dict, optional
        Fixed radius (default: searched), shared by every group (by noise-component name).
    radii : {"common", "split", "components"}
        The search (see :func:`certify_tube`).
    samples : int
        Random starts of each group's sampling validation (default 400).
    grid : int
        Points per ray coordinate of the ``split``/``components`` searches (default 7).
    """
    T = check_tube_arguments(horizon, domain, max_cells)
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
        raise ModelError(f"max_iterations must be a positive integer, got {max_iterations!r}")
    if radii not in ("common", "split", "components"):
        raise ModelError(f"radii must be 'common', 'split' or 'components', got {radii!r}")
    if truncation in ("functional", "levels", "nonlinear") and radii != "common":
        raise ModelError("the functional truncation has one radius c; use radii='common'")
    start = time.perf_counter()
    prob = _NetworkProblem(network, T, domain, bool(input_bounds), method, max_cells, truncation, max_iterations)
    groups = prob.groups
    guess = []
    for g in groups:
        sub = g[0].subsystem
        user = None
        if isinstance(initial_guess, Box):
            user = initial_guess
        elif isinstance(initial_guess, dict):
            user = initial_guess.get(g[0].name, initial_guess.get(sub.name))
        elif initial_guess is not None:
            raise ModelError("initial_guess must be a Box or a dict {subsystem or instance name: Box}")
        if user is not None and sub.internal_inputs and (not isinstance(user, Box)
                                                         or user.variables != sub.internal_inputs):
            raise ModelError(f"initial_guess for {g[0].name!r} must be a Box over {list(sub.internal_inputs)}")
        guess.append(user)
    # default guess: the feeds over I0 (step 0 of any tube, which does not depend on W' or the radius)
    at0 = prob.needed(prob.tubes(0.0, [None] * len(groups), T=1), at_zero=True)
    for gi, g in enumerate(groups):
        sub = g[0].subsystem
        if not sub.internal_inputs:
            guess[gi] = None
        elif guess[gi] is None:
            lo, hi = at0[gi]
            pad = 0.01 * (hi - lo) + 1e-9 * (1 + np.abs(hi) + np.abs(lo))
            W = sub.internal_input_set
            guess[gi] = Box(sub.internal_inputs, np.maximum(lo - pad, W.lower), np.minimum(hi + pad, W.upper))
    gauss = gaussian_names(prob.components)

    def as_dict(r):
        return {n: float(r) for n in gauss} if np.isscalar(r) else r

    for _ in range(2):  # the stacked search, then (should its result not check per group) the per-group one
        search = []
        cache = {}

        def attempt(rad):
            key = tuple(sorted(rad.items())) if isinstance(rad, dict) else rad
            if key not in cache:
                # warm start: a fixed point at smaller radii is below the one needed now
                starts = list(guess)
                for k2, out in cache.items():
                    if out[0] and isinstance(k2, tuple) and isinstance(key, tuple) and \
                            all(dict(k2).get(n, 0.0) <= v for n, v in key):
                        starts = [None if g is None else Box(g.variables, np.minimum(g.lower, b.lower),
                                                             np.maximum(g.upper, b.upper))
                                  for g, b in zip(starts, out[3])]
                cache[key] = prob.fixed_point(rad, starts)
                search.append((dict(rad) if isinstance(rad, dict) else rad, bool(cache[key][0])))
            return cache[key]

        if radius is not None:
            if isinstance(radius, dict) or np.isscalar(radius):
                rad = as_dict(radius)
            else:
                rad = dict(zip(gauss, component_radii(radius, [c for c in prob.components if c.gaussian])))
        elif not gauss:
            rad = {}
        elif truncation == "functional":
            c, _ = bisect_largest_passing(lambda c: attempt(as_dict(c))[0])
            rad = as_dict(0.0 if c is None else c)
        elif truncation in ("levels", "nonlinear"):
            rad = as_dict(_best_feed_level(attempt, as_dict, groups))
        else:
            best, _ = search_radii(lambda r: attempt(r)[0], prob.components, T, radii, grid)
            rad = best if best is not None else as_dict(0.0)
        ok, why, tubes, boxes, needed, iters = attempt(rad)
        if ok:
            boxes, needed, tubes = prob.tighten(rad, boxes, needed, tubes)
        if any(isinstance(t, _Light) for t in tubes):  # the certificate: every group's tube by compute_tube
            tubes = prob.tubes(rad, boxes, full=True)
            if ok:
                full_needed = prob.needed(tubes)
                if not all(t.passed for t in tubes) or not all(
                        nd is None or (np.all(nd[0] >= bx.lower) and np.all(nd[1] <= bx.upper))
                        for nd, bx in zip(full_needed, boxes)):
                    prob.batched = False
                    continue
                needed = full_needed
        break
    search_s = time.perf_counter() - start
    results = tuple(validate_tube(t, samples, rng) if ok else t for t in tubes)
    needed_boxes = tuple(None if nd is None else Box(groups[gi][0].subsystem.internal_inputs, nd[0], nd[1])
                         for gi, nd in enumerate(needed or [None] * len(groups)))
    zero = all(v == 0 for v in rad.values())
    if not ok:
        status = CertificateStatus.UNVERIFIED
        reason = f"unverified: {why}" + (" (even with zero noise)" if zero and gauss else "")
    elif not all(r.verified for r in results):
        status = CertificateStatus.UNVERIFIED
        reason = "; ".join(r.reason for r in results if not r.verified)
    else:
        status = CertificateStatus.VERIFIED
        reason = (f"W' fixed point after {iters} iterations; every group's tube passes and validates at "
                  + (", ".join(f"{n} = {v:.4g}" for n, v in rad.items()) or "the full noise support"))
    return NetworkTubeResult(status, reason, T, domain, truncation, dict(rad) if gauss else None, results,
                             tuple(tuple(i.name for i in g) for g in groups), tuple(boxes), needed_boxes, iters,
                             search, {"search": search_s, "total": time.perf_counter() - start})


def unavailable_network_tube(horizon: int, domain: str, reason: str) -> NetworkTubeResult:
    """The network tube of a model the kind does not apply to (e.g. a moment-table noise, which has no
    tail formula): status ``unavailable`` with the one-line ``reason``, no groups, no number; ``horizon`` and
    ``domain`` are the run's."""
    return NetworkTubeResult(CertificateStatus.UNAVAILABLE, reason, int(horizon), domain, "box", None, (), (), (), (),
                             0)


def _rho(cov_lo, sl_a, su_a, sl_b, su_b):
    with np.errstate(divide="ignore", invalid="ignore"):
        pos = round_down(cov_lo / round_up(su_a * su_b))
        neg = round_down(cov_lo / round_down(sl_a * sl_b))
    return np.where(cov_lo > 0, pos, np.where(np.isfinite(neg), neg, -1.0))


def batch_signature(cl, domain, input_bounds):
    """What must be equal for two affine closed loops ``cl`` to share a :class:`LevelsBatch` (None: not batchable):
    the rows, noise columns and sets, the ``domain`` and ``input_bounds`` the checks use."""
    if not cl.affine or not any(c.gaussian for c in cl.components):
        return None
    sub = cl.subsystem
    rows = affine_rows(cl)
    keys = _keys(cl, rows)
    first = [keys.index(k) for k in keys]
    sets = [sub.state_set.lower, sub.state_set.upper]
    if sub.input_set is not None and len(sub.inputs):
        sets += [sub.input_set.lower, sub.input_set.upper]
    sets += [v for b in sub.unsafe_set.boxes for v in (b.lower, b.upper)]
    return (cl.n, cl.p, cl.n_disturbances, cl.exact_estimate, tuple((r[0], r[1]) for r in rows), tuple(first),
            tuple((c.name, c.gaussian, None if c.gaussian else (float(c.lower), float(c.upper)))
                  for c in cl.components), len(sub.unsafe_set.boxes),
            tuple(np.asarray(v, float).tobytes() for v in sets), domain, bool(input_bounds))


class LevelsBatch:
    """The per-row-levels local tubes of the closed loops ``cls`` (one :func:`batch_signature`) over ``T`` steps,
    checked in ``domain`` (``"strict"`` or ``"assumed"``) and, with ``input_bounds``, against ``U``."""

    def __init__(self, cls, T, domain, input_bounds):
        self.cls, self.T, self.domain, self.input_bounds = list(cls), T, domain, bool(input_bounds)
        cl0 = self.cls[0]
        self.sub0 = cl0.subsystem
        rows = affine_rows(cl0)
        self.groups, self.index = [r[0] for r in rows], [r[1] for r in rows]
        self.keys = _keys(cl0, rows)
        self.p = cl0.p
        parts = []
        for cl in self.cls:
            setup = _setup(cl, None, 0.0, "levels", self.input_bounds)
            parts.append(fixed_moment_parts(local_model(cl, setup), T))
            self.tail_V = (setup.Vlo[2 * cl.p:], setup.Vhi[2 * cl.p:])  # the bounded noise columns (equal by signature)
        self.parts = {k: (np.stack([pt[k] for pt in parts]) if k != "cols" else parts[0][k]) for k in parts[0]}
        self.fed = {k for k, g in zip(self.keys, self.groups) if g in ("y", "yh")}
        distinct = list(dict.fromkeys(self.keys))
        self.ev_cols = {key: [r for r, k in enumerate(self.keys) if k == key] for key in distinct}
        self.distinct = distinct
        self.e = len(distinct)
        self.key_col = {k: j for j, k in enumerate(distinct)}
        first = [self.ev_cols[key][0] for key in distinct]
        self.cols = first + first
        self.counted = _counted_columns(self.groups, self.keys, domain, self.input_bounds, self.fed, self.e)
        self.xrows = [next(r for r, (g, j) in enumerate(zip(self.groups, self.index)) if g == "x" and j == i)
                      for i in range(self.sub0.n_states)]

    def _limits(self, mean_lo, mean_hi, var_hi):
        """:func:`~netbarrier.certificates.tube.levels.row_limits` for a stack (G, T+1, q)."""
        sub = self.sub0
        shape = mean_lo.shape
        L, U = np.full(shape, -np.inf), np.full(shape, np.inf)
        strict = np.zeros(shape, dtype=bool)
        X = sub.state_set
        for r, (g, j) in enumerate(zip(self.groups, self.index)):
            if (g == "xh" or g == "x") and self.domain == DomainMode.STRICT:
                L[..., r], U[..., r] = X.lower[j], X.upper[j]
            elif g == "u" and self.input_bounds:
                L[..., :-1, r], U[..., :-1, r] = sub.input_set.lower[j], sub.input_set.upper[j]
        s = np.sqrt(var_hi)
        for b in sub.unsafe_set.boxes:
            best = np.full(shape[:-1], -np.inf)
            pick = np.full(shape[:-1], -1)
            cands = []
            for i, r in enumerate(self.xrows):
                for above, num in ((True, mean_lo[..., r] - b.upper[i]), (False, b.lower[i] - mean_hi[..., r])):
                    sr = s[..., r]
                    with np.errstate(divide="ignore", invalid="ignore"):
                        score = np.where(sr == 0, np.inf * np.sign(num), num / np.where(sr == 0, 1.0, sr))
                    take = (num > 0) & ((pick < 0) | (score > best))
                    best = np.where(take, score, best)
                    pick = np.where(take, len(cands), pick)
                    cands.append((r, above, i))
            none = pick < 0
            r0 = self.xrows[0]
            L[..., r0] = np.where(none, np.inf, L[..., r0])
            strict[..., r0] |= none
            for t, (r, above, i) in enumerate(cands):
                m = pick == t
                if above:
                    L[..., r] = np.where(m, np.maximum(L[..., r], b.upper[i]), L[..., r])
                else:
                    U[..., r] = np.where(m, np.minimum(U[..., r], b.lower[i]), U[..., r])
                strict[..., r] |= m
        return L, U, strict

    def evaluate(self, wlo, whi, c_feed, members=None):
        """Per group (or the groups ``members`` of the batch): ``(passed, tail, y ranges, yh ranges)`` of the
        local tube with ``W'`` in ``[wlo, whi]`` (arrays (G, p)) and the fed rows capped at ``c_feed``
        (ranges of shape (T+1, outputs, 2), as ``TubeResult.output_ranges``)."""
        sel = np.arange(len(self.cls)) if members is None else np.asarray(members, int)
        parts = {k: (v[sel] if isinstance(v, np.ndarray) else v) for k, v in self.parts.items()}
        G = sel.size
        tlo, thi = self.tail_V
        Vlo = np.concatenate([np.asarray(wlo, float), np.asarray(wlo, float), np.broadcast_to(tlo, (G, tlo.size))], 1)
        Vhi = np.concatenate([np.asarray(whi, float), np.asarray(whi, float), np.broadcast_to(thi, (G, thi.size))], 1)
        bounded = [j for j in range(Vlo.shape[1]) if j < 2 * self.p or not self._gauss_col(j)]
        Vlo, Vhi = Vlo[:, bounded], Vhi[:, bounded]
        with np.errstate(over="ignore", invalid="ignore"):
            return self._evaluate(parts, Vlo, Vhi, c_feed, G)

    def _gauss_col(self, j):
        comps = self.cls[0].components
        return comps[j - 2 * self.p].gaussian

    def _evaluate(self, parts, Vlo, Vhi, c_feed, G):
        mean_lo, mean_hi = mean_ranges(parts, Vlo, Vhi)
        var_lo, var_hi, cov_lo = parts["var_lo"], parts["var_hi"], parts["cov_lo"]
        cross_lo, cross_hi = parts["cross_lo"], parts["cross_hi"]
        L, U, strict = self._limits(mean_lo, mean_hi, var_hi)
        c_lo, c_hi, s = row_levels(mean_lo, mean_hi, var_hi, L, U, strict)
        keys, e = self.keys, self.e
        cap = np.array([min(MAX_LEVEL, float(c_feed)) if k in self.fed else MAX_LEVEL for k in keys])
        c_lo, c_hi = np.minimum(c_lo, cap), np.minimum(c_hi, cap)
        up = np.stack([c_hi[..., self.ev_cols[key]].min(axis=-1) for key in self.distinct], axis=-1)
        dn = np.stack([c_lo[..., self.ev_cols[key]].min(axis=-1) for key in self.distinct], axis=-1)
        levels = np.concatenate([up, dn], axis=-1)
        row_lo = np.stack([levels[..., e + self.key_col[k]] for k in keys], axis=-1)
        row_hi = np.stack([levels[..., self.key_col[k]] for k in keys], axis=-1)
        spread_lo = np.where(s > 0, round_up(np.maximum(row_lo, 0.0) * s), 0.0)
        spread_hi = np.where(s > 0, round_up(np.maximum(row_hi, 0.0) * s), 0.0)
        lo_all = np.where(row_lo < 0, -np.inf, round_down(mean_lo - spread_lo))
        hi_all = np.where(row_hi < 0, np.inf, round_up(mean_hi + spread_hi))
        counted = self.counted
        ev_rows = [self.cols[j] for j in counted]
        tails_all = np.zeros(G)
        if counted:
            ev = levels[..., counted]
            ev = np.where(np.isfinite(ev) & (var_hi[..., ev_rows] > 0), ev, np.inf)
            tails_all = self._union(ev, ev_rows, var_lo, var_hi, cov_lo, cross_lo, cross_hi)
        lo, hi = {}, {}
        for g in ("x", "xh", "y", "yh", "u"):
            idx = [r for r, gr in enumerate(self.groups) if gr == g]
            lo[g], hi[g] = lo_all[..., idx], hi_all[..., idx]
        _, fail = condition_margins(self.sub0, lo, hi, self.domain, self.input_bounds)
        bad = fail.any(axis=-1)
        for key in ("x", "xh", "u"):
            for b in (lo[key], hi[key]):
                if b.shape[-1]:
                    bad |= ~np.isfinite(b).all(axis=(-2, -1))
        y = np.stack([lo["y"], hi["y"]], axis=-1)
        yh = np.stack([lo["yh"], hi["yh"]], axis=-1)
        return [(not bool(bad[g]), min(1.0, float(tails_all[g])), y[g], yh[g]) for g in range(G)]

    def _union(self, levels, rows, var_lo, var_hi, cov_lo, cross_lo, cross_hi):
        """Per group: :func:`~netbarrier.certificates.tube.levels.union_bound` (Hunter-Worsley) of the event
        columns ``levels`` (G, T+1, E), the candidate pair terms of all groups in one call."""
        G, T1, E = levels.shape
        half = E // 2
        tails = upper_tail(levels)
        vl, vh = var_lo[..., rows], var_hi[..., rows]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            thr = round_up(round_up(levels * round_up(np.sqrt(vh))) / round_down(np.sqrt(vl)))
        thr = np.where(np.isfinite(levels) & (vl > 0) & np.isfinite(thr), thr, np.inf)
        sl, su = round_down(np.sqrt(vl)), round_up(np.sqrt(vh))
        A, B, R, M = [], [], [], []
        nodes = []
        if T1 >= 2:
            rho = _rho(cov_lo[:, :-1][..., rows], sl[:, :-1], su[:, :-1], sl[:, 1:], su[:, 1:])
            M.append((np.isfinite(thr[:, :-1]) & np.isfinite(thr[:, 1:]) & (rho > 0)).reshape(G, -1))
            A.append(thr[:, :-1].reshape(G, -1))
            B.append(thr[:, 1:].reshape(G, -1))
            R.append(rho.reshape(G, -1))
            nodes += [((k, j), (k + 1, j)) for k in range(T1 - 1) for j in range(E)]
        for j in range(E):
            for j2 in range(j + 1, E):
                ra, rb = rows[j], rows[j2]
                if ra == rb:
                    continue
                same = (j < half) == (j2 < half)
                cov = cross_lo[:, :, ra, rb] if same else -cross_hi[:, :, ra, rb]
                rho = _rho(cov, sl[:, :, j], su[:, :, j], sl[:, :, j2], su[:, :, j2])
                M.append(np.isfinite(thr[:, :, j]) & np.isfinite(thr[:, :, j2]) & (rho > 0))
                A.append(thr[:, :, j])
                B.append(thr[:, :, j2])
                R.append(rho)
                nodes += [((k, j), (k, j2)) for k in range(T1)]
        out = np.zeros(G)
        have = bool(nodes)
        if have:
            M, A, B, R = (np.concatenate(v, axis=1) for v in (M, A, B, R))
            low = np.zeros(M.shape)
            if M.any():
                low[M] = orthant_lower(A[M], B[M], np.clip(R[M], -1.0, 1.0))
        for g in range(G):
            t = tails[g]
            plain = float(round_up(np.sum(t) * (1 + 1e-15 * max(1, t.size))))
            keep_low = np.zeros(0)
            if have:
                idx = np.flatnonzero(M[g] & (low[g] > PAIR_FLOOR * plain))
                if idx.size:
                    idx = idx[np.argsort(-low[g, idx], kind="stable")]
                    keep_low = low[g, forest_edges([nodes[i] for i in idx], idx)]
            out[g] = chain_union(t.ravel(), keep_low)
        return out


def _finite(result):
    """``result``, or the same result unverified when its bound is not a finite number in [0, 1] (an overflow)."""
    if not result.verified or 0.0 <= result.delta <= 1.0:
        return result
    from dataclasses import replace

    return replace(result, status=CertificateStatus.UNVERIFIED,
                   reason=f"the tube's bound {result.delta!r} is not a number in [0, 1] (an overflow)")


def _local(network, horizon, domain, input_bounds):
    for truncation in ("levels", "functional"):  # per-row levels, else one common level
        try:
            res = certify_network_tubes(network, horizon, domain, input_bounds, truncation=truncation)
        except ModelError:  # not affine (or not Gaussian): SPEC 2.4's per-sample truncation
            break
        if res.verified:
            return res
    try:
        return better_tube(certify_network_tubes(network, horizon, domain, input_bounds, truncation="box"),
                           network, horizon, domain, input_bounds)  # the nonlinear tube where it applies
    except ModelError as exc:
        return unavailable_network_tube(horizon, domain, f"skipped, the tube kind does not apply to this "
                                                         f"model: {exc}")


LOCAL_SECONDS_PER_GROUP = 0.1  # the local tubes' W' fixed point and validation, per distinct closed loop (measured: 96 s at N = 1000)
WHOLE_SECONDS_PER_CONE = 0.045  # the network tube, per distinct cone of the whole network (measured)
SECOND_OPINION_S = 10.0  # a computation estimated at most this long runs even when the other met good_enough


def estimated_seconds(network, horizon: int) -> tuple[float, float]:
    """``(local tubes, network tube)``: the estimated seconds of each on ``network`` over ``horizon`` steps, from
    its sizes: distinct closed loops for the local tubes; for the network tube its cones, at most one per
    instance and about ``horizon + 3`` per distinct closed loop."""
    groups = len({(id(i.subsystem), id(i.estimator), id(i.controller)) for i in network.instances})
    cones = min(len(network.instances), groups * (horizon + 3))
    return groups * LOCAL_SECONDS_PER_GROUP, cones * WHOLE_SECONDS_PER_CONE


def best_network_tube(network, horizon: int, domain: str = "strict", input_bounds: bool = False,
                      approach: str = "A", good_enough: float | None = None, budget_s: float | None = None):
    """The smaller verified of the local tubes (:func:`certify_network_tubes`: per-row levels where affine and
    Gaussian, else one common level, else boxes) and the network tube (:func:`certify_whole_network_tube`, affine
    Gaussian networks only; used alone where the local ``W'`` fixed point does not close).

    ``network`` is the closed-loop network, ``horizon`` is ``T``, ``domain`` ``"strict"`` or
    ``"assumed"``, ``approach`` whose event (``"B"``: the true state's exits are not counted; the
    local tubes bound approach A's event, which contains it).  Both bound the same event (some subsystem fails within ``T``, exits counted in strict mode,
    inputs with ``input_bounds``).  A kind that does not apply steps aside; when neither verifies,
    the local result is returned with the network tube's reason appended.  The one estimated cheaper
    (:func:`estimated_seconds`) runs first; with ``good_enough`` (``certificate.target_failure``), a validated
    bound at most that ends the search there when the other is estimated above :data:`SECOND_OPINION_S` (a
    cheap one always runs, so small networks get the smaller bound either way), and with ``budget_s`` the second
    runs only when its estimate fits in what is left of it (the result's reason then says it was skipped).
    """
    from ...models.systems import nonpolynomial_map

    for inst in network.instances:  # SPEC 2.5.3: the tubes compose the closed loop as exact polynomials
        where = nonpolynomial_map(inst.subsystem, inst.estimator, inst.controller)
        if where is not None:
            return unavailable_network_tube(horizon, domain, f"the tube kinds need polynomial maps; {where} is not "
                                                             f"a polynomial")
    local_s, whole_s = estimated_seconds(network, horizon)
    start = time.perf_counter()

    def affordable(seconds: float) -> bool:
        return budget_s is None or time.perf_counter() - start + seconds <= budget_s

    def whole():
        try:
            # every cone (at most one per instance): the cost was estimated and accepted by the caller
            return _finite(certify_whole_network_tube(network, horizon, domain, input_bounds, approach=approach,
                                                      max_cones=len(network.instances))), ""
        except ModelError as exc:
            return None, str(exc)

    def enough(result, other_s: float) -> bool:  # good enough, and the other computation is not cheap
        return (good_enough is not None and other_s > SECOND_OPINION_S and result is not None and result.verified
                and result.delta <= good_enough)

    skipped = "skipped: its estimated cost, {:.0f} s, is above what is left of the budget of {:g} s"
    with np.errstate(over="ignore", invalid="ignore"):  # a tube that overflows fails with its reason
        if whole_s < local_s:
            net, why = whole()
            if enough(net, local_s) or (not affordable(local_s) and net is not None and net.verified):
                return net
            local = _finite(_local(network, horizon, domain, input_bounds)) if affordable(local_s) else \
                unavailable_network_tube(horizon, domain, skipped.format(local_s, budget_s))
        else:
            local = _finite(_local(network, horizon, domain, input_bounds))
            if enough(local, whole_s):
                return local
            net, why = whole() if affordable(whole_s) else (None, skipped.format(whole_s, budget_s))
    if net is not None and net.verified and (not local.verified or net.delta < local.delta):
        return net
    if not local.verified and net is not None:
        why = net.reason
    if not local.verified:
        from dataclasses import replace

        return replace(local, reason=f"{local.reason}; network tube: {why}")
    return local


def better_tube(box, network, horizon, domain, input_bounds):
    """The smaller verified of the network's box tube ``box`` and its nonlinear tube (same ``network``,
    ``horizon``, ``domain``, ``input_bounds``; :func:`~netbarrier.certificates.tube.certify_network_tubes` with
    ``truncation="nonlinear"``).  Where the nonlinear tube does not apply (a noise that is not additive) or does
    not verify (a remainder that blows up), ``box`` is returned with its one-line reason appended.

    .. math::  \\delta = \\min(\\delta_{\\mathrm{box}}, \\delta_{\\mathrm{nonlinear}})
    """
    from dataclasses import replace

    from ...errors import ModelError

    try:
        nl = certify_network_tubes(network, horizon, domain, input_bounds, truncation="nonlinear")
    except ModelError as exc:
        return replace(box, reason=f"{box.reason}; nonlinear tube: {exc}") if not box.verified else box
    if nl.verified and (not box.verified or nl.delta < box.delta):
        return nl
    if not box.verified:
        return replace(box, reason=f"{box.reason}; nonlinear tube: {nl.reason}")
    return box
