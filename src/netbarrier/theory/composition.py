"""Composition of local certificates (SPEC section 4).  Pure math; no solver.

==================  =========================================================================
semantics           guarantee
==================  =========================================================================
``sound-union``     ``P(tau <= T) <= sum_i delta_i (+ sum_i theta_i)`` with
                    ``delta_i = (gamma_i + T psi_i_eff) / lambda_i`` (c-martingale) and
                    ``psi_i_eff = psi~_i + rho~_i max_{W x W} |[w; wh]|^2 / (2p)``: every local
                    certificate holds robustly for internal inputs in ``W_i`` (default)
``paper-max``       Thms 5.2/5.3: ``B = max_i B_i / s_i`` if every cycle gain product of the
                    gain graph is < 1 (Karp); **not sound for noisy subsystems** and its event
                    is the product set (all subsystems unsafe at once), see SPEC 4.1
==================  =========================================================================

Gains are linear: ``kappa_ii = kappa-bar_i`` and ``kappa_ij = rho_i / alpha_j`` for an edge
``j -> i``.  The small-gain test is ``max cycle geometric mean < 1`` (Karp's algorithm on the
log gains, per strongly connected component); scalings ``s_i`` come from longest-path
potentials with every ``kappa_ij s_j / s_i < 1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from ..enums import CompositionSemantics, GuaranteeStatus
from .bounds import Bound, c_martingale, theorem_3_3, theorem_3_6
from ..errors import ModelError
from ..math.intervals import enclose_rational, round_up
from .events import Event

PAPER_MAX_WARNINGS = (
    "paper-max is NOT a sound guarantee for noisy subsystems: its proof (eq. A.2) uses "
    "E[max_i Y_i] <= max_i E[Y_i], which is false for non-degenerate random Y_i (SPEC 4.1).",
    "paper-max bounds the product event 'all subsystems are unsafe at the same time', not "
    "'some subsystem becomes unsafe' (SPEC 4.1).",
)


@dataclass(frozen=True)
class LocalConstants:
    """Constants of one verified local certificate in sum form.

    ``E[B+] <= decay_sum B + gain_sum |[w; wh]|^2/(2p) + offset_sum`` on the domain, ``B >= alpha |h1|^2``,
    ``B <= initial_level`` on the initial set, ``B >= unsafe_level`` on the unsafe set (and exits
    in strict mode).  ``input_energy`` is ``max_{W x W} |[w; wh]|^2 / (2p)``.
    """

    initial_level: float
    unsafe_level: float
    decay_sum: float
    gain_sum: float
    offset_sum: float
    alpha: float
    input_energy: float = 0.0

    @property
    def effective_offset(self) -> float:
        """ψ_eff = ψ̃ + ρ̃ ``input_energy``: the offset the sound composition uses (internal inputs anywhere in ``W``)."""
        return self.offset_sum + self.gain_sum * self.input_energy

    def delta(self, horizon: int, event: str) -> Bound:
        """The certificate's c-martingale bound δ_i = (γ + T ψ_eff) / λ over ``horizon`` T steps, about ``event`` (in words)."""
        return c_martingale(self.initial_level, self.unsafe_level, self.effective_offset, horizon, event)


