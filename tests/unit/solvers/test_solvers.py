"""Backend adapters agree on reference problems; unknown solvers are refused."""

import numpy as np
import pytest

from netbarrier import SolverUnavailableError, variables
from netbarrier.math.sets import Box
from netbarrier.solvers import available_solvers, get_backend
from netbarrier.solvers.scs_backend import lower_from_upper
from netbarrier.sos import SOSProgram, solve_program
from netbarrier.validate.verify import verify_certificate


def bound_program():
    x, y = variables(("x", "y"))
    prog = SOSProgram(("x", "y"))
    gamma = prog.new_scalar("gamma")
    prog.add_sos(x**4 + y**4 - 3 * x**2 * y + x + 5 - gamma, "lower")
    prog.add_nonnegative_on(x**2 + 2 - gamma * 0.5, Box(("x", "y"), [-1, 0], [2, 1]), "box")
    prog.maximize(gamma)
    return prog, gamma


def test_scs_agrees_with_clarabel():
    assert "scs" in available_solvers()
    values = {}
    for name in ("clarabel", "scs"):
        prog, gamma = bound_program()
        result = solve_program(prog, solver=name)
        values[name] = result.value(gamma)
        if name == "clarabel":
            assert verify_certificate(result).verified
    assert values["scs"] == pytest.approx(values["clarabel"], rel=1e-5)


def test_scs_triangle_permutation():
    # lower-triangle column-major (0,0),(1,0),(2,0),(1,1),(2,1),(2,2) -> upper indices
    assert lower_from_upper(3).tolist() == [0, 1, 3, 2, 4, 5]


def test_unknown_solver_is_refused():
    with pytest.raises(SolverUnavailableError, match="unknown solver"):
        get_backend("sedumi")
    prog, _ = bound_program()
    with pytest.raises(SolverUnavailableError):
        solve_program(prog, solver=object())


def test_sdpa_reduction_round_trip():
    """The SDPAP standard form reproduces the neutral problem (no SDPA needed)."""
    from netbarrier.solvers.sdpa_backend import reduce

    x, y = variables(("x", "y"))
    prog = SOSProgram(("x", "y"))
    gamma = prog.new_scalar("gamma", nonnegative=True)
    prog.add_sos(x**4 + y**4 - 3 * x**2 * y + x + 5 - gamma, "lower")
    prog.add_nonnegative_on(x**2 + 2 - gamma * 0.5, Box(("x", "y"), [-1, 0], [2, 1]), "box")
    prog.maximize(gamma)
    result = solve_program(prog, interior=False)
    big_a, big_b, c, (free, nonneg, sizes), T = reduce(result.compiled.problem)
    assert nonneg == 1 and len(sizes) == len([b for b in prog.blocks if b.kind == "gram"])
    lifted = np.linalg.lstsq(T.toarray(), result.output.x, rcond=None)[0]
    np.testing.assert_allclose(T @ lifted, result.output.x, atol=1e-12)
    np.testing.assert_allclose(big_a @ lifted, big_b, atol=1e-7)
    assert c @ lifted == pytest.approx(result.compiled.problem.q @ result.output.x)


def test_mosek_data_layout_and_refusal():
    from netbarrier.solvers import mosek_backend

    # coefficients on vec(X) (column-major) -> symmetric lower-triangle A_bar
    i, j, v = mosek_backend.lower_triangle_entries(np.array([1.0, 2.0, 3.0, 4.0]), 2)
    assert (i.tolist(), j.tolist(), v.tolist()) == ([0, 1, 1], [0, 0, 1], [1.0, 2.5, 4.0])
    full = mosek_backend._symmetric_from_lower(np.array([1.0, 2.0, 3.0]), 2)
    np.testing.assert_array_equal(full, [[1.0, 2.0], [2.0, 3.0]])
    reason = mosek_backend.unavailable_reason()
    if reason is not None:  # not installed or not licensed here: refused with the reason, never a traceback
        with pytest.raises(SolverUnavailableError, match="mosek|MOSEK"):
            get_backend("mosek")


def test_inaccurate_infeasibility_is_not_infeasible():
    from netbarrier.conic.contract import SolverStatus
    from netbarrier.solvers.clarabel_backend import STATUS_MAP as CLARABEL
    from netbarrier.solvers.scs_backend import STATUS_MAP as SCS

    assert CLARABEL["AlmostPrimalInfeasible"] is SolverStatus.ALMOST_INFEASIBLE
    assert CLARABEL["AlmostDualInfeasible"] is SolverStatus.ALMOST_UNBOUNDED
    assert SCS[-7] is SolverStatus.ALMOST_INFEASIBLE and SCS[-6] is SolverStatus.ALMOST_UNBOUNDED
    assert not SolverStatus.ALMOST_INFEASIBLE.has_solution
