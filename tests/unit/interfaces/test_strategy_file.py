"""A grid strategy as a controller (SPEC 6.5, issue 31 item 3): ``synthesize --strategy-inputs`` writes the table
law, ``run --controller`` and ``verify --saved-controller`` recompute its bound from the model (a network of three
coupled subsystems: the union of SPEC 4.2), the Monte Carlo of the written table stays inside its bound, and a
table that does not fit the model exits 2 naming the file and the key."""

import json
import shutil

import pytest

from netbarrier.interfaces.cli import main
from netbarrier.interfaces.model_file import loads_model
from netbarrier.interfaces.strategy_file import is_table_controller, read_strategy_file

CHAIN = """
[model]
name = "scalar_chain"
horizon = 5
[types.cell]
states = ["x"]
inputs = ["u"]
internal_inputs = ["w"]
process_noise = ["n"]
dynamics = ["1.1*x + u + 0.05*w + n"]
internal_output = ["x"]
[types.cell.sets]
state = { lower = [-1.0], upper = [1.0] }
input = { lower = [-0.5], upper = [0.5] }
internal_input = { lower = [-1.0], upper = [1.0] }
initial = { lower = [-0.3], upper = [0.3] }
unsafe = [{ lower = [-1.0], upper = [-0.8] }, { lower = [0.8], upper = [1.0] }]
[types.cell.noise]
process = { kind = "gaussian", std = [0.25] }
[types.cell.estimator]
kind = "exact"
[network]
type = "cell"
count = 3
topology = "chain"
connection = { output = 0, input = 0 }
[certificate]
domain = "strict"
grid_max_cells = 60
strategy_inputs = 3
[simulation]
runs = 4000
seed = 7
"""


@pytest.fixture(scope="module")
def synthesized(tmp_path_factory):
    folder = tmp_path_factory.mktemp("strategy")
    model = folder / "chain.toml"
    model.write_text(CHAIN)
    out = folder / "ctrl"
    code = main(["synthesize", str(model), "--out", str(out), "--quiet"])
    return model, out, code


@pytest.fixture
def written(synthesized, tmp_path):
    """A fresh copy of the synthesized controller directory (each test may tamper with its own)."""
    model, out, code = synthesized
    copy = tmp_path / "ctrl"
    shutil.copytree(out, copy)
    return model, copy, code


def test_synthesize_writes_a_table_law_that_run_and_verify_recompute(written, capsys):
    model, out, code = written
    assert code == 0 and is_table_controller(out) and (out / "strategy.json").exists()
    claimed = json.loads((out / "strategy_certificate.json").read_text())
    assert claimed["subsystems"][0]["status"] == "verified" and claimed["subsystems"][0]["instances"] == 3
    delta = claimed["subsystems"][0]["bound"]
    assert claimed["bound"] == pytest.approx(min(1.0, 3 * delta), rel=1e-12)  # the union over the instances
    saved = read_strategy_file(out, loads_model(CHAIN, str(model)))
    assert len(saved.laws) == 1
    capsys.readouterr()
    assert main(["verify", str(model), "--saved-controller", str(out), "--json"]) == 0
    recomputed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert recomputed["bound"] == claimed["bound"]  # the same table, the same model: the same number
    assert main(["run", str(model), "--controller", str(out), "--json", "--out", str(out / "run")]) == 0
    run = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    mc = run["monte_carlo"]["events"]["unsafe_or_exit"]
    assert run["bound"] == claimed["bound"] and not run["contradicted"]
    assert mc["runs"] == 4000 and mc["frequency"] <= run["bound"]
    assert (out / "run" / "summary.json").exists()


def _tamper(out, change):
    data = json.loads((out / "strategy.json").read_text())
    change(data["subsystems"][0])
    (out / "strategy.json").write_text(json.dumps(data))


@pytest.mark.parametrize("change, key", [
    (lambda e: e["inputs"].__setitem__(0, [0.75]), "subsystems[0].inputs[0]: is [0.75], outside U"),
    (lambda e: e["table"].pop(), "subsystems[0].table: has 4 steps"),
    (lambda e: e["table"][2].pop(), "subsystems[0].table[2]"),
    (lambda e: e["table"][1].__setitem__(0, 9), "subsystems[0].table[1]: has an index outside inputs"),
    (lambda e: e["partition"][0].remove(0.8), "subsystems[0].partition: does not fit the model"),
    (lambda e: e["partition"].append([0.0, 1.0]), "subsystems[0].partition: does not fit the model: it has 2"),
    (lambda e: e.__setitem__("observed", ["x_hat"]), "subsystems[0].observed"),
    (lambda e: e.__setitem__("type", "car"), "subsystems[0].type"),
], ids=["input-outside-U", "steps", "cells", "index", "unsafe-face", "dimension", "observed", "type"])
def test_a_tampered_table_exits_2_naming_the_file_and_the_key(written, capsys, change, key):
    model, out, _ = written
    _tamper(out, change)
    capsys.readouterr()
    for command in (["verify", str(model), "--saved-controller", str(out)], ["run", str(model), "--controller",
                                                                              str(out), "--quiet"]):
        assert main(command) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "strategy.json: " + key in err, err


