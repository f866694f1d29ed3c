"""Witnesses: the lower side of the bracket (SPEC section 7.1).

A certificate bounds ``sup_{I0} P(E)`` from above.  A *witness* bounds it from below,
statistically: a point of ``I0`` found by search, ``M`` fresh Monte Carlo runs from it, and the
one-sided Clopper-Pearson lower bound ``p`` of their frequency, reported as
"from (x0, xh0) = ...: P(E) >= p".  It is a statistical statement at the stated confidence,
never a guarantee, and is labelled so.

What is searched
    One pair ``(x(0), xh(0))`` per *class* of instances: the instances of one subsystem type
    (``Subsystem.name``) with the same ``I0``.  Every instance of a class starts from the same
    pair, so a homogeneous network (the platoon) has one 2n-dimensional search space however
    many instances it has, and a heterogeneous one whose instances differ only in parameters
    (``examples/platoon_heterogeneous.toml``) still has one.  A type whose instances have
    different ``I0`` is split into one class per distinct ``I0`` (labelled ``type[k]``).
    Sharing the pair is a choice, not a restriction of the bound: any point of ``I0``
    (per instance) gives a valid lower bound on the supremum, and for the events counted here
    ("some subsystem ...") putting every instance at its own worst pair is the natural
    candidate.  It misses starts that conflict through the coupling (a ring of two vehicles whose
    worst start has one ahead of and one behind its set point), so a small network, whose joint
    start has at most :data:`JOINT_DIMENSION` coordinates, searches the joint start instead: every
    instance is its own class (labelled by its name).  Internal inputs are not searched: unfed ones take their declared ``w0``, the
    others are the neighbours' outputs.

How
    1. The vertices of ``I0`` (a product over classes and state components of one polygon per
       component in the ``(x_j, xh_j)`` plane), each evaluated by ``search_runs`` runs.  When the
       product has more than ``max_vertices`` (default 64) elements, ``max_vertices`` distinct
       vertices are drawn at random (seeded) instead.
    2. A coordinate pattern (compass) search for ``budget`` further evaluations, started at the
       best vertex, on the unit-cube parametrisation of ``I0`` used by
       :meth:`netbarrier.math.sets.InitialPairs.sample` (``x_j = lo_j + s_j (hi_j - lo_j)`` over the
       projection of ``I0`` on ``x``, then ``xh_j`` at fraction ``t_j`` of the section of ``I0``
       at that ``x_j``): every ``(s, t)`` in ``[0, 1]^{2n}`` maps into ``I0``, so the search
       clips to the cube and never leaves ``I0``.  Steps start at 1/4 of the cube and halve
       after a poll without improvement, down to 1/32.  A candidate replaces the incumbent
       only if its count is strictly larger (ties keep the first found); the search stops
       early when a candidate fails in every run.
    Every search evaluation uses the same seed (common random numbers), so candidates are
    compared on the same noise.  A large network searches with fewer runs per evaluation
    (at most ``SEARCH_INSTANCE_RUNS`` instance-runs, at least ``MIN_SEARCH_RUNS`` runs), so that an
    evaluation of 10^6 instances takes seconds, not minutes.  The final ``runs`` runs use a different, independent seed,
    so the reported frequency is not biased upwards by the selection.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from itertools import product

import numpy as np

from ..enums import BoundSide
from ..errors import ModelError
from ..math.rounding import format_bound
from ..theory.events import Event
from ..models.network import Network
from ..math.sets import Box, InitialPairs
from .simulate import clopper_pearson_interval, simulate

JOINT_DIMENSION = 16
"""A network whose instances' pairs ``(x, xh)`` have at most this many coordinates in all searches one start
per instance (the joint start), not one per class."""
FIRST_STEP = 1.0 / 8  # the search's first step, a fraction of the cube along every coordinate (< 1/4 of the box)
MIN_STEP = 1.0 / 1024  # it halves after a poll without improvement, down to this (narrow failure regions)
RESTARTS = 3  # the search restarts from the best few candidates (hints and vertices), best first
SEARCH_INSTANCE_RUNS = 5_000_000  # a search evaluation simulates at most this many instance-runs ...
MIN_SEARCH_RUNS = 10  # ... but never fewer runs than this (the final runs are never cut)


def clopper_pearson_lower(count: int, runs: int, confidence: float = 0.999) -> float:
    """One-sided Clopper-Pearson lower confidence bound of a binomial proportion.

    ``Beta(1 - confidence; count, runs - count + 1)`` quantile, 0 when ``count == 0``: the lower
    end of the two-sided interval at confidence ``2 * confidence - 1``.
    """
    if not 0.5 < confidence < 1:
        raise ModelError(f"confidence must lie in (0.5, 1), got {confidence!r}")
    if int(runs) != runs or runs <= 0 or int(count) != count or not 0 <= count <= runs:
        raise ModelError(f"Clopper-Pearson needs 0 <= count <= runs and runs >= 1, got {count}/{runs}")
    return clopper_pearson_interval(int(count), int(runs), 2 * confidence - 1)[0]


@dataclass(frozen=True)
class WitnessPoint:
    """The initial pair of one class of instances (see the module doc).

    ``x0`` is the initial state and ``xh0`` the initial estimate, in the order of ``states``."""

    label: str                      # type name, or "type[k]" when a type has several I0
    type: str                       # Subsystem.name
    instances: tuple[str, ...]      # the instances that start here
    states: tuple[str, ...]         # state names; the estimates are NAME_hat
    x0: tuple[float, ...]
    xh0: tuple[float, ...]

    @property
    def vector(self) -> list[float]:
        """``[x0..., xh0...]``, as ``simulate(start=...)`` takes it."""
        return list(self.x0) + list(self.xh0)

    def to_dict(self) -> dict:
        """JSON-ready dictionary: label, type, the number of instances, state and estimate names, ``x0`` and ``xh0``."""
        return {"label": self.label, "type": self.type, "instances": len(self.instances),
                "states": list(self.states), "estimates": [f"{s}_hat" for s in self.states],
                "x0": list(self.x0), "xh0": list(self.xh0)}


@dataclass(frozen=True)
class Witness:
    """A statistical lower bound on ``sup_{I0} P(event)`` (SPEC 7.1).

    ``points`` are the initial pairs found (one per class of instances); ``count`` of ``runs``
    fresh runs from them had the event, which gives ``lower_bound`` at ``confidence`` over
    ``horizon`` T steps.  The search used ``search_runs`` runs per evaluation and took
    ``seconds`` in all."""

    event: Event
    points: tuple[WitnessPoint, ...]
    frequency: float                # count / runs of the fresh runs
    count: int
    runs: int
    lower_bound: float              # one-sided Clopper-Pearson at ``confidence``
    confidence: float
    horizon: int
    search_evaluations: int         # Monte Carlo evaluations of the search (vertices included)
    search_vertices: int            # of which vertices of I0
    search_runs: int
    search_count: int               # best count in the search (biased upwards by the selection)
    seconds: float
    start_keys: tuple = ()          # per point: the keys of simulate(start=...)

    @property
    def point(self) -> dict:
        """``{label: (x0, xh0)}``."""
        return {p.label: (p.x0, p.xh0) for p in self.points}

    def start(self) -> dict:
        """The mapping for ``simulate(network, ..., start=witness.start())`` that reproduces it."""
        out = {}
        for p, keys in zip(self.points, self.start_keys):
            for key in keys:
                out[key] = p.vector
        return out

    def describe(self) -> str:
        """One line: "from (d, v, d_hat, v_hat) = (...): P(event) >= p (count/runs runs, ...)"."""
        parts = []
        for p in self.points:
            names = ", ".join(list(p.states) + [f"{s}_hat" for s in p.states])
            values = ", ".join(_num(v) for v in p.vector)
            parts.append((f"{p.label} " if len(self.points) > 1 else "") + f"({names}) = ({values})")
        return (f"from {'; '.join(parts)}: P({self.event.value}) >= {_floor_sig(self.lower_bound)} "
                f"({self.count}/{self.runs} runs, {self.confidence * 100:g} % Clopper-Pearson; "
                f"statistical, not a guarantee)")

    def as_monte_carlo(self):
        """The fresh runs as a Monte Carlo result with one event (for the contradiction check)."""
        from .simulate import EventFrequency, MonteCarloResult

        event = EventFrequency(self.event.value, self.event.description, self.count, self.runs, 0.95)
        return MonteCarloResult(self.runs, self.horizon, {self.event.value: event})

    def to_dict(self) -> dict:
        """JSON-ready dictionary: the event, the points, the fresh runs' frequency and lower bound, the search's figures and the statement in words (labelled statistical, not a guarantee)."""
        return {"event": self.event.value, "description": self.event.description,
                "kind": "witness", "guarantee": "statistical, not a guarantee",
                "points": [p.to_dict() for p in self.points],
                "frequency": self.frequency, "count": self.count, "runs": self.runs,
                "lower_bound": self.lower_bound, "confidence": self.confidence, "horizon": self.horizon,
                "search": {"evaluations": self.search_evaluations, "vertices": self.search_vertices,
                           "runs": self.search_runs, "best_count": self.search_count,
                           "best_frequency": self.search_count / self.search_runs},
                "seconds": self.seconds, "statement": self.describe()}


class _Class:
    """Instances of one type with one I0, and the unit-cube parametrisation of that I0."""

    def __init__(self, label, sub, members, keys):
        self.label, self.sub, self.members, self.keys = label, sub, members, keys
        self.pairs: InitialPairs = sub.initial_pairs
        self.n = sub.n_states
        box = self.pairs.state_box()
        self.xlo, self.xhi = box.lower.astype(float), box.upper.astype(float)
        self.hlo, self.hhi = self.pairs.estimate.lower.astype(float), self.pairs.estimate.upper.astype(float)
        if self.pairs.error is None:
            self.elo, self.ehi = np.full(self.n, -np.inf), np.full(self.n, np.inf)
        else:
            self.elo, self.ehi = self.pairs.error.lower.astype(float), self.pairs.error.upper.astype(float)

    def _section(self, x):
        lo = np.maximum(self.hlo, x + self.elo)
        hi = np.maximum(lo, np.minimum(self.hhi, x + self.ehi))
        return lo, hi

    def to_point(self, u) -> np.ndarray:
        """``[x, xh]`` in I0 for ``u = [s, t]`` in the unit cube."""
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        x = self.xlo + u[:self.n] * (self.xhi - self.xlo)
        lo, hi = self._section(x)
        return np.concatenate([x, lo + u[self.n:] * (hi - lo)])

    def to_cube(self, point) -> np.ndarray:
        point = np.asarray(point, dtype=float)
        x, xh = point[:self.n], point[self.n:]
        span = self.xhi - self.xlo
        s = np.where(span > 0, (x - self.xlo) / np.where(span > 0, span, 1.0), 0.0)
        lo, hi = self._section(np.clip(x, self.xlo, self.xhi))
        width = hi - lo
        t = np.where(width > 0, (xh - lo) / np.where(width > 0, width, 1.0), 0.0)
        return np.clip(np.concatenate([s, t]), 0.0, 1.0)

    def live(self) -> np.ndarray:
        """Per cube coordinate ``[s, t]``, whether it moves the point: ``s_j`` unless ``x_j`` is fixed, ``t_j``
        unless every section of ``I0`` in ``xh_j`` is one point (an exact estimate, a zero error box)."""
        s = self.xhi > self.xlo
        t = (self.hhi > self.hlo) & (self.ehi > self.elo)
        return np.concatenate([s, t])

    def component_vertices(self) -> list[list[tuple[float, float]]]:
        """Per state component, the vertices ``(x_j, xh_j)`` of its polygon of I0."""
        out = []
        p = self.pairs
        for j, name in enumerate(p.state.variables):
            one = lambda box: None if box is None else Box((name,), box.lower[j:j + 1], box.upper[j:j + 1])
            verts = InitialPairs(one(p.state), one(p.estimate), one(p.error)).vertices()
            out.append([(float(v[0]), float(v[1])) for v in verts])
        return out


def _classes(network: Network) -> list[_Class]:
    """One :class:`_Class` per (type, ``I0``): computed once per class of the network's wiring (instances
    sharing their subsystem object share their ``I0``), not once per instance."""
    wiring = network.wiring()
    by_key: dict[tuple, list[np.ndarray]] = {}
    for rep, members in zip(wiring.representatives.tolist(), wiring.members):
        sub = network.instances[rep].subsystem
        p = sub.initial_pairs
        bounds = tuple(tuple(np.asarray(b, dtype=float).tolist()) for b in
                       (p.state.lower, p.state.upper, p.estimate.lower, p.estimate.upper))
        error = None if p.error is None else (tuple(p.error.lower.tolist()), tuple(p.error.upper.tolist()))
        by_key.setdefault((sub.name, tuple(sub.states), bounds, error), []).append(members)
    per_type: dict[str, int] = {}
    for key in by_key:
        per_type[key[0]] = per_type.get(key[0], 0) + 1
    classes, seen = [], {}
    for key, parts in by_key.items():
        members = np.sort(np.concatenate(parts))
        name = key[0]
        names = tuple(network.instances[k].name for k in members.tolist())
        if per_type[name] == 1:
            label, keys = name, (name,)
        else:
            seen[name] = seen.get(name, 0) + 1
            label, keys = f"{name}[{seen[name]}]", names
        classes.append(_Class(label, network.instances[int(members[0])].subsystem, names, keys))
    return classes


def _per_instance(network: Network, classes: list[_Class]) -> list[_Class]:
    """Every instance of ``classes`` as its own class (the joint start), in the network's order."""
    out = []
    for c in classes:
        for name in c.members:
            out.append(_Class(name, c.sub, (name,), (name,)))
    order = {inst.name: k for k, inst in enumerate(network.instances)}
    return sorted(out, key=lambda c: order[c.label])