@dataclass(frozen=True)
class Guarantee:
    """A composed bound on the probability of ``event`` within the horizon.

    ``delta`` is the barrier part and ``theta`` the estimation-error part (approach B); the
    bound on the event is ``delta + theta`` and ``safety = 1 - delta - theta``.  For
    ``sound-union`` with status ``verified`` that is a certified lower bound on the safety
    probability; ``paper-max`` numbers are the paper's formula only (SPEC 4.1) and are never
    serialised under a key called a lower bound.  ``event_id`` is the
    :class:`netbarrier.theory.events.Event` value the Monte Carlo compares against.

    Attributes
    ----------
    semantics : CompositionSemantics
        Which composition produced the number (``"sound-union"`` or ``"paper-max"``).
    event : str
        The event bounded, in words.
    status : GuaranteeStatus
        ``verified``, ``no-useful-bound``, ``unverified``, ``refused``, ``contradicted``,
        ``small-gain-violated`` or ``computed-unsound`` (paper-max).
    delta, theta : float or None
        The barrier part δ and the estimation-error part θ of the bound.
    safety_probability_lower_bound : float or None
        ``1 - delta - theta`` (a certified lower bound only for a verified sound-union).
    theorem : str
        The theorem(s) the number comes from.
    constants : dict
        The composed constants (γ, λ, per-certificate δ_i, cycle gains, ...).
    warnings : tuple of str
        Caveats printed with the number (paper-max's unsoundness, for one).
    event_id : str or None
        The :class:`~netbarrier.theory.events.Event` value of ``event``.
    """

    semantics: CompositionSemantics
    event: str
    status: GuaranteeStatus
    delta: float | None
    theta: float | None
    safety_probability_lower_bound: float | None
    theorem: str
    constants: dict = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    event_id: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "semantics", CompositionSemantics.parse(self.semantics, "semantics"))
        object.__setattr__(self, "status", GuaranteeStatus.parse(self.status, "status"))

    @property
    def failure_bound(self) -> float | None:
        """``delta + theta`` (clipped to 1), the number compared with the event's frequency."""
        if self.delta is None:
            return None
        if not self.theta:
            return min(1.0, self.delta)
        return min(1.0, enclose_rational(Fraction(self.delta) + Fraction(self.theta))[1])

    def to_dict(self) -> dict:
        """JSON-ready dictionary; the bound is keyed by what it is.

        A verified ``sound-union`` gives ``failure_probability_upper_bound`` and
        ``safety_probability_lower_bound`` (``None`` unless verified); ``paper-max`` gives
        ``paper_formula_failure`` and ``paper_formula_safety``, never a key called a lower bound.
        """
        out = {"semantics": self.semantics.value, "event": self.event, "event_id": self.event_id, "status": self.status.value,
               "delta": self.delta, "theta": self.theta, "theorem": self.theorem,
               "constants": dict(self.constants), "warnings": list(self.warnings)}
        if self.semantics == CompositionSemantics.SOUND_UNION:
            certified = self.status == GuaranteeStatus.VERIFIED
            out["failure_probability_upper_bound"] = self.failure_bound if certified else None
            out["safety_probability_lower_bound"] = self.safety_probability_lower_bound if certified else None
        else:  # not a guarantee: the paper's formula, labelled as such
            out["paper_formula_failure"] = self.failure_bound
            out["paper_formula_safety"] = self.safety_probability_lower_bound
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "Guarantee":
        """The guarantee :meth:`to_dict` wrote, with ``semantics`` and ``status`` as enum members.

        ``data`` is the dictionary (keys other than :meth:`to_dict`'s are ignored, so a run's
        guarantee entry with its approach and witness reads as well).  The bound is read back from
        the key that holds it: ``safety_probability_lower_bound`` for ``sound-union`` (None unless
        verified, as written) and ``paper_formula_safety`` for ``paper-max``; ``delta`` and ``theta``
        give the failure bound again.
        """
        semantics = CompositionSemantics.parse(data["semantics"], "semantics")
        safety = (data["safety_probability_lower_bound"] if semantics is CompositionSemantics.SOUND_UNION
                  else data["paper_formula_safety"])
        return cls(semantics, data["event"], GuaranteeStatus.parse(data["status"], "status"), data["delta"],
                   data["theta"], safety, data["theorem"], dict(data["constants"]), tuple(data["warnings"]),
                   data.get("event_id"))


# ------------------------------------------------------------------- sound union
PER_CERTIFICATE_LISTED = 1000  # the report lists this many certificates, largest delta_i first


