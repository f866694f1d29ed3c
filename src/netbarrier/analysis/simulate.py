"""Closed-loop Monte Carlo of a network (SPEC section 7).

Instances sharing the same subsystem, estimator and controller objects form a
group and are simulated together as arrays of shape ``(runs, instances,
variables)``; runs are processed in chunks sized to ``memory_budget_mb``.
Per run it records the first time of each elementary occurrence (some state
unsafe, all unsafe at once, a state or an estimate outside ``X``, an input
outside ``U``) and decides every event of :class:`netbarrier.theory.events.Event` from
them (the one table shared with the pipeline and the report); ``x(0), xh(0)``
are drawn from the subsystem's set of initial pairs ``I0``, and an internal input
that no edge feeds takes its subsystem's unfed value ``w0``.

and reports each frequency with a one-sided Clopper-Pearson upper bound.
Nothing is clipped: states leave their sets and inputs leave ``U`` as the
dynamics dictate, and that is what is counted.
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import CannotSample, ModelError
from ..theory.events import FIRST_TIMES, Event
from ..models.network import Network
from ..math import Polynomial
from ..math.expression import Expression

CACHE_ELEMENTS = 50_000

EVENTS = {event.value: event.description for event in Event}


def clopper_pearson_upper(count: int, runs: int, confidence: float = 0.95) -> float:
    """One-sided upper confidence bound of a binomial proportion: ``count`` successes in ``runs`` trials.

    Exact (beta quantile, ``scipy.special.betaincinv``: scipy.stats costs a second to import) at level
    ``confidence`` (default 0.95); 1 when every run counted."""
    from scipy.special import betaincinv

    if runs <= 0:
        raise ModelError("Clopper-Pearson needs at least one run")
    if count >= runs:
        return 1.0
    return float(betaincinv(count + 1, runs - count, confidence))


def clopper_pearson_interval(count: int, runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided Clopper-Pearson interval ``(lower, upper)`` of ``count`` successes in ``runs`` trials at level ``confidence``."""
    from scipy.special import betaincinv

    alpha = 1 - confidence
    lo = 0.0 if count == 0 else float(betaincinv(count, runs - count + 1, alpha / 2))
    hi = 1.0 if count == runs else float(betaincinv(count + 1, runs - count, 1 - alpha / 2))
    return lo, hi


@dataclass(frozen=True)
class EventFrequency:
    """How often one event happened in the Monte Carlo.

    Attributes
    ----------
    name : str
        The event's :class:`~netbarrier.theory.events.Event` value.
    description : str
        The event in words.
    count : int
        The runs in which it happened.
    runs : int
        The runs simulated.
    confidence : float
        The level of :attr:`upper_bound`.
    """

    name: str
    description: str
    count: int
    runs: int
    confidence: float

    @property
    def frequency(self) -> float:
        """``count / runs``."""
        return self.count / self.runs

    @property
    def upper_bound(self) -> float:
        """The one-sided Clopper-Pearson upper bound of the event's probability at ``confidence``."""
        return clopper_pearson_upper(self.count, self.runs, self.confidence)

    def to_dict(self) -> dict:
        """JSON-ready dictionary: event, description, count, runs, frequency, Clopper-Pearson upper bound and confidence."""
        return {"event": self.name, "description": self.description, "count": self.count, "runs": self.runs,
                "frequency": self.frequency, "clopper_pearson_upper": self.upper_bound,
                "confidence": self.confidence}

    @classmethod
    def from_dict(cls, data: dict) -> "EventFrequency":
        """The frequency :meth:`to_dict` wrote (the frequency and the upper bound follow from the count).

        ``data`` is that dictionary."""
        return cls(data["event"], data["description"], data["count"], data["runs"], data["confidence"])


@dataclass(frozen=True, eq=False)
class MonteCarloResult:
    """The closed-loop Monte Carlo of a network (:func:`simulate`).

    Attributes
    ----------
    runs, horizon : int
        M runs of T steps.
    events : dict
        ``{event value: EventFrequency}`` for every event of the table.
    recorded : str or None
        The instance whose first runs are kept, if any.
    states, estimates : ndarray or None
        ``(record_runs, T + 1, n)`` true states and estimates of the recorded instance.
    inputs : ndarray or None
        ``(record_runs, T, m)`` inputs of the recorded instance.
    chunks : int
        Into how many chunks the runs were split (the memory budget).
    """

    runs: int
    horizon: int
    events: dict
    recorded: str | None = None
    states: np.ndarray | None = None      # (record_runs, T+1, n) true states of the recorded instance
    estimates: np.ndarray | None = None   # (record_runs, T+1, n)
    inputs: np.ndarray | None = None      # (record_runs, T, m)
    chunks: int = 1

    def to_dict(self) -> dict:
        """JSON-ready dictionary: runs, horizon, chunks and every event's frequency (the recorded runs are left out)."""
        return {"runs": self.runs, "horizon": self.horizon, "chunks": self.chunks,
                "events": {k: v.to_dict() for k, v in self.events.items()}}


