"""Independent condition checker (issue 11, "Tests and evidence").

For each example model, a local barrier is synthesized and validated by the library; then every
condition of SPEC 2.1 (A1-A4 or B1-B4, the strict-mode exits, the input conditions when enabled)
is re-checked here on sampled points by ``tests/independent_model.py``, which reads the model
file itself (``tomllib`` + a whitelisted ``ast`` evaluator on numpy arrays) and computes
``E[B(successor)]`` by tensor Gauss-Hermite / Gauss-Legendre quadrature, without the project's
polynomial engine.  From the library it takes only the certificate under test: the barrier's
variable names, exponent matrix and coefficients, and the decision scalars gamma, rho~ and psi~;
kappa~, alpha, lambda and epsilon are read from the model file and compared with the library's.
Instance parameters drawn at random by the loader (the heterogeneous platoon) are taken from the
loaded model as numbers.

Tolerance: a point fails when ``value < -1e-9 * (1 + scale)``, ``scale`` being the sum of the
absolute values of the terms of the condition at that point (the same form as the library's
falsifier).  Rounding in a sum of at most a few hundred double terms is below ``1e-13 * scale``,
and the quadrature is exact (checked below against more nodes and against Monte Carlo), so
1e-9 leaves four orders of magnitude above rounding while any violation that could move a
probability bound is many orders larger.  A verified certificate holds exactly (SPEC 5), so any
failure here is a soundness bug.

Negative controls: the same checker must find violations for a perturbed certificate (gamma
decreased by 10 %, B halved, psi~ set to 0) and for the unperturbed certificate against a
perturbed model (a model-side change the certificate was not built for).

Cases use degree 2 in strict mode and 4 in assumed mode to stay fast (about 15 s in all);
``NETBARRIER_FULL_CHECK=1`` adds each example with exactly its own ``[certificate]`` settings
(the ACC strict degree-4 search alone takes about 20 s).
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from independent_model import TOL, Barrier, Certificate, Checker, Expr, ModelType, Unsupported  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
EXAMPLES = ROOT / "examples"


@dataclasses.dataclass(frozen=True)
class Case:
    example: str
    approach: str
    domain: str
    degree: int
    wrong_model: tuple  # (old text, new text): a model-side change the certificate must fail on

    @property
    def id(self):
        return f"{self.example}-{self.approach}-{self.domain}-deg{self.degree}"


ACC_WRONG = ('"v + u + n2"', '"v + 1.3*u + n2"')     # the input acts 30 % harder than certified
ACC_WRONG_B = ('measurement = { kind = "gaussian", std = [0.01] }',
               'measurement = { kind = "gaussian", std = [0.3] }')  # 30x the measurement noise
ROOM_WRONG = ("gain = [[0.5]]", "gain = [[-0.5]]")  # the estimator's gain flipped

CASES = [
    Case("acc_platoon", "A", "assumed", 4, ACC_WRONG),
    Case("acc_platoon", "A", "strict", 2, ACC_WRONG),
    Case("acc_platoon", "B", "strict", 4, ACC_WRONG_B),
    Case("acc_platoon", "B", "assumed", 2, ACC_WRONG_B),
    Case("ring_road", "A", "assumed", 2, ACC_WRONG),
    Case("ring_road_strong_coupling", "A", "assumed", 4, ACC_WRONG),
    Case("platoon_heterogeneous", "A", "assumed", 2, ACC_WRONG),
    Case("room_temperature", "A", "strict", 2, ROOM_WRONG),
    Case("acc_platoon_estimated", "A", "assumed", 2, ACC_WRONG),   # I0 with an initial-error box E0
    Case("acc_platoon_estimated", "B", "assumed", 2, ACC_WRONG_B),  # epsilon 0.1
]
MUST_RUN = {"acc_platoon"}  # never skipped: the checker must reproduce this model
# an example another change removes or renames drops out of the list; acc_platoon must stay
CASES = [c for c in CASES if (EXAMPLES / f"{c.example}.toml").exists() or c.example in MUST_RUN]
BASE_CASES = tuple(CASES)
FULL = bool(os.environ.get("NETBARRIER_FULL_CHECK"))


def _full_cases():
    import tomllib

    out = []
    for path in sorted(EXAMPLES.glob("*.toml")):
        cert = tomllib.loads(path.read_text()).get("certificate", {})
        wrong = ROOM_WRONG if "room" in path.stem else ACC_WRONG
        for approach in cert.get("approaches", ["A"]):
            out.append(Case(path.stem, approach, cert.get("domain", "strict"), cert.get("degree", 4),
                            ACC_WRONG_B if approach == "B" and wrong is ACC_WRONG else wrong))
    return [c for c in out if c not in CASES]


if FULL:
    CASES = CASES + _full_cases()
# the degree-4 approach-A certificates take seconds to search: those cases are in the slow tier
PARAMS = [pytest.param(c, marks=pytest.mark.slow) if c.degree == 4 and c.approach == "A" else c for c in CASES]


def _library_text(example: str) -> str:
    """The model text the library loads: a 1000-vehicle network is cut to 3 instances (the local
    problem of one instance does not depend on the count; loading 1000 takes seconds)."""
    text = (EXAMPLES / f"{example}.toml").read_text()
    return re.sub(r"(?m)^count = 1000\b", "count = 3", text)


@lru_cache(maxsize=None)
def certified(case: Case):
    """``(library result, parameters, type name)`` of the case's first distinct subsystem."""
    from netbarrier.certificates.barrier import synthesize_local_barrier
    from netbarrier.interfaces.model_file import loads_model
    from netbarrier.orchestration.pipeline import barrier_options, local_problems

    model = loads_model(_library_text(case.example), str(EXAMPLES / f"{case.example}.toml"))
    # a certificate with gamma >= lambda is still one whose conditions can be checked: no early exit
    opts = replace(barrier_options(model, domain=case.domain, degree=case.degree), stop_without_bound=False)
    problem = local_problems(model, case.approach, opts)[0]
    result = synthesize_local_barrier(problem.subsystem, problem.estimator, problem.controller, case.approach, opts)
    return result, dict(problem.parameters), problem.type_name


