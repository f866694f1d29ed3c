"""SOS programs over named indeterminates.

=====================================  ==========================================================
user condition                         identity imposed (coefficient-wise, ``Q_b >= 0``)
=====================================  ==========================================================
``add_sos(p)``                         ``p = m_0^T Q_0 m_0``
``add_nonnegative_on(p, S)``           ``p~ = m_0^T Q_0 m_0 + sum_k g~_k * m_k^T Q_k m_k``  (Putinar)
``add_equality(p)``                    every coefficient of ``p`` is ``0``
``add_inequality(c)``                  ``c >= 0`` for an affine scalar ``c`` of the decisions
=====================================  ==========================================================

``S = {g_k >= 0}``.  Box coordinates of ``S`` are rescaled, ``z = center + half_width * t``,
so ``p~(t) = p(center + half_width * t)`` and box inequalities become ``1 - t_k^2``;
the identity in ``t`` implies ``p >= 0`` on ``S`` because the map is a bijection.
Every decision (scalar, polynomial coefficient or Gram entry) is one column of the
conic problem; Gram blocks are the PSD cones.

Structural pieces that depend only on exponents, sets and column positions (Gram bases,
``m^T Q m`` over a block, its products with the set's inequalities, the rescaling maps)
are memoised on the bytes of their inputs (:class:`_Memo`): many local problems of a
network share their structure and differ only in coefficients, and re-validating cached
certificates rebuilds each program.  The memoised objects are never modified in place.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.sparse as sp

from ..errors import SOSProgramError
from ..math.monomials import as_exponents, monomials_up_to, unique_rows
from ..math.parametric import ParametricPolynomial
from ..math.polynomial import Polynomial, check_variables
from ..math.sets import Box, SemialgebraicSet, as_semialgebraic
from .basis import PRUNING_RULES, gram_basis
from ..conic.problem import SQRT2, svec_indices, triangle_size


class _Memo:
    """A bounded least-recently-used map for pure structural computations (keys: bytes of the inputs)."""

    def __init__(self, size: int = 4096):
        self.size = size
        self.items: OrderedDict = OrderedDict()

    def get(self, key, compute):
        found = self.items.get(key)
        if found is not None:
            self.items.move_to_end(key)
            return found
        value = compute()
        self.items[key] = value
        if len(self.items) > self.size:
            self.items.popitem(last=False)
        return value


_GRAM = _Memo()      # gram_polynomial
_WEIGHTED = _Memo()  # gram_polynomial(block) * g
_SCALING = _Memo()   # affine scaling maps of rescaled expressions
_BASIS = _Memo()     # gram_basis(support)
_INEQUALITIES = _Memo()  # scaled_inequalities


def _read_only(value):
    """``value`` with its NumPy arrays made read-only (memoised values are shared between programs)."""
    for name in ("exponents", "constant"):
        array = getattr(value, name, None)
        if isinstance(array, np.ndarray):
            array.setflags(write=False)
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    return value


def _array_key(a: np.ndarray) -> tuple:
    a = np.ascontiguousarray(a)
    return a.shape, a.dtype.str, a.tobytes()


def _poly_key(p) -> tuple:
    return tuple(p.variables), _array_key(p.exponents), _array_key(p.coefficients)


@dataclass(frozen=True, eq=False)
class DecisionBlock:
    """A contiguous range of decision columns.

    ``kind`` is ``"free"``, ``"nonnegative"`` or ``"gram"``; a Gram block holds
    ``svec(Q)`` of a PSD matrix ``Q`` indexed by ``basis`` (its monomials).  ``name`` is unique in
    the program; the block's columns are ``start .. start + size - 1``.
    """

    name: str
    kind: str
    start: int
    size: int
    basis: np.ndarray | None = None

    @property
    def columns(self) -> slice:
        """The block's decision columns, as a slice of the decision vector."""
        return slice(self.start, self.start + self.size)

    @property
    def order(self) -> int:
        """The order of the Gram matrix (the size of ``basis``; 0 without a basis)."""
        return 0 if self.basis is None else self.basis.shape[0]


