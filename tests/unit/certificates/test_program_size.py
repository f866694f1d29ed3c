"""The barrier program's size, estimated from the polynomial maps before anything is built (issue 19 item 3)."""

import time
from math import comb
from pathlib import Path

import pytest

from netbarrier.certificates.barrier import barrier_program, estimate_program_size
from netbarrier.conic.memory import estimate_solver_memory, psd_block_memory
from netbarrier.errors import ProblemTooLarge
from netbarrier.interfaces.model_file import load_model, loads_model
from netbarrier.orchestration.pipeline import barrier_options, certify_approach
from netbarrier.sos.compile import compile_program

ROOT = Path(__file__).resolve().parents[3]
ACC = ROOT / "examples" / "acc_platoon.toml"


@pytest.mark.parametrize("approach, variables", [("A", 6), ("B", 5)])
@pytest.mark.parametrize("degree", [4, 8, 20])
def test_the_acc_estimate_is_the_full_half_degree_basis(approach, variables, degree):
    model = load_model(ACC)
    sub, est = model.subsystem("vehicle")
    ctrl = model.controller_of("vehicle", (), approach)
    size = estimate_program_size(sub, est, ctrl, approach, barrier_options(model, degree=degree))
    # x, xh, w, wh (A) or xh, wh, e (B: error-bounded measurement model); the ACC loop is affine
    assert (size.variables, size.degree, size.blocks) == (variables, degree, 1)
    assert size.gram_order == comb(variables + degree // 2, degree // 2)
    assert size.memory_bytes == psd_block_memory([size.gram_order])


def test_the_estimate_is_a_lower_bound_of_the_compiled_program():
    model = load_model(ACC)
    sub, est = model.subsystem("vehicle")
    ctrl = model.controller_of("vehicle", (), "A")
    opts = barrier_options(model, degree=4)
    size = estimate_program_size(sub, est, ctrl, "A", opts)
    compiled = compile_program(barrier_program(sub, est, ctrl, "A", opts).program)
    orders = [c.order for c in compiled.problem.cones if c.kind.name == "PSD_TRIANGLE"]
    assert size.gram_order >= max(orders) and size.memory_bytes <= estimate_solver_memory(compiled.problem)


def test_a_degree_that_cannot_fit_is_refused_before_anything_is_built(monkeypatch):
    monkeypatch.setenv("NETBARRIER_MEMORY_BUDGET", "8G")
    model = loads_model(ACC.read_text().replace("degree = 4", "degree = 20").replace("count = 1000", "count = 3"),
                        "acc20.toml")
    start = time.perf_counter()
    with pytest.raises(ProblemTooLarge) as caught:
        certify_approach(model, "A")
    assert time.perf_counter() - start < 2.0
    message = str(caught.value)
    assert message.startswith("certificate.degree = 20: the barrier program of type 'vehicle' (approach A)")
    assert "Gram block(s) of order 8008" in message and "budget of 8 GB (NETBARRIER_MEMORY_BUDGET=8G)" in message