def compose_sound_union(locals_with_counts, horizon: int, thetas_with_counts=None,
                        event: str = "some subsystem enters its unsafe set or leaves its domain within T") -> Guarantee:
    """``sum_i count_i delta_i (+ sum_i count_i theta_i)``, clipped to ``[0, 1]``.

    ``delta_i = (gamma_i + T psi_eff,i) / lambda_i`` (c-martingale), vectorised over certificates;
    the constants list the ``PER_CERTIFICATE_LISTED`` largest ``delta_i`` (``index`` into the input).

    Parameters
    ----------
    locals_with_counts : sequence of (LocalConstants, int)
        One entry per distinct local certificate and how many instances share it.
    horizon : int
        T, the number of steps.
    thetas_with_counts : sequence of (float, int), optional
        Per-distinct-subsystem estimation-error bounds (approach B).
    event : str, optional
        The event bounded, in words (default: some subsystem enters its unsafe set or leaves
        its domain within T).
    """
    consts = [c for c, _ in locals_with_counts]
    counts = np.array([n for _, n in locals_with_counts], dtype=float)
    gamma = np.array([c.initial_level for c in consts], dtype=float)
    lam = np.array([c.unsafe_level for c in consts], dtype=float)
    psi = np.array([c.effective_offset for c in consts], dtype=float)
    bad = ~(np.isfinite(gamma) & np.isfinite(psi) & np.isfinite(lam) & (gamma >= 0) & (psi >= 0) & (lam > 0))
    if bad.any():
        k = int(np.argmax(bad))
        raise ModelError(f"local certificate {k}: gamma, psi must be finite and >= 0 and lambda > 0, got "
                         f"{gamma[k]!r}, {psi[k]!r}, {lam[k]!r}")
    raw = (gamma + psi * horizon) / lam  # the c-martingale bound of each certificate (listed, rounded)
    # the sum exactly, in rationals over the distinct (gamma, psi, lambda), then rounded up: the bound
    # handed out is never below the exact one (SPEC 5: never round a certificate down)
    exact_delta = _union_upper(gamma, psi, lam, counts, horizon)
    order = np.argsort(-raw, kind="stable")[:PER_CERTIFICATE_LISTED]
    parts = [{"index": int(k), "delta_i": min(1.0, enclose_rational(_local_bound(gamma[k], psi[k], lam[k], horizon))[1]),
              "count": int(counts[k]), "gamma": float(gamma[k]), "lambda": float(lam[k]),
              "psi_effective": float(psi[k])} for k in order]
    exact_theta = sum((int(count) * Fraction(theta) for theta, count in thetas_with_counts or ()), Fraction(0))
    exact_total = exact_delta + exact_theta
    delta = min(1.0, enclose_rational(exact_delta)[1])
    theta = None if thetas_with_counts is None else min(1.0, enclose_rational(exact_theta)[1])
    lower = max(0.0, enclose_rational(1 - exact_total)[0])
    status = GuaranteeStatus.VERIFIED if exact_total < 1 else GuaranteeStatus.NO_USEFUL_BOUND
    theorem = "union bound over local c-martingale bounds" + (" + Theorem 3.6 (theta)" if theta is not None else "")
    return Guarantee(CompositionSemantics.SOUND_UNION, event, status, delta, theta, lower, theorem,
                     {"horizon": horizon, "certificates": len(consts), "per_certificate": parts})


EXACT_UNION_ROWS = 20_000  # distinct (gamma, psi, lambda) summed in exact rationals; beyond, directed floats


def _union_upper(gamma, psi, lam, counts, horizon: int) -> Fraction:
    """An upper bound, as a rational, of ``sum_i counts_i (gamma_i + T psi_i) / lambda_i``: the exact sum
    over the distinct ``(gamma, psi, lambda)`` when there are at most :data:`EXACT_UNION_ROWS`, else
    the float sum rounded up after every operation (each term rounded up, :func:`math.fsum` of
    them, one step up: never below the exact sum, a few ulps above it)."""
    rows, inverse = np.unique(np.stack([gamma, psi, lam], axis=1), axis=0, return_inverse=True)
    weights = np.bincount(inverse.ravel(), weights=counts, minlength=len(rows))
    if len(rows) <= EXACT_UNION_ROWS:
        return sum((int(w) * _local_bound(g, s, lm, horizon) for (g, s, lm), w in
                    zip(rows.tolist(), weights.tolist())), Fraction(0))
    g, s, lm = rows.T
    terms = round_up(weights * round_up(round_up(g + round_up(s * horizon)) / lm))
    return Fraction(float(round_up(math.fsum(terms.tolist()))))


def _local_bound(gamma: float, psi: float, lam: float, horizon: int) -> Fraction:
    """``(gamma + T psi) / lambda`` exactly (the floats are rationals)."""
    return (Fraction(gamma) + Fraction(psi) * horizon) / Fraction(lam)


