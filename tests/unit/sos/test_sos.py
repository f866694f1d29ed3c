"""SOS programs with known answers, round trips and the validator's ability to fail."""


import numpy as np
import pytest

from netbarrier import Polynomial, SOSProgramError, variables
from netbarrier.math.sets import Box, SemialgebraicSet
from netbarrier.solvers import SolverStatus
from netbarrier.solvers.fake import FakeSolver
from netbarrier.sos import SOSProgram, compile_program, solve_program
from netbarrier.conic import smat
from netbarrier.conic.problem import ConeKind
from netbarrier.sos.result import NoSolutionError
from netbarrier.validate.verify import CertificateStatus, VerificationSettings, verify_certificate


def motzkin():
    x, y = variables(("x", "y"))
    return x**4 * y**2 + x**2 * y**4 - 3 * x**2 * y**2 + 1


def test_motzkin_is_not_sos():
    prog = SOSProgram(("x", "y"))
    prog.add_sos(motzkin(), "motzkin")
    result = solve_program(prog)
    assert result.status is SolverStatus.INFEASIBLE
    assert verify_certificate(result).status is CertificateStatus.INFEASIBLE
    with pytest.raises(NoSolutionError):
        result.decisions


@pytest.mark.slow
def test_motzkin_times_sum_of_squares_is_verified_exactly():
    x, y = variables(("x", "y"))
    prog = SOSProgram(("x", "y"))
    con = prog.add_sos((x**2 + y**2 + 1) * motzkin(), "motzkin-product")
    result = solve_program(prog)
    assert result.status is SolverStatus.OPTIMAL
    # Newton polytope pruning keeps only the 9 monomials in conv(support)/2
    assert con.blocks[0].order == 9
    # real zeros at (+-1, +-1) make every Gram matrix singular: the float test must fail ...
    assert not verify_certificate(result, VerificationSettings(exact=False)).verified
    # ... and the exact re-check with facial reduction through those zeros succeeds
    verification = verify_certificate(result)
    assert verification.verified, verification.reason
    assert "4 rational zeros" in verification.check("motzkin-product").reason


def test_univariate_minimum_to_1e6():
    (x,) = variables(("x",))
    p = x**4 - 3 * x**2 + x + 5
    prog = SOSProgram(("x",))
    gamma = prog.new_scalar("gamma")
    prog.add_sos(p - gamma, "lower")
    prog.maximize(gamma)
    result = solve_program(prog)
    # exact minimum: the real root of p' = 4x^3 - 6x + 1 with the smallest p
    roots = np.roots([4, 0, -6, 1]).real
    exact = min(p.evaluate(roots[:, None]))
    verification = verify_certificate(result)
    assert verification.verified, verification.reason
    assert result.value(gamma) == pytest.approx(exact, abs=1e-6)
    assert result.value(gamma) <= exact + 1e-9  # a certified lower bound never exceeds the minimum
    assert result.objective == pytest.approx(result.value(gamma))


def test_constrained_problem_exact_answer():
    (x,) = variables(("x",))
    prog = SOSProgram(("x",))
    gamma = prog.new_scalar("gamma")
    con = prog.add_nonnegative_on(gamma - x, Box(("x",), [-1.0], [2.0]), "upper")
    prog.minimize(gamma)
    result = solve_program(prog)
    verification = verify_certificate(result)
    assert verification.verified, verification.reason
    assert 2.0 - 1e-9 <= result.value(gamma) <= 2.0 + 1e-5
    # the certificate mapped back to the original coordinate: gamma - x = s0 + s1 * g
    s0 = result.multipliers(con)[0][1]
    g1, s1 = result.multipliers(con)[1]
    rebuilt = s0 + s1 * g1
    assert rebuilt.equals(result.polynomial(gamma - x), atol=1e-7)
    assert g1.evaluate([[-1.0]])[0] == pytest.approx(0.0, abs=1e-12)


