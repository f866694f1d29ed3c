"""The domain model: a loaded network model, its options, and accessors for its built subsystems.

:mod:`netbarrier.interfaces` parses a model file into these objects; everything downstream (the
pipeline, the runner, the certificate file) reads a model only through them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..errors import ModelError
from ..options import CertificationOptions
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
        """A readable description: counts per type, then up to ``limit`` distinct subsystems (None: all)."""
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
            lines.append(f"  type {t}: {n} instances, {distinct} distinct parameter sets")
        shown = list(self._built.items())
        if limit is not None and len(shown) > limit:
            lines.append(f"  the first {limit} of {len(shown)} distinct subsystems (--verbose lists all):")
            shown = shown[:limit]
        for (type_name, params), (sub, est, ctrls) in shown:
            count = counts[(type_name, params)]
            tag = f" with {dict(params)}" if params else ""
            lines.append(f"  type {type_name}{tag}: {count} instances, states {list(sub.states)}, inputs "
                         f"{list(sub.inputs)}, internal inputs {list(sub.internal_inputs)}, measurements "
                         f"{len(sub.measurement)}, controllers {sorted(ctrls) or 'none'}")
            lines.append(f"    X = {_box_text(sub.state_set)}, X_a = {_box_text(sub.initial_set)}, U = "
                         f"{_box_text(sub.input_set)}, X_b = " + " u ".join(_box_text(b) for b in sub.unsafe_set.boxes))
        return "\n".join(lines)


def _box_text(box: Box) -> str:
    return " x ".join(f"[{lo:g}, {hi:g}]" for lo, hi in zip(box.lower, box.upper))
