"""The grammar with functions leaves every polynomial model as it was (SPEC 2.5.3): each bundled polynomial
example loads to polynomials only, and the two non-polynomial examples to expressions."""

from pathlib import Path

import pytest

from netbarrier.interfaces.model_file import load_model

ROOT = Path(__file__).resolve().parents[3]
NONPOLYNOMIAL = {"pendulum.toml", "unicycles.toml"}
EXAMPLES = [pytest.param(p, id=p.name, marks=[pytest.mark.slow] if "heterogeneous" in p.name else [])
            for p in sorted((ROOT / "examples").rglob("*.toml"))]  # 1000 distinct types load in about 1.4 s


@pytest.mark.parametrize("path", EXAMPLES)
def test_a_polynomial_example_loads_to_polynomials_only(path):
    model = load_model(path)
    maps = model.nonpolynomial_maps()
    if path.name in NONPOLYNOMIAL:
        assert maps and all(" = " in m for m in maps)
    else:
        assert maps == []
