"""Subsystems, estimators and controllers (SPEC section 1).

A :class:`Subsystem` is ``x+ = f(x, u, w, s1)``, ``y1 = h1(x)``, ``y2 = h2(x, s2)``
with its sets and noise models.  Every polynomial lives in the subsystem's
``space = states + inputs + internal_inputs + process_noise + measurement_noise``.
An :class:`Estimator` is ``xh+ = fh(xh, u, wh, y2)`` and a :class:`Controller` is
``u = l(xh, wh)``, both over :func:`estimator_space`.  Algorithms are functions:
:func:`luenberger`, :func:`linearize`, :func:`place_observer_gain`,
:func:`kalman_gain`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ModelError, SOSProgramError
from .noise import GaussianNoise, Noise
from ..math import Polynomial
from ..math.expression import Expression
from ..math.sets import Box, BoxUnion, InitialPairs, box_contains


def hat(name: str) -> str:
    """Name of the estimate of ``name`` (``d`` -> ``d_hat``)."""
    return f"{name}_hat"


def _check_polys(polys, space, allowed, what) -> tuple[Polynomial, ...]:
    out = []
    for k, p in enumerate(polys):
        if not isinstance(p, (Polynomial, Expression)):
            raise ModelError(f"{what}[{k}] must be a Polynomial or an Expression, got {type(p).__name__}")
        if p.variables != space:
            p = p.embed(space)
        stray = [v for v in p.used_variables() if v not in allowed]
        if stray:
            raise ModelError(f"{what}[{k}] uses {stray}; it may only use {list(allowed)}")
        out.append(p)
    return tuple(out)


@dataclass(frozen=True, eq=False)
class Subsystem:
    """One subsystem ``Sigma_i`` (Def. 2.1 of the paper).

    Attributes
    ----------
    name : str
        The subsystem's (type's) name, used in messages.
    states, inputs, internal_inputs, process_noise, measurement_noise : tuple of str
        Variable names (``x``, ``u``, ``w``, ``s1``, ``s2``).
    dynamics : tuple of Polynomial
        ``f`` (one per state) over ``x, u, w, s1``.
    internal_output : tuple of Polynomial
        ``h1`` over ``x`` (sent to neighbours).
    measurement : tuple of Polynomial
        ``h2`` over ``x, s2``.
    state_set, input_set, initial_set : Box
        ``X``, ``U``, ``X_a`` (``X_a`` inside ``X``).
    internal_input_set : Box or None
        ``W`` (None when there are no internal inputs).
    unsafe_set : BoxUnion
        ``X_b`` (disjoint from ``X_a``).
    process_noise_model, measurement_noise_model : noise model
    initial_estimate_set : Box or None
        ``X̂_a``, where the estimate starts (default None: ``X_a``).
    initial_error_set : Box or None
        ``E0``, a box for ``xh(0) - x(0)`` (default None: unbounded, the paper's setting).
    unfed_inputs : tuple of float or None
        ``w0``, the value of each internal input that no edge feeds (default None: 0); every
        local certificate holds only for ``w in W``, so a network refuses ``w0`` outside ``W``.
    target_set : BoxUnion or None
        ``G``, a reach-avoid target (SPEC 2.7): boxes inside ``X``, disjoint from ``X_b`` (default None:
        a safety specification).
    """

    name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    internal_inputs: tuple[str, ...]
    process_noise: tuple[str, ...]
    measurement_noise: tuple[str, ...]
    dynamics: tuple[Polynomial, ...]
    internal_output: tuple[Polynomial, ...]
    measurement: tuple[Polynomial, ...]
    state_set: Box
    input_set: Box
    internal_input_set: Box | None
    initial_set: Box
    unsafe_set: BoxUnion
    process_noise_model: Noise
    measurement_noise_model: Noise
    initial_estimate_set: Box | None = None
    initial_error_set: Box | None = None
    unfed_inputs: tuple[float, ...] | None = None
    target_set: BoxUnion | None = None

    def __post_init__(self):
        names = [tuple(getattr(self, f)) for f in ("states", "inputs", "internal_inputs", "process_noise",
                                                    "measurement_noise")]
        for field_name, value in zip(("states", "inputs", "internal_inputs", "process_noise",
                                      "measurement_noise"), names):
            object.__setattr__(self, field_name, value)
        space = self.space
        if len(set(space)) != len(space):
            raise ModelError(f"subsystem {self.name!r}: variable names must be distinct, got {list(space)}")
        x, u, w, s1, s2 = names
        if len(self.dynamics) != len(x):
            raise ModelError(f"subsystem {self.name!r}: {len(x)} states but {len(self.dynamics)} dynamics")
        object.__setattr__(self, "dynamics", _check_polys(self.dynamics, space, x + u + w + s1, "dynamics"))
        object.__setattr__(self, "internal_output", _check_polys(self.internal_output, space, x, "internal_output"))
        object.__setattr__(self, "measurement", _check_polys(self.measurement, space, x + s2, "measurement"))
        self._check_sets()
        if self.process_noise_model.dim != len(s1) or self.measurement_noise_model.dim != len(s2):
            raise ModelError(
                f"subsystem {self.name!r}: noise models have dimensions {self.process_noise_model.dim} and "
                f"{self.measurement_noise_model.dim}, expected {len(s1)} (process) and {len(s2)} (measurement)")

    def _check_sets(self):
        checks = [("state_set", self.state_set, self.states), ("input_set", self.input_set, self.inputs),
                  ("initial_set", self.initial_set, self.states)]
        if self.internal_inputs:
            checks.append(("internal_input_set", self.internal_input_set, self.internal_inputs))
        for label, box, names in checks:
            if not isinstance(box, Box) or box.variables != tuple(names):
                raise ModelError(f"subsystem {self.name!r}: {label} must be a Box over {list(names)}")
        if self.unsafe_set.variables != self.states:
            raise ModelError(f"subsystem {self.name!r}: unsafe_set must be over the states {list(self.states)}")
        for label, box in (("initial_estimate_set", self.initial_estimate_set),
                           ("initial_error_set", self.initial_error_set)):
            if box is not None and (not isinstance(box, Box) or box.variables != self.states):
                raise ModelError(f"subsystem {self.name!r}: {label} must be a Box over {list(self.states)}")
        if self.initial_estimate_set is not None and not box_contains(self.state_set, self.initial_estimate_set):
            raise ModelError(f"subsystem {self.name!r}: the initial-estimate set must lie inside the state set X")
        try:
            self.initial_pairs
        except SOSProgramError as exc:
            raise ModelError(f"subsystem {self.name!r}: {exc}") from None
        if self.unfed_inputs is not None:
            values = tuple(float(v) for v in self.unfed_inputs)
            if len(values) != len(self.internal_inputs) or not all(np.isfinite(values)):
                raise ModelError(f"subsystem {self.name!r}: unfed_inputs needs {len(self.internal_inputs)} finite "
                                 f"values (one per internal input), got {list(self.unfed_inputs)}")
            object.__setattr__(self, "unfed_inputs", values)
        if not box_contains(self.state_set, self.initial_set):
            raise ModelError(f"subsystem {self.name!r}: the initial set X_a must lie inside the state set X")
        if self.unsafe_set.intersects(self.initial_set):
            raise ModelError(f"subsystem {self.name!r}: the initial set X_a intersects the unsafe set X_b")
        if self.target_set is not None:
            if self.target_set.variables != self.states or not self.target_set.boxes:
                raise ModelError(f"subsystem {self.name!r}: target_set must be boxes over the states {list(self.states)}")
            for k, box in enumerate(self.target_set.boxes):
                if not box_contains(self.state_set, box):
                    raise ModelError(f"subsystem {self.name!r}: target box {k} is not inside the state set X")
                if self.unsafe_set.intersects(box):
                    raise ModelError(f"subsystem {self.name!r}: target box {k} meets the unsafe set X_b")

    @property
    def initial_pairs(self) -> InitialPairs:
        """``I0``, the set of initial pairs ``(x(0), xh(0))`` (SPEC section 1)."""
        return InitialPairs(self.initial_set, self.initial_estimate_set or self.initial_set, self.initial_error_set)

    @property
    def unfed_values(self) -> np.ndarray:
        """``w0``: the value of each internal input when no edge feeds it (default 0)."""
        if self.unfed_inputs is None:
            return np.zeros(len(self.internal_inputs))
        return np.array(self.unfed_inputs, dtype=float)

    @property
    def space(self) -> tuple[str, ...]:
        """All variable names ``x, u, w, s1, s2``, in that order: the space of ``dynamics``."""
        return self.states + self.inputs + self.internal_inputs + self.process_noise + self.measurement_noise

    @property
    def n_states(self) -> int:
        """The number of states."""
        return len(self.states)


def estimator_space(sub: Subsystem, measurements: tuple[str, ...]) -> tuple[str, ...]:
    """``xh + u + wh + y2`` variable names of an estimator of ``sub`` whose measurement variables are ``measurements``."""
    return tuple(hat(s) for s in sub.states) + sub.inputs + tuple(hat(w) for w in sub.internal_inputs) + measurements


@dataclass(frozen=True, eq=False)
class Estimator:
    """``xh+ = fh(xh, u, wh, y2)`` (Assumption 1); ``gain`` is set for Luenberger estimators.

    ``exact`` marks a fully observed subsystem (SPEC 1): ``xh = x`` at all times, no measurement
    and no estimator dynamics; its barrier is ``B(x)``, the classical stochastic barrier.
    ``measurements`` names ``y2``, ``space`` is the estimator's space (:func:`estimator_space`) and
    ``dynamics`` gives ``fh``, one polynomial per state over ``space``.
    """

    measurements: tuple[str, ...]
    space: tuple[str, ...]
    dynamics: tuple[Polynomial, ...]
    gain: np.ndarray | None = None
    exact: bool = False


@dataclass(frozen=True, eq=False)
class Controller:
    """``u = l(xh, wh)``: one polynomial per input over the estimator space (no ``u``, no ``y2``);
    ``law`` holds them and ``name`` is the controller's name in the model.

    ``synthesized`` marks a law designed by netbarrier (SPEC 6), not given in the model: its
    certificates always include the input conditions (``u`` stays in ``U``).
    """

    law: tuple[Polynomial, ...]
    name: str = "controller"
    synthesized: bool = False


def make_estimator(sub: Subsystem, dynamics, measurements=None) -> Estimator:
    """A general polynomial estimator of ``sub`` (``dynamics`` over :func:`estimator_space`).

    ``measurements`` names ``y2`` (default ``y2_0, y2_1, ...``)."""
    measurements = tuple(measurements or (f"y2_{k}" for k in range(len(sub.measurement))))
    space = estimator_space(sub, measurements)
    if len(dynamics) != sub.n_states:
        raise ModelError(f"estimator needs {sub.n_states} dynamics, got {len(dynamics)}")
    return Estimator(measurements, space, _check_polys(dynamics, space, space, "estimator dynamics"))


def exact_estimator(sub: Subsystem) -> Estimator:
    """The estimator of a fully observed ``sub``: ``xh = x`` (no measurement, no estimator dynamics)."""
    space = estimator_space(sub, ())
    return Estimator((), space, tuple(Polynomial.variable(hat(s), space) for s in sub.states), None, True)


def make_controller(sub: Subsystem, estimator: Estimator, law, name: str = "controller") -> Controller:
    """The controller called ``name`` with one ``law`` per input of ``sub``, validated.

    Each law must be a polynomial over ``estimator``'s space that uses only the estimates ``xh``
    and ``wh`` (ModelError otherwise).
    """
    if len(law) != len(sub.inputs):
        raise ModelError(f"controller {name!r} needs {len(sub.inputs)} laws (one per input), got {len(law)}")
    allowed = tuple(hat(s) for s in sub.states) + tuple(hat(w) for w in sub.internal_inputs)
    return Controller(_check_polys(law, estimator.space, allowed, f"controller {name!r}"), name)


def luenberger(sub: Subsystem, gain, measurements=None) -> Estimator:
    """``fh = f(xh, u, wh, 0) + K (y2 - h2(xh, 0))`` with the given gain ``K`` (states x measurements).

    ``sub`` is the subsystem and ``measurements`` names ``y2`` (default ``y2_0, y2_1, ...``).
    """
    measurements = tuple(measurements or (f"y2_{k}" for k in range(len(sub.measurement))))
    gain = np.atleast_2d(np.asarray(gain, dtype=float))
    if gain.shape != (sub.n_states, len(sub.measurement)):
        raise ModelError(f"estimator gain K must be {sub.n_states}x{len(sub.measurement)} "
                         f"(states x measurements), got {gain.shape[0]}x{gain.shape[1]}")
    space = estimator_space(sub, measurements)
    to_est = {}
    for name in sub.space:
        if name in sub.states or name in sub.internal_inputs:
            to_est[name] = Polynomial.variable(hat(name), space)
        elif name in sub.inputs:
            to_est[name] = Polynomial.variable(name, space)
        else:
            to_est[name] = Polynomial.zero(space)  # noise set to 0
    predicted = [f.compose(to_est) for f in sub.dynamics]
    innovation = [Polynomial.variable(y, space) - h.compose(to_est) for y, h in zip(measurements, sub.measurement)]
    dynamics = []
    for i, pred in enumerate(predicted):
        total = pred
        for j, innov in enumerate(innovation):
            if gain[i, j] != 0:
                total = total + gain[i, j] * innov
        dynamics.append(total)
    return Estimator(measurements, space, tuple(dynamics), gain)


def jacobian(polys, wrt, point) -> np.ndarray:
    """The Jacobian of the polynomials ``polys`` with respect to the variables ``wrt`` at ``point``.

    ``point`` holds a value for every variable of ``polys``; the result has one row per
    polynomial and one column per variable of ``wrt`` (shape ``(len(polys), len(wrt))``).
    """
    return np.array([[p.diff(v).evaluate(point) for v in wrt] for p in polys]).reshape(len(polys), len(wrt))


def linearize(sub: Subsystem, state=None, input=None):
    """``(A, B, G, C, H)`` at ``(x*, u*)`` with ``w = 0`` and zero noise.

    ``A = df/dx``, ``B = df/du``, ``G = df/ds1``, ``C = dh2/dx``, ``H = dh2/ds2`` of ``sub``;
    ``state`` is ``x*`` and ``input`` ``u*`` (default 0 each).
    """
    point = np.zeros(len(sub.space))
    if state is not None:
        point[: sub.n_states] = state
    if input is not None:
        point[sub.n_states: sub.n_states + len(sub.inputs)] = input
    return (jacobian(sub.dynamics, sub.states, point), jacobian(sub.dynamics, sub.inputs, point),
            jacobian(sub.dynamics, sub.process_noise, point), jacobian(sub.measurement, sub.states, point),
            jacobian(sub.measurement, sub.measurement_noise, point))


def place_observer_gain(sub: Subsystem, poles, state=None, input=None) -> np.ndarray:
    """Observer gain ``K`` with ``eig(A - K C) = poles`` (scipy's ``place_poles`` on the dual).

    ``A`` and ``C`` are :func:`linearize`'s of ``sub`` at ``state`` and ``input``.
    """
    from scipy.signal import place_poles

    A, _, _, C, _ = linearize(sub, state, input)
    result = place_poles(A.T, C.T, np.asarray(poles))
    return result.gain_matrix.T


def kalman_gain(sub: Subsystem, state=None, input=None) -> np.ndarray:
    """Steady-state predictor Kalman gain ``K = A P C^T (C P C^T + R)^-1`` from scipy's DARE.

    ``P`` solves the discrete Riccati equation with process covariance
    ``G Sigma_1 G^T`` and measurement covariance ``H Sigma_2 H^T``; both noise
    models must be Gaussian.  The matrices are :func:`linearize`'s of ``sub`` at ``state`` and
    ``input``.
    """
    from scipy.linalg import solve_discrete_are

    for label, model in (("process", sub.process_noise_model), ("measurement", sub.measurement_noise_model)):
        if not isinstance(model, GaussianNoise):
            raise ModelError(f"the Kalman gain needs Gaussian {label} noise, got {type(model).__name__}")
    A, _, G, C, H = linearize(sub, state, input)
    Q = G @ sub.process_noise_model.covariance @ G.T
    R = H @ sub.measurement_noise_model.covariance @ H.T
    P = solve_discrete_are(A.T, C.T, Q, R)
    return A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + R)


def nonpolynomial_map(sub: Subsystem, est: Estimator | None = None, ctrl: Controller | None = None) -> str | None:
    """The first map of ``sub`` (with its estimator ``est`` and controller ``ctrl``) that is not a polynomial
    (an :class:`~netbarrier.math.expression.Expression`, SPEC 2.5.3), named as ``type.field[k] = text``; None
    when every map is a polynomial."""
    groups = [("dynamics", sub.dynamics), ("internal_output", sub.internal_output), ("measurement", sub.measurement)]
    if est is not None and not est.exact:
        groups.append(("estimator.dynamics", est.dynamics))
    if ctrl is not None:
        groups.append((f"controllers.{ctrl.name}", ctrl.law))
    for field, maps in groups:
        for k, m in enumerate(maps):
            if isinstance(m, Expression):
                return f"{sub.name}.{field}[{k}] = {m}"
    return None