def independent(case: Case, text: str | None = None):
    """The independent model and the certificate under test, as plain arrays and numbers."""
    result, params, type_name = certified(case)
    if case not in BASE_CASES and not result.verified:  # opt-in full settings only
        pytest.skip(f"{case.id}: the library verifies no certificate ({result.reason}): nothing to check")
    assert result.verified, f"{case.id}: the library did not verify a certificate: {result.reason}"
    try:
        model = ModelType(text or (EXAMPLES / f"{case.example}.toml").read_text(), type_name, case.approach, params)
    except Unsupported as exc:
        if case.example in MUST_RUN:
            raise
        pytest.skip(f"{case.example}: not reproducible independently: {exc}")
    c = result.constants
    raw = model.certificate
    kappa = raw.get("kappa", 0.95)
    kappa = kappa[0] if isinstance(kappa, list) else kappa
    alpha, epsilon = raw.get("alpha", 1e-5), raw.get("epsilon", 0.01)
    # the library's constants are the model file's
    assert c.decay_sum == pytest.approx(kappa, rel=1e-15)
    assert c.alpha == pytest.approx(alpha, rel=1e-15)
    assert c.unsafe_level == 1.0
    assert result.options.epsilon == pytest.approx(epsilon, rel=1e-15)
    assert result.options.domain == case.domain and result.options.degree == case.degree
    rho_mode, rho_bound = raw.get("rho", "bounded"), raw.get("rho_bound", 4e-8)
    assert c.gain_sum >= 0 and c.offset_sum >= 0 and c.initial_level >= 0
    if rho_mode == "fixed":
        assert c.gain_sum == pytest.approx(rho_bound, rel=1e-9)
    elif rho_mode == "bounded":
        assert c.gain_sum <= rho_bound * (1 + 1e-9)
    elif rho_mode == "zero":
        assert c.gain_sum <= 1e-12
    if raw.get("measurement_model", "error-bounded") != "error-bounded" and case.approach == "B":
        pytest.skip(f"{case.example}: the 'paper' measurement model's Y2 box is not reproduced independently")
    b = result.barrier
    barrier = Barrier(tuple(b.variables), np.array(b.exponents, dtype=int), np.array(b.coefficients, dtype=float))
    cert = Certificate(case.approach, barrier, gamma=c.initial_level, lam=1.0, kappa=kappa, rho=c.gain_sum,
                       psi=c.offset_sum, alpha=alpha, domain=case.domain, epsilon=epsilon,
                       input_bounds=bool(raw.get("input_bounds", False)))
    return model, cert


