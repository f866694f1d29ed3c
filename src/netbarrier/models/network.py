"""Networks of subsystems (Defs. 4.1-4.2 of the paper): instances and named connections.

An :class:`Edge` ``source.output -> target.input`` sets ``w_target[input] =
y1_source[output]``; the estimators are wired the same way (``wh`` from the
neighbours' estimates).  An internal input with no edge takes its subsystem's
unfed value ``w0`` (default 0; the platoon leader), which must lie in ``W``.  Builders return edge lists for common topologies.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from itertools import product

import numpy as np

from ..errors import ModelError
from ..math import Polynomial
from ..math.enclosure import enclose_on_subdivision
from ..math.expression import Expression
from ..math.intervals import enclose_rational
from ..math.sets import Box
from .systems import Controller, Estimator, Subsystem


@dataclass(frozen=True, eq=False)
class Instance:
    """One subsystem of the network with its estimator and (optional) controller.

    ``name`` is the instance's unique name in the network (the edges refer to it)."""

    name: str
    subsystem: Subsystem
    estimator: Estimator
    controller: Controller | None = None


@dataclass(frozen=True)
class Edge:
    """``source`` internal output ``output`` feeds ``target`` internal input ``input`` (indices)."""

    source: str
    target: str
    output: int = 0
    input: int = 0


@dataclass(frozen=True, eq=False)
class Network:
    """Instances and the edges between them (Def. 4.2), validated on construction.

    Attributes
    ----------
    instances : tuple of Instance
        The subsystems, with unique names (at least one).
    edges : tuple of Edge
        Each internal input is fed at most once; an unfed one takes its unfed value, which must
        lie in ``W`` (else ModelError).
    """

    instances: tuple[Instance, ...]
    edges: tuple[Edge, ...]

    def __post_init__(self):
        instances, edges = tuple(self.instances), tuple(self.edges)
        if not instances:
            raise ModelError("a network needs at least one instance (N >= 1)")
        index = {}
        for k, inst in enumerate(instances):
            if inst.name in index:
                raise ModelError(f"duplicate instance name {inst.name!r}")
            index[inst.name] = k
        fed = {}
        for e in edges:
            for end in (e.source, e.target):
                if end not in index:
                    raise ModelError(f"edge {e.source} -> {e.target}: unknown instance {end!r}")
            src, dst = instances[index[e.source]].subsystem, instances[index[e.target]].subsystem
            if not 0 <= e.output < len(src.internal_output):
                raise ModelError(f"edge {e.source} -> {e.target}: output index {e.output} out of range "
                                 f"({e.source} has {len(src.internal_output)} internal outputs)")
            if not 0 <= e.input < len(dst.internal_inputs):
                raise ModelError(f"edge {e.source} -> {e.target}: input index {e.input} out of range "
                                 f"({e.target} has {len(dst.internal_inputs)} internal inputs)")
            key = (e.target, e.input)
            if key in fed:
                raise ModelError(f"internal input {e.input} of {e.target!r} is fed twice ({fed[key]} and {e.source})")
            fed[key] = e.source
        outside = {}  # per subsystem object: its unfed values outside W (checked once, not per instance)
        for inst in instances:
            sub = inst.subsystem
            if id(sub) not in outside:
                W = sub.internal_input_set
                outside[id(sub)] = [(j, name, value) for j, (name, value) in
                                    enumerate(zip(sub.internal_inputs, sub.unfed_values))
                                    if not W.lower[j] <= value <= W.upper[j]]
            for j, name, value in outside[id(sub)]:
                W = sub.internal_input_set
                if (inst.name, j) not in fed:
                    raise ModelError(
                        f"instance {inst.name!r}: internal input {name!r} has no incoming edge, so it takes its "
                        f"unfed value {value:g} (types.{sub.name}.unfed_inputs, default 0), which is outside "
                        f"W = [{W.lower[j]:g}, {W.upper[j]:g}]; every local certificate holds only for w in W")
        object.__setattr__(self, "instances", instances)
        object.__setattr__(self, "edges", edges)
        object.__setattr__(self, "_index", index)

    def __len__(self) -> int:
        return len(self.instances)

    def index(self, name: str) -> int:
        """The position of the instance called ``name`` in ``instances``."""
        return self._index[name]

    def has(self, name: str) -> bool:
        """Whether an instance of the network is called ``name``."""
        return name in self._index

    def wiring(self) -> "Wiring":
        """The network as arrays (:class:`Wiring`), computed on the first call and kept (the network is
        immutable): what the O(N) passes of the simulator, the pipeline and the checks read instead of
        looping over instances and edges in Python."""
        cached = getattr(self, "_wiring", None)
        if cached is None:
            cached = Wiring.of(self)
            object.__setattr__(self, "_wiring", cached)
        return cached

    def incoming(self) -> dict[str, list[Edge]]:
        """``{instance name: edges feeding it}`` for every instance (an empty list when unfed)."""
        out: dict[str, list[Edge]] = {inst.name: [] for inst in self.instances}
        for e in self.edges:
            out[e.target].append(e)
        return out