# ---------------------------------------------------------------- gain graphs
@dataclass(frozen=True, eq=False)
class GainGraph:
    """Directed graph on ``n`` nodes; edge ``k`` is ``src[k] -> dst[k]`` with linear gain ``gain[k] > 0``."""

    n: int
    src: np.ndarray
    dst: np.ndarray
    gain: np.ndarray

    def __post_init__(self):
        src, dst, gain = (np.asarray(a) for a in (self.src, self.dst, self.gain))
        if not (src.shape == dst.shape == gain.shape):
            raise ModelError("gain graph arrays must have the same length")
        if src.size and (src.min() < 0 or dst.min() < 0 or max(src.max(), dst.max()) >= self.n):
            raise ModelError("gain graph edge endpoints must be node indices")
        if np.any(gain < 0) or not np.all(np.isfinite(gain)):
            raise ModelError("gains must be finite and >= 0")
        object.__setattr__(self, "src", src.astype(np.int64))
        object.__setattr__(self, "dst", dst.astype(np.int64))
        object.__setattr__(self, "gain", gain.astype(float))


def _karp(n, src, dst, weight):
    """Max cycle mean of a strongly connected graph with ``n`` nodes (log weights) and one optimal cycle."""
    D = np.full((n + 1, n), -np.inf)
    parent = np.full((n + 1, n), -1, dtype=np.int64)
    D[0] = 0.0
    order = np.argsort(dst, kind="stable")
    s, d, w = src[order], dst[order], weight[order]
    for k in range(1, n + 1):
        cand = D[k - 1][s] + w
        best = np.full(n, -np.inf)
        np.maximum.at(best, d, cand)
        D[k] = best
        hit = cand == best[d]
        first = np.full(n, -1, dtype=np.int64)
        idx = np.nonzero(hit)[0][::-1]
        first[d[idx]] = s[idx]
        parent[k] = first
    finite = np.isfinite(D[n])
    ks = np.arange(n)[:, None]
    with np.errstate(invalid="ignore"):
        ratios = (D[n][None, :] - D[:n]) / (n - ks)
    ratios[~np.isfinite(D[:n])] = np.inf
    per_node = np.where(finite, ratios.min(axis=0), -np.inf)
    v = int(np.argmax(per_node))
    walk = [v]
    for k in range(n, 0, -1):
        walk.append(int(parent[k][walk[-1]]))
    walk = walk[::-1]  # nodes of an n-edge walk ending at v
    best_cycle, best_mean = None, -np.inf
    weights = {}
    for a, b, ww in zip(src.tolist(), dst.tolist(), weight.tolist()):
        weights[(a, b)] = max(weights.get((a, b), -np.inf), ww)
    seen = {}
    for pos, node in enumerate(walk):
        if node in seen:
            cyc = walk[seen[node]:pos + 1]
            mean = np.mean([weights[(cyc[t], cyc[t + 1])] for t in range(len(cyc) - 1)])
            if mean > best_mean:
                best_cycle, best_mean = cyc[:-1], mean
        seen[node] = pos
    return float(per_node[v]), best_cycle


