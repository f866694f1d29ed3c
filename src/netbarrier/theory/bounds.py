"""Finite-horizon probability bounds (SPEC section 3).  Pure math; no solver.

=========================  =====================================================================
function                   bound on the probability of the event it states
=========================  =====================================================================
``theorem_3_3``            ``1 - (1 - g/l)(1 - psi/l)^T``            if ``l >= psi/kappa``
                           ``(g/l)(1-kappa)^T + psi/(kappa l)(1 - (1-kappa)^T)``  otherwise
``c_martingale``           ``(g + psi~ T) / l`` (Kushner; sum form with ``kappa~ <= 1``)
``theorem_3_6``            Theorem 3.3's formula with ``(phi0, E_eps, mu, c)``
``theorem_3_8``            ``delta + theta``
=========================  =====================================================================

Every value is clipped to ``[0, 1]`` and carries the theorem, the formula
branch and the event, so a printed number always says what it bounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ModelError


@dataclass(frozen=True)
class Bound:
    """An upper bound ``value`` on the probability of ``event``, from ``theorem`` (``branch``).

    Attributes
    ----------
    value : float
        The bound, clipped to ``[0, 1]``.
    theorem : str
        The theorem or lemma it comes from (``"Theorem 3.3"``, ``"c-martingale (Kushner)"``, ...).
    branch : str
        Which branch of the theorem's formula gave ``value``, in words.
    event : str
        The event whose probability is bounded, in words (the caller's ``event``).
    constants : dict
        The inputs of the formula by their paper names (``gamma``, ``lambda``, ``kappa``, ``psi``,
        ``horizon``, ...).
    raw : float or None
        The unclipped value of the formula (may be ``>= 1`` or, for sums, exceed 1); ``None`` if
        the formula was not evaluated.
    """

    value: float
    theorem: str
    branch: str
    event: str
    constants: dict = field(default_factory=dict)
    raw: float | None = None

    @property
    def useful(self) -> bool:
        """Whether the bound says something: ``value < 1``."""
        return self.value < 1.0

    @property
    def safety(self) -> float:
        """The complementary lower bound ``1 - value``."""
        return 1.0 - self.value

    def to_dict(self) -> dict:
        """JSON-ready dictionary: value, ``1 - value``, theorem, branch, event, constants, unclipped value.

        No key calls it a "lower bound": a formula's value is a guarantee only where it came from a
        validated certificate, and the composition and the CLI add that label.
        """
        # a formula's value, not yet a guarantee: whether it is one depends on where it came from,
        # so no key here says "lower bound" (the composition and the CLI add that label)
        return {"value": self.value, "one_minus_value": self.safety, "theorem": self.theorem,
                "branch": self.branch, "event": self.event, "constants": dict(self.constants),
                "unclipped": self.raw, "below_one": self.useful}

    @classmethod
    def from_dict(cls, data: dict) -> "Bound":
        """The bound :meth:`to_dict` wrote (``one_minus_value`` and ``below_one`` follow from ``value``).

        ``data`` is that dictionary."""
        return cls(data["value"], data["theorem"], data["branch"], data["event"], dict(data["constants"]),
                   data["unclipped"])


def _clip(x: float) -> float:
    return min(1.0, max(0.0, x))


def _check(**values):
    for name, (value, low, strict) in values.items():
        if not isinstance(value, (int, float)) or value != value:
            raise ModelError(f"{name} must be a number, got {value!r}")
        if value < low or (strict and value == low):
            raise ModelError(f"{name} must be {'>' if strict else '>='} {low}, got {value!r}")


def _horizon(horizon) -> int:
    if isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1:
        raise ModelError(f"the horizon must be a positive integer, got {horizon!r}")
    return int(horizon)


def _kushner(start, level, rate, offset, horizon, theorem, event, names) -> Bound:
    constants = {names[0]: start, names[1]: level, names[2]: rate, names[3]: offset, "horizon": horizon}
    if start >= level:
        return Bound(1.0, theorem, f"{names[0]} >= {names[1]}: no useful bound", event, constants, 1.0)
    if level >= offset / rate:
        raw = 1.0 - (1.0 - start / level) * (1.0 - offset / level) ** horizon
        branch = f"{names[1]} >= {names[3]}/{names[2]}"
    else:
        decay = (1.0 - rate) ** horizon
        raw = start / level * decay + offset / (rate * level) * (1.0 - decay)
        branch = f"{names[1]} < {names[3]}/{names[2]}"
    return Bound(_clip(raw), theorem, branch, event, constants, raw)


def theorem_3_3(initial_level: float, unsafe_level: float, decay: float, offset: float, horizon: int,
                event: str = "the state reaches the unsafe set within the horizon") -> Bound:
    """Theorem 3.3 for a CBF in max form ``E[B+] <= max{kappa B, psi}``.

    Parameters
    ----------
    initial_level : float
        gamma, ``B <= gamma`` on the initial set.
    unsafe_level : float
        lambda, ``B >= lambda`` on the unsafe set (``> 0``).
    decay : float
        kappa in ``(0, 1)``.
    offset : float
        psi ``>= 0``.
    horizon : int
        T.
    event : str, optional
        The event the bound is about, carried into the returned :class:`Bound` (default: the
        state reaches the unsafe set within the horizon).
    """
    _check(initial_level=(initial_level, 0.0, False), unsafe_level=(unsafe_level, 0.0, True),
           decay=(decay, 0.0, True), offset=(offset, 0.0, False))
    if decay >= 1:
        raise ModelError(f"Theorem 3.3 needs 0 < kappa < 1, got {decay!r}")
    return _kushner(float(initial_level), float(unsafe_level), float(decay), float(offset), _horizon(horizon),
                    "Theorem 3.3", event, ("gamma", "lambda", "kappa", "psi"))


def c_martingale(initial_level: float, unsafe_level: float, offset: float, horizon: int,
                 event: str = "the state reaches the unsafe set within the horizon") -> Bound:
    """``(gamma + psi~ T) / lambda`` for ``E[B+] <= kappa~ B + psi~`` with ``kappa~ <= 1``, ``B >= 0``.

    Parameters
    ----------
    initial_level : float
        γ (``gamma``), ``B <= gamma`` on the initial set (``>= 0``).
    unsafe_level : float
        λ (``lambda``), ``B >= lambda`` on the unsafe set (``> 0``).
    offset : float
        ψ̃ (``psi~``), the additive term of the sum-form condition (``>= 0``).
    horizon : int
        T, the number of steps (a positive integer).
    event : str, optional
        The event the bound is about, carried into the returned :class:`Bound`.
    """
    _check(initial_level=(initial_level, 0.0, False), unsafe_level=(unsafe_level, 0.0, True),
           offset=(offset, 0.0, False))
    horizon = _horizon(horizon)
    raw = (initial_level + offset * horizon) / unsafe_level
    constants = {"gamma": initial_level, "lambda": unsafe_level, "psi": offset, "horizon": horizon}
    branch = "(gamma + psi T) / lambda" if raw < 1 else "(gamma + psi T) / lambda >= 1: no useful bound"
    return Bound(_clip(raw), "c-martingale (Kushner)", branch, event, constants, raw)


def theorem_3_6(initial_value: float, level: float, decay: float, offset: float, horizon: int,
                event: str = "the estimation error reaches epsilon within the horizon") -> Bound:
    """Theorem 3.6 for an SSF: ``initial_value`` phi(a, a^), ``level`` E_eps, ``decay`` mu, ``offset`` c.

    Parameters
    ----------
    initial_value : float
        φ(a, â) (``phi0``): the SSF's value at the initial state and estimate (``>= 0``).
    level : float
        E_ε (``E_eps``): the level the SSF reaches when the estimation error reaches ε (``> 0``).
    decay : float
        μ (``mu``) in ``(0, 1)``, the SSF's decay rate.
    offset : float
        c, the SSF's additive constant (``>= 0``).
    horizon : int
        T, the number of steps (a positive integer).
    event : str, optional
        The event the bound is about (default: the estimation error reaches epsilon within the
        horizon).
    """
    _check(initial_value=(initial_value, 0.0, False), level=(level, 0.0, True), decay=(decay, 0.0, True),
           offset=(offset, 0.0, False))
    if decay >= 1:
        raise ModelError(f"Theorem 3.6 needs 0 < mu < 1, got {decay!r}")
    return _kushner(float(initial_value), float(level), float(decay), float(offset), _horizon(horizon),
                    "Theorem 3.6", event, ("phi0", "E_eps", "mu", "c"))


def theorem_3_8(delta: Bound, theta: Bound,
                event: str = "the state reaches the unsafe set within the horizon") -> Bound:
    """``P(x reaches X_b) <= delta + theta`` (the estimator's CBF bound plus the estimation-error bound).

    Parameters
    ----------
    delta : Bound
        δ, the bound of the estimator's control barrier certificate (Theorem 3.3 or the
        c-martingale).
    theta : Bound
        θ, the bound on the estimation error reaching ε (Theorem 3.6).
    event : str, optional
        The event the sum bounds, carried into the returned :class:`Bound`.
    """
    raw = delta.value + theta.value
    return Bound(_clip(raw), "Theorem 3.8", f"delta ({delta.theorem}) + theta ({theta.theorem})", event,
                 {"delta": delta.value, "theta": theta.value}, raw)