@dataclass(frozen=True, eq=False)
class Wiring:
    """A :class:`Network` as arrays (:meth:`Network.wiring`).

    Attributes
    ----------
    classes : ndarray of int, shape (N,)
        The class of each instance: instances sharing the same subsystem, estimator and controller
        objects form one class (numbered in order of first appearance).
    representatives : ndarray of int
        The position of the first instance of each class.
    members : tuple of ndarray of int
        The positions of the instances of each class, increasing.
    source, target, output, input : ndarray of int, shape (E,)
        Per edge: the positions of its source and target instances, the source's internal
        output and the target's internal input.
    output_offsets : ndarray of int, shape (N,)
        The first column of each instance's internal outputs when they are stacked in instance
        order (``output_width`` columns in all).
    output_width : int
        The number of internal outputs of the whole network.
    """

    classes: np.ndarray
    representatives: np.ndarray
    members: tuple
    source: np.ndarray
    target: np.ndarray
    output: np.ndarray
    input: np.ndarray
    output_offsets: np.ndarray
    output_width: int

    @classmethod
    def of(cls, network: "Network") -> "Wiring":
        """The wiring of ``network`` (one pass over its instances and edges)."""
        ids: dict[tuple, int] = {}
        classes = np.fromiter((ids.setdefault((id(i.subsystem), id(i.estimator), id(i.controller)), len(ids))
                               for i in network.instances), dtype=np.int64, count=len(network.instances))
        _, first = np.unique(classes, return_index=True)  # classes are numbered by first appearance
        order = np.argsort(classes, kind="stable")
        members = tuple(np.split(order, np.cumsum(np.bincount(classes, minlength=len(ids)))[:-1]))
        widths = np.array([len(network.instances[k].subsystem.internal_output) for k in first], dtype=np.int64)
        per_instance = widths[classes]
        offsets = np.concatenate([[0], np.cumsum(per_instance)[:-1]]).astype(np.int64)
        index = network._index
        edges = network.edges
        source = np.fromiter((index[e.source] for e in edges), dtype=np.int64, count=len(edges))
        target = np.fromiter((index[e.target] for e in edges), dtype=np.int64, count=len(edges))
        output = np.fromiter((e.output for e in edges), dtype=np.int64, count=len(edges))
        inputs = np.fromiter((e.input for e in edges), dtype=np.int64, count=len(edges))
        return cls(classes, first.astype(np.int64), members, source, target, output, inputs, offsets,
                   int(per_instance.sum()))

    def edges_into(self, positions) -> np.ndarray:
        """The indices of the edges whose target is one of the instances at ``positions`` (any order)."""
        positions = np.asarray(positions, dtype=np.int64).reshape(-1)
        if getattr(self, "_into", None) is None:  # edges sorted by target, with the start of each target's run
            order = np.argsort(self.target, kind="stable")
            start = np.searchsorted(self.target[order], np.arange(len(self.classes) + 1))
            object.__setattr__(self, "_into", (order, start))
        order, start = self._into
        first, counts = start[positions], start[positions + 1] - start[positions]
        total = int(counts.sum())
        if not total:
            return np.zeros(0, dtype=np.int64)
        ends = np.cumsum(counts)
        steps = np.arange(total) - np.repeat(ends - counts, counts)
        return order[np.repeat(first, counts) + steps]


# ---------------------------------------------------------------- topologies
def chain_edges(names, output: int = 0, input: int = 0) -> list[Edge]:
    """``names[k-1] -> names[k]`` (a platoon: each follows the one ahead).

    Each edge takes internal output ``output`` of the source to internal input ``input`` of the
    target.
    """
    return [Edge(a, b, output, input) for a, b in zip(names[:-1], names[1:])]


