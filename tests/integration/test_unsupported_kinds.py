"""Valid models that a kind or the Monte Carlo cannot handle (issue 19): a reason in the result, never a crash."""

import json

import pytest

from netbarrier.interfaces.cli import main
from netbarrier.interfaces.model_file import loads_model
from netbarrier.orchestration.runner import RunOptions, run

MOMENTS = """
[model]
name = "moments"
horizon = 10

[types.s]
states = ["x"]
inputs = ["u"]
internal_inputs = ["w"]
process_noise = ["n1"]
measurement_noise = ["m"]
dynamics = ["0.9*x + 0.01*w + u + n1"]
internal_output = ["x"]
measurement = ["x + m"]

[types.s.sets]
state = { lower = [-2.0], upper = [2.0] }
input = { lower = [-1.0], upper = [1.0] }
internal_input = { lower = [-2.0], upper = [2.0] }
initial = { lower = [-0.5], upper = [0.5] }
unsafe = [ { lower = [-2.0], upper = [-1.5] }, { lower = [1.5], upper = [2.0] } ]

[types.s.noise]
process = { kind = "moments", moments = [{index = [1], value = 0.0}, {index = [2], value = 1e-4},
                                         {index = [3], value = 0.0}, {index = [4], value = 3e-8}] }
measurement = { kind = "gaussian", std = [0.01] }

[types.s.estimator]
kind = "luenberger"
gain = [[0.5]]

[types.s.controllers]
A = ["-0.2*x_hat"]

[network]
type = "s"
count = 3
prefix = "s"
topology = "chain"
connection = { output = 0, input = 0 }

[certificate]
approaches = ["A"]
degree = 2
kinds = ["barrier", "tube"]
kappa = 0.95
rho_bound = 1e-3
alpha = 1e-5
domain = "strict"

[simulation]
runs = 20
seed = 1
"""


def test_a_moment_table_model_keeps_its_certificate_and_says_why_nothing_was_simulated():
    result = run(loads_model(MOMENTS, "moments.toml"), RunOptions(witness_seconds=1.0))
    sound = result.reports[0].guarantees[0]
    assert sound.status == "verified" and 0 < sound.failure_bound < 1  # the barrier needs only the moments
    assert result.monte_carlo == {} and result.exit_status == 0
    warnings = result.guarantees[0].guarantee.warnings
    skipped = [w for w in warnings if w.startswith("Monte Carlo skipped: ")]
    assert len(skipped) == 1 and "moment table without samples" in skipped[0]
    tube = [w for w in warnings if w.startswith("tube: skipped, the tube kind does not apply")]
    assert len(tube) == 1 and "no tail formula" in tube[0]
    assert result.guarantees[0].witness is None
    back = type(result).from_json(result.to_json())  # the reasons survive the one serialisation
    assert back.guarantees[0].guarantee.warnings == warnings


@pytest.mark.slow
def test_the_cli_runs_a_moment_table_model_to_its_json_line(tmp_path, capsys):
    path = tmp_path / "moments.toml"
    path.write_text(MOMENTS)
    code = main(["run", str(path), "--out", str(tmp_path / "out"), "--json", "--quiet", "--no-cache"])
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0 and data["monte_carlo"] == {}
    assert any(w.startswith("Monte Carlo skipped: ") for w in data["guarantees"][0]["warnings"])
    assert "Monte Carlo skipped" in (tmp_path / "out" / "report.md").read_text()


def test_a_tube_named_alone_for_a_moment_table_model_is_refused_naming_the_key(tmp_path, capsys):
    path = tmp_path / "moments_tube.toml"
    path.write_text(MOMENTS.replace('kinds = ["barrier", "tube"]', 'kinds = ["tube"]'))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-cache", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'certificate.kinds = ["tube"]' in err[0] and "no tail formula" in err[0]
