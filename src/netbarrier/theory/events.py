"""The events a guarantee bounds and the Monte Carlo counts: one table for the pipeline, the
simulator and the report.

An event is decided per run from the first times (``0..T``) at which something happens:

=================  ============================================================
first time         of
=================  ============================================================
``unsafe``         some subsystem's true state in its unsafe set ``X_b``
``all_unsafe``     every subsystem in its ``X_b`` at one time
``state_exit``     some true state outside its state set ``X``
``estimate_exit``  some estimate outside its state set ``X``
``input``          some input ``u(k)``, ``k < T``, outside ``U``
``reached``        every subsystem with a target ``G`` has been in it (at some time up to now)
=================  ============================================================

A *strict* event happens when any of its failures or exits happens within ``T``; an
*assumed* event ("before any exit") when one of its failures happens at a time at which no
exit has happened yet, not even at that time.  The latter is what an assumed-mode
certificate bounds (SPEC 4.2): its conditions hold only while every subsystem stays in its
domain, so it is not a conditional probability.

Reach-avoid (SPEC 2.7) adds two forms, in which leaving the state set always counts (the target lies
inside it): a *network* event, "some subsystem has not reached its target by T, or one of the
failures or exits happens within T" (every subsystem must stay safe for the whole horizon, which the
coupling argument needs), and a *single*-system event, "the target is not reached within T before
one of the failures or exits" (reaching it ends the run).
"""

from __future__ import annotations

import enum

import numpy as np
from ..enums import Approach, DomainMode

FIRST_TIMES = ("unsafe", "all_unsafe", "state_exit", "estimate_exit", "input", "reached")

_EXITS_A = ("state_exit", "estimate_exit")
_EXITS_B = ("estimate_exit",)

# event: (failures, exits that count as failures, exits that stop the run first, description)
_TABLE = {
    "some_unsafe": (("unsafe",), (), (), "some subsystem enters its unsafe set within T"),
    "all_unsafe": (("all_unsafe",), (), (), "all subsystems are in their unsafe sets at one time within T "
                                             "(the paper's product event)"),
    "domain_exit": ((), _EXITS_A, (), "some state or estimate leaves its state set within T"),
    "estimate_exit": ((), _EXITS_B, (), "some estimate leaves its state set within T"),
    "input_violation": (("input",), (), (), "some input leaves the input set U within T"),
    "unsafe_or_exit": (("unsafe",), _EXITS_A, (), "some subsystem enters its unsafe set, or some state or "
                                                  "estimate leaves its state set, within T"),
    "unsafe_or_estimate_exit": (("unsafe",), _EXITS_B, (), "some subsystem enters its unsafe set, or some "
                                                           "estimate leaves its state set, within T"),
    "unsafe_before_exit": (("unsafe",), (), _EXITS_A, "some subsystem enters its unsafe set within T before any "
                                                      "state or estimate leaves its state set"),
    "unsafe_before_estimate_exit": (("unsafe",), (), _EXITS_B, "some subsystem enters its unsafe set within T "
                                                               "before any estimate leaves its state set"),
    "unsafe_or_input_or_exit": (("unsafe", "input"), _EXITS_A, (), "some subsystem enters its unsafe set, some "
                                "input leaves U, or some state or estimate leaves its state set, within T"),
    "unsafe_or_input_or_estimate_exit": (("unsafe", "input"), _EXITS_B, (), "some subsystem enters its unsafe "
                                         "set, some input leaves U, or some estimate leaves its state set, within T"),
    "unsafe_or_input_before_exit": (("unsafe", "input"), (), _EXITS_A, "some subsystem enters its unsafe set or "
                                    "some input leaves U, within T, before any state or estimate leaves its set"),
    "unsafe_or_input_before_estimate_exit": (("unsafe", "input"), (), _EXITS_B, "some subsystem enters its unsafe "
                                             "set or some input leaves U, within T, before any estimate leaves "
                                             "its state set"),
    "miss_or_unsafe_or_exit": (("unsafe",), _EXITS_A, (), "some subsystem does not reach its target within T, or "
                               "some subsystem enters its unsafe set or some state or estimate leaves its state "
                               "set within T"),
    "miss_or_unsafe_or_input_or_exit": (("unsafe", "input"), _EXITS_A, (), "some subsystem does not reach its "
                                        "target within T, or some subsystem enters its unsafe set, some input "
                                        "leaves U, or some state or estimate leaves its state set, within T"),
    "unsafe_or_exit_before_target": (("unsafe",), _EXITS_A, (), "the subsystem does not reach its target within T "
                                     "before entering its unsafe set or its state or estimate leaving its state set"),
    "unsafe_or_input_or_exit_before_target": (("unsafe", "input"), _EXITS_A, (), "the subsystem does not reach its "
                                              "target within T before entering its unsafe set, an input leaving "
                                              "U, or its state or estimate leaving its state set"),
}
_REACH = {"miss_or_unsafe_or_exit": "network", "miss_or_unsafe_or_input_or_exit": "network",
          "unsafe_or_exit_before_target": "single", "unsafe_or_input_or_exit_before_target": "single"}


