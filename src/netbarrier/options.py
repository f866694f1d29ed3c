"""The one options type of certification: :class:`CertificationOptions`, validated once.

It is built at the edge (the model file's ``[certificate]`` table, the CLI's flags, or a
library call) and every algorithm receives it, or a field of it: the barrier and SPSF searches,
the tube, the controller synthesis, the pipeline.  Construction validates every field and turns
strings into the enums of :mod:`netbarrier.enums`, so inside the package an options object is
always valid; an invalid value raises :class:`OptionError`, which names the field, the value and
what was expected (the model-file reader prefixes the file and the table).

One search (one certificate kind, one κ̃) reads :attr:`CertificationOptions.kind` and
:attr:`CertificationOptions.decay`; a model's options may hold several kinds and a κ̃ grid, and
are narrowed to one search by :meth:`CertificationOptions.for_search`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from .enums import Approach, CertificateKind, DomainMode, MeasurementModel, RhoMode
from .errors import ModelError

MAX_DEGREE = 20           # degree and multiplier_degree
MAX_KAPPA_GRID = 100      # kappa as a grid
BARRIER_KINDS = (CertificateKind.BARRIER, CertificateKind.TIME_VARYING)  # the kinds an SOS search finds
AUTOMATIC_KINDS = (CertificateKind.TUBE, CertificateKind.GRID, CertificateKind.BARRIER)
"""The kinds tried, cheapest first, when a model names none (SPEC 2.6)."""


class OptionError(ModelError):
    """An invalid option: ``field`` (the option's name), ``shown`` (what it is) and ``expected``.

    Parameters
    ----------
    field : str
        The option's name (the model file's key in ``[certificate]``).
    shown : str
        What the value is, for the message (``"is 3"``).
    expected : str
        What was expected (``"an even integer >= 2 and <= 20"``).
    """

    def __init__(self, field: str, shown: str, expected: str):
        self.field, self.shown, self.expected = field, shown, expected
        super().__init__(f"{field} {shown}: expected {expected}")


@dataclass(frozen=True)
class CertificationOptions:
    """Every setting of the certification, with its default.

    Attributes
    ----------
    approaches : tuple of Approach
        Approaches certified (default ``("A",)``).
    kinds : tuple of CertificateKind
        Certificate kinds searched per subsystem; the best verified one is used (default
        ``("barrier",)``; also ``"time-varying"``, ``B_0..B_T``, and ``"tube"``, SPEC 2.4).
    degree : int
        Total degree of the barrier ``B``, even, 2..20 (default 4).
    multiplier_degree : int or None
        Degree of the Putinar multipliers, even, 0..20 (default None: automatic, SPEC 2.2).
    kappa : float or tuple of float
        κ̃ in ``(0, 1]``, or a grid of them searched for the smallest local bound (default 0.95).
    rho : RhoMode
        ρ̃ bounded by ``rho_bound``, fixed to it (a prescribed gain, as in the paper), free, or 0
        (default ``"bounded"``).
    rho_bound : float
        Upper bound of ρ̃ (``"bounded"``) or its value (``"fixed"``), ``>= 0`` (default 4e-8).
    alpha : float
        α in ``B >= α |h1|^2``, ``>= 0`` (default 0: ``B >= 0``, all the sound union needs; the
        paper-max composition needs ``α > 0``).
    unsafe_level : float
        λ, the level of ``B`` on the unsafe set, ``> 0`` (default 1).
    domain : DomainMode
        ``"strict"`` (leaving ``X`` is a failure) or ``"assumed"`` (default ``"strict"``).
    horizon : int
        T, the number of steps every bound is over, ``>= 1`` (default 10; a model sets its own).
    epsilon : float
        Approach B: the estimation-error radius ε, ``> 0`` (default 0.01).
    measurement_model : MeasurementModel
        Approach B: how ``y2`` enters B4 (default ``"error-bounded"``).
    max_psi : float or None
        Upper bound on ψ̃, ``>= 0`` (default None: free); 0 asks for a decrease without offset.
    solver : str
        SDP backend name (default ``"clarabel"``).
    solver_tolerance : float
        Gap and feasibility tolerance of the SDP solver, in ``[1e-14, 1e-3]`` (default 1e-8); an
        "almost optimal" stop is retried once at 1e-7 when its final iterate meets it.
    solver_max_iterations : int
        Iteration limit of the SDP solver, 1..100000 (default 200).
    margin_first : float or None
        Cap of the one-solve interior path of :func:`netbarrier.sos.solve_program`, ``> 0``
        (default 1e-7; None: always solve, then re-solve for an interior point).
    input_bounds : bool
        Also certify ``u in U`` until the bounded event (SPEC 6; default False).
    stop_without_bound : bool
        Stop a search with status ``no-useful-bound`` as soon as a solve's dual shows that no
        bound below 1 exists at this degree (default True).
    synthesis_kappa : tuple of float
        κ̃ values the LMI design tries when ``kappa`` is one value (default ``(0.9, 0.95, 0.99, 1.0)``).
    synthesis_input_share : float
        η: the share of each input's margin given to the ``x̂``-feedforward of the design, in
        ``[0, 1)`` (default 0.2).
    synthesis_feedforward : bool
        Synthesize the feedforward ``F_w`` (default True; False fixes ``F_w = 0``).
    synthesis_equilibrium : tuple of float or None
        The design point ``x̂*`` (default None: the point closest to the centre of ``X_a`` at which
        some input holds the linearised model at rest).
    synthesis_initial_error : {"zero", "box"}
        The design's initial states: matched ``x̂(0) = x(0)`` at the vertices of ``X_a``
        (``"zero"``, default) or every pair of vertices of ``X_a x X_a`` (``"box"``).
    automatic_kinds : bool
        The kinds were chosen automatically (a model without ``certificate.kinds``: every kind of
        :data:`AUTOMATIC_KINDS` that applies is tried and a kind that does not apply is skipped with
        its reason; default False: the kinds were requested, and one that does not apply is refused).
    grid_max_cells : int
        The largest partition the grid kind (SPEC 2.5) refines to, 2..10^7 (default 200 000).
    grid_time_budget_s : float or None
        Seconds after which the grid kind starts no refinement of one subsystem, ``> 0`` (default
        None: the sizes decide, ``grid_max_cells`` and the entry budget, so the same model gives the
        same bound at any load; the partition being solved always finishes).
    time_budget_s : float or None
        Seconds for the whole certification of one approach, ``> 0`` (default None: no limit): the
        tube runs first, the local kinds are skipped (with the reason) once it is spent, and each
        grid gets at most what is left.
    target_failure : float or None
        A failure probability in ``(0, 1)`` that is good enough (default None): when the tube's
        validated bound meets it, the local kinds are not searched.
    reach : str or None
        The reach-avoid form of the specification (SPEC 2.7), set from the model's targets: None (safety),
        ``"single"`` or ``"network"`` (:attr:`netbarrier.models.model.Model.reach`).
    strategy_inputs : int or None
        Values per input coordinate of the finite input set ``U_f`` of a grid strategy (SPEC 6.5),
        1..1000 (default None: ``synthesize`` designs laws; a number: it synthesizes the strategy).
    """

    approaches: tuple = (Approach.A,)
    kinds: tuple = (CertificateKind.BARRIER,)
    degree: int = 4
    multiplier_degree: int | None = None
    kappa: float | tuple = 0.95
    rho: RhoMode = RhoMode.BOUNDED
    rho_bound: float = 4e-8
    alpha: float = 0.0
    unsafe_level: float = 1.0
    domain: DomainMode = DomainMode.STRICT
    horizon: int = 10
    epsilon: float = 0.01
    measurement_model: MeasurementModel = MeasurementModel.ERROR_BOUNDED
    max_psi: float | None = None
    solver: str = "clarabel"
    solver_tolerance: float = 1e-8
    solver_max_iterations: int = 200
    margin_first: float | None = 1e-7
    input_bounds: bool = False
    stop_without_bound: bool = True
    synthesis_kappa: tuple = (0.9, 0.95, 0.99, 1.0)
    synthesis_input_share: float = 0.2
    synthesis_feedforward: bool = True
    synthesis_equilibrium: tuple | None = None
    synthesis_initial_error: str = "zero"
    automatic_kinds: bool = False
    grid_max_cells: int = 200_000
    grid_time_budget_s: float | None = None
    time_budget_s: float | None = None
    target_failure: float | None = None
    strategy_inputs: int | None = None
    reach: str | None = None

    def __post_init__(self):
        def set_(name, value):  # a frozen dataclass normalises its own fields only here
            object.__setattr__(self, name, value)

        set_("approaches", _members(Approach, self.approaches, "approaches", 'a non-empty list of "A" and/or "B" '
                                    "(each at most once)"))
        set_("kinds", _members(CertificateKind, self.kinds, "kinds", "a non-empty list of distinct kinds among "
                               + ", ".join(k.value for k in CertificateKind)))
        for name, enum in (("rho", RhoMode), ("domain", DomainMode), ("measurement_model", MeasurementModel)):
            set_(name, _member(enum, getattr(self, name), name))
        _check_int(self.degree, "degree", 2, MAX_DEGREE, even=True)
        if self.multiplier_degree is not None:
            _check_int(self.multiplier_degree, "multiplier_degree", 0, MAX_DEGREE, even=True)
        set_("kappa", _kappa(self.kappa))
        set_("synthesis_kappa", _kappa(tuple(self.synthesis_kappa), "synthesis_kappa"))
        for name, low, strict in (("rho_bound", 0.0, False), ("alpha", 0.0, False), ("unsafe_level", 0.0, True),
                                  ("epsilon", 0.0, True)):
            _check_number(getattr(self, name), name, low, strict)
        for name in ("max_psi", "margin_first"):
            if getattr(self, name) is not None:
                _check_number(getattr(self, name), name, 0.0, name == "margin_first")
        _check_int(self.horizon, "horizon", 1, 10**9)
        if not isinstance(self.solver, str) or not self.solver:
            raise OptionError("solver", f"is {self.solver!r}", "a backend name")
        tol = self.solver_tolerance
        if not _is_number(tol) or not 1e-14 <= tol <= 1e-3:
            raise OptionError("solver_tolerance", f"is {tol!r}", "a number in [1e-14, 1e-3]")
        _check_int(self.solver_max_iterations, "solver_max_iterations", 1, 100_000)
        _check_int(self.grid_max_cells, "grid_max_cells", 2, 10**7)
        if self.reach not in (None, "single", "network"):
            raise OptionError("reach", f"is {self.reach!r}", 'None, "single" or "network"')
        if self.strategy_inputs is not None:
            _check_int(self.strategy_inputs, "strategy_inputs", 1, 1000)
        if self.grid_time_budget_s is not None:
            _check_number(self.grid_time_budget_s, "grid_time_budget_s", 0.0, True)
        if self.time_budget_s is not None:
            _check_number(self.time_budget_s, "time_budget_s", 0.0, True)
        target = self.target_failure
        if target is not None and (not _is_number(target) or not 0 < target < 1):
            raise OptionError("target_failure", f"is {target!r}", "a number in (0, 1)")
        for name in ("input_bounds", "stop_without_bound", "synthesis_feedforward", "automatic_kinds"):
            if not isinstance(getattr(self, name), bool):
                raise OptionError(name, f"is {getattr(self, name)!r}", "true or false")
        share = self.synthesis_input_share
        if not _is_number(share) or not 0 <= share < 1:
            raise OptionError("synthesis_input_share", f"is {share!r}", "a number in [0, 1)")
        if self.synthesis_initial_error not in ("zero", "box"):
            raise OptionError("synthesis_initial_error", f"is {self.synthesis_initial_error!r}", '"zero" or "box"')
        if self.synthesis_equilibrium is not None:
            set_("synthesis_equilibrium", tuple(float(v) for v in self.synthesis_equilibrium))

    @property
    def decay(self) -> float:
        """κ̃ of one search: ``kappa`` when it is one value (a grid is narrowed by :meth:`for_search`)."""
        if isinstance(self.kappa, tuple):
            raise ValueError(f"kappa is a grid {list(self.kappa)}: narrow it to one search first (for_search)")
        return self.kappa

    @property
    def kind(self) -> CertificateKind:
        """The certificate kind of one search: the only entry of ``kinds`` (several are narrowed by :meth:`for_search`)."""
        if len(self.kinds) != 1:
            raise ValueError(f"kinds {[k.value for k in self.kinds]} name several searches: narrow to one first")
        return self.kinds[0]

    @property
    def kappa_values(self) -> tuple[float, ...]:
        """The κ̃ values these options allow: the grid, or the one value."""
        return self.kappa if isinstance(self.kappa, tuple) else (self.kappa,)

    def for_search(self, kind=None, decay=None) -> "CertificationOptions":
        """These options narrowed to one search.

        Parameters
        ----------
        kind : CertificateKind or str, optional
            The search's kind (default: the only one of ``kinds``).
        decay : float, optional
            The search's κ̃ (default: ``kappa``, or the first value of its grid).
        """
        kind = self.kind if kind is None else CertificateKind.parse(kind, "kind")
        decay = self.kappa_values[0] if decay is None else float(decay)
        return replace(self, kinds=(kind,), kappa=decay)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_number(value, name: str, low: float, strict: bool) -> None:
    if not _is_number(value) or value < low or (strict and value == low):
        raise OptionError(name, f"is {value!r}", "a positive number" if strict else ">= 0")


def _check_int(value, name: str, low: int, high: int, even: bool = False) -> None:
    ok = isinstance(value, int) and not isinstance(value, bool) and low <= value <= high and not (even and value % 2)
    if not ok:
        what = f"an even integer >= {low} and <= {high}" if even else f"an integer in {low}..{high}"
        raise OptionError(name, f"is {value!r}", what)


def _member(enum, value, name: str):
    try:
        return enum.parse(value)
    except ModelError:
        raise OptionError(name, f"is {value!r}", " or ".join(repr(m.value) for m in enum)) from None


def _members(enum, values, name: str, expected: str) -> tuple:
    if isinstance(values, str) or not isinstance(values, (tuple, list)) or not values:
        raise OptionError(name, f"is {values!r}", expected)
    try:
        out = tuple(enum.parse(v) for v in values)
    except ModelError:
        raise OptionError(name, f"is {list(values)!r}", expected) from None
    if len(set(out)) != len(out):
        raise OptionError(name, f"is {[v.value for v in out]!r}", expected)
    return out


def _kappa(value, name: str = "kappa"):
    expected = "a number in (0, 1] or a non-empty list of them (a grid)"
    if isinstance(value, list):
        value = tuple(value)
    if isinstance(value, tuple):
        if not value:
            raise OptionError(name, "is ()", expected)
        if len(value) > MAX_KAPPA_GRID:
            raise OptionError(name, f"is a grid of {len(value)} values", f"at most {MAX_KAPPA_GRID} values")
        if not all(_is_number(k) and 0 < k <= 1 for k in value):
            raise OptionError(name, f"is {value}", expected)
        return tuple(float(k) for k in value)
    if not _is_number(value) or not 0 < value <= 1:
        raise OptionError(name, f"is {value}", expected)
    return float(value)
