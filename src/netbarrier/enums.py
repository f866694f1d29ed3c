"""The small typed vocabularies of netbarrier: approach, domain mode, composition semantics,
certificate kind and the statuses of certificates and guarantees.

Each is a string enum: its members compare equal to, and serialise as, the strings the model
files, certificate files, the CLI and ``summary.json`` use (``Approach.A == "A"``,
``json.dumps(DomainMode.STRICT) == '"strict"'``).  Strings become members only at the edge
(:meth:`StrEnum.parse` names the field and the choices in its error); inside the package
nothing compares a raw string.
"""

from __future__ import annotations

from enum import Enum

from .errors import ModelError


class StrEnum(str, Enum):
    """A string enum whose ``str()`` and format are its value (``enum.StrEnum`` of Python 3.11)."""

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)

    @classmethod
    def parse(cls, value, field: str = ""):
        """The member whose value is ``value`` (a member passes through).

        Parameters
        ----------
        value : str or StrEnum
            The text read at the edge.
        field : str
            Where it was read (``"certificate.domain"``, ``"--domain"``), for the error message.

        Raises
        ------
        ModelError
            ``value`` is no member's value; the message names ``field`` and the choices.
        """
        if isinstance(value, cls):
            return value
        for member in cls:
            if isinstance(value, str) and value == member.value:
                return member
        where = f"{field}: " if field else ""
        choices = ", ".join(repr(m.value) for m in cls)
        raise ModelError(f"{where}expected one of {choices}, got {value!r}")


class Approach(StrEnum):
    """Which local certificate of the estimation problem (SPEC 2.1).

    ``A``: a barrier on the pair ``(x, x̂)``; ``B``: a barrier on ``x̂`` plus an SPSF of the error.
    """

    A = "A"
    B = "B"


class DomainMode(StrEnum):
    """``STRICT``: leaving ``X`` is a failure (certified); ``ASSUMED``: the state is assumed to stay in
    ``X`` (the bound is conditional on it, as in the paper)."""

    STRICT = "strict"
    ASSUMED = "assumed"


class MeasurementModel(StrEnum):
    """How ``y2`` enters approach B's condition B4: ``ERROR_BOUNDED`` (sound, SPEC 2.2) or ``PAPER``."""

    ERROR_BOUNDED = "error-bounded"
    PAPER = "paper"


class RhoMode(StrEnum):
    """The internal-input gain ρ̃ of a barrier search: bounded by ``rho_bound``, fixed to it, free or 0."""

    BOUNDED = "bounded"
    FIXED = "fixed"
    FREE = "free"
    ZERO = "zero"


class BoundSide(StrEnum):
    """Which side a printed bound must keep: ``UPPER`` (a failure bound, rounded up) or ``LOWER`` (a
    safety bound, rounded down); see :func:`netbarrier.math.rounding.format_bound`."""

    UPPER = "upper"
    LOWER = "lower"


class CompositionSemantics(StrEnum):
    """``SOUND_UNION``: the union bound over instances (SPEC 4, the guarantee); ``PAPER_MAX``: the
    paper's max-type formula, computed and labelled, never a guarantee (SPEC 4.1)."""

    SOUND_UNION = "sound-union"
    PAPER_MAX = "paper-max"


class CertificateKind(StrEnum):
    """A kind of local certificate: a static barrier, a time-varying one ``B_0..B_T``, or a tube (SPEC 2.4)."""

    BARRIER = "barrier"
    TIME_VARYING = "time-varying"
    TUBE = "tube"
    GRID = "grid"


class CertificateStatus(StrEnum):
    """The verdict on a certificate: only ``VERIFIED`` hands out numbers.

    ``UNVERIFIED``: the solver returned a point that failed validation (or a re-validated claim
    did not match); ``INFEASIBLE``: the solver proved the program infeasible; ``SOLVER_FAILURE``:
    no point to validate (an inaccurate infeasibility, unboundedness, a
    solver failure or limit, a worker that died); ``NO_USEFUL_BOUND``: the search stopped because
    no certificate of the program can give a bound below 1 (its objective's lower bound is already
    ``>= lambda``; nothing was validated and no number is handed out); ``UNAVAILABLE``: the search
    does not apply to the subsystem (an SPSF of a kind the system does not have, or a job that
    raised).
    """

    VERIFIED = "verified"
    UNVERIFIED = "unverified"
    INFEASIBLE = "infeasible"
    SOLVER_FAILURE = "solver-failure"
    NO_USEFUL_BOUND = "no-useful-bound"
    UNAVAILABLE = "unavailable"


class GuaranteeStatus(StrEnum):
    """The verdict on a composed guarantee (SPEC 4).

    ``VERIFIED``: every certificate behind it was validated and the bound is below 1;
    ``NO_USEFUL_BOUND``: validated, but the bound is 1 or more; ``UNVERIFIED``: some certificate
    was not validated; ``REFUSED``: the composition does not apply; ``CONTRADICTED``: the Monte
    Carlo or a witness exceeded a verified bound (a bug, exit 3); ``SMALL_GAIN_VIOLATED`` and
    ``COMPUTED_UNSOUND``: the paper-max formula's statuses; ``NOT_APPLICABLE``: the paper-max formula
    needs what the certificates do not have (a static barrier, ``alpha > 0``, ``kappa~ < 1``).
    """

    VERIFIED = "verified"
    NO_USEFUL_BOUND = "no-useful-bound"
    UNVERIFIED = "unverified"
    REFUSED = "refused"
    CONTRADICTED = "contradicted"
    SMALL_GAIN_VIOLATED = "small-gain-violated"
    COMPUTED_UNSOUND = "computed-unsound"
    NOT_APPLICABLE = "not-applicable"