@dataclass(frozen=True, eq=False)
class Rescaling:
    """``z_j = center_j + half_width_j * t_j`` on the listed coordinates, identity elsewhere.

    ``variables`` are the rescaled coordinates (a box's), ``center`` and ``half_width`` one number
    each: the box maps to ``t in [-1, 1]``.
    """

    variables: tuple[str, ...]
    center: np.ndarray
    half_width: np.ndarray

    def coefficients(self, space) -> tuple[np.ndarray, np.ndarray]:
        """``(shift, scale)`` over every variable of ``space`` (identity where not rescaled)."""
        shift, scale = np.zeros(len(space)), np.ones(len(space))
        for j, name in enumerate(self.variables):
            k = space.index(name)
            shift[k], scale[k] = self.center[j], self.half_width[j]
        return shift, scale

    def apply(self, poly, space):
        """``p(center + half_width * t)`` for a numeric or parametric polynomial ``poly`` over ``space``."""
        shift, scale = self.coefficients(tuple(space))
        if not isinstance(poly, ParametricPolynomial):
            return poly.rescale(shift, scale)
        from ..math.compose import affine_scaling_matrix

        exps, matrix = _SCALING.get((_array_key(poly.exponents), _array_key(shift), _array_key(scale)),
                                    lambda: tuple(map(_read_only, affine_scaling_matrix(poly.exponents, shift,
                                                                                         scale))))
        return ParametricPolynomial._make(poly.variables, exps, matrix @ poly.constant, matrix @ poly.linear)

    def forward(self, space) -> list[Polynomial]:
        """Substitutes ``z(t)`` for every variable of ``space`` (as polynomials in ``t``)."""
        out = []
        for name in space:
            t = Polynomial.variable(name, space)
            if name in self.variables:
                j = self.variables.index(name)
                t = self.center[j] + self.half_width[j] * t
            out.append(t)
        return out

    def backward(self, space) -> list[Polynomial]:
        """Substitutes ``t(z)`` for every variable of ``space``."""
        out = []
        for name in space:
            z = Polynomial.variable(name, space)
            if name in self.variables:
                j = self.variables.index(name)
                z = (z - self.center[j]) * (1.0 / self.half_width[j])
            out.append(z)
        return out


@dataclass(frozen=True, eq=False)
class SOSConstraint:
    """A nonnegativity condition and the data of its certificate.

    ``weights[b]`` multiplies Gram block ``blocks[b]`` (``weights[0] == 1``).
    ``reference``, when given, recomputes the constrained polynomial from the
    decision values by an independent code path (used by the validator).

    ``name`` is the condition's unique name, ``expression`` the constrained polynomial,
    ``domain`` its set (None: global SOS), ``rescaling`` the box rescaling of the Putinar
    certificate (None: none) and ``scaled_expression`` the expression in rescaled coordinates.
    """

    name: str
    expression: ParametricPolynomial
    domain: SemialgebraicSet | None
    rescaling: Rescaling | None
    scaled_expression: ParametricPolynomial
    weights: tuple[Polynomial, ...]
    blocks: tuple[DecisionBlock, ...]
    reference: Callable[[np.ndarray], Polynomial] | None = None


@dataclass(frozen=True, eq=False)
class EqualityConstraint:
    """Every coefficient of ``expression`` must vanish.

    ``certificate`` is the name of the SOS constraint whose identity this is
    (``None`` for a user equality); the validator checks identities itself.
    """

    name: str
    expression: ParametricPolynomial
    certificate: str | None = None


@dataclass(frozen=True, eq=False)
class InequalityConstraint:
    """``expression >= 0`` for a scalar (degree 0) affine ``expression`` of the decisions; ``name`` is unique in the program."""

    name: str
    expression: ParametricPolynomial


