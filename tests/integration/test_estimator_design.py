"""``synthesize --estimator`` end to end (issue 22 item 2): the law and the estimator gain designed, written,
re-certified by ``verify --saved-controller`` and used by ``run --controller`` in place of the model's gain."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from netbarrier.analysis.observer import observer_contraction
from netbarrier.interfaces.cli import main
from netbarrier.interfaces.controller_file import CONTROLLER_FILE
from netbarrier.interfaces.model_file import load_model

ROOT = Path(__file__).resolve().parents[2]
# the estimated platoon at N = 3 and noise x3 (the published law is certified only at about 0.06)
TEXT = (ROOT / "examples" / "acc_platoon_estimated.toml").read_text().replace("count = 1000", "count = 3") \
    .replace("std = [0.01, 0.01]", "std = [0.03, 0.03]").replace("std = [0.01]", "std = [0.03]") \
    .replace("runs = 1000", "runs = 100").replace('approaches = ["A", "B"]', 'approaches = ["A"]')


@pytest.mark.slow
def test_synthesize_estimator_writes_a_certified_gain_that_run_and_verify_use(tmp_path, capsys):
    model = tmp_path / "acc3x.toml"
    model.write_text(TEXT)
    out = tmp_path / "design"
    assert main(["synthesize", str(model), "--out", str(out), "--budget", "8", "--estimator", "--quiet",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    designed, published = summary["designed"], summary["published"]
    assert designed["verified"] and designed["bound"] < 1e-6 and published["bound"] > 1e4 * designed["bound"]
    assert published["estimators"]["vehicle"]["gain"] == [[1.7], [-0.72]]  # judged with the model's gain
    gain = designed["estimators"]["vehicle"]["gain"]
    assert designed["estimators"]["vehicle"]["contraction"]["verified"]
    # the file: the gain in the model-file syntax, at full precision, with a readable header
    text = (out / CONTROLLER_FILE).read_text()
    table = tomllib.loads(text)["types"]["vehicle"]["estimator"]
    assert table == {"kind": "luenberger", "gain": gain}
    assert "designed Luenberger gain K = " in text and "the model's K = [[1.7], [-0.72]]" in text
    assert "error dynamics A - K C certified: exact Lyapunov certificate" in text
    # the gain's certificate holds when recomputed here from the model alone
    sub, _ = load_model(model).subsystem("vehicle", ())
    assert observer_contraction(sub, np.array(gain)).verified
    report = (out / "controller_report.md").read_text()
    row = next(line for line in report.splitlines() if line.startswith("| estimator gain |"))
    assert "K = [[1.7], [-0.72]]" in row and row.count("K = ") == 2  # published and designed side by side
    assert "| error contraction (exact) |" in report
    # verify and run recompute everything with the saved gain and find the same bound
    assert main(["verify", str(model), "--saved-controller", str(out), "--json"]) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["recomputed"]
    assert again["bound"] == pytest.approx(designed["bound"], rel=1e-6) and again["estimators"]["vehicle"]["gain"] == gain
    assert main(["run", str(model), "--controller", str(out), "--kinds", "tube", "--runs", "50", "--quiet", "--json",
                 "--no-cache"]) == 0
    run = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    sound = next(g for g in run["guarantees"] if g["semantics"] == "sound-union")
    assert sound["failure_probability_upper_bound"] == pytest.approx(designed["bound"], rel=1e-6)
    # every stage was judged with a named gain; the chosen candidate is the best of them
    stages = json.loads((out / "controller_certificate.json").read_text())["design"]["designs"][0]["candidates"]
    assert [s["stage"] for s in stages][-2:] == ["kalman", "local"] and all("estimator_gain" in s for s in stages)