def ring_edges(names, output: int = 0, input: int = 0) -> list[Edge]:
    """A ring: :func:`chain_edges` plus ``names[-1] -> names[0]`` (internal output ``output`` to internal input ``input``)."""
    return chain_edges(names, output, input) + ([Edge(names[-1], names[0], output, input)] if len(names) > 1 else [])


def two_way_ring_edges(names, output: int = 0) -> list[Edge]:
    """A circular corridor: ``names[k-1]`` feeds input 0 of ``names[k]`` and ``names[k+1]`` its input 1.

    Every edge carries the source's internal output ``output``; at least 3 instances.
    """
    n = len(names)
    if n < 3:
        raise ModelError(f"a two-way ring needs at least 3 instances, got {n}")
    return [Edge(names[(k - 1) % n], names[k], output, 0) for k in range(n)] + \
        [Edge(names[(k + 1) % n], names[k], output, 1) for k in range(n)]


def star_edges(names, center: int = 0, output: int = 0, input: int = 0) -> list[Edge]:
    """The hub ``names[center]`` feeds every other instance (its internal output ``output`` to their input ``input``)."""
    return [Edge(names[center], n, output, input) for k, n in enumerate(names) if k != center]


def grid_edges(names, rows: int, cols: int, output: int = 0) -> list[Edge]:
    """Row-major grid: the left neighbour feeds input 0, the upper neighbour input 1.

    ``names`` holds ``rows * cols`` instances row by row; every edge carries the source's internal
    output ``output``."""
    if rows * cols != len(names):
        raise ModelError(f"a {rows}x{cols} grid needs {rows * cols} instances, got {len(names)}")
    edges = []
    for r, c in product(range(rows), range(cols)):
        here = names[r * cols + c]
        if c > 0:
            edges.append(Edge(names[r * cols + c - 1], here, output, 0))
        if r > 0:
            edges.append(Edge(names[(r - 1) * cols + c], here, output, 1))
    return edges


# ------------------------------------------------------------ range checking
def _term_interval(lo, hi, e):
    if e == 0:
        return 1, 1
    cands = [lo**e, hi**e]
    if e % 2 == 0 and lo < 0 < hi:
        cands.append(0)
    return min(cands), max(cands)


def interval_range(poly: Polynomial, box_lower, box_upper) -> tuple[float, float]:
    """A rigorous outer bound of ``poly`` over the box ``[box_lower, box_upper]`` (natural interval extension, per term).

    The arithmetic is exact (rationals) and the result is rounded outward, so the interval
    contains the range in exact arithmetic, and is exact where the natural extension is.
    """
    lower = [Fraction(float(v)) for v in box_lower]
    upper = [Fraction(float(v)) for v in box_upper]
    total_lo = total_hi = Fraction(0)
    for row, c in zip(poly.exponents.tolist(), poly.coefficients.tolist()):
        lo = hi = Fraction(1)
        for j, e in enumerate(row):
            if e == 0:
                continue
            a, b = _term_interval(lower[j], upper[j], e)
            prods = [lo * a, lo * b, hi * a, hi * b]
            lo, hi = min(prods), max(prods)
        c = Fraction(c)
        lo, hi = sorted((c * lo, c * hi))
        total_lo, total_hi = total_lo + lo, total_hi + hi
    return enclose_rational(total_lo)[0], enclose_rational(total_hi)[1]


def polynomial_range(poly: Polynomial, box: Box, depth: int = 6) -> tuple[float, float]:
    """Outer bound of ``poly`` over ``box`` refined by bisecting the widest side ``depth`` times
    (rigorous: :func:`interval_range` on each piece; the pieces cover the box exactly)."""
    pieces = [(box.lower.astype(float), box.upper.astype(float))]
    depth = depth if poly.degree > 1 else 0  # the natural extension of an affine polynomial is exact
    for _ in range(depth):
        nxt = []
        for lo, hi in pieces:
            j = int(np.argmax(hi - lo))
            mid = (lo[j] + hi[j]) / 2
            a_hi, b_lo = hi.copy(), lo.copy()
            a_hi[j], b_lo[j] = mid, mid
            nxt += [(lo, a_hi), (b_lo, hi)]
        pieces = nxt
    bounds = [interval_range(poly, lo, hi) for lo, hi in pieces]
    return min(b[0] for b in bounds), max(b[1] for b in bounds)


UNCOVERED_EDGE_RULE = ("the union of local barriers refuses this edge, since its W must cover the neighbour's "
                       "output over X; a tube bounds that output by the neighbour's own tube and may still certify")
"""What an edge whose ``W`` does not cover the neighbour's output means, said the same way by ``check`` and ``run``."""