def _expected_names(case: Case, model: ModelType) -> set:
    label = case.approach
    names = {f"{label}1", f"{label}2", f"{label}4"} | {f"{label}3.{k}" for k in range(len(model.Xb))}
    if case.domain == "strict":
        tracked = model.states + [f"{s}_hat" for s in model.states] if label == "A" else \
            [f"{s}_hat" for s in model.states]
        names |= {f"exit.{n}.{side}" for n in tracked for side in ("hi", "lo")}
    return names


# ------------------------------------------------------------------ the certificates hold
@pytest.mark.parametrize("case", PARAMS, ids=lambda c: c.id)
def test_verified_certificate_satisfies_every_condition(case):
    model, cert = independent(case)
    checker = Checker(model, cert, samples=40000, decrease_samples=20000)
    reports = checker.check_all()
    summary = "\n".join(str(r) for r in reports)
    print(f"\n{case.id} (gamma {cert.gamma:.6g}, psi {cert.psi:.6g}, rho {cert.rho:.3g}, "
          f"{checker.nodes} nodes per noise dimension):\n{summary}")
    assert _expected_names(case, model) <= {r.name for r in reports}, summary
    bad = [r for r in reports if not r.ok]
    assert not bad, f"SOUNDNESS: {case.id}: a verified certificate violates a condition:\n" + \
        "\n".join(str(r) for r in bad)


# ------------------------------------------------------------------ the checker can fail
@pytest.mark.parametrize("case", PARAMS, ids=lambda c: c.id)
def test_checker_finds_violations_of_a_perturbed_certificate(case):
    model, cert = independent(case)
    label = case.approach

    def failing(c):
        return {r.name for r in Checker(model, c, samples=5000, decrease_samples=3000).check_all() if not r.ok}

    assert f"{label}2" in failing(dataclasses.replace(cert, gamma=0.9 * cert.gamma))
    halved = failing(dataclasses.replace(cert, barrier=cert.barrier.scaled(0.5)))
    assert any(n.startswith((f"{label}3.", "exit.")) for n in halved), halved
    assert not Checker(model, dataclasses.replace(cert, psi=0.0)).decrease().ok


@pytest.mark.parametrize("case", PARAMS, ids=lambda c: c.id)
def test_checker_finds_violations_against_a_wrong_model(case):
    old, new = case.wrong_model
    text = (EXAMPLES / f"{case.example}.toml").read_text()
    assert old in text, f"the perturbation {old!r} no longer matches {case.example}.toml"
    model, cert = independent(case, text.replace(old, new))
    report = Checker(model, cert).decrease()
    assert not report.ok, f"{case.id}: the checker does not see the model change {old} -> {new}: {report}"


# ------------------------------------------------------------------ the checker itself
@pytest.mark.parametrize("case", [p for p, c in zip(PARAMS, CASES) if c.example == "acc_platoon" and c.degree == 4],
                         ids=lambda c: c.id)
def test_quadrature_is_exact_and_agrees_with_monte_carlo(case):
    model, cert = independent(case)
    checker = Checker(model, cert, decrease_samples=300)
    names, pts = checker.decrease_points()
    exact, _ = checker.expectation(names, pts)
    more, _ = checker.expectation(names, pts, nodes=checker.nodes + 3)
    assert np.max(np.abs(exact - more) / (1 + np.abs(more))) < 1e-12  # exact for the degree
    rng = np.random.default_rng(7)
    sample = checker.monte_carlo(names, pts[:6], 40000, rng)
    z = (exact[:6] - sample[:, 0]) / sample[:, 1]
    assert np.all(np.abs(z) < 5), z


def test_expression_evaluator():
    e = Expr("2*x^2 - x*y/4 + tau*(y - 1)**3", ("x", "y"), {"tau": 0.5})
    x, y = np.array([1.0, -2.0]), np.array([3.0, 0.5])
    assert np.allclose(e({"x": x, "y": y}), 2 * x**2 - x * y / 4 + 0.5 * (y - 1) ** 3, rtol=0, atol=1e-15)
    assert e.degree(["x", "y"]) == 3 and e.degree(["x"]) == 2 and e.degree([]) == 0
    for bad in ("f(x)", "x**y", "x/y", "x^-1", "x^0.5", "x < y", "z", "x.real", "[x]", "'x'"):
        with pytest.raises((ValueError, SyntaxError)):
            Expr(bad, ("x", "y"), {})
    assert TOL == 1e-9
