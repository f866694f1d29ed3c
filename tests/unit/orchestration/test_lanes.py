"""Side-by-side approaches (netbarrier.orchestration.lanes): order, local arguments, errors, and a run
whose approaches run side by side gives the same certified numbers as the serial run."""

import operator
from pathlib import Path

import pytest

from netbarrier.orchestration.lanes import Call, Lanes
from netbarrier.orchestration.runner import approaches_side_by_side

ROOT = Path(__file__).resolve().parents[3]


def test_one_lane_runs_every_call_here_with_its_local_arguments():
    seen = []

    def record(value, tag=None):
        seen.append((value, tag))
        return value * 2

    with Lanes(1) as lanes:
        assert lanes.map([Call(record, (1,), local={"tag": "a"}), Call(record, (2,), local={"tag": "b"})]) == [2, 4]
    assert seen == [(1, "a"), (2, "b")]


@pytest.mark.slow
def test_two_lanes_keep_the_order_and_raise_a_worker_error_here():
    with Lanes(2) as lanes:
        assert not lanes.is_local(1) and lanes.is_local(2)
        assert lanes.map([Call(operator.add, (1, 2)), Call(operator.mul, (3, 4)), Call(pow, (2, 5))]) == [3, 12, 32]
        with pytest.raises(ZeroDivisionError):
            lanes.map([Call(operator.add, (1, 2)), Call(operator.truediv, (1, 0))])


def test_side_by_side_only_when_the_local_pool_would_idle():
    from netbarrier.interfaces.model_file import load_model

    one_type = load_model(ROOT / "examples" / "acc_platoon_estimated.toml")  # 1 distinct subsystem
    assert approaches_side_by_side(one_type, ("A", "B"), jobs=2)
    assert not approaches_side_by_side(one_type, ("A", "B"), jobs=1)
    assert not approaches_side_by_side(one_type, ("A",), jobs=2)
    assert not approaches_side_by_side(one_type, ("A", "B"), jobs=2, cluster="tcp://127.0.0.1:1")


@pytest.mark.slow
def test_a_side_by_side_run_certifies_what_the_serial_run_certifies():
    from netbarrier.interfaces.model_file import loads_model
    from netbarrier.orchestration.runner import RunOptions, run

    text = (ROOT / "examples" / "acc_platoon_estimated.toml").read_text().replace("count = 1000", "count = 3") \
        .replace('kinds = ["barrier", "tube"]', 'kinds = ["tube"]')  # the tube alone: no SDP, a shorter test
    model = loads_model(text, "three vehicles")
    serial = run(model, RunOptions(jobs=1, runs=50, witness_seconds=1.0))
    side = run(model, RunOptions(jobs=2, runs=50, witness_seconds=1.0))
    assert serial.approaches == side.approaches and len(serial.approaches) == 2
    # the same certificates, the same seeds: the same numbers (the witnesses included), in either process
    assert [_untimed(g.to_dict()) for g in serial.guarantees] == [_untimed(g.to_dict()) for g in side.guarantees]
    assert serial.monte_carlo == side.monte_carlo


def _untimed(value):
    """``value`` without its timings (seconds differ from run to run)."""
    if isinstance(value, dict):
        return {k: _untimed(v) for k, v in value.items() if k not in ("timings", "seconds")}
    if isinstance(value, (list, tuple)):
        return [_untimed(v) for v in value]
    return value


def test_lanes_whose_workers_cannot_start_run_every_call_here():
    lanes = Lanes(2)
    lanes.pool.shutdown()  # a pool that refuses work, as where processes cannot be spawned
    assert lanes.map([Call(operator.add, (1, 2)), Call(operator.mul, (3, 4))]) == [3, 12]
    assert not lanes.side_by_side and lanes.is_local(1)
    lanes.close()
