"""Issue 7: controller synthesis by LMIs, certified refinement, and the end-to-end run without a controller."""

import io
import json
from contextlib import redirect_stdout
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from netbarrier.certificates.barrier import synthesize_local_barrier
from netbarrier.options import CertificationOptions
from netbarrier.interfaces.cli import main
from netbarrier.interfaces.model_file import loads_model
from netbarrier.models.noise import GaussianNoise
from netbarrier.math import Polynomial
from netbarrier.analysis.refinement import affine_coefficients, refine_controller
from netbarrier.math.sets import Box, BoxUnion
from netbarrier.analysis.synthesis import linear_model, synthesize_controller
from netbarrier.models.systems import Subsystem, luenberger

ROOT = Path(__file__).resolve().parents[3]
DT, STD, INIT = 0.1, 0.02, 0.05


def double_integrator(unsafe_from=1.5):
    """``p+ = p + dt v``, ``v+ = v + dt u + noise``, ``y = p + noise``; unsafe ``|p| >= unsafe_from``."""
    space = ("p", "v", "u", "n1", "n2", "m")
    var = {n: Polynomial.variable(n, space) for n in space}
    X = Box(("p", "v"), [-2.0, -2.0], [2.0, 2.0])
    unsafe = BoxUnion((Box(("p", "v"), [unsafe_from, -2.0], [2.0, 2.0]), Box(("p", "v"), [-2.0, -2.0], [-unsafe_from, 2.0])))
    sub = Subsystem("double_integrator", ("p", "v"), ("u",), (), ("n1", "n2"), ("m",),
                    (var["p"] + DT * var["v"] + var["n1"], var["v"] + DT * var["u"] + var["n2"]),
                    (), (var["p"] + var["m"],), X, Box(("u",), [-1.0], [1.0]), None,
                    Box(("p", "v"), [-INIT, -INIT], [INIT, INIT]), unsafe,
                    GaussianNoise.from_std([STD, STD]), GaussianNoise.from_std([STD]))
    return sub, luenberger(sub, [[0.8], [1.0]])


@pytest.mark.slow
def test_lmi_synthesis_succeeds_and_its_claims_hold_numerically():
    sub, est = double_integrator()
    opts = CertificationOptions(kappa=(0.95, 1.0), domain="strict", synthesis_initial_error="box")  # approach A's X_a x X_a
    r = synthesize_controller(sub, est, opts)
    assert r.verified, r.reason
    A, B, A_w, G, C, H, K, xs, us = linear_model(sub, est)
    F, P = r.gain, r.barrier_matrix
    M = np.block([[A + B @ F, K @ C], [np.zeros((2, 2)), A - K @ C]])
    # decrease without inputs: M^T P M <= kappa P (an oracle independent of the SOS machinery)
    assert np.linalg.eigvalsh(r.decay * P - M.T @ P @ M).min() > -1e-7
    S = np.vstack([np.hstack([np.zeros((2, 2)), K @ H * STD]), np.hstack([G * STD, -K @ H * STD])])
    assert np.trace(S.T @ P @ S) <= r.offset * (1 + 1e-6)
    corners = Box(("p", "v"), [-INIT, -INIT], [INIT, INIT]).corners()
    starts = [np.concatenate([xh - xs, x - xh]) for xh in corners for x in corners]  # z = (xh - xh*, e)
    assert max(z @ P @ z for z in starts) <= r.initial_level * (1 + 1e-6)
    # the sublevel set {B <= 1} stays within |p| < 1.5 and |u| <= 1 (max over an ellipsoid: sqrt(a^T P^-1 a))
    Qinv = np.linalg.inv(P)
    a = np.array([1.0, 0, 1.0, 0])  # p = xh_p + e_p
    assert np.sqrt(a @ Qinv @ a) <= 1.5 + 1e-6
    f = np.concatenate([F[0], np.zeros(2)])
    assert np.sqrt(f @ Qinv @ f) <= 1.0 + 1e-6
    # and the synthesized controller's certificate verifies on the polynomial model, inputs included
    cert = synthesize_local_barrier(sub, est, r.controller, "A", CertificationOptions(degree=2, domain="strict",
                                                                                 input_bounds=True))
    assert cert.verified and cert.delta().value < 1
    # the LMI barrier is one feasible point of this degree-2 program: the SOS bound is no worse
    lmi_bound = r.initial_level + 10 * (r.offset + 0.0)
    assert cert.delta().value <= lmi_bound * (1 + 1e-3)
    assert any(c.name.startswith("input.u") for c in cert.verification.checks)


@pytest.mark.slow
def test_refinement_never_returns_a_worse_bound_than_its_start():
    sub, est = double_integrator()
    lmi = synthesize_controller(sub, est, CertificationOptions(kappa=(1.0,), domain="strict"))
    opts = CertificationOptions(degree=2, domain="strict")
    r = refine_controller(sub, est, lmi.controller, "A", opts, budget=6)
    assert len(r.history) <= 6 and r.history[0] is r.start
    names, start = affine_coefficients(sub, est, lmi.controller)
    assert names == ["p_hat", "v_hat", "1"] and np.allclose(r.start.coefficients, start)
    assert r.best.bound <= r.start.bound and r.best.bound == min(e.bound for e in r.history)
    assert r.verified and r.best.result.options.input_bounds
    assert r.paper_form().startswith("u = ")


def test_an_unsafe_set_hugging_the_initial_set_is_infeasible():
    sub, est = double_integrator(unsafe_from=INIT + 1e-6)
    r = synthesize_controller(sub, est, CertificationOptions(kappa=(1.0,), domain="assumed"))
    assert r.status.value == "infeasible" and r.controller is None
    assert all(a["status"] == "infeasible" for a in r.attempts)
    assert "F" not in r.to_dict() and r.gain is None  # a failed synthesis hands out no numbers