@dataclass
class SOSProgram:
    """A sum-of-squares program (see module doc for the conditions).

    Parameters
    ----------
    variables : tuple of str
        Indeterminates shared by every polynomial of the program.
    pruning : {"newton", "diagonal", "none"}
        Gram basis pruning rule (default ``"newton"``), see :mod:`netbarrier.sos.basis`.
    rescale_boxes : bool
        Rescale box coordinates to ``[-1, 1]`` in Putinar conditions (default True).

    Attributes
    ----------
    blocks : list of DecisionBlock
        The decision blocks in column order (filled by ``new_*`` and the constraints).
    sos_constraints : list of SOSConstraint
        The SOS and Putinar conditions.
    equalities : list of EqualityConstraint
        The coefficient identities (the certificates' and the user's).
    inequalities : list of InequalityConstraint
        The scalar inequalities.
    objective : ParametricPolynomial or None
        The objective (a scalar), set by :meth:`minimize` or :meth:`maximize`.
    objective_sign : float
        ``+1`` to minimise, ``-1`` to maximise.
    """

    variables: tuple[str, ...]
    pruning: str = "newton"
    rescale_boxes: bool = True
    blocks: list[DecisionBlock] = field(default_factory=list)
    sos_constraints: list[SOSConstraint] = field(default_factory=list)
    equalities: list[EqualityConstraint] = field(default_factory=list)
    inequalities: list[InequalityConstraint] = field(default_factory=list)
    objective: ParametricPolynomial | None = None
    objective_sign: float = 1.0

    def __post_init__(self):
        self.variables = check_variables(self.variables)
        if self.pruning not in PRUNING_RULES:
            raise SOSProgramError(f"unknown pruning rule {self.pruning!r}; expected one of {PRUNING_RULES}")
        self._names: set[str] = set()

    # ------------------------------------------------------------- snapshots
    def snapshot(self) -> "ProgramState":
        """The program as it stands, frozen (its lists as tuples): :meth:`restore` continues from it.

        The conditions and blocks are shared, not copied (they are frozen records, never modified
        in place); adding to this program or to a restored one afterwards leaves the snapshot as it was."""
        return ProgramState(self.variables, self.pruning, self.rescale_boxes, tuple(self.blocks),
                            tuple(self.sos_constraints), tuple(self.equalities), tuple(self.inequalities),
                            self.objective, self.objective_sign, frozenset(self._names))

    @classmethod
    def restore(cls, state: "ProgramState") -> "SOSProgram":
        """A new program equal to the one :meth:`snapshot` froze as ``state`` (its own lists, so it can grow)."""
        prog = cls(state.variables, state.pruning, state.rescale_boxes, list(state.blocks),
                   list(state.sos_constraints), list(state.equalities), list(state.inequalities),
                   state.objective, state.objective_sign)
        prog._names = set(state.names)
        return prog

    # ------------------------------------------------------------- decisions
    @property
    def width(self) -> int:
        """The number of decision columns allocated so far."""
        return self.blocks[-1].start + self.blocks[-1].size if self.blocks else 0

    def _claim(self, name: str) -> str:
        if not isinstance(name, str) or not name:
            raise SOSProgramError(f"names must be non-empty strings, got {name!r}")
        if name in self._names:
            raise SOSProgramError(f"name {name!r} is already used in this program")
        self._names.add(name)
        return name

    def _add_block(self, name, kind, size, basis=None) -> DecisionBlock:
        block = DecisionBlock(self._claim(name), kind, self.width, size, basis)
        self.blocks.append(block)
        return block

    def monomials(self, variables, max_degree: int, min_degree: int = 0) -> np.ndarray:
        """Exponent rows (over the program's variables) of all monomials in ``variables``
        of total degree ``min_degree`` (default 0) to ``max_degree``, in canonical order."""
        variables = check_variables(variables)
        unknown = [v for v in variables if v not in self.variables]
        if unknown:
            raise SOSProgramError(f"unknown variables {unknown}; the program has {list(self.variables)}")
        sub = monomials_up_to(len(variables), max_degree, min_degree)
        out = np.zeros((sub.shape[0], len(self.variables)), dtype=np.int64)
        out[:, [self.variables.index(v) for v in variables]] = sub
        return out

    def new_scalar(self, name: str, nonnegative: bool = False) -> ParametricPolynomial:
        """A decision scalar called ``name``, as a constant parametric polynomial (``nonnegative``: ``>= 0``)."""
        block = self._add_block(name, "nonnegative" if nonnegative else "free", 1)
        return ParametricPolynomial.decision_combination(
            np.zeros((1, len(self.variables)), np.int64), self.variables, block.start
        )

    def new_polynomial(self, name: str, monomials) -> ParametricPolynomial:
        """``sum_t d_t z^monomials[t]`` with fresh free coefficients ``d`` (one block called ``name``)."""
        basis = self._check_basis(monomials)
        block = self._add_block(name, "free", basis.shape[0], basis)
        return ParametricPolynomial.decision_combination(basis, self.variables, block.start)

    def new_sos_polynomial(self, name: str, half_basis) -> ParametricPolynomial:
        """``m(z)^T Q m(z)`` with a fresh PSD Gram matrix ``Q`` (a block called ``name``) over ``half_basis``."""
        basis = self._check_basis(half_basis)
        block = self._add_block(name, "gram", triangle_size(basis.shape[0]), basis)
        return gram_polynomial(block, self.variables)

    def _check_basis(self, monomials) -> np.ndarray:
        basis = as_exponents(monomials, len(self.variables))
        if basis.shape[0] == 0:
            raise SOSProgramError("a monomial basis must contain at least one monomial")
        uniq, _ = unique_rows(basis)
        if uniq.shape[0] != basis.shape[0]:
            raise SOSProgramError("a monomial basis must not repeat a monomial")
        return uniq

    # ----------------------------------------------------------- constraints
    def _as_parametric(self, expr, what: str) -> ParametricPolynomial:
        if isinstance(expr, (int, float)) and not isinstance(expr, bool):
            expr = Polynomial.constant(float(expr), self.variables)
        if isinstance(expr, Polynomial):
            expr = ParametricPolynomial.from_polynomial(expr)
        if not isinstance(expr, ParametricPolynomial):
            raise SOSProgramError(f"{what} must be a polynomial, got {type(expr).__name__}")
        if expr.variables != self.variables:
            raise SOSProgramError(
                f"{what} is over variables {list(expr.variables)} but the program's variables are "
                f"{list(self.variables)}; build it in the program's space or .embed(...) it"
            )
        if expr.width > self.width:
            raise SOSProgramError(f"{what} uses decision variables that do not belong to this program")
        return expr

    def add_sos(self, expr, name: str, reference=None) -> SOSConstraint:
        """Require ``expr`` to be a sum of squares (so ``expr >= 0`` everywhere).

        ``name`` names the condition (unique in the program).  ``reference``, optional, is
        ``decisions -> Polynomial``: the same polynomial by an independent code path, which the
        validator uses instead of ``expr``."""
        return self._add_certificate(expr, None, name, None, reference)

    def add_nonnegative_on(self, expr, domain, name: str, multiplier_degree: int | None = None,
                           reference=None) -> SOSConstraint:
        """Require ``expr >= 0`` on ``domain`` via a Putinar certificate.

        Parameters
        ----------
        expr : ParametricPolynomial or Polynomial
            The polynomial required nonnegative.
        domain : Box or SemialgebraicSet
            The set ``{g_k >= 0}`` (required; use :meth:`add_sos` for a global condition).
        name : str
            The condition's name (unique in the program).
        multiplier_degree : int, optional
            Degree of every SOS multiplier ``s_k`` (even).  Default: the largest even
            number with ``deg s_k + deg g_k <= 2 * ceil(deg expr / 2)``.
        reference : callable, optional
        ``decisions -> Polynomial``: the constrained polynomial recomputed by an independent code
        path, which the validator uses instead of ``expr`` (default None: ``expr``).
        """
        if domain is None:
            raise SOSProgramError(f"constraint {name!r}: a set is required; use add_sos for a global condition")
        domain = as_semialgebraic(domain, self.variables) if isinstance(domain, (Box, SemialgebraicSet)) else domain
        if not isinstance(domain, SemialgebraicSet):
            raise SOSProgramError(f"constraint {name!r}: expected a Box or SemialgebraicSet, got {type(domain).__name__}")
        if not domain.all_inequalities():
            raise SOSProgramError(
                f"constraint {name!r}: the set has no inequalities; a set {{g_k >= 0}} with at least one g_k is required"
            )
        if multiplier_degree is not None and (int(multiplier_degree) != multiplier_degree or multiplier_degree < 0
                                              or multiplier_degree % 2):
            raise SOSProgramError(
                f"constraint {name!r}: multiplier_degree must be a non-negative even integer, got {multiplier_degree!r}"
            )
        return self._add_certificate(expr, domain, name, multiplier_degree, reference)

    def add_equality(self, expr, name: str) -> EqualityConstraint:
        """Require every coefficient of ``expr`` to vanish (a condition called ``name``)."""
        con = EqualityConstraint(self._claim(name), self._as_parametric(expr, f"equality {name!r}"))
        self.equalities.append(con)
        return con

    def add_inequality(self, expr, name: str) -> InequalityConstraint:
        """Require the affine scalar ``expr`` (degree 0) to be ``>= 0`` (a condition called ``name``)."""
        expr = self._as_parametric(expr, f"inequality {name!r}")
        if not expr.is_constant():
            raise SOSProgramError(
                f"inequality {name!r} must be a scalar (degree 0) expression; use add_sos or add_nonnegative_on"
            )
        con = InequalityConstraint(self._claim(name), expr)
        self.inequalities.append(con)
        return con

    def minimize(self, expr) -> None:
        """Minimise the scalar ``expr`` (a degree-0 expression of the decisions)."""
        self._set_objective(expr, 1.0)

    def maximize(self, expr) -> None:
        """Maximise the scalar ``expr`` (a degree-0 expression of the decisions)."""
        self._set_objective(expr, -1.0)

    def _set_objective(self, expr, sign):
        expr = self._as_parametric(expr, "the objective")
        if not expr.is_constant():
            raise SOSProgramError("the objective must be a scalar (degree 0) expression of the decisions")
        self.objective, self.objective_sign = expr, sign

    # --------------------------------------------------------- certificates
    def _add_certificate(self, expr, domain, name, multiplier_degree, reference) -> SOSConstraint:
        expr = self._as_parametric(expr, f"constraint {name!r}")
        self._claim(name)
        rescaling, weights = None, [Polynomial.constant(1.0, self.variables)]
        scaled = expr
        if domain is not None:
            rescaling = self._rescaling(domain) if self.rescale_boxes else None
            if rescaling is not None:
                scaled = rescaling.apply(expr, self.variables)
            weights += _connected(scaled, _scaled_inequalities(domain, rescaling, self.variables))
        if scaled.nterms == 0 and len(weights) == 1:
            raise SOSProgramError(f"constraint {name!r}: the polynomial is identically zero")
        blocks, weighted = self._certificate_blocks(name, scaled, weights, multiplier_degree)
        identity = ParametricPolynomial.sum([scaled] + weighted, [1.0] + [-1.0] * len(weighted))
        self.equalities.append(EqualityConstraint(name + "/identity", identity, certificate=name))
        con = SOSConstraint(name, expr, domain, rescaling, scaled, tuple(weights), tuple(blocks), reference)
        self.sos_constraints.append(con)
        return con

    def _rescaling(self, domain: SemialgebraicSet) -> Rescaling | None:
        names, centers, widths = [], [], []
        for box in domain.boxes:
            for v, c, h in zip(box.variables, box.center, box.half_width):
                if v not in names:
                    names.append(v)
                    centers.append(c)
                    widths.append(h if h > 0 else 1.0)
        if not names:
            return None
        return Rescaling(tuple(names), np.array(centers), np.array(widths))

    def _certificate_blocks(self, name, scaled, weights, multiplier_degree):
        used = set(scaled.used_variables())
        for g in weights[1:]:
            used.update(g.used_variables())
        active = [v for v in self.variables if v in used]
        target = 2 * ((max(scaled.degree, 0) + 1) // 2)
        if multiplier_degree is not None:
            target = max(target, max((multiplier_degree + g.degree for g in weights[1:]), default=0))
            target += target % 2
        blocks, weighted = [None], [None]  # weighted[k] = g_k * m_k^T Q_k m_k (g_0 = 1)
        support_parts = [scaled.exponents]
        for k, g in enumerate(weights[1:], start=1):
            degree = multiplier_degree if multiplier_degree is not None else max(0, target - g.degree)
            degree -= degree % 2
            basis = self.monomials(active, degree // 2) if active else np.zeros((1, len(self.variables)), np.int64)
            block = self._add_block(f"{name}/multiplier{k}", "gram", triangle_size(basis.shape[0]), basis)
            blocks.append(block)
            product = _WEIGHTED.get((_gram_key(block, self.variables), _poly_key(g)),
                                    lambda: _read_only(gram_polynomial(block, self.variables) * g))
            weighted.append(product)
            support_parts.append(product.exponents)
        support, _ = unique_rows(np.vstack(support_parts))
        basis = _BASIS.get((self.pruning, _array_key(support)), lambda: _read_only(gram_basis(support, self.pruning)))
        if basis.shape[0] == 0:
            raise SOSProgramError(
                f"constraint {name!r}: no Gram basis fits the polynomial's support (its degree may be odd "
                f"or its Newton polytope empty); the condition cannot hold as a sum of squares"
            )
        block = self._add_block(f"{name}/gram", "gram", triangle_size(basis.shape[0]), basis)
        blocks[0], weighted[0] = block, gram_polynomial(block, self.variables)
        return blocks, weighted


@dataclass(frozen=True, eq=False)
class ProgramState:
    """A frozen :class:`SOSProgram` (:meth:`SOSProgram.snapshot`).

    Attributes
    ----------
    variables : tuple of str
        The program's indeterminates.
    pruning : str
        Its Gram basis pruning rule.
    rescale_boxes : bool
        Whether its Putinar conditions rescale box coordinates.
    blocks : tuple of DecisionBlock
        Its decision blocks, in column order.
    sos_constraints : tuple of SOSConstraint
        Its SOS and Putinar conditions.
    equalities : tuple of EqualityConstraint
        Its coefficient identities.
    inequalities : tuple of InequalityConstraint
        Its scalar inequalities.
    objective : ParametricPolynomial or None
        Its objective.
    objective_sign : float
        ``+1`` to minimise, ``-1`` to maximise.
    names : frozenset of str
        Every name the program has used.
    """

    variables: tuple[str, ...]
    pruning: str
    rescale_boxes: bool
    blocks: tuple[DecisionBlock, ...]
    sos_constraints: tuple[SOSConstraint, ...]
    equalities: tuple[EqualityConstraint, ...]
    inequalities: tuple[InequalityConstraint, ...]
    objective: ParametricPolynomial | None
    objective_sign: float
    names: frozenset


def _scaled_inequalities(domain: SemialgebraicSet, rescaling: Rescaling | None, space) -> list[Polynomial]:
    """:func:`scaled_inequalities`, memoised on the set, the rescaling and the space."""
    key = (tuple(space), tuple(_poly_key(g) for g in domain.inequalities),
           tuple((tuple(b.variables), _array_key(b.lower), _array_key(b.upper)) for b in domain.boxes),
           None if rescaling is None else (tuple(rescaling.variables), _array_key(rescaling.center),
                                           _array_key(rescaling.half_width)))
    return list(_INEQUALITIES.get(key, lambda: tuple(scaled_inequalities(domain, rescaling, space))))


def scaled_inequalities(domain: SemialgebraicSet, rescaling: Rescaling | None, space) -> list[Polynomial]:
    """The inequalities of ``domain`` in the coordinates of ``rescaling`` (None: unscaled), over ``space``; box ones as ``(t - lo')(hi' - t)``."""
    out = []
    forward = rescaling.forward(space) if rescaling is not None else None
    for g in domain.inequalities:
        out.append(g.compose(forward) if forward is not None else g)
    for box in domain.boxes:
        lower, upper = box.lower.copy(), box.upper.copy()
        if rescaling is not None:
            for k, v in enumerate(box.variables):
                if v in rescaling.variables:
                    j = rescaling.variables.index(v)
                    lower[k] = (lower[k] - rescaling.center[j]) / rescaling.half_width[j]
                    upper[k] = (upper[k] - rescaling.center[j]) / rescaling.half_width[j]
        out.extend(Box(box.variables, lower, upper).inequalities(space))
    return out


def _gram_key(block: DecisionBlock, space) -> tuple:
    return tuple(space), block.start, _array_key(block.basis)


def gram_polynomial(block: DecisionBlock, space) -> ParametricPolynomial:
    """``m^T Q m`` with ``svec(Q)`` in the block's columns (off-diagonals count twice; memoised), over ``space``."""
    return _GRAM.get(_gram_key(block, space), lambda: _read_only(_gram_polynomial(block, space)))


def _gram_polynomial(block: DecisionBlock, space) -> ParametricPolynomial:
    rows, cols = svec_indices(block.order)
    exps = block.basis[rows] + block.basis[cols]
    factor = np.where(rows == cols, 1.0, SQRT2)  # 2 * Q_ij = 2 * x_ij / sqrt(2)
    npairs = rows.shape[0]
    linear = sp.csr_matrix(
        (factor, (np.arange(npairs), block.start + np.arange(npairs))), shape=(npairs, block.start + npairs)
    )
    return ParametricPolynomial._make(tuple(space), exps, np.zeros(npairs), linear)


def _connected(expr, inequalities) -> list:
    """The inequalities linked to ``expr``'s variables, directly or through other inequalities.

    The rest constrain only variables that neither ``expr`` nor any linked inequality uses; the set
    is a product with them, so dropping them loses nothing and keeps every multiplier small.
    """
    linked = set(expr.used_variables())
    pending = [(g, set(g.used_variables())) for g in inequalities]
    grew = True
    while grew:
        grew = False
        for _, names in pending:
            if names & linked and not names <= linked:
                linked |= names
                grew = True
    return [g for g, names in pending if names & linked]
