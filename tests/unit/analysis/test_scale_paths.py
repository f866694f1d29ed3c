"""Issue 19: the passes over a large network do their per-subsystem work once per distinct subsystem."""

from pathlib import Path

from netbarrier.analysis import published
from netbarrier.analysis.witness import find_witness
from netbarrier.interfaces.model_file import loads_model
from netbarrier.theory.events import Event

ACC = (Path(__file__).resolve().parents[3] / "examples" / "acc_platoon.toml").read_text()


def platoon(count):
    return loads_model(ACC.replace("count = 1000 ", f"count = {count} "), "acc.toml")


def test_the_paper_case_study_check_linearises_once_per_distinct_subsystem(monkeypatch):
    from netbarrier.models import systems

    calls = []
    real = systems.linearize
    monkeypatch.setattr(systems, "linearize", lambda sub, *a: calls.append(sub) or real(sub, *a))
    assert published.is_paper_case_study(platoon(2000).network("A")) and len(calls) == 1


def test_a_large_network_searches_with_fewer_runs_and_says_where_it_is():
    net = platoon(50).network("A")
    lines = []
    w = find_witness(net, 3, Event.SOME_UNSAFE, runs=20, search_runs=200, budget=2, max_vertices=2,
                     max_instance_runs=1000, progress=lines.append)
    assert w.search_runs == 20 and w.runs == 20  # 1000 // 50 instances; the final runs are not cut
    assert len(lines) == 2 and "2 vertices of I0" in lines[0] and "20 runs of 50 instances" in lines[0]
    assert "20 fresh runs" in lines[1]
    small = find_witness(net, 3, Event.SOME_UNSAFE, runs=5, search_runs=200, budget=0, max_vertices=1,
                         max_instance_runs=100)
    assert small.search_runs == 10  # never below MIN_SEARCH_RUNS
    assert find_witness(net, 3, Event.SOME_UNSAFE, runs=5, search_runs=30, budget=0, max_vertices=1,
                        max_instance_runs=None).search_runs == 30