def max_cycle_gain(graph: GainGraph) -> tuple[float, list[int] | None]:
    """Largest cycle geometric-mean gain and a cycle achieving it (``(0.0, None)`` when acyclic).

    ``graph`` is a :class:`GainGraph` (zero gains are ignored); Karp's algorithm runs per strongly
    connected component."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    positive = graph.gain > 0
    src, dst, logw = graph.src[positive], graph.dst[positive], np.log(graph.gain[positive])
    if src.size == 0:
        return 0.0, None
    adj = csr_matrix((np.ones(src.size), (src, dst)), shape=(graph.n, graph.n))
    _, labels = connected_components(adj, directed=True, connection="strong")
    best, cycle = -np.inf, None
    self_loops = src == dst
    if self_loops.any():
        k = int(np.argmax(np.where(self_loops, logw, -np.inf)))
        best, cycle = float(logw[k]), [int(src[k])]
    same = labels[src] == labels[dst]
    sizes = np.bincount(labels)
    for comp in np.unique(labels[src[same & (src != dst)]]):
        nodes = np.nonzero(labels == comp)[0]
        if sizes[comp] < 2:
            continue
        local = -np.ones(graph.n, dtype=np.int64)
        local[nodes] = np.arange(nodes.size)
        mask = same & (labels[src] == comp)
        value, cyc = _karp(nodes.size, local[src[mask]], local[dst[mask]], logw[mask])
        if value > best:
            best, cycle = value, [int(nodes[c]) for c in cyc]
    return (float(np.exp(best)) if np.isfinite(best) else 0.0), cycle


def scalings(graph: GainGraph, cycle_gain: float) -> np.ndarray:
    """``s_i > 0`` with ``gain_ij s_j / s_i <= sqrt(cycle_gain) < 1`` on every edge: ``exp(log_scalings)``.

    Long paths of gains above the target make the scalings span more than the float range;
    entries then underflow to 0, which :func:`compose_paper_max` reports as no useful bound.
    ``graph`` is the :class:`GainGraph` and ``cycle_gain`` its :func:`max_cycle_gain` (``< 1``).
    """
    return np.exp(log_scalings(graph, cycle_gain))


def log_scalings(graph: GainGraph, cycle_gain: float) -> np.ndarray:
    """``log s_i <= 0`` (max 0) with ``log gain_ij + log s_j - log s_i <= log sqrt(cycle_gain)``.

    With ``w_ij = log gain_ij - log target`` no cycle has positive weight, so longest paths
    ``phi`` exist and ``s = exp(phi)`` works.  They are computed in ``O(N + E)`` plus the
    Bellman-Ford passes inside strongly connected components: components are visited in
    topological order, each one's potentials fixed before its out-edges are relaxed.
    ``graph`` is the :class:`GainGraph`; ``cycle_gain >= 1`` raises ModelError (no scalings exist).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    if cycle_gain >= 1:
        raise ModelError(f"no scalings exist: the largest cycle gain is {cycle_gain:.6g} >= 1")
    target = np.sqrt(cycle_gain) if cycle_gain > 0 else 0.5
    positive = graph.gain > 0
    src, dst = graph.src[positive], graph.dst[positive]
    w = np.log(graph.gain[positive]) - np.log(target)
    n = graph.n
    adj = csr_matrix((np.ones(src.size), (src, dst)), shape=(n, n))
    n_comp, labels = connected_components(adj, directed=True, connection="strong")
    inner = labels[src] == labels[dst]
    by_node = np.argsort(src, kind="stable")  # out-edges between components, per source node
    by_node = by_node[~inner[by_node]]
    heads = np.searchsorted(src[by_node], np.arange(n + 1)).tolist()
    out_dst, out_w = dst[by_node].tolist(), w[by_node].tolist()
    members = np.argsort(labels, kind="stable")
    member_heads = np.searchsorted(labels[members], np.arange(n_comp + 1)).tolist()
    members = members.tolist()
    inner_edges = np.nonzero(inner & (src != dst))[0]  # self-loops have w < 0: never binding
    inner_edges = inner_edges[np.argsort(labels[src[inner_edges]], kind="stable")]
    inner_heads = np.searchsorted(labels[src[inner_edges]], np.arange(n_comp + 1))
    big = {int(c): inner_edges[inner_heads[c]:inner_heads[c + 1]]
           for c in np.nonzero(np.diff(inner_heads))[0]}
    potential = [0.0] * n
    for comp in _topological_order(n_comp, labels[src], labels[dst]):
        nodes = members[member_heads[comp]:member_heads[comp + 1]]
        if comp in big:  # Bellman-Ford inside a cycle-carrying component (at most its size passes)
            e = big[comp]
            local = np.array([potential[v] for v in nodes])
            index = {node: k for k, node in enumerate(nodes)}
            s_loc = np.array([index[v] for v in src[e].tolist()])
            d_loc = np.array([index[v] for v in dst[e].tolist()])
            for _ in range(len(nodes) + 1):
                cand = local[s_loc] + w[e]
                if np.all(cand <= local[d_loc] + 1e-15):
                    break
                np.maximum.at(local, d_loc, cand)
            for node, value in zip(nodes, local.tolist()):
                potential[node] = value
        for node in nodes:
            base = potential[node]
            for k in range(heads[node], heads[node + 1]):
                t, value = out_dst[k], base + out_w[k]
                if value > potential[t]:
                    potential[t] = value
    potential = np.array(potential)
    return potential - potential.max()