def test_equality_constrained_problem():
    # min x + y on the unit circle = -sqrt(2): x + y - gamma - lam (x^2 + y^2 - 1) SOS
    x, y = variables(("x", "y"))
    prog = SOSProgram(("x", "y"))
    gamma = prog.new_scalar("gamma")
    lam = prog.new_polynomial("lambda", prog.monomials(("x", "y"), 0))
    beta = prog.new_scalar("beta")
    prog.add_sos(x + y - gamma - lam * (x**2 + y**2 - 1), "circle")
    prog.add_equality(beta - 2 * gamma, "beta-is-twice-gamma")
    prog.maximize(beta)
    result = solve_program(prog)
    verification = verify_certificate(result)
    assert verification.verified, verification.reason
    assert result.value(gamma) == pytest.approx(-np.sqrt(2), abs=1e-5)
    assert result.value(beta) == pytest.approx(2 * result.value(gamma), abs=1e-8)
    assert result.value(lam) == pytest.approx(-1 / np.sqrt(2), abs=1e-4)


def random_program(rng):
    x, y = variables(("x", "y"))
    prog = SOSProgram(("x", "y"))
    a = prog.new_scalar("a", nonnegative=True)
    q = prog.new_polynomial("q", prog.monomials(("x", "y"), 2))
    prog.add_sos(q + 1.0 + float(rng.uniform(0.5, 2)) * (x**4 + y**4), "global")
    prog.add_nonnegative_on(a - q, Box(("x", "y"), [-1, -2], [1, 0.5]), "box")
    prog.add_inequality(3.0 - a, "a-at-most-3")
    prog.minimize(a + q.compose([x * 0, y * 0]))
    return prog, a, q


@pytest.mark.slow
def test_round_trip_with_fake_backend(rng):
    prog, a, q = random_program(rng)
    compiled = compile_program(prog)
    x = rng.normal(size=compiled.width)
    fake = FakeSolver(x=x)
    result = solve_program(prog, solver=fake, interior=False)
    assert fake.calls and fake.calls[0].A.shape == compiled.problem.A.shape
    assert result.value(a) == x[prog.blocks[0].start]
    block_q = prog.blocks[1]
    expected_q = Polynomial(prog.variables, block_q.basis, x[block_q.columns])
    assert result.polynomial(q).equals(expected_q)
    block = prog.sos_constraints[0].blocks[0]
    np.testing.assert_array_equal(result.gram(block), smat(x[block.columns], block.order))
    # random numbers are no certificate
    assert verify_certificate(result).status is CertificateStatus.UNVERIFIED


def test_round_trip_with_clarabel(rng):
    prog, a, q = random_program(rng)
    result = solve_program(prog)
    assert result.status is SolverStatus.OPTIMAL
    problem = result.compiled.problem
    x = result.output.x
    slack = problem.b - problem.A @ x
    for cone, rows in problem.cone_slices():
        if cone.kind is ConeKind.ZERO:
            assert np.abs(slack[rows]).max() < 1e-7
        elif cone.kind is ConeKind.NONNEGATIVE:
            assert slack[rows].min() > -1e-9
        else:
            assert np.linalg.eigvalsh(smat(slack[rows], cone.order))[0] > -1e-9
    verification = verify_certificate(result, rng=1)
    assert verification.verified, verification.reason
    # the same x through the fake backend recovers the same objects
    replay = solve_program(prog, solver=FakeSolver(x=x), interior=False)
    assert replay.value(a) == result.value(a)
    assert replay.polynomial(q).equals(result.polynomial(q))


def solved_motzkin_bound():
    prog = SOSProgram(("x", "y"))
    gamma = prog.new_scalar("gamma")
    x, y = variables(("x", "y"))
    prog.add_sos(motzkin() + x**6 + y**6 - gamma, "shifted")
    prog.maximize(gamma)
    return prog, solve_program(prog)


FLOAT_ONLY = VerificationSettings(exact=False)


def test_validator_rejects_corrupted_gram():
    prog, result = solved_motzkin_bound()
    assert verify_certificate(result, FLOAT_ONLY).verified
    x = result.output.x.copy()
    block = prog.sos_constraints[0].blocks[0]
    x[block.start] += 1e-3  # corrupt one diagonal Gram entry
    corrupted = solve_program(prog, solver=FakeSolver(x=x), interior=False)
    verification = verify_certificate(corrupted, FLOAT_ONLY)
    assert verification.status is CertificateStatus.UNVERIFIED
    assert "Gram" in verification.reason or "residual" in verification.reason


@pytest.mark.slow
def test_validator_rejects_a_bound_above_the_minimum_even_exactly():
    prog, result = solved_motzkin_bound()
    x = result.output.x.copy()
    x[prog.blocks[0].start] += 0.05  # claim gamma larger than the true minimum
    wrong = solve_program(prog, solver=FakeSolver(x=x), interior=False)
    for settings in (FLOAT_ONLY, VerificationSettings()):
        assert verify_certificate(wrong, settings).status is CertificateStatus.UNVERIFIED


