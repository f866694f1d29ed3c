"""The domain model: a loaded network model, its options, and accessors for its built subsystems.

:mod:`netbarrier.interfaces` parses a model file into these objects; everything downstream (the
pipeline, the runner, the certificate file) reads a model only through them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ModelError
from ..options import CertificationOptions
from .systems import linearize, nonpolynomial_map
from .network import Edge, Instance, Network, check_internal_input_ranges
from ..math.sets import Box


@dataclass(frozen=True)
class SimulationOptions:
    """``[simulation]``: runs (1000), seed (0), initial ("random"), memory_budget_mb (512)."""

    runs: int = 1000
    seed: int = 0
    initial: str = "random"
    memory_budget_mb: float = 512.0


@dataclass(frozen=True, eq=False)
class Model:
    """A loaded model: named types, instances, edges and options.

    Attributes
    ----------
    name : str
        The model's name (``[model] name``).
    path : str
        The file it was read from (``"<string>"`` for :func:`loads_model`), used in messages.
    instances : tuple of (str, str, tuple)
        ``(instance name, type name, parameter overrides)`` per subsystem of the network.
    edges : tuple of Edge
        The interconnection: which instance's output feeds which internal input.
    certificate : CertificationOptions
        The ``[certificate]`` table (its ``horizon`` is the model's T).
    simulation : SimulationOptions
        The ``[simulation]`` table.
    """

    name: str
    path: str
    instances: tuple[tuple[str, str, tuple], ...]  # (name, type, parameter overrides)
    edges: tuple[Edge, ...]
    certificate: CertificationOptions
    simulation: SimulationOptions
    _built: dict
    # the networks already built, by controller name: every phase of a run asks for the same ones, and at
    # N = 10^6 each costs seconds (a copy made by replace() starts empty)
    _networks: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def horizon(self) -> int:
        """T, the number of steps every bound is over (``[model] horizon``, kept in the options)."""
        return self.certificate.horizon

    @property
    def reach(self) -> str | None:
        """The reach-avoid form of the specification (SPEC 2.7): None (safety: no type has a target),
        ``"single"`` (one instance: reaching its target ends the run) or ``"network"`` (every instance must
        reach its target by T and stay in its safe set throughout)."""
        if not any(sub.target_set is not None for sub, _, _ in self._built.values()):
            return None
        return "single" if len(self.instances) == 1 else "network"

    def subsystem(self, type_name: str, parameters: tuple = ()) -> tuple:
        """``(Subsystem, Estimator)`` of the distinct subsystem ``(type_name, parameters)``."""
        sub, est, _ = self._built[(type_name, parameters)]
        return sub, est

    def controller_of(self, type_name: str, parameters: tuple, name: str):
        """The controller ``name`` of the distinct subsystem ``(type_name, parameters)``."""
        ctrls = self._built[(type_name, parameters)][2]
        if name not in ctrls:
            raise ModelError(f"{self.path}: type {type_name!r} has no controller {name!r} "
                             f"(it has {sorted(ctrls) or 'none'})")
        return ctrls[name]

    def distinct_keys(self) -> tuple:
        """``(type, parameters)`` of every distinct subsystem."""
        return tuple(self._built)

    def kappa_values(self) -> tuple[float, ...]:
        """The kappa~ values the model allows: its grid, or its single value."""
        return self.certificate.kappa_values

    def controllers(self) -> tuple[str, ...]:
        """The names of all controllers the model's types define, sorted."""
        names = set()
        for _, _, ctrls in self._built.values():
            names |= set(ctrls)
        return tuple(sorted(names))

    def network(self, controller: str | None = None) -> Network:
        """The network with the named controller on every instance (None: no controllers).

        Built once per controller name and then shared (a :class:`Network` is immutable)."""
        if controller not in self._networks:
            self._networks[controller] = self._build_network(controller)
        return self._networks[controller]

    def _build_network(self, controller: str | None) -> Network:
        instances = []
        for name, type_name, params in self.instances:
            sub, est, ctrls = self._built[(type_name, params)]
            if controller is not None and controller not in ctrls:
                raise ModelError(f"{self.path}: type {type_name!r} has no controller {controller!r} "
                                 f"(it has {sorted(ctrls) or 'none'})")
            instances.append(Instance(name, sub, est, ctrls.get(controller) if controller else None))
        return Network(tuple(instances), self.edges)

    def with_controllers(self, name: str, controllers: dict) -> "Model":
        """A copy with the controller ``name`` added to every ``(type, parameters)`` in ``controllers``."""
        built = {key: (sub, est, {**ctrls, name: controllers[key]}) if key in controllers else (sub, est, ctrls)
                 for key, (sub, est, ctrls) in self._built.items()}
        return replace(self, _built=built)

    def with_estimators(self, estimators: dict) -> "Model":
        """A copy in which every ``(type, parameters)`` in ``estimators`` takes that estimator in place of
        its own (the same estimator space: the controllers stay valid); a key the model does not have, or
        an estimator over another space, raises ModelError."""
        built = dict(self._built)
        for key, est in estimators.items():
            if key not in built:
                raise ModelError(f"{self.path}: no distinct subsystem {key!r} to take a new estimator")
            sub, old, ctrls = built[key]
            if est.space != old.space or len(est.dynamics) != len(old.dynamics):
                raise ModelError(f"{self.path}: type {key[0]!r}: the new estimator is over {list(est.space)}, "
                                 f"not over the model's estimator space {list(old.space)}")
            built[key] = (sub, est, ctrls)
        return replace(self, _built=built)

    def with_parameters(self, parameters: dict) -> "Model":
        """A copy in which each instance named in ``parameters`` takes the distinct subsystem
        ``parameters[name]`` (a ``(type, parameters)`` of :meth:`distinct_keys` of the same type); the
        others keep theirs, and distinct subsystems no instance uses any more are dropped.  (A search
        on a few representative subsystems of a heterogeneous network uses it; the network's
        structure, its edges and unfed inputs, stays as it is.)"""
        instances = []
        for name, type_name, params in self.instances:
            key = parameters.get(name, (type_name, params))
            if key not in self._built or key[0] != type_name:
                raise ModelError(f"instance {name!r} of type {type_name!r} cannot take the subsystem {key!r}")
            instances.append((name, type_name, key[1]))
        used = {(t, p) for _, t, p in instances}
        return replace(self, instances=tuple(instances), _built={k: v for k, v in self._built.items() if k in used})

    def distinct_subsystems(self) -> list[tuple[str, tuple, int]]:
        """``(type, parameters, instance count)`` of every distinct subsystem."""
        counts: dict = {}
        for _, type_name, params in self.instances:
            counts[(type_name, params)] = counts.get((type_name, params), 0) + 1
        return [(t, p, c) for (t, p), c in counts.items()]

    def range_problems(self) -> list[str]:
        """The internal-input range problems of the network without controllers (:func:`~netbarrier.models.network.check_internal_input_ranges`): one message per edge whose ``W`` does not cover the neighbour's output."""
        return check_internal_input_ranges(self.network())

    def summary(self, limit: int | None = 5) -> str:
        """A readable description of what decides the result: counts per type, then for up to ``limit``
        distinct subsystems (None: all) the dimensions, the sets (``X``, ``X_a``, ``X̂_a``, ``E0``,
        ``U``, ``X_b``, ``W`` and how it is fed), the noise, the estimator, and the certificate options."""
        lines = [f"model {self.name!r} ({self.path}): horizon {self.horizon}, {len(self.instances)} instances, "
                 f"{len(self.edges)} edges"]
        counts: dict = {}
        for _, t, p in self.instances:
            counts[(t, p)] = counts.get((t, p), 0) + 1
        by_type: dict = {}
        for (t, _), n in counts.items():
            by_type.setdefault(t, [0, 0])
            by_type[t][0] += n
            by_type[t][1] += 1
        for t, (n, distinct) in by_type.items():
            if distinct > 1:  # one parameter set: the type's own line below says the same
                lines.append(f"  type {t}: {n} instances, {distinct} distinct parameter sets")
        shown = list(self._built.items())
        if limit is not None and len(shown) > limit:
            lines.append(f"  the first {limit} of {len(shown)} distinct subsystems (--verbose lists all):")
            shown = shown[:limit]
        fed = self._fed_inputs(counts)
        for (type_name, params), (sub, est, ctrls) in shown:
            count = counts[(type_name, params)]
            tag = f" with {dict(params)}" if params else ""
            lines.append(f"  type {type_name}{tag}: {count} instances, states {list(sub.states)}, inputs "
                         f"{list(sub.inputs)}, internal inputs {list(sub.internal_inputs)}, measurements "
                         f"{len(sub.measurement)}, controllers {sorted(ctrls) or 'none'}")
            lines.append(f"    X = {_box_text(sub.state_set)}, X_a = {_box_text(sub.initial_set)}, U = "
                         f"{_box_text(sub.input_set)}, X_b = " + " u ".join(_box_text(b) for b in sub.unsafe_set.boxes))
            if sub.target_set is not None:
                lines.append("    reach-avoid target G = " + " u ".join(_box_text(b) for b in sub.target_set.boxes)
                             + f" ({self.reach}: SPEC 2.7; only the grid kind bounds it)")
            estimate = sub.initial_estimate_set
            error = sub.initial_error_set
            lines.append(f"    initial estimate X^_a = {_box_text(estimate) if estimate is not None else 'X_a'}, "
                         f"E0 = {_box_text(error) if error is not None else 'unbounded'}")
            if sub.internal_inputs:
                feeds = fed.get((type_name, params), (0, 0))
                lines.append(f"    W = {_box_text(sub.internal_input_set)}: {feeds[0]} of {feeds[1]} internal inputs "
                             f"fed by edges, the others take w0 = {list(sub.unfed_inputs or (0.0,) * len(sub.internal_inputs))}")
            lines.append(f"    noise: process {_noise_text(sub.process_noise_model)}; measurement "
                         f"{_noise_text(sub.measurement_noise_model)}")
            lines.append(f"    estimator: {_estimator_text(sub, est)}")
            where = _nonpolynomial(sub, est, ctrls)
            if where:  # SPEC 2.5.3
                lines.append(f"    {NONPOLYNOMIAL_LINE.format(where)}")
        c = self.certificate
        lines.append(f"  certificate: approaches {[a.value for a in c.approaches]}, kinds {[k.value for k in c.kinds]}, "
                     f"degree {c.degree}, domain {c.domain.value}, horizon {c.horizon}, epsilon {c.epsilon:g}, kappa "
                     f"{list(c.kappa_values) if isinstance(c.kappa, tuple) else c.kappa}, solver {c.solver}")
        return "\n".join(lines)

    def nonpolynomial_maps(self) -> list[str]:
        """One ``type.field[k] = text`` per distinct subsystem with a non-polynomial map (SPEC 2.5.3: the SOS
        kinds and the tubes do not apply to it)."""
        return [w for w in (_nonpolynomial(sub, est, ctrls) for sub, est, ctrls in self._built.values()) if w]

    def _fed_inputs(self, counts: dict) -> dict:
        """``{(type, parameters): (internal inputs fed by an edge, internal inputs)}``; ``counts`` is the
        number of instances of each ``(type, parameters)``."""
        from collections import Counter

        pairs = {(e.target, e.input) for e in self.edges}  # each fed input once
        if len(counts) == 1:  # one distinct subsystem (the common large network): no lookup per edge
            fed = Counter({next(iter(counts)): len(pairs)})
        else:
            key_of = {name: (t, p) for name, t, p in self.instances}
            fed = Counter(key_of[target] for target, _ in pairs)
        return {key: (fed[key], n * len(self._built[key][0].internal_inputs)) for key, n in counts.items()}

    def warnings(self) -> list[str]:
        """One line per problem of the model that a search cannot fix: an unsafe box outside ``X``
        (never reached in strict mode, not checked in assumed mode) and estimator error dynamics of
        spectral radius ``>= 1`` (linearised at the centre of ``X``: the estimate need not converge).
        (An initial set that meets the unsafe set is refused when the file is read.)"""
        out = []
        for (type_name, params), (sub, est, _) in self._built.items():
            tag = f"type {type_name}" + (f" {dict(params)}" if params else "")
            X = sub.state_set
            for k, b in enumerate(sub.unsafe_set.boxes):
                if np.any(b.lower > X.upper) or np.any(b.upper < X.lower):
                    out.append(f"{tag}: unsafe box {k} {_box_text(b)} lies outside X = {_box_text(X)}")
            radius = _error_spectral_radius(sub, est)
            if radius is not None and radius >= 1:
                out.append(f"{tag}: the estimator's error dynamics A - K C have spectral radius {radius:.4g} >= 1 "
                           f"(linearised at the centre of X): the estimation error need not shrink")
        return out


def _noise_text(noise) -> str:
    kind = type(noise).__name__.replace("Noise", "")
    if hasattr(noise, "covariance"):
        cov = np.atleast_2d(noise.covariance)
        diagonal = np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
        shown = f"diag {[float(v) for v in np.diag(cov)]}" if diagonal else f"{cov.tolist()}"
        return f"{kind}, mean {[float(v) for v in noise.mean]}, covariance {shown}"
    if hasattr(noise, "lower"):
        return f"{kind} on {[float(v) for v in noise.lower]} .. {[float(v) for v in noise.upper]}"
    return kind if getattr(noise, "dim", 1) else "none"


def _estimator_text(sub, est) -> str:
    if est.exact:
        return "exact (fully observed: x^ = x)"
    if est.gain is None:
        return "polynomial estimator (no gain)"
    radius = _error_spectral_radius(sub, est)
    return (f"Luenberger, gain K = {np.round(np.asarray(est.gain, dtype=float), 6).tolist()}, error dynamics "
            f"A - K C spectral radius {radius:.4g} (linearised at the centre of X)")


def _error_spectral_radius(sub, est) -> float | None:
    """The spectral radius of ``A - K C`` at the centre of ``X`` (None without a Luenberger gain)."""
    if est.exact or est.gain is None or not sub.measurement:
        return None
    A, _, _, C, _ = linearize(sub, state=(sub.state_set.lower + sub.state_set.upper) / 2)
    return float(np.max(np.abs(np.linalg.eigvals(A - np.asarray(est.gain, dtype=float) @ C))))


def _box_text(box: Box) -> str:
    return " x ".join(f"[{lo:g}, {hi:g}]" for lo, hi in zip(box.lower, box.upper))


NONPOLYNOMIAL_LINE = "not polynomial ({}): the SOS kinds (barrier, time-varying) and the tubes do not apply; the grid does"
"""What ``check``, the run and the report say of a type with a non-polynomial map."""


def _nonpolynomial(sub, est, ctrls) -> str | None:
    return next((w for w in (nonpolynomial_map(sub, est, c) for c in ctrls.values()) if w), None) or \
        nonpolynomial_map(sub, est)