def _topological_order(n: int, src: np.ndarray, dst: np.ndarray) -> list[int]:
    """Kahn's algorithm on the condensation (edges between different components only)."""
    cross = src != dst
    s, d = src[cross], dst[cross]
    indegree = np.bincount(d, minlength=n).tolist()
    order_idx = np.argsort(s, kind="stable")
    heads = np.searchsorted(s[order_idx], np.arange(n + 1)).tolist()
    targets = d[order_idx].tolist()
    stack = [k for k in range(n) if indegree[k] == 0]
    out = []
    while stack:
        k = stack.pop()
        out.append(k)
        for t in targets[heads[k]:heads[k + 1]]:
            indegree[t] -= 1
            if indegree[t] == 0:
                stack.append(t)
    return out


def small_gain_graph(decays, gains, denominators, edges) -> GainGraph:
    """Gain graph of a max composition: self-loops ``decays[i]``, edge ``j -> i`` gain ``gains[i] / denominators[j]``.

    ``edges`` lists ``(j, i)`` pairs (``j`` feeds ``i``; a list of pairs or an ``(E, 2)`` integer array);
    ``denominators`` are α_j (barriers) or ``eps_phi_j`` (SSFs).
    """
    n = len(decays)
    gains, denominators = np.asarray(gains, float), np.asarray(denominators, float)
    pairs = np.asarray(edges, dtype=np.int64).reshape(-1, 2)  # a list of pairs or an (E, 2) array
    e_src, e_dst = pairs[:, 0], pairs[:, 1]
    edge_gain = gains[e_dst] / denominators[e_src] if e_src.size else np.zeros(0)
    return GainGraph(n, np.concatenate([np.arange(n), e_src]), np.concatenate([np.arange(n), e_dst]),
                     np.concatenate([np.asarray(decays, float), edge_gain]))


def compose_paper_max(initial_levels, unsafe_levels, decays, offsets, gains, alphas, edges, horizon: int) -> Guarantee:
    """Theorems 5.2/5.3 with linear gains, as published (see module doc and the warnings).

    Per instance ``i``: gamma-bar_i, lambda-bar_i, kappa-bar_i, psi-bar_i (max form), rho_i, alpha_i;
    ``edges`` lists ``(j, i)`` pairs (j feeds i).

    Parameters
    ----------
    initial_levels, unsafe_levels : array_like of float
        γ̄_i and λ̄_i of the max-form certificates, per instance.
    decays : array_like of float
        κ̄_i in ``(0, 1)``, the self-loop gains.
    offsets : array_like of float
        ψ̄_i, the max-form offsets.
    gains : array_like of float
        ρ_i, the internal-input gains.
    alphas : array_like of float
        α_i in ``B_i >= alpha_i |h1_i|^2`` (the edge gain ``j -> i`` is ``rho_i / alpha_j``).
    edges : sequence of (int, int)
        ``(j, i)`` pairs: instance ``j`` feeds instance ``i``.
    horizon : int
        T, the number of steps.
    """
    graph = small_gain_graph(decays, gains, alphas, edges)
    cycle_gain, cycle = max_cycle_gain(graph)
    event = Event.ALL_UNSAFE.description
    if cycle_gain >= 1:
        return Guarantee(CompositionSemantics.PAPER_MAX, event, GuaranteeStatus.SMALL_GAIN_VIOLATED, None, None, None, "Assumption 5.1",
                         {"max_cycle_gain": cycle_gain, "cycle": cycle}, PAPER_MAX_WARNINGS)
    s = scalings(graph, cycle_gain)
    if not np.all(s > 0):
        return Guarantee(CompositionSemantics.PAPER_MAX, event, GuaranteeStatus.NO_USEFUL_BOUND, 1.0, None, 0.0, "Theorems 5.2/5.3",
                         {"max_cycle_gain": cycle_gain, "reason": "the small-gain scalings span more than the "
                          "floating-point range (long paths of gains above 1): the composed gamma is infinite"},
                         PAPER_MAX_WARNINGS)
    gamma = float(np.max(np.asarray(initial_levels) / s))
    lam = float(np.max(np.asarray(unsafe_levels) / s))
    kappa = float(np.max(graph.gain * s[graph.src] / s[graph.dst]))
    psi = float(np.max(np.asarray(offsets) / s))
    bound = theorem_3_3(gamma, lam, kappa, psi, horizon, event)
    status = GuaranteeStatus.COMPUTED_UNSOUND if bound.useful else GuaranteeStatus.NO_USEFUL_BOUND
    return Guarantee(CompositionSemantics.PAPER_MAX, event, status, bound.value, None, bound.safety, "Theorems 5.2/5.3 + Theorem 3.3",
                     {"gamma": gamma, "lambda": lam, "kappa": kappa, "psi": psi, "max_cycle_gain": cycle_gain,
                      "branch": bound.branch, "scalings_identity": bool(np.allclose(s, 1.0))}, PAPER_MAX_WARNINGS)