class _Terms:
    """A polynomial compiled for in-place evaluation on arrays indexed like its variables (an expression,
    SPEC 2.5.3, is evaluated by its own float tree)."""

    def __new__(cls, poly):
        if isinstance(poly, Expression):
            return _ExpressionTerms(poly)
        return super().__new__(cls)

    def __init__(self, poly: Polynomial):
        self.terms = []
        for row, c in zip(poly.exponents.tolist(), poly.coefficients):
            self.terms.append((float(c), [(j, e) for j, e in enumerate(row) if e]))

    def __call__(self, arrays, out, scratch):
        first = True
        for c, factors in self.terms:
            target = out if first else scratch
            if not factors:
                if first:
                    out.fill(c)
                else:
                    out += c
                first = False
                continue
            (j0, e0), rest = factors[0], factors[1:]
            if e0 == 1 and not rest and c == 1.0 and not first:
                np.add(out, arrays[j0], out=out)
                continue
            if e0 == 1:
                np.multiply(arrays[j0], c, out=target) if not rest else np.copyto(target, arrays[j0])
            else:
                np.power(arrays[j0], e0, out=target)
            for j, e in rest:
                np.multiply(target, arrays[j] if e == 1 else arrays[j] ** e, out=target)
            if rest or e0 != 1:
                if c != 1.0:
                    np.multiply(target, c, out=target)
            if not first:
                np.add(out, scratch, out=out)
            first = False
        if first:
            out.fill(0.0)
        return out


class _ExpressionTerms:
    """An expression evaluated in floats on arrays indexed like its variables (the same call as :class:`_Terms`)."""

    def __init__(self, expr):
        self.expr = expr

    def __call__(self, arrays, out, scratch):
        out[...] = self.expr.evaluate_arrays(arrays)
        return out


class _Group:
    """Instances sharing subsystem, estimator and controller objects."""

    def __init__(self, network: Network, members: np.ndarray, constant: dict):
        inst = network.instances[int(members[0])]
        self.members = np.asarray(members, dtype=np.int64)
        self.sub, self.est, self.ctrl = inst.subsystem, inst.estimator, inst.controller
        if self.ctrl is None:
            raise ModelError(f"instance {inst.name!r} has no controller to simulate")
        sub = self.sub
        self.f = [_Terms(p) for p in sub.dynamics]
        self.h1 = [_Terms(p) for p in sub.internal_output]
        self.h2 = [_Terms(p) for p in sub.measurement]
        self.fh = [_Terms(p) for p in self.est.dynamics]
        self.law = [_Terms(p) for p in self.ctrl.law]
        self.table = getattr(self.ctrl, "table", None)  # a lookup law (SPEC 6.5): the cell of xh, step k
        wiring = network.wiring()
        p = len(sub.internal_inputs)
        unfed = np.array([constant[float(v)] for v in sub.unfed_values], dtype=np.int64)
        gather = np.tile(unfed, (self.members.size, 1)).reshape(self.members.size, p)
        row = np.full(len(network), -1, dtype=np.int64)  # position -> row of this group
        row[self.members] = np.arange(self.members.size)
        fed = row[wiring.target] >= 0  # the edges into this group's instances
        gather[row[wiring.target[fed]], wiring.input[fed]] = (wiring.output_offsets[wiring.source[fed]]
                                                              + wiring.output[fed])
        self.gather = gather
        self.output_columns = [wiring.output_offsets[self.members] + o for o in range(len(sub.internal_output))]

    @property
    def size(self) -> int:
        return self.members.size


