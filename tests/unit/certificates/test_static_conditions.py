"""Issue 23: the memoised first part of a barrier program (certificates.barrier.static_conditions).

Every vehicle of the heterogeneous platoon shares the conditions that read no dynamics; the
memoised program must be the fresh one bit for bit, and vehicles with other parameters (or other
options) must still get their own programs."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from netbarrier.certificates.barrier import barrier_program, frame, static_conditions
from netbarrier.interfaces.model_file import loads_model
from netbarrier.orchestration.pipeline import barrier_options, local_problems
from netbarrier.sos.compile import compile_program

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def vehicles():
    text = (ROOT / "examples" / "platoon_heterogeneous.toml").read_text().replace("count = 1000 ", "count = 3 ")
    model = loads_model(text, "platoon_heterogeneous (N = 3)")
    problems = local_problems(model, "A", barrier_options(model))
    assert len(problems) == 3
    return problems


def _image(prog):
    """Every bit of the compiled conic problem and the block layout."""
    c = compile_program(prog).problem
    return (c.A.shape, c.A.indptr.tobytes(), c.A.indices.tobytes(), c.A.data.tobytes(), c.b.tobytes(),
            c.q.tobytes(), tuple((cone.kind, cone.dim) for cone in c.cones), c.objective_offset,
            tuple((b.name, b.kind, b.start, b.size) for b in prog.blocks))


def _build(p, memoised, **kw):
    return barrier_program(p.subsystem, p.estimator, p.controller, p.approach, p.options, memoised=memoised, **kw)


@pytest.mark.parametrize("extra", [{}, {"drop": "A3.1"}, {"only": "A2"}])
def test_memoised_programs_are_the_fresh_ones_bit_for_bit(vehicles, extra):
    for p in vehicles + vehicles:  # the second round hits the memo
        built, fresh = _build(p, True, **extra), _build(p, False, **extra)
        assert _image(built.program) == _image(fresh.program)
        for a, b in ((built.barrier, fresh.barrier), (built.rho, fresh.rho)):
            assert a.exponents.tobytes() == b.exponents.tobytes() and (a.linear != b.linear).nnz == 0
        decisions = np.linspace(-1.0, 1.0, built.program.width)
        ref, ref_fresh = built.program.sos_constraints[-1].reference, fresh.program.sos_constraints[-1].reference
        if ref is not None:
            assert ref(decisions).coefficients.tobytes() == ref_fresh(decisions).coefficients.tobytes()


def test_vehicles_with_other_parameters_get_other_programs(vehicles):
    images = [_image(_build(p, True).program) for p in vehicles]
    assert len({img[3] for img in images}) == 3  # tau and sigma enter A4: three different A matrices
    first = [static_conditions(frame(p.subsystem, p.estimator, p.controller, p.approach, p.options), p.options)[0]
             for p in vehicles]
    assert len({_image(prog) for prog in first}) == 1  # ... while the part without dynamics is shared


def test_other_options_or_sets_miss_the_memo(vehicles):
    p = vehicles[0]
    f = frame(p.subsystem, p.estimator, p.controller, p.approach, p.options)
    base = _image(static_conditions(f, p.options)[0])
    for opts in (replace(p.options, alpha=2e-5), replace(p.options, rho_bound=5e-8), replace(p.options, unsafe_level=0.5)):
        memo, fresh = static_conditions(f, opts)[0], static_conditions(f, opts, memoised=False)[0]
        assert _image(memo) == _image(fresh) != base
    region = f.unsafe[0][1]
    moved = replace(region, upper=region.upper + np.array([0.0, 0.0, 0.0, 0.25]))
    g = replace(f, unsafe=((f.unsafe[0][0], moved),) + f.unsafe[1:])
    assert _image(static_conditions(g, p.options)[0]) == _image(static_conditions(g, p.options, memoised=False)[0]) != base


def test_the_shared_part_is_read_only_and_restored_programs_are_independent(vehicles):
    p = vehicles[0]
    f = frame(p.subsystem, p.estimator, p.controller, p.approach, p.options)
    one, (barrier, *_) = static_conditions(f, p.options)
    two, _ = static_conditions(f, p.options)
    with pytest.raises(ValueError):
        barrier.constant[0] = 1.0
    with pytest.raises(ValueError):
        one.sos_constraints[0].expression.linear.data[0] = 1.0
    one.add_inequality(barrier * 0.0 + 1.0, "extra")
    assert len(two.inequalities) + 1 == len(one.inequalities) and "extra" not in [c.name for c in two.inequalities]
    assert _image(static_conditions(f, p.options)[0]) == _image(two)