def _hinted_candidates(classes, hints: dict) -> list[list[np.ndarray]]:
    """The hinted initial pairs as per-class points (the ``k``-th hint of every class; the centre of ``I0``
    for a class with fewer hints), each mapped into its class's ``I0`` through the unit cube."""
    count = max((len(hints.get(c.sub.name, ())) for c in classes), default=0)
    out = []
    for k in range(count):
        points = []
        for c in classes:
            given = hints.get(c.sub.name, ())
            cube = c.to_cube(np.asarray(given[k], float)) if k < len(given) else np.full(2 * c.n, 0.5)
            points.append(c.to_point(cube))
        out.append(points)
    return out


def _vertex_candidates(classes, max_vertices, rng) -> list[list[np.ndarray]]:
    """Vertices of I0 (all of them, or ``max_vertices`` distinct ones at random), as per-class points."""
    factors = [comp for c in classes for comp in c.component_vertices()]
    sizes = [len(f) for f in factors]
    total = math.prod(sizes)
    if total <= max_vertices:
        combos = list(product(*[range(s) for s in sizes]))
    else:
        combos, chosen = [], set()
        for _ in range(50 * max_vertices):
            combo = tuple(int(rng.integers(s)) for s in sizes)
            if combo not in chosen:
                chosen.add(combo)
                combos.append(combo)
                if len(combos) == max_vertices:
                    break
    out = []
    for combo in combos:
        pos, points = 0, []
        for c in classes:
            pairs = [factors[pos + j][combo[pos + j]] for j in range(c.n)]
            points.append(np.array([p[0] for p in pairs] + [p[1] for p in pairs]))
            pos += c.n
        out.append(points)
    return out