def compose_paper_max_ssf(eps_phis, decays, gains, offsets, edges, level: float, initial_value: float,
                          horizon: int) -> Guarantee:
    """Proposition 5.5 with linear gains: ``phi = max_i phi_i / z_i`` and Theorem 3.6, as published.

    Per instance ``i`` (max form): ``eps_phi_i`` in ``phi_i >= eps_phi_i |e_i|^2``, ``mu-bar_i``,
    ``varrho_i``, ``c-bar_i``; ``edges`` lists ``(j, i)``.  Gains ``mu_ij = varrho_i / eps_phi_j``.
    ``level`` is ``epsilon^2``: the composed ``phi >= min_i(eps_phi_i / z_i) |e|_inf^2``.
    Inherits the soundness caveat of the max composition (SPEC 4.1).

    Parameters
    ----------
    eps_phis : array_like of float
        ``eps_phi_i`` in ``phi_i >= eps_phi_i |e_i|^2``, per instance.
    decays : array_like of float
        μ̄_i, the max-form decay rates.
    gains : array_like of float
        ``varrho_i``, the internal-input gains.
    offsets : array_like of float
        c̄_i, the max-form offsets.
    edges : sequence of (int, int)
        ``(j, i)`` pairs: instance ``j`` feeds instance ``i``.
    level : float
        ``epsilon^2``, the squared estimation-error radius.
    initial_value : float
        φ at the initial states and estimates (Theorem 3.6's ``phi0``).
    horizon : int
        T, the number of steps.
    """
    eps_phis = np.asarray(eps_phis, float)
    graph = small_gain_graph(decays, gains, eps_phis, edges)
    cycle_gain, cycle = max_cycle_gain(graph)
    event = "some estimation error reaches epsilon within T (max-composed SSF)"
    if cycle_gain >= 1:
        return Guarantee(CompositionSemantics.PAPER_MAX, event, GuaranteeStatus.SMALL_GAIN_VIOLATED, None, None, None, "Assumption 5.4",
                         {"max_cycle_gain": cycle_gain, "cycle": cycle}, PAPER_MAX_WARNINGS[:1])
    z = scalings(graph, cycle_gain)
    if not np.all(z > 0):
        return Guarantee(CompositionSemantics.PAPER_MAX, event, GuaranteeStatus.NO_USEFUL_BOUND, None, 1.0, None, "Proposition 5.5",
                         {"max_cycle_gain": cycle_gain, "reason": "the small-gain scalings span more than the "
                          "floating-point range"}, PAPER_MAX_WARNINGS[:1])
    mu = float(np.max(graph.gain * z[graph.src] / z[graph.dst]))
    c = float(np.max(np.asarray(offsets) / z))
    eps_phi = float(np.min(eps_phis / z))
    bound = theorem_3_6(initial_value, eps_phi * level, mu, c, horizon, event)
    return Guarantee(CompositionSemantics.PAPER_MAX, event, GuaranteeStatus.COMPUTED_UNSOUND, None, bound.value, None,
                     "Proposition 5.5 + Theorem 3.6", {"mu": mu, "c": c, "eps_phi": eps_phi,
                                                       "max_cycle_gain": cycle_gain, "branch": bound.branch},
                     PAPER_MAX_WARNINGS[:1])