def test_synthesis_options_are_validated():
    with pytest.raises(ValueError, match="kappa"):
        CertificationOptions(kappa=(1.5,))
    with pytest.raises(ValueError, match="synthesis_initial_error"):
        CertificationOptions(synthesis_initial_error="sometimes")


NO_CONTROLLER = (ROOT / "examples" / "acc_platoon.toml").read_text()
NO_CONTROLLER = NO_CONTROLLER[:NO_CONTROLLER.index("[types.vehicle.controllers]")] + \
    NO_CONTROLLER[NO_CONTROLLER.index("[network]"):]
NO_CONTROLLER = NO_CONTROLLER.replace("count = 1000", "count = 4").replace("runs = 1000", "runs = 100") \
    .replace('approaches = ["A", "B"]', 'approaches = ["A"]').replace('domain = "strict"', 'domain = "assumed"') \
    .replace("degree = 4", "degree = 2")


@pytest.mark.slow
def test_run_without_a_controller_synthesizes_one_and_simulates_it(tmp_path, capsys):
    path = tmp_path / "acc_nocontroller.toml"
    path.write_text(NO_CONTROLLER)
    assert loads_model(NO_CONTROLLER).controllers() == ()
    buffer = io.StringIO()
    with redirect_stdout(buffer):
        code = main(["run", str(path), "--json", "--quiet", "--refine-budget", "3", "--no-cache"])
    data = json.loads(buffer.getvalue().strip().splitlines()[-1])
    (record,) = data["synthesis"]
    assert record["lmi"][0]["status"] == "verified" and record["refinement"]["law"].startswith("u = ")
    assert record["refinement"]["best"]["bound"] <= record["refinement"]["start"]["bound"]
    sound = next(g for g in data["guarantees"] if g["semantics"] == "sound-union")
    assert sound["status"] in ("verified", "no-useful-bound") and "input leaves U" in sound["event"]
    assert code == (0 if sound["status"] == "verified" else 1)  # exit 0 exactly with a guarantee
    assert data["monte_carlo"]["A"]["runs"] == 100
    assert data["monte_carlo"]["A"]["events"]["input_violation"]["count"] == 0 or sound["status"] != "verified"
    with redirect_stdout(buffer := io.StringIO()):
        code = main(["synthesize", "--no-design", str(path), "--out", str(tmp_path), "--quiet", "--refine-budget", "1",
                     "--no-cache", "--json"])
    assert code == (0 if json.loads(buffer.getvalue())["guarantee"] else 1)
    saved = json.loads((tmp_path / "certificates.json").read_text())
    assert saved["certificates"][0]["controller"]["name"] == "synthesized"
    assert saved["certificates"][0]["controller"]["synthesized"]
    # the law is not in the model: verified from the file only when asked, and the output says so
    assert main(["verify", str(tmp_path / "certificates.json"), str(path)]) == 1
    assert "--saved-controller" in capsys.readouterr().out
    assert main(["verify", str(tmp_path / "certificates.json"), str(path), "--saved-controller"]) == 0
    assert "controller taken from the certificate file" in capsys.readouterr().out


@pytest.mark.slow
def test_polynomial_subsystem_is_designed_from_its_linearisation():
    text = (ROOT / "examples" / "room_temperature.toml").read_text()
    text = text[:text.index("[types.room.controllers]")] + text[text.index("[network]"):]
    model = loads_model(text.replace("count = 100", "count = 3"), "rooms.toml")
    sub, est = model.subsystem(*model.distinct_subsystems()[0][:2])
    *_, xs, us = linear_model(sub, est)
    assert abs(xs[0]) < 1e-9 and 0 < us[0] < 1  # the heater duty that holds 20 C
    lmi = synthesize_controller(sub, est, CertificationOptions(kappa=(0.95, 1.0), domain="strict"))
    assert lmi.verified, lmi.reason
    cert = synthesize_local_barrier(sub, est, lmi.controller, "A",
                                    replace(CertificationOptions(degree=2, domain="strict"), input_bounds=True))
    assert cert.verified  # the polynomial (bilinear) closed loop, not the linearisation


def test_affine_controller_builds_the_law_and_refuses_a_wrong_shape():
    from netbarrier.analysis.synthesis import affine_controller

    sub, est = double_integrator()
    ctrl = affine_controller(sub, est, [0.5, -2.0, 0.25])
    assert affine_coefficients(sub, est, ctrl)[1].tolist() == [0.5, -2.0, 0.25]
    with pytest.raises(ValueError, match=r"1 row\(s\) of 3 coefficients \(p_hat, v_hat, 1\), got shape \(1, 2\)"):
        affine_controller(sub, est, [0.5, -2.0])


@pytest.mark.slow
def test_design_falls_back_to_assumed_mode_only_when_the_requested_mode_fails():
    from netbarrier.analysis.synthesis import design_controller

    sub, est = double_integrator()
    tried = design_controller(sub, est, CertificationOptions(kappa=(1.0,), domain="strict"))
    assert [mode for mode, _ in tried] == ["strict"] and tried[-1][1].verified
    sub, est = double_integrator(unsafe_from=INIT + 1e-6)
    tried = design_controller(sub, est, CertificationOptions(kappa=(1.0,), domain="strict"))
    assert [mode for mode, _ in tried] == ["strict", "assumed"]
    assert all(r.status.value == "infeasible" for _, r in tried)
