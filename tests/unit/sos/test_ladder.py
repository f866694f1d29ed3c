"""The lean ladder (issue 23, item 1): per-condition multiplier degrees, Newton-polytope bases, splits of
Gram blocks into diagonal blocks, and the early exit of a ladder of searches."""

import numpy as np
import pytest

from netbarrier import variables
from netbarrier.certificates.barrier import LadderRung, LocalBarrierResult, climb
from netbarrier.conic import smat
from netbarrier.conic.problem import ConeKind
from netbarrier.math.sets import Box, SemialgebraicSet
from netbarrier.options import CertificationOptions
from netbarrier.sos import SOSProgram, compile_program, gram_basis, solve_program
from netbarrier.sos.face import restrict
from netbarrier.theory.composition import LocalConstants
from netbarrier.validate.verify import CertificateStatus, verify_certificate


def _orders(con):
    return [b.order for b in con.blocks]


def test_multiplier_degrees_are_chosen_per_condition_and_per_multiplier():
    x, y = variables(("x", "y"))
    prog = SOSProgram(("x", "y"))
    box = Box(("x", "y"), [-1.0, -1.0], [1.0, 1.0])
    quartic = prog.add_nonnegative_on(3 - x**4 - y**4 + 0.1 * x * y, box, "quartic")
    quadratic = prog.add_nonnegative_on(3 - x**2 - y**2, box, "quadratic")
    half = SOSProgram(("x", "y")).add_nonnegative_on((1 - x) * (1 + x**2) + y**4, SemialgebraicSet(("x", "y"), (1 - x,)), "half")
    # degree 4, box inequalities of degree 2: multipliers of degree 2*floor((4-2)/2) = 2 (basis 1, x, y),
    # the SOS part up to degree ceil(4/2) = 2 (6 monomials)
    assert _orders(quartic) == [6, 3, 3]
    assert [int(b.basis.sum(axis=1).max()) for b in quartic.blocks] == [2, 1, 1]
    # degree 2 on the same set: constant multipliers, a linear SOS part
    assert _orders(quadratic) == [3, 1, 1]
    # a linear inequality next to a quartic: 2*floor((4-1)/2) = 2
    assert _orders(half)[1] == 3 and int(half.blocks[1].basis.sum(axis=1).max()) == 1
    result = solve_program(prog)
    assert verify_certificate(result).verified


def test_newton_polytope_removes_what_it_should_and_keeps_an_sos_polynomial_feasible():
    x, y = variables(("x", "y"))
    p = 1 + x**2 * y**4 + x**4 * y**2  # = 1^2 + (x y^2)^2 + (x^2 y)^2
    support = np.array(sorted(map(tuple, p.exponents)), dtype=np.int64)
    newton = {tuple(m) for m in gram_basis(support, "newton")}
    everything = {tuple(m) for m in gram_basis(support, "none")}
    # half Newton polytope conv{(0,0), (1,2), (2,1)}: x y is inside it but no pair of the basis other
    # than (xy, xy) reaches x^2 y^2, which p lacks, so the diagonal rule drops it too
    assert newton == {(0, 0), (1, 2), (2, 1)}
    assert {(1, 0), (0, 1), (1, 1)} <= everything - newton
    prog = SOSProgram(("x", "y"))
    con = prog.add_sos(p, "p")
    assert {tuple(m) for m in con.blocks[0].basis} == newton
    result = solve_program(prog)
    assert verify_certificate(result).verified


def _index(basis, exponent):
    return int(np.nonzero((basis == np.array(exponent)).all(axis=1))[0][0])


def test_a_split_is_block_diagonal_keeps_every_monomial_and_validates():
    x, y = variables(("x", "y"))
    prog = SOSProgram(("x", "y"))
    con = prog.add_sos(x**4 + x**2 + 1 + y**2, "p")  # even in x and in y: the parity classes split Q exactly
    block = con.blocks[0]
    basis = block.basis
    groups = ([_index(basis, (0, 0)), _index(basis, (2, 0))], [_index(basis, (1, 0))], [_index(basis, (0, 1))])
    split = {block.name: tuple(np.array(g) for g in groups)}
    restricted = restrict(compile_program(prog), split)
    assert restricted.complete and restricted.orders() == {block.name: (2, block.order)}
    cones = [c.order for c in restricted.compiled.problem.cones if c.kind is ConeKind.PSD_TRIANGLE]
    assert cones == [2, 1, 1]
    x_reduced = np.arange(1.0, restricted.compiled.problem.A.shape[1] + 1)
    q = smat(restricted.expand(x_reduced)[block.columns], block.order)
    one, square = _index(basis, (0, 0)), _index(basis, (2, 0))
    assert q[one, square] != 0 and q[one, _index(basis, (1, 0))] == 0 and q[_index(basis, (1, 0)), _index(basis, (0, 1))] == 0
    result = solve_program(prog, face=split)
    gram = result.gram(block)
    assert gram[one, _index(basis, (0, 1))] == 0.0 and gram[square, _index(basis, (1, 0))] == 0.0
    verification = verify_certificate(result)
    assert verification.verified, verification.reason
    assert verification.check("p").grams[0].order == block.order  # the whole Q: no row forced to 0
    assert result.outcome.face == {block.name: (2, block.order)}


def _scripted(bounds, searched):
    """A search whose kappa~ -> local bound is ``bounds`` (None: unverified); ``searched`` records the calls."""
    def search(kappa):
        searched.append(kappa)
        opts = CertificationOptions(kappa=kappa, horizon=1)
        bound = bounds[kappa]
        if bound is None:
            return LocalBarrierResult("A", "s", CertificateStatus.UNVERIFIED, "scripted", opts)
        constants = LocalConstants(bound, 1.0, kappa, 0.0, 0.0, 0.0, 0.0)
        return LocalBarrierResult("A", "s", CertificateStatus.VERIFIED, "scripted", opts, constants=constants,
                                  solve_s=1.0)
    return search


def test_the_ladder_stops_at_the_first_rung_no_better_than_the_last():
    searched = []
    best = climb([0.7, 0.8, 0.85, 0.9, 1.0], _scripted({0.7: 0.3, 0.8: None, 0.85: 0.2, 0.9: 0.25, 1.0: 0.01},
                                                        searched))
    assert searched == [0.7, 0.8, 0.85, 0.9]  # 0.9 is worse than 0.85: 1.0 is never searched
    assert best.verified and best.delta().value == pytest.approx(0.2) and best.options.decay == 0.85
    assert [r.kappa for r in best.rungs] == searched
    assert [r.status for r in best.rungs] == ["verified", "unverified", "verified", "verified"]
    assert best.rungs[1].delta_i is None and best.rungs[3].delta_i == pytest.approx(0.25)
    assert all(isinstance(r, LadderRung) and r.total_s == 1.0 for r in best.rungs if r.delta_i is not None)
    assert best.to_dict()["solver"]["rungs"][2]["delta_i"] == pytest.approx(0.2)
    searched.clear()
    none = climb([0.7, 0.8], _scripted({0.7: None, 0.8: None}, searched))
    assert searched == [0.7, 0.8] and not none.verified and len(none.rungs) == 2
