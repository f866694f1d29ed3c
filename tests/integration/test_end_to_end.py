"""CLI end to end on a reduced platoon (N = 5): exit codes, JSON, reports, save/verify round trip."""

import json
from pathlib import Path

import pytest

from netbarrier.interfaces.cli import main

ROOT = Path(__file__).resolve().parents[2]
ACC_TEXT = (ROOT / "examples" / "acc_platoon.toml").read_text()


@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "acc5.toml"
    path.write_text(ACC_TEXT.replace("count = 1000", "count = 5").replace("runs = 1000", "runs = 200")
                    .replace('domain = "strict"', 'domain = "assumed"'))
    return path


@pytest.fixture(scope="module")
def run_output(small_model, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    import io
    from contextlib import redirect_stdout

    buffer = io.StringIO()
    with redirect_stdout(buffer):
        code = main(["run", str(small_model), "--out", str(out), "--json", "--quiet"])
    return code, json.loads(buffer.getvalue().strip().splitlines()[-1]), out


@pytest.mark.slow
def test_run_exit_code_and_summary_keys(run_output):
    code, data, _ = run_output
    sound_b = next(g for g in data["guarantees"] if g["approach"] == "B" and g["semantics"] == "sound-union")
    assert sound_b["status"] == "no-useful-bound"  # the paper's initial estimate: theta_i = 1
    assert code == 1  # A is certified, B is not: exit 0 needs every approach (issue 33 item 9)
    for key in ("model", "approach", "guarantees", "subsystems", "monte_carlo", "published", "timings"):
        assert key in data
    assert data["approach"] == ["A", "B"]
    semantics = {(g["approach"], g["semantics"]) for g in data["guarantees"]}
    assert semantics == {("A", "sound-union"), ("A", "paper-max"), ("B", "sound-union"), ("B", "paper-max")}
    for g in data["guarantees"]:
        assert isinstance(g["event"], str) and g["status"] and isinstance(g["warnings"], list)
        if g["semantics"] == "paper-max":
            assert any("NOT a sound guarantee" in w for w in g["warnings"])
    sound_a = next(g for g in data["guarantees"] if g == g and g["approach"] == "A" and g["semantics"] == "sound-union")
    assert sound_a["status"] == "verified" and 0 < sound_a["safety_probability_lower_bound"] < 1
    assert sound_a["delta"] == pytest.approx(5 * data["subsystems"][0]["delta_i"], rel=1e-9)
    assert data["published"]["implied_safety_A"] == pytest.approx(0.87124, abs=1e-5)
    for block in data["monte_carlo"].values():
        assert block["runs"] == 200 and "some_unsafe" in block["events"]
        assert all(not c["contradicted"] for c in block["contradictions"])


@pytest.mark.slow
def test_report_files_name_each_guarantee(run_output):
    _, _, out = run_output
    text = (out / "report.md").read_text()
    assert "sound-union" in text and "paper-max" in text and "87.12" in text
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "sound-union" in html
    assert (out / "trajectories_A.png").stat().st_size > 10_000


def test_synthesize_verify_round_trip(small_model, tmp_path, capsys):
    assert main(["synthesize", "--no-design", str(small_model), "--out", str(tmp_path), "--approach", "A", "--quiet"]) == 0
    saved = json.loads((tmp_path / "certificates.json").read_text())
    assert saved["certificates"][0]["status"] == "verified"
    assert main(["verify", str(tmp_path / "certificates.json"), str(small_model)]) == 0
    assert "verified" in capsys.readouterr().out
    # a tampered certificate (gamma claimed too small) must not verify
    saved["certificates"][0]["gamma"] *= 0.5
    (tmp_path / "tampered.json").write_text(json.dumps(saved))
    assert main(["verify", str(tmp_path / "tampered.json"), str(small_model)]) == 1


@pytest.mark.slow
def test_a_tube_certificate_is_saved_and_recomputed_by_verify(tmp_path, capsys):
    """Issue 33 item 2: ``synthesize --no-design`` on the estimated platoon (the tube meets the target, so the
    local searches are skipped) saved nothing to verify; the network tube is saved and recomputed now."""
    text = (ROOT / "examples" / "acc_platoon_estimated.toml").read_text().replace("count = 1000", "count = 3")
    model = tmp_path / "estimated.toml"
    model.write_text(text)
    assert main(["synthesize", "--no-design", str(model), "--out", str(tmp_path), "--quiet"]) == 0
    saved = json.loads((tmp_path / "certificates.json").read_text())
    assert [e["kind"] for e in saved["certificates"]] == ["tube", "tube"]
    assert all(e["status"] == "verified" and 0 < e["bound"] < 1e-6 for e in saved["certificates"])
    capsys.readouterr()
    assert main(["verify", str(tmp_path / "certificates.json"), str(model)]) == 0
    out = capsys.readouterr().out
    assert out.count("(tube): verified: recomputed from the model") == 2
    saved["certificates"][0]["bound"] = 1e-30  # a claim below what the model gives
    (tmp_path / "tampered.json").write_text(json.dumps(saved))
    assert main(["verify", str(tmp_path / "tampered.json"), str(model)]) == 1
    assert "network A (tube): unverified: the saved bound 1e-30 is below" in capsys.readouterr().out


def test_bound_calculator_hand_value(capsys):
    assert main(["bound", "--gamma", "0.12", "--lambda", "1", "--kappa", "0.95", "--psi", "0.001",
                 "--horizon", "10"]) == 0
    out = capsys.readouterr().out
    assert "delta 0.12876" in out and "Theorem 3.3" in out


def test_bad_input_paths_exit_2_without_traceback(small_model, tmp_path, capsys):
    (tmp_path / "bad.json").write_text("{not json")
    (tmp_path / "other.json").write_text(json.dumps({"netbarrier_certificates": 1, "certificates": [
        {"type": "truck", "parameters": [], "approach": "A", "status": "verified"}]}))
    cases = [["run", str(tmp_path / "missing.toml")], ["run", str(ROOT / "README.md")],
             ["verify", str(tmp_path / "bad.json"), str(small_model)],
             ["verify", str(tmp_path / "other.json"), str(small_model)],
             ["simulate", str(tmp_path / "missing.toml")], ["synthesize", str(tmp_path / "x.toml")]]
    for argv in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.strip().count("\n") == 0 and "Traceback" not in err, err


def test_readme_python_equivalent(small_model):
    """The README's first command (install + run on the example), as Python, on the small model."""
    from netbarrier.interfaces.model_file import load_model
    from netbarrier.orchestration.pipeline import certify_approach
    from netbarrier.analysis.simulate import simulate

    model = load_model(small_model)
    report = certify_approach(model, "A", "assumed")
    assert report.any_verified()
    mc = simulate(model.network("A"), 50, model.horizon, rng=0)
    assert mc.runs == 50


@pytest.mark.slow
def test_heterogeneous_parallel_equals_serial(tmp_path):
    from netbarrier.interfaces.model_file import load_model
    from netbarrier.orchestration.pipeline import certify_approach

    text = ACC_TEXT.replace("count = 1000", "count = 3").replace("kappa = 0.95", "kappa = [0.9, 1.0]")
    text += "\n[network.overrides.car2]\nparameters = { tau = 0.02 }\n"
    path = tmp_path / "hetero.toml"
    path.write_text(text)
    model = load_model(path)
    assert len(model.distinct_subsystems()) == 2 and model.certificate.kappa == (0.9, 1.0)
    serial = certify_approach(model, "A", "assumed", jobs=1)
    parallel = certify_approach(model, "A", "assumed", jobs=2)
    for (_, p1, c1, r1), (_, p2, c2, r2) in zip(serial.locals, parallel.locals):
        assert (p1, c1) == (p2, c2) and r1.status == r2.status
        assert r1.constants.initial_level == r2.constants.initial_level
    assert serial.guarantees[0].delta == parallel.guarantees[0].delta


def test_sound_composition_refuses_an_uncovered_edge(tmp_path):
    from netbarrier.interfaces.model_file import load_model
    from netbarrier.orchestration.pipeline import certify_approach

    text = ACC_TEXT.replace("count = 1000", "count = 3").replace(
        "internal_input = { lower = [-2.0], upper = [3.0] }", "internal_input = { lower = [-1.0], upper = [1.0] }")
    path = tmp_path / "narrow.toml"
    path.write_text(text)
    report = certify_approach(load_model(path), "A", "assumed")
    sound = next(g for g in report.guarantees if g.semantics == "sound-union")
    assert sound.status == "refused" and sound.safety_probability_lower_bound is None
    assert any("edge car1 -> car2" in w for w in sound.warnings)


@pytest.mark.slow
@pytest.mark.parametrize("example, status", [("acc_platoon_estimated", 0), ("acc_platoon", 1), ("ring_road", 0),
                                             ("room_temperature", 0)])  # ring and rooms: the tube, the grid
def test_the_bundled_examples_exit_0_exactly_when_they_have_a_guarantee(example, status):
    from netbarrier.interfaces.model_file import load_model
    from netbarrier.orchestration.runner import RunOptions, run

    result = run(load_model(ROOT / "examples" / f"{example}.toml"), RunOptions(runs=100, witness_seconds=1))
    assert result.exit_status == status
    assert result.has_guarantee == (status == 0)
    if status == 0:  # every certified example gets a small bound (platoon and ring: the tube; rooms: the grid)
        sound = next(g for g in result.guarantees if g.sound and g.verified)
        assert sound.failure_probability_upper_bound < 1e-6


ARCH_COMP = sorted((ROOT / "examples" / "arch_comp").glob("*.toml"))


@pytest.mark.parametrize("path", ARCH_COMP, ids=[p.stem for p in ARCH_COMP])
def test_the_arch_comp_models_load_and_name_their_source_and_deviations(path, capsys):
    """Every ARCH-COMP file checks (exit 0), says where it comes from and what it changes, and is listed in the
    folder's README (benchmarks/arch_comp.py runs them)."""
    from netbarrier.interfaces.cli import main

    assert len(ARCH_COMP) >= 4
    assert main(["check", str(path)]) == 0
    header = path.read_text().split("[model]")[0]
    assert "ARCH-COMP" in header and "Deviations:" in header and ("IMPaCT" in header or "ArchComp" in header)
    assert f"`{path.name}`" in (path.parent / "README.md").read_text()
    if "target = " in path.read_text():
        assert "reach-avoid target G" in capsys.readouterr().out


@pytest.mark.slow
def test_the_arch_comp_integrator_chain_safety_is_certified_below_1e_10():
    from netbarrier.interfaces.model_file import load_model
    from netbarrier.orchestration.runner import RunOptions, run

    result = run(load_model(ROOT / "examples" / "arch_comp" / "integrator_chain_2d_safety.toml"),
                 RunOptions(runs=200, witness_seconds=1))
    sound = next(g for g in result.guarantees if g.sound)
    assert result.exit_status == 0 and sound.verified and sound.failure_probability_upper_bound < 1e-10