class Event(enum.Enum):
    """A failure event over the horizon (see the module table)."""

    SOME_UNSAFE = "some_unsafe"
    ALL_UNSAFE = "all_unsafe"
    DOMAIN_EXIT = "domain_exit"
    ESTIMATE_EXIT = "estimate_exit"
    INPUT_VIOLATION = "input_violation"
    UNSAFE_OR_EXIT = "unsafe_or_exit"
    UNSAFE_OR_ESTIMATE_EXIT = "unsafe_or_estimate_exit"
    UNSAFE_BEFORE_EXIT = "unsafe_before_exit"
    UNSAFE_BEFORE_ESTIMATE_EXIT = "unsafe_before_estimate_exit"
    UNSAFE_OR_INPUT_OR_EXIT = "unsafe_or_input_or_exit"
    UNSAFE_OR_INPUT_OR_ESTIMATE_EXIT = "unsafe_or_input_or_estimate_exit"
    UNSAFE_OR_INPUT_BEFORE_EXIT = "unsafe_or_input_before_exit"
    UNSAFE_OR_INPUT_BEFORE_ESTIMATE_EXIT = "unsafe_or_input_before_estimate_exit"
    MISS_OR_UNSAFE_OR_EXIT = "miss_or_unsafe_or_exit"
    MISS_OR_UNSAFE_OR_INPUT_OR_EXIT = "miss_or_unsafe_or_input_or_exit"
    UNSAFE_OR_EXIT_BEFORE_TARGET = "unsafe_or_exit_before_target"
    UNSAFE_OR_INPUT_OR_EXIT_BEFORE_TARGET = "unsafe_or_input_or_exit_before_target"

    @property
    def reach(self) -> bool:
        """Whether this is a reach-avoid event (its complement is "the target is reached safely", not safety)."""
        return self.value in _REACH

    @property
    def description(self) -> str:
        """The event in words, as the report and the summary print it."""
        return _TABLE[self.value][3]

    def occurred(self, first: dict, horizon: int) -> np.ndarray:
        """Per run, whether the event happened, from the first times of :data:`FIRST_TIMES`
        (integer arrays, ``horizon + 1`` where it never happened)."""
        failures, counted_exits, stopping_exits, _ = _TABLE[self.value]
        never = np.full_like(first["unsafe"], horizon + 1)
        fail = np.minimum.reduce([first[k] for k in failures + counted_exits] + [never])
        reach = _REACH.get(self.value)
        if reach == "network":
            return (fail <= horizon) | (first["reached"] > horizon)
        if reach == "single":  # (the target and the failures never coincide: G is inside X and off X_b)
            return (first["reached"] > horizon) | (fail < first["reached"])
        if not stopping_exits:
            return fail <= horizon
        stop = np.minimum.reduce([first[k] for k in stopping_exits] + [never])
        return (fail <= horizon) & (fail < stop)


def certified_event(approach: str, domain: str, input_bounds: bool, reach: str | None = None) -> Event:
    """The event the sound composition bounds for an approach, domain mode and input conditions.

    ``reach`` (:attr:`netbarrier.models.model.Model.reach`: None, ``"single"`` or ``"network"``) gives the
    reach-avoid event, the same in both domain modes (exits count: the target lies inside ``X``).

    Approach B's barrier lives on the estimate alone, so only estimate exits are certified
    (strict) or stop the run (assumed); approach A covers states and estimates.  ``approach`` is ``"A"`` or
    ``"B"``, ``domain`` is ``"strict"`` or ``"assumed"``, and ``input_bounds`` adds "some input
    leaves U" (the input conditions are certified).
    """
    if reach == "network":
        return Event.MISS_OR_UNSAFE_OR_INPUT_OR_EXIT if input_bounds else Event.MISS_OR_UNSAFE_OR_EXIT
    if reach == "single":
        return Event.UNSAFE_OR_INPUT_OR_EXIT_BEFORE_TARGET if input_bounds else Event.UNSAFE_OR_EXIT_BEFORE_TARGET
    estimate_only = approach == Approach.B
    prefix = "unsafe_or_input" if input_bounds else "unsafe"
    if domain == DomainMode.STRICT:
        name = f"{prefix}_or_{'estimate_exit' if estimate_only else 'exit'}"
    else:
        name = f"{prefix}_before_{'estimate_exit' if estimate_only else 'exit'}"
    return Event(name)