def sampling_obstacle(network: Network) -> str | None:
    """Why the runs of ``network`` cannot be drawn, or None when every noise model has a sampler.

    A moment-table noise without samples defines its moments only, not a distribution to draw
    from: the Monte Carlo (and the witness search, which simulates) of such a model is skipped
    with this reason, while its certificates, which need only the moments, stand.
    :func:`simulate` raises :class:`~netbarrier.errors.CannotSample` with the same text.
    """
    for k in network.wiring().representatives:
        sub = network.instances[int(k)].subsystem
        for kind, model in (("process", sub.process_noise_model), ("measurement", sub.measurement_noise_model)):
            if model.dim and not model.can_sample:
                return (f"the {kind} noise of {sub.name!r} is a {type(model).__name__} with no sampler (a moment "
                        f"table without samples): the runs cannot be drawn, so no Monte Carlo or witness search "
                        f"was done; the certificates, which need only its moments, stand")
    return None


def simulate(network: Network, runs: int, horizon: int, rng=None, initial: str = "random",
             memory_budget_mb: float = 512.0, record: str | None = None, record_runs: int = 10,
             confidence: float = 0.95, progress: bool | None = None,
             start: dict | None = None) -> MonteCarloResult:
    """Monte Carlo of the closed-loop network (see module doc).

    Parameters
    ----------
    network : Network
        The closed loop: every instance needs a controller.
    runs, horizon : int
        ``M`` runs of ``T`` steps (states at times ``0..T``).
    rng : numpy Generator or int seed
        Seeds the run's own noise stream (default None: fresh entropy).
    initial : {"random", "corners"}
        ``(x(0), xh(0))`` drawn from each subsystem's ``I0`` (:class:`netbarrier.math.sets.InitialPairs`),
        or at its vertices (run ``r`` takes vertex ``r mod count``).
    memory_budget_mb : float
        Upper bound on the working arrays; runs are processed in chunks to respect it.
    record : str, optional
        Instance whose first ``record_runs`` trajectories are kept (for the figures).
    record_runs : int
        How many runs of ``record`` are kept (default 10).
    confidence : float
        Confidence of the Clopper-Pearson upper bounds (default 0.95).
    progress : bool, optional
        Show a progress bar (default: only when stderr is a terminal).
    start : dict, optional
        Fixed initial pairs instead of ``initial``: ``{key: [x0..., xh0...]}``, where ``key`` is an
        instance name or a subsystem (type) name (an instance name wins). Every run starts each
        instance it names from that pair; the other instances follow ``initial``. The pair is
        not required to lie in ``I0`` (:mod:`netbarrier.analysis.witness` keeps its points there); one
        outside it gets a :class:`StartOutsideI0` warning, since what the runs from it show is not what a
        certificate bounds. The
        random draws of ``initial`` are made all the same, so the noise stream does not depend
        on ``start`` (common random numbers across starts).

    Raises
    ------
    CannotSample
        When some noise model has no sampler (:func:`sampling_obstacle` says which).
    """
    if int(runs) != runs or runs <= 0:
        raise ModelError(f"runs must be a positive integer, got {runs!r}")
    if int(horizon) != horizon or horizon <= 0:
        raise ModelError(f"horizon must be a positive integer, got {horizon!r}")
    if initial not in ("random", "corners"):
        raise ModelError(f"initial must be 'random' or 'corners', got {initial!r}")
    obstacle = sampling_obstacle(network)
    if obstacle is not None:
        raise CannotSample(obstacle)
    # the noise stream: an SFC64 generator seeded from the caller's rng (reproducible, and about
    # 20 % faster per normal than the default PCG64, which dominates the cost of a step)
    rng = np.random.Generator(np.random.SFC64(np.random.default_rng(rng).integers(2**63)))
    groups, width, constants = _groups(network)
    _attach_start(network, groups, start)
    bytes_per_run = 8 * len(network) * 16 * max(2, max(g.sub.n_states + len(g.sub.internal_inputs) for g in groups))
    # arrays of about CACHE_ELEMENTS entries stay in cache; the budget caps the chunk from above
    chunk = max(1, min(runs, int(memory_budget_mb * 2**20 // bytes_per_run),
                       max(1, CACHE_ELEMENTS // len(network))))
    counts = {name: 0 for name in EVENTS}
    record_index = None if record is None else network.index(record)
    recorded = {"x": [], "xh": [], "u": []}
    starts = range(0, runs, chunk)
    bar = _progress(len(starts), progress)
    for start in starts:
        size = min(chunk, runs - start)
        flags = _simulate_chunk(groups, width, constants, size, horizon, rng, initial, start, record_index,
                                max(0, record_runs - start), recorded)
        for name, hit in flags.items():
            counts[name] += int(hit.sum())
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    events = {name: EventFrequency(name, EVENTS[name], counts[name], runs, confidence) for name in EVENTS}
    stack = (lambda key: np.concatenate(recorded[key], axis=0)[:record_runs]) if recorded["x"] else None
    return MonteCarloResult(runs, horizon, events, record,
                            stack("x") if stack else None, stack("xh") if stack else None,
                            stack("u") if stack else None, len(starts))


def _progress(total, progress):
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress or total <= 1:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    return tqdm(total=total, desc="Monte Carlo", unit="chunk")


def _groups(network: Network):
    """The simulation groups (one per class of :meth:`~netbarrier.models.network.Network.wiring`), the
    width of the signal arrays (every internal output, then one column per distinct unfed value) and
    ``{unfed value: column}``."""
    wiring = network.wiring()
    reps = [network.instances[int(k)].subsystem for k in wiring.representatives]
    values = sorted({float(v) for sub in reps for v in sub.unfed_values})
    pos = wiring.output_width
    constants = {v: pos + k for k, v in enumerate(values)}
    return [_Group(network, members, constants) for members in wiring.members], pos + len(values), constants


def _initial(pairs, shape, rng, initial, first_run):
    """Coordinate arrays ``(x, xh)`` of shape ``shape`` drawn from ``I0`` (``pairs``): at random, or
    run ``r`` at vertex ``r mod (number of vertices)`` of ``I0``."""
    if initial == "random":
        return pairs.sample(shape, rng)
    vertices = pairs.vertices()
    n = vertices.shape[1] // 2
    idx = (first_run + np.arange(shape[0])) % vertices.shape[0]
    coords = [np.repeat(vertices[idx, j][:, None], shape[1], axis=1) for j in range(2 * n)]
    return coords[:n], coords[n:]


class StartOutsideI0(UserWarning):
    """``simulate(start=...)`` was given a pair outside the model's initial set ``I0`` (allowed, but what the runs
    from it show is not what a certificate bounds)."""


START_TOLERANCE = 1e-9  # a start on a face of I0, off by rounding (1 - 1.05 = -0.0500000000000000444), is inside


def outside_initial_set(sub, pair) -> str | None:
    """Which condition of ``I0`` the pair ``[x0..., xh0...]`` breaks for the subsystem ``sub`` (``x0`` in ``X_a``,
    ``xh0`` in ``X̂_a``, ``xh0 - x0`` in ``E0``, each to :data:`START_TOLERANCE`), or None when it lies in ``I0``."""
    n = sub.n_states
    x, xh = np.asarray(pair[:n], float), np.asarray(pair[n:], float)
    tests = (("x(0)", x, sub.initial_set, "X_a"),
             ("xh(0)", xh, sub.initial_estimate_set or sub.initial_set, "the initial estimate set"),
             ("xh(0) - x(0)", xh - x, sub.initial_error_set, "E0"))
    for label, value, box, name in tests:
        if box is None:
            continue
        slack = START_TOLERANCE * np.maximum(1.0, np.abs(value))
        if np.any(value < box.lower - slack) or np.any(value > box.upper + slack):
            return f"{label} = {np.round(value, 12).tolist()} is not in {name}"
    return None


def _attach_start(network, groups, start):
    """Resolve ``simulate(start=...)`` per group: ``g.start`` is None or ``(columns, vectors)``."""
    if start is None:
        for g in groups:
            g.start = None
        return
    if not isinstance(start, dict):
        raise ModelError(f"start must be a dict {{instance or type name: [x0..., xh0...]}}, got {type(start).__name__}")
    types = {g.sub.name for g in groups}
    unknown = sorted(str(k) for k in start if not (isinstance(k, str) and (network.has(k) or k in types)))
    if unknown:
        raise ModelError(f"start names {unknown}, which are neither instances nor subsystem types of the network")
    named = {network.index(k): k for k in start if network.has(k)}  # an instance name wins over its type
    positions = np.array(sorted(named), dtype=np.int64)
    for g in groups:
        checked = {}

        def vector_of(key, g=g, checked=checked):
            if key not in checked:
                vector = np.asarray(start[key], dtype=float).reshape(-1)
                if vector.size != 2 * g.sub.n_states or not np.all(np.isfinite(vector)):
                    raise ModelError(f"start[{key!r}] must be {2 * g.sub.n_states} finite numbers "
                                     f"[{', '.join(g.sub.states)}, then their estimates], got {start[key]!r}")
                outside = outside_initial_set(g.sub, vector)
                if outside is not None:
                    warnings.warn(f"start[{key!r}] lies outside I0 ({outside}): a frequency from it is not bounded by "
                                  f"any certificate of the model", StartOutsideI0, stacklevel=4)
                checked[key] = vector
            return checked[key]

        cols = np.searchsorted(g.members, positions)
        hit = (cols < g.size) & (g.members[np.minimum(cols, g.size - 1)] == positions) if positions.size else \
            np.zeros(0, dtype=bool)
        hit_cols, hit_keys = cols[hit], [named[k] for k in positions[hit].tolist()]
        if g.sub.name in start:  # every member starts from its type's pair, the named instances from theirs
            columns = np.arange(g.size, dtype=np.int64)
            vectors = np.tile(vector_of(g.sub.name), (g.size, 1))
            for c, key in zip(hit_cols.tolist(), hit_keys):
                vectors[c] = vector_of(key)
        elif hit_keys:
            columns = hit_cols.astype(np.int64)
            vectors = np.array([vector_of(key) for key in hit_keys])
        else:
            g.start = None
            continue
        g.start = (columns, vectors)


def _apply_start(g, x, xh):
    """Overwrite the drawn ``(x(0), xh(0))`` of the instances that ``simulate(start=...)`` names."""
    if getattr(g, "start", None) is None:
        return
    columns, vectors = g.start
    n = len(x)
    for j in range(n):
        x[j][:, columns] = vectors[:, j]
        xh[j][:, columns] = vectors[:, n + j]


class _NoiseDraw:
    """Draws one noise sample per step as coordinate arrays, into reused buffers when Gaussian.

    A diagonal Gaussian is drawn with ``standard_normal(out=...)`` (no allocation), then
    scaled and shifted in place; other models go through their ``sample`` method.
    """

    def __init__(self, model, shape):
        from ..models.noise import GaussianNoise

        self.model, self.shape = model, shape
        self.fast = isinstance(model, GaussianNoise) and model.is_diagonal()
        if self.fast:
            self.std = np.sqrt(np.diag(model.covariance))
            self.mean = model.mean
            self.buffers = [np.empty(shape) for _ in range(model.dim)]

    def __call__(self, rng):
        if not self.fast:
            draw = self.model.sample(self.shape, rng)
            return [np.ascontiguousarray(draw[..., j]) for j in range(self.model.dim)]
        for j, buf in enumerate(self.buffers):
            rng.standard_normal(out=buf)
            if self.std[j] != 1.0:
                buf *= self.std[j]
            if self.mean[j] != 0.0:
                buf += self.mean[j]
        return self.buffers


class _Membership:
    """In-place box membership tests on coordinate arrays."""

    def __init__(self, shape):
        self.a = np.empty(shape, dtype=bool)
        self.b = np.empty(shape, dtype=bool)

    def in_box(self, box, coords, out):
        out.fill(True)
        for j, c in enumerate(coords):
            np.greater_equal(c, box.lower[j], out=self.a)
            np.less_equal(c, box.upper[j], out=self.b)
            out &= self.a
            out &= self.b
        return out


def _simulate_chunk(groups, width, constants, size, horizon, rng, initial, first_run, record_index, record_runs,
                    recorded):
    first = {name: np.full(size, horizon + 1, dtype=np.int64) for name in FIRST_TIMES}

    def happened(name, now, k):
        np.minimum(first[name], np.where(now, k, horizon + 1), out=first[name])

    states, estimates, work = {}, {}, {}
    for g in groups:
        shape = (size, g.size)
        states[id(g)], estimates[id(g)] = _initial(g.sub.initial_pairs, shape, rng, initial, first_run)
        _apply_start(g, states[id(g)], estimates[id(g)])
        work[id(g)] = {"scratch": np.empty(shape), "member": _Membership(shape),
                       "hit": np.empty(shape, dtype=bool), "tmp": np.empty(shape, dtype=bool),
                       "s1": _NoiseDraw(g.sub.process_noise_model, shape),
                       "s2": _NoiseDraw(g.sub.measurement_noise_model, shape),
                       "reached": np.full(shape, g.sub.target_set is None)}  # no target: nothing to reach
    rec = None
    signal = np.zeros((size, width))
    signal_hat = np.zeros((size, width))
    for value, column in constants.items():  # unfed internal inputs: w = wh = w0
        signal[:, column] = signal_hat[:, column] = value
    for k in range(horizon + 1):
        all_unsafe_now = np.ones(size, dtype=bool)
        all_reached_now = np.ones(size, dtype=bool)
        for g in groups:
            w = work[id(g)]
            member, hit, tmp = w["member"], w["hit"], w["tmp"]
            if g.sub.target_set is not None:
                for box in g.sub.target_set.boxes:
                    w["reached"] |= member.in_box(box, states[id(g)], tmp)
            all_reached_now &= w["reached"].all(axis=1)
            hit.fill(False)
            for box in g.sub.unsafe_set.boxes:
                hit |= member.in_box(box, states[id(g)], tmp)
            happened("unsafe", hit.any(axis=1), k)
            all_unsafe_now &= hit.all(axis=1)
            happened("state_exit", ~member.in_box(g.sub.state_set, states[id(g)], hit).all(axis=1), k)
            happened("estimate_exit", ~member.in_box(g.sub.state_set, estimates[id(g)], hit).all(axis=1), k)
        happened("all_unsafe", all_unsafe_now, k)
        happened("reached", all_reached_now, k)
        if rec is not None or (record_index is not None and record_runs > 0):
            rec = _record(rec, groups, states, estimates, None, record_index, record_runs)
        if k == horizon:
            break
        for g in groups:
            _write_outputs(g, states[id(g)], signal, work[id(g)]["scratch"])
            _write_outputs(g, estimates[id(g)], signal_hat, work[id(g)]["scratch"])
        inputs = {}
        for g in groups:
            sub, scratch = g.sub, work[id(g)]["scratch"]
            shape = (size, g.size)
            x, xh = states[id(g)], estimates[id(g)]
            w_in = [signal[:, g.gather[:, j]] for j in range(len(sub.internal_inputs))]
            wh_in = [signal_hat[:, g.gather[:, j]] for j in range(len(sub.internal_inputs))]
            law_vars = xh + [None] * len(sub.inputs) + wh_in + [None] * len(g.est.measurements)
            u = g.table.lookup(k, xh) if g.table is not None else \
                [law(law_vars, np.empty(shape), scratch) for law in g.law]
            inside = work[id(g)]["member"].in_box(sub.input_set, u, work[id(g)]["tmp"])
            happened("input", ~inside.all(axis=1), k)
            s1 = work[id(g)]["s1"](rng)
            s2 = work[id(g)]["s2"](rng)
            sub_vars = x + u + w_in + s1 + s2
            y2 = [h(sub_vars, np.empty(shape), scratch) for h in g.h2]
            est_vars = xh + u + wh_in + y2
            states[id(g)] = [f(sub_vars, np.empty(shape), scratch) for f in g.f]
            estimates[id(g)] = states[id(g)] if g.est.exact else [f(est_vars, np.empty(shape), scratch)
                                                                   for f in g.fh]
            inputs[id(g)] = u
        if rec is not None:
            _record_inputs(rec, groups, inputs, record_index, record_runs)
    if rec is not None:
        for key in ("x", "xh", "u"):
            recorded[key].append(np.stack(rec[key], axis=1))
    return {event.value: event.occurred(first, horizon) for event in Event}


def _write_outputs(g, coords, signal, scratch):
    arrays = coords + [None] * (len(g.sub.space) - g.sub.n_states)
    for o, h in enumerate(g.h1):
        signal[:, g.output_columns[o]] = h(arrays, np.empty_like(scratch), scratch)


def _locate(groups, record_index):
    for g in groups:
        hits = np.nonzero(g.members == record_index)[0]
        if hits.size:
            return g, int(hits[0])
    raise ModelError("recorded instance not found")


def _record(rec, groups, states, estimates, _, record_index, record_runs):
    g, col = _locate(groups, record_index)
    rec = rec or {"x": [], "xh": [], "u": []}
    rec["x"].append(np.stack([c[:record_runs, col] for c in states[id(g)]], axis=-1))
    rec["xh"].append(np.stack([c[:record_runs, col] for c in estimates[id(g)]], axis=-1))
    return rec


def _record_inputs(rec, groups, inputs, record_index, record_runs):
    g, col = _locate(groups, record_index)
    u = [c[:record_runs, col] for c in inputs[id(g)]]
    rec["u"].append(np.stack(u, axis=-1) if u else np.zeros((min(record_runs, len(rec["x"][0])), 0)))