def check_internal_input_ranges(network: Network) -> list[str]:
    """Edges whose source output range over its ``X`` is not provably inside the target's ``W``.

    Returns one message per offending edge of ``network`` (empty when every ``W`` covers its feeds).
    """
    wiring = network.wiring()
    if not len(network.edges):
        return []
    # one range check per (source class, output, target class, input): identical instances share it
    kinds = np.stack([wiring.classes[wiring.source], wiring.output, wiring.classes[wiring.target], wiring.input], axis=1)
    unique, which = np.unique(kinds, axis=0, return_inverse=True)
    ranges, bad = {}, []
    for src_cls, output, dst_cls, j in unique.tolist():
        src = network.instances[int(wiring.representatives[src_cls])].subsystem
        dst = network.instances[int(wiring.representatives[dst_cls])].subsystem
        if (src_cls, output) not in ranges:
            h = src.internal_output[output]
            if isinstance(h, Expression):  # SPEC 2.5.3: arb enclosures on a subdivision of X (outward)
                lo, hi = enclose_on_subdivision(h.embed(src.states), src.state_set.lower, src.state_set.upper)
                ranges[(src_cls, output)] = (-np.inf, np.inf) if np.isnan(lo) else (lo, hi)
            else:
                h = h.embed(src.space) if h.variables != src.space else h
                states_only = Polynomial(src.states, h.exponents[:, : src.n_states], h.coefficients)
                ranges[(src_cls, output)] = polynomial_range(states_only, src.state_set)
        lo, hi = ranges[(src_cls, output)]
        w = dst.internal_input_set
        wl, wu = float(w.lower[j]), float(w.upper[j])
        bad.append((lo, hi, wl, wu) if lo < wl or hi > wu else None)
    which = np.asarray(which).reshape(-1)
    failing = np.array([b is not None for b in bad], dtype=bool)
    problems = []
    for k in np.flatnonzero(failing[which]).tolist():  # one message per offending edge, in edge order
        e = network.edges[k]
        lo, hi, wl, wu = bad[which[k]]
        problems.append(
            f"edge {e.source} -> {e.target}: output {e.output} of {e.source} ranges over "
            f"[{lo:.6g}, {hi:.6g}] on its state set, not inside W[{e.input}] = [{wl:.6g}, {wu:.6g}] of {e.target}")
    return problems


def network_matrices(network: Network):
    """``(A_bar, B_bar, C_bar)`` of a network whose dynamics and outputs are linear (zero noise).

    ``x+ = A_bar x + B_bar u`` and ``y2 = C_bar x`` for the stacked states, inputs and
    measurements, the internal inputs substituted by the neighbours' ``h1`` (Def. 4.2).
    """
    offsets, pos, in_pos, out_pos = {}, 0, 0, 0
    for inst in network.instances:
        sub = inst.subsystem
        offsets[inst.name] = (pos, in_pos, out_pos)
        pos, in_pos, out_pos = pos + sub.n_states, in_pos + len(sub.inputs), out_pos + len(sub.measurement)
    A, B, C = np.zeros((pos, pos)), np.zeros((pos, in_pos)), np.zeros((out_pos, pos))
    incoming = network.incoming()
    for inst in network.instances:
        sub = inst.subsystem
        if any(p.degree > 1 for p in sub.dynamics + sub.internal_output + sub.measurement):
            raise ModelError(f"network_matrices needs linear subsystems; {inst.name!r} is not")
        x0, u0, y0 = offsets[inst.name]
        zero = np.zeros(len(sub.space))
        for r, f in enumerate(sub.dynamics):
            for c, name in enumerate(sub.states):
                A[x0 + r, x0 + c] = f.diff(name).evaluate(zero)
            for c, name in enumerate(sub.inputs):
                B[x0 + r, u0 + c] = f.diff(name).evaluate(zero)
            for e in incoming[inst.name]:
                src = network.instances[network.index(e.source)].subsystem
                dfdw = f.diff(sub.internal_inputs[e.input]).evaluate(zero)
                s0 = offsets[e.source][0]
                h = src.internal_output[e.output]
                for c, name in enumerate(src.states):
                    A[x0 + r, s0 + c] += dfdw * h.diff(name).evaluate(np.zeros(len(src.space)))
        for r, h in enumerate(sub.measurement):
            for c, name in enumerate(sub.states):
                C[y0 + r, x0 + c] = h.diff(name).evaluate(zero)
    return A, B, C