def find_witness(network: Network, horizon: int, event, runs: int = 1000, search_runs: int = 200,
                 budget: int = 400, rng=0, confidence: float = 0.999, max_vertices: int = 64,
                 max_seconds: float | None = None, memory_budget_mb: float = 512.0,
                 max_instance_runs: int | None = SEARCH_INSTANCE_RUNS, progress=None, hints=None,
                 restarts: int = RESTARTS, joint_dimension: int = JOINT_DIMENSION) -> Witness:
    """Search ``I0`` for the initial pair with the highest frequency of ``event`` (module doc).

    Parameters
    ----------
    network : Network
        Every instance needs a controller (as for :func:`netbarrier.analysis.simulate.simulate`).
    horizon : int
        ``T``.
    event : Event or str
        The event, a member (or value) of :class:`netbarrier.theory.events.Event`.
    runs : int
        Fresh runs from the best point for the reported frequency and bound.
    search_runs : int
        Runs per search evaluation (all with one seed: common random numbers).
    budget : int
        Evaluations of the local search after the vertices.
    rng : numpy Generator or int seed
        Source of the seeds of the search, of the final runs and of the vertex sample; numpy's
        global random state is never used.
    confidence : float
        Of the one-sided Clopper-Pearson lower bound (default 0.999).
    max_vertices : int
        Cap on the vertices evaluated (a random sample of them beyond it).
    max_seconds : float, optional
        Start no evaluation that, with the final runs at the evaluations' pace so far, would end after this
        many seconds (the first vertex is always evaluated, so a single evaluation longer than the limit
        still overruns it).
    memory_budget_mb : float
        The simulator's memory budget per evaluation (default 512).
    max_instance_runs : int or None
        Cap on ``search_runs * N`` per search evaluation (default :data:`SEARCH_INSTANCE_RUNS`): a
        network of ``N`` instances searches with ``max(MIN_SEARCH_RUNS, max_instance_runs // N)`` runs
        per evaluation when that is fewer, so one evaluation of a 10^6-instance network does not
        take minutes (the final ``runs`` are never cut; None: no cap).
    progress : callable, optional
        ``progress(message)`` is told where the search is: its size, the best vertex, the final runs.
    hints : dict, optional
        ``{subsystem name: [point, ...]}``: initial pairs ``(x, xh)`` (arrays of ``2 n``, mapped into ``I0``)
        evaluated before the vertices, e.g. the cells where a grid certificate's value is largest; a
        class without hints starts from the centre of its ``I0`` box.
    restarts : int
        The local search starts from the best ``restarts`` distinct candidates (hints and vertices, by count),
        one after the other, while ``budget`` and ``max_seconds`` allow (default :data:`RESTARTS`).
    joint_dimension : int
        A network of more than one instance whose pairs have at most this many coordinates in all searches
        the joint start, one pair per instance (default :data:`JOINT_DIMENSION`; 0: always one per class).
    """
    t0 = time.perf_counter()
    event = Event(event) if not isinstance(event, Event) else event
    for label, value, low in (("runs", runs, 1), ("search_runs", search_runs, 1), ("budget", budget, 0),
                              ("max_vertices", max_vertices, 1), ("restarts", restarts, 1),
                              ("joint_dimension", joint_dimension, 0)):
        if int(value) != value or value < low:
            raise ModelError(f"{label} must be an integer >= {low}, got {value!r}")
    if not 0.5 < confidence < 1:
        raise ModelError(f"confidence must lie in (0.5, 1), got {confidence!r}")
    if max_instance_runs is not None and (int(max_instance_runs) != max_instance_runs or max_instance_runs < 1):
        raise ModelError(f"max_instance_runs must be an integer >= 1 or None, got {max_instance_runs!r}")
    gen = np.random.default_rng(rng)
    search_seed, final_seed, vertex_seed = (int(s) for s in gen.integers(2**63, size=3))
    direction_seed = int(gen.integers(2**63))  # the search's directions (drawn after the others: they keep their values)
    if max_instance_runs is not None:
        search_runs = min(int(search_runs), max(MIN_SEARCH_RUNS, int(max_instance_runs) // len(network)))
    say = progress or (lambda message: None)
    classes = _classes(network)
    if len(network) > 1 and sum(2 * c.n * len(c.members) for c in classes) <= joint_dimension:
        classes = _per_instance(network, classes)

    def start_map(points):
        return {key: p.tolist() for c, p in zip(classes, points) for key in c.keys}

    cache: dict[tuple, int] = {}
    evaluations, evaluating_s = 0, 0.0

    def evaluate(points) -> int:
        nonlocal evaluations, evaluating_s
        key = tuple(round(float(v), 12) for p in points for v in p)
        if key not in cache:
            started = time.perf_counter()
            result = simulate(network, search_runs, horizon, rng=search_seed, start=start_map(points),
                              memory_budget_mb=memory_budget_mb, progress=False)
            cache[key] = result.events[event.value].count
            evaluations += 1
            evaluating_s += time.perf_counter() - started
        return cache[key]

    def out_of_time() -> bool:
        """Whether one more evaluation and the final runs (at the evaluations' pace) would pass ``max_seconds``."""
        if max_seconds is None:
            return False
        pace = evaluating_s / max(evaluations, 1)
        return time.perf_counter() - t0 + pace * (1 + runs / search_runs) > max_seconds

    best_points, best = None, -1
    vertices = _hinted_candidates(classes, hints or {}) + _vertex_candidates(classes, max_vertices,
                                                                              np.random.default_rng(vertex_seed))
    say(f"{event.value}: {len(vertices)} vertices of I0, then up to {budget} search steps, {search_runs} runs of "
        f"{len(network)} instances each" + (f", at most {max_seconds:g} s" if max_seconds is not None else ""))
    seen = []  # (count, order, points) of every candidate evaluated, for the restarts
    for points in vertices:
        count = evaluate(points)
        seen.append((count, len(seen), points))
        if count > best:
            best_points, best = points, count
        if best == search_runs or out_of_time():
            break
    n_vertices = evaluations

    # random-direction pattern search on the unit cube (in I0 by construction), restarted from the best few
    sizes = [2 * c.n for c in classes]

    def points_of(u):
        out, pos = [], 0
        for c, s in zip(classes, sizes):
            out.append(c.to_point(u[pos:pos + s]))
            pos += s
        return out

    def cube_of(points):
        return np.concatenate([c.to_cube(p) for c, p in zip(classes, points)])

    directions = np.random.default_rng(direction_seed)
    live = np.concatenate([c.live() for c in classes])  # the coordinates that move the point (not a zero width)
    starts, keys = [], set()
    for count, _, points in sorted(seen, key=lambda t: (-t[0], t[1])):
        key = tuple(np.round(cube_of(points), 12))
        if key not in keys:
            keys.add(key)
            starts.append((count, points))
        if len(starts) == restarts:
            break
    spent = 0
    for start_count, start_points in starts:
        u, here = cube_of(start_points), start_count
        step = FIRST_STEP
        while best < search_runs and spent < budget and step >= MIN_STEP and not out_of_time():
            improved = False
            for _ in range(max(2, 2 * int(live.sum()))):
                d = np.where(live, directions.standard_normal(u.size), 0.0)
                d /= max(float(np.abs(d).max()), 1e-300)
                length = step * directions.uniform(0.5, 1.0)  # at most ``step`` along every coordinate
                for sign in (1.0, -1.0):
                    if spent >= budget or best == search_runs or out_of_time():
                        break
                    trial = np.clip(u + sign * length * d, 0.0, 1.0)
                    if np.array_equal(trial, u):
                        continue
                    before = evaluations
                    points = points_of(trial)
                    count = evaluate(points)
                    spent += evaluations - before
                    if count > here:
                        u, here, improved = trial, count, True
                        step = min(FIRST_STEP, 2 * step)  # a success widens the next poll
                        if count > best:
                            best_points, best = points, count
                        break
                if improved or spent >= budget or best == search_runs or out_of_time():
                    break
            if not improved:
                step /= 2
        if best == search_runs or spent >= budget or out_of_time():
            break

    say(f"{event.value}: best {best}/{search_runs} after {evaluations} evaluations "
        f"({time.perf_counter() - t0:.1f} s); {runs} fresh runs from it")
    final = simulate(network, runs, horizon, rng=final_seed, start=start_map(best_points),
                     memory_budget_mb=memory_budget_mb, progress=False)
    count = final.events[event.value].count
    witness_points = tuple(
        WitnessPoint(c.label, c.sub.name, c.members, tuple(c.sub.states),
                     tuple(float(v) for v in p[:c.n]), tuple(float(v) for v in p[c.n:]))
        for c, p in zip(classes, best_points))
    return Witness(event, witness_points, count / runs, int(count), int(runs),
                   clopper_pearson_lower(count, runs, confidence), confidence, int(horizon),
                   evaluations, n_vertices, int(search_runs), int(best), time.perf_counter() - t0,
                   tuple(c.keys for c in classes))


def _num(v: float) -> str:
    return np.format_float_positional(float(v), precision=4, unique=True, trim="0")


def _floor_sig(p: float, digits: int = 3) -> str:
    """``p`` rounded down to ``digits`` significant digits (a printed lower bound never exceeds it;
    :func:`netbarrier.math.rounding.format_bound`, exact, where ``floor(p / 10**e + 1e-9)`` rounded
    0.26799999999 up to 0.268)."""
    return format_bound(min(max(float(p), 0.0), 1.0), BoundSide.LOWER, digits)
