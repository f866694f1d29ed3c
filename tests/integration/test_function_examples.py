"""The two non-polynomial examples (SPEC 2.5.3, issue 30 item 5) run end to end: a verified grid bound, at
least the Monte Carlo witness's lower confidence limit (and its frequency), within a stated factor of it, the
SOS kinds and the tubes saying in one line why they do not apply."""

import io
import json
from contextlib import redirect_stdout
from pathlib import Path

import pytest

from netbarrier.interfaces.cli import main

ROOT = Path(__file__).resolve().parents[2]

# the bound over the witnessed frequency: measured 1.63 (pendulum) and 1.84 (unicycles); the examples' cell cap
# (not a time budget) ends the refinement, so every machine gets the same partition
FACTOR = 2.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pendulum", "unicycles"])
def test_the_function_example_has_a_verified_bound_above_its_monte_carlo(name, tmp_path):
    buffer = io.StringIO()
    with redirect_stdout(buffer):
        code = main(["run", str(ROOT / "examples" / f"{name}.toml"), "--out", str(tmp_path), "--json", "--quiet"])
    assert code == 0
    summary = json.loads(buffer.getvalue().strip().splitlines()[-1])
    sound = next(g for g in summary["guarantees"] if g["semantics"] == "sound-union")
    assert sound["status"] == "verified" and "grid" in sound["theorem"]
    bound, witness = sound["failure_probability_upper_bound"], sound["witness"]
    assert witness["lower_bound"] <= witness["frequency"] <= bound <= FACTOR * witness["frequency"]
    events = summary["monte_carlo"]["A"]["events"]
    assert events[sound["event_id"]]["frequency"] <= bound  # from random initial states: below the worst start
    report = (tmp_path / "report.md").read_text()
    assert "the SOS kinds need polynomial maps" in report and "the tube kinds need polynomial maps" in report