def test_validator_rejects_truncated_solution():
    prog, result = solved_motzkin_bound()
    truncated = solve_program(prog, solver=FakeSolver(x=np.round(result.output.x, 2)), interior=False)
    verification = verify_certificate(truncated, FLOAT_ONLY)
    assert verification.status is CertificateStatus.UNVERIFIED


def test_almost_optimal_is_never_verified():
    prog, result = solved_motzkin_bound()
    fake = FakeSolver(x=result.output.x, status=SolverStatus.ALMOST_OPTIMAL)
    almost = solve_program(prog, solver=fake, interior=False)
    verification = verify_certificate(almost)
    assert verification.status is CertificateStatus.UNVERIFIED
    assert "not optimal" in verification.reason
    failed = solve_program(prog, solver=FakeSolver(x=None, status=SolverStatus.FAILURE), interior=False)
    assert verify_certificate(failed).status is CertificateStatus.SOLVER_FAILURE


def test_falsifier_catches_a_wrong_reference():
    prog = SOSProgram(("x",))
    (x,) = variables(("x",))
    gamma = prog.new_scalar("gamma")
    # the reference claims the constrained polynomial is gamma - x - 1, which is negative near x = 2
    prog.add_nonnegative_on(gamma - x, Box(("x",), [-1.0], [2.0]), "upper",
                            reference=lambda d: Polynomial.constant(d[0], ("x",)) - x - 1.0)
    prog.minimize(gamma)
    verification = verify_certificate(solve_program(prog))
    assert verification.status is CertificateStatus.UNVERIFIED


def test_falsifier_tolerance_is_relative_to_the_absolute_polynomial():
    from netbarrier.validate.verify import VerificationSettings, falsify

    prog = SOSProgram(("x",))
    (x,) = variables(("x",))
    gamma = prog.new_scalar("gamma")
    prog.add_nonnegative_on(gamma - x, Box(("x",), [-1.0], [1.0]), "upper")  # the box centre 0 is a sample
    prog.minimize(gamma)
    result = solve_program(prog)
    con, decisions = prog.sos_constraints[0], result.output.x
    # p = x^2 - s is most negative at x = 0, where |p|(|z|) = s: the default tol = 1e-9 fails the
    # sample exactly when -s < -1e-9 (1 + s)
    for shift, passes in ((5e-10, True), (2e-9, False)):
        low, at, ok = falsify(con, result, decisions, VerificationSettings(), 0, poly=x**2 - shift)
        assert low == -shift and at == (0.0,) and ok is passes
    # a negative tolerance is stricter than exact: nonnegative samples can fail too, so every one is checked
    strict = VerificationSettings(falsifier_tolerance=-0.5)
    assert falsify(con, result, decisions, strict, 0, poly=x**2 + 0.25)[2] is False  # 0.25 < 0.5 (1 + 0.25)
    assert falsify(con, result, decisions, strict, 0, poly=x**2 + 2.0)[2] is True


def test_bad_program_input():
    x, y = variables(("x", "y"))
    (w,) = variables(("w",))
    prog = SOSProgram(("x", "y"))
    with pytest.raises(SOSProgramError, match="program's variables"):
        prog.add_sos(w**2, "wrong-space")
    with pytest.raises(SOSProgramError, match="at least one monomial"):
        prog.new_polynomial("empty", np.zeros((0, 2), dtype=int))
    with pytest.raises(SOSProgramError, match="no inequalities"):
        prog.add_nonnegative_on(x**2, SemialgebraicSet(("x", "y")), "no-set")
    with pytest.raises(SOSProgramError, match="a set is required"):
        prog.add_nonnegative_on(x**2, None, "none")
    with pytest.raises(SOSProgramError, match="empty"):
        Box(("x",), [1.0], [0.0])
    with pytest.raises(SOSProgramError, match="already used"):
        prog.new_scalar("a")
        prog.new_scalar("a")
    with pytest.raises(SOSProgramError, match="even"):
        prog.add_nonnegative_on(x**2, Box(("x",), [0], [1]), "odd", multiplier_degree=3)
    with pytest.raises(SOSProgramError, match="odd"):
        prog.add_sos(x**3, "cubic")
    with pytest.raises(SOSProgramError, match="scalar"):
        prog.minimize(x)