@pytest.mark.parametrize("line, message", [
    ("strategy_inputs = 0", "certificate.strategy_inputs"),
    ('strategy_inputs = "five"', "certificate.strategy_inputs"),
])
def test_a_bad_strategy_inputs_key_exits_2_naming_it(tmp_path, capsys, line, message):
    model = tmp_path / "bad.toml"
    model.write_text(CHAIN.replace("strategy_inputs = 3", line))
    assert main(["synthesize", str(model), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    model.write_text(CHAIN)
    assert main(["synthesize", str(model), "--strategy-inputs", "0", "--quiet"]) == 2
    assert "--strategy-inputs" in capsys.readouterr().err


@pytest.mark.slow
def test_for_an_affine_subsystem_the_designed_law_and_the_strategy_are_judged_and_the_better_written(tmp_path,
                                                                                                    capsys):
    text = CHAIN.replace('internal_inputs = ["w"]\n', "").replace(" + 0.05*w", "") \
        .replace('internal_input = { lower = [-1.0], upper = [1.0] }\n', "") \
        .replace('process_noise = ["n"]', 'process_noise = ["n"]\nmeasurement_noise = ["m"]\nmeasurement = ["x + m"]') \
        .replace('kind = "exact"', 'kind = "luenberger"\ngain = [[0.8]]') \
        .replace('process = { kind = "gaussian", std = [0.25] }',
                 'process = { kind = "gaussian", std = [0.1] }\nmeasurement = { kind = "gaussian", std = [0.05] }') \
        .replace('topology = "chain"\nconnection = { output = 0, input = 0 }', 'topology = "none"') \
        .replace("count = 3", "count = 1").replace("grid_max_cells = 60", "grid_max_cells = 300")
    model = tmp_path / "estimated.toml"
    model.write_text(text)
    out = tmp_path / "ctrl"
    assert main(["synthesize", str(model), "--out", str(out), "--seconds-per-type", "5", "--budget", "5",
                 "--runs", "500", "--quiet"]) == 0
    judged = json.loads((out / "strategy_certificate.json").read_text())
    strategy, affine = judged["bound"], judged["affine"]["bound"]
    assert affine is not None and judged["subsystems"][0]["status"] in ("verified", "no-useful-bound")
    assert judged["written"] == ("affine" if strategy is None or affine < strategy else "strategy")
    assert is_table_controller(out) == (judged["written"] == "strategy")


@pytest.mark.slow
def test_a_heterogeneous_network_gets_one_table_per_distinct_subsystem_and_their_union(tmp_path, capsys):
    text = CHAIN.replace('process_noise = ["n"]', 'process_noise = ["n"]\nparameters = { c = 0.05 }') \
        .replace("0.05*w", "c*w").replace("count = 3", "count = 2") \
        .replace("[certificate]", '[network.random_parameters]\nseed = 3\nc = { distribution = "uniform", lower = '
                                  '0.0, upper = 0.1 }\n[certificate]')
    model = tmp_path / "mixed.toml"
    model.write_text(text)
    out = tmp_path / "ctrl"
    assert main(["synthesize", str(model), "--out", str(out), "--runs", "0", "--quiet"]) == 0
    entries = json.loads((out / "strategy.json").read_text())["subsystems"]
    assert len(entries) == 2 and entries[0]["parameters"] != entries[1]["parameters"]
    claimed = json.loads((out / "strategy_certificate.json").read_text())
    assert claimed["bound"] == pytest.approx(sum(s["bound"] for s in claimed["subsystems"]), rel=1e-12)
    capsys.readouterr()
    assert main(["verify", str(model), "--saved-controller", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["bound"] == claimed["bound"]


def test_the_simulator_applies_the_written_table_at_the_cell_of_the_estimate(written):
    """Every recorded input is the table's entry at that step and at the cell of the recorded state, or the
    declared outside input once the state has left X (what the certificate counts as a failure)."""
    import numpy as np

    from netbarrier.analysis.simulate import simulate
    from netbarrier.models.table_law import TableController

    model_path, out, _ = written
    model = loads_model(CHAIN, str(model_path))
    saved = read_strategy_file(out, model)
    (key, law), = saved.laws.items()
    controllers = {key: TableController((), "strategy", True, table=law)}
    network = model.with_controllers("strategy", controllers).network("strategy")
    name = network.instances[1].name
    mc = simulate(network, 200, model.horizon, rng=5, record=name, record_runs=50)
    x, u = mc.states[:, :-1, 0], mc.inputs[:, :, 0]
    for k in range(model.horizon):
        inside = (x[:, k] >= -1.0) & (x[:, k] <= 1.0)
        expected = law.lookup(k, [x[:, k]])[0]
        assert np.array_equal(u[:, k], expected)
        assert np.all(u[~inside, k] == law.outside[0])
        assert np.all(np.isin(u[inside, k], law.inputs[k, :, 0]))
