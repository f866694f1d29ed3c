"""``netbarrier export-grid`` (issue 29 item 6): the grid abstraction of a 1-D model as Storm DRN with
interval probabilities and its sidecar; Storm's bounded reachability with the uncertainty maximised, over
the ``init`` states, is netbarrier's unpadded value (to 1e-9 relative) and not above its validated bound."""

import json
from fractions import Fraction

import numpy as np
import pytest

from oracles import scalar_case_text
from netbarrier.interfaces.cli import main

RELATIVE = 1e-9


def _model(tmp_path, dynamics="0.9*x + 0.1*n"):
    text = scalar_case_text(dynamics, ("gaussian", 1.0), (-1.0, 1.0), [(-1.0, -0.9), (0.9, 1.0)], (-0.3, 0.3), 6,
                            True, certificate="grid_max_cells = 300", kinds='["grid"]')
    path = tmp_path / "case.toml"
    path.write_text(text)
    return path


def _greedy_step(rows, values):
    """One Bellman step of the sorted greedy (the adversary fills the lower bounds, then gives the free mass
    to the largest values first) in plain floats, without netbarrier's padding (its values are padded)."""
    out = np.empty(rows.indptr.size - 1)
    for r in range(out.size):
        k = slice(int(rows.indptr[r]), int(rows.indptr[r + 1]))
        idx, lo, width = rows.indices[k], rows.lower[k], rows.width[k]
        v = values[idx]
        free = 1.0 - lo.sum()
        total = float(lo @ v)
        for j in np.argsort(-v, kind="stable"):
            if free <= 0:
                break
            take = min(width[j], free)
            total += take * v[j]
            free -= take
        out[r] = min(1.0, max(0.0, total))
    return out


def _unpadded_start(path, record):
    """The unpadded value of the exported partition (rebuilt from the certificate's ``edges`` and
    ``sigmas``): the largest over the cells meeting I0, and the chain."""
    from netbarrier.certificates.grid import Partition, abstraction, certify_grid, grid_model
    from netbarrier.interfaces.model_file import load_model

    model = load_model(str(path))
    sub, est = model.subsystem("cell")
    gm = grid_model(sub, est, model.controller_of("cell", (), "A"))
    result = certify_grid(sub, est, None, model.certificate, model.certificate.grid_max_cells)
    assert result.bound == record["bound"]
    chain = abstraction(gm, Partition(tuple(np.asarray(e) for e in result.edges)), True, False, result.sigmas)
    fixed = chain.terminal_values()
    values = fixed.copy()
    for _ in range(record["horizon"]):
        updated = fixed.copy()
        updated[chain.row_states] = _greedy_step(chain.rows, values)
        values = updated
    return float(values[:chain.partition.cells][chain.initial].max()), chain


def test_export_grid_writes_drn_that_storm_reads_with_netbarriers_value(tmp_path, capsys):
    path = _model(tmp_path)
    out = tmp_path / "out"
    assert main(["export-grid", str(path), "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    sidecar = json.loads((out / "grid_export.json").read_text())
    assert printed["subsystems"] == sidecar["subsystems"]
    assert sidecar["model"] == "scalar_case" and sidecar["horizon"] == 6
    (record,) = sidecar["subsystems"]
    assert record["status"] == "verified" and record["file"] == "cell.drn" and record["horizon"] == 6
    assert 0 < record["cells"] <= 300 and record["entries"] > 0 and record["states"] == record["cells"] + 2
    assert record["rebuilt_bound"] == record["bound"]
    text = (out / "cell.drn").read_text()
    assert "@type: DTMC" in text and " init" in text and " unsafe" in text
    plain, chain = _unpadded_start(path, record)
    assert chain.partition.cells == record["cells"] and chain.rows.entries == record["entries"]
    assert 0 < plain <= record["bound"]

    stormpy = pytest.importorskip("stormpy", minversion="2.0", reason="stormpy (>= 2.0) is missing: the Storm "
                                                                     "check of the exported DRN is skipped")
    model = stormpy.build_model_from_drn[stormpy.RationalInterval](str(out / "cell.drn"))
    assert model.nr_states == record["states"]
    init = sorted(int(s) for s in model.initial_states)
    assert init == [int(s) for s in np.flatnonzero(chain.initial)]
    unsafe = sorted(s for s in range(model.nr_states) if "unsafe" in model.labeling.get_labels_of_state(s))
    assert unsafe == sorted(list(np.flatnonzero(chain.unsafe)) + [chain.fail])
    prop = stormpy.parse_properties(f'P=? [F<={record["horizon"]} "unsafe"]')[0]
    result = stormpy.model_checking(model, prop, uncertainty_resolution_mode=stormpy.UncertaintyResolutionMode.MAXIMIZE)
    storm = max(float(Fraction(str(result.get_value(s)))) for s in init)  # exact rationals
    print(f"storm {storm!r} netbarrier unpadded {plain!r} validated {record['bound']!r}")
    assert storm >= plain * (1 - RELATIVE)
    assert storm <= record["bound"]


def test_export_grid_refuses_a_model_the_grid_does_not_apply_to(tmp_path, capsys):
    path = _model(tmp_path, "0.9*x + 0.1*x*n")
    out = tmp_path / "out"
    assert main(["export-grid", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'cell'" in err[0] and "the grid does not apply" in err[0] and "noise" in err[0]
    assert not out.exists()


def test_export_grid_unwritable_out_exits_4(tmp_path, capsys):
    path = _model(tmp_path)
    assert main(["export-grid", str(path), "--out", "/proc/netbarrier-export", "--quiet"]) == 4
    assert "cannot be written" in capsys.readouterr().err


def test_a_reach_avoid_model_is_not_exported_with_one_line(tmp_path, capsys):
    from pathlib import Path

    example = Path(__file__).resolve().parents[3] / "examples" / "arch_comp" / "van_der_pol_reach.toml"
    assert main(["export-grid", str(example), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "a reach-avoid target is not exported" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_a_factored_only_certificate_is_not_written_and_says_why(tmp_path, monkeypatch, capsys):
    """A 2-D certificate whose partition keeps only the marginals (its joint rows above MAX_ENTRIES): the DRN
    needs the joint rows, so nothing is written for it, the sidecar says why, and the exit status is 1."""
    import importlib
    from pathlib import Path

    abstraction_module = importlib.import_module("netbarrier.certificates.grid.abstraction")
    text = (Path(__file__).resolve().parents[3] / "examples" / "arch_comp" / "van_der_pol_reach.toml").read_text()
    text = text.replace("target = [{ lower = [-1.2, -2.9], upper = [-0.9, -2.0] }]\n", "").replace(
        "horizon = 12", "horizon = 3").replace('kinds = ["grid"]', 'kinds = ["grid"]\ngrid_max_cells = 2500')
    safety = tmp_path / "vdp_safety.toml"
    safety.write_text(text)
    monkeypatch.setattr(abstraction_module, "MAX_ENTRIES", 20_000)
    assert main(["export-grid", str(safety), "--out", str(tmp_path / "out")]) == 1
    sidecar = json.loads((tmp_path / "out" / "grid_export.json").read_text())
    (record,) = sidecar["subsystems"]
    assert record["status"] == "verified" and record["file"] is None
    assert "keeps only the marginals" in record["reason"]
    assert "nothing written" in capsys.readouterr().out
