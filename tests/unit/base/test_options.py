"""The base layer: the string enums and the one options type, validated once at construction."""

import json
import math
from dataclasses import asdict, fields, replace

import pytest

from netbarrier.enums import Approach, CertificateKind, CertificateStatus, DomainMode, GuaranteeStatus, RhoMode
from netbarrier.errors import ModelError
from netbarrier.options import CertificationOptions, OptionError


def test_enum_members_are_their_strings_in_comparisons_json_and_text():
    assert Approach.A == "A" and DomainMode.STRICT == "strict" and hash(DomainMode.STRICT) == hash("strict")
    assert json.dumps({Approach.B: CertificateStatus.VERIFIED}) == '{"B": "verified"}'
    assert f"{GuaranteeStatus.NO_USEFUL_BOUND}" == "no-useful-bound" == str(GuaranteeStatus.NO_USEFUL_BOUND)
    assert f"{CertificateKind.TUBE:>6}" == "  tube"
    assert CertificateKind.parse("time-varying") is CertificateKind.TIME_VARYING
    assert RhoMode.parse(RhoMode.FREE) is RhoMode.FREE


def test_an_unknown_string_names_the_field_and_every_choice():
    with pytest.raises(ModelError, match=r"certificate\.domain: expected one of 'strict', 'assumed', got 'loose'"):
        DomainMode.parse("loose", "certificate.domain")
    with pytest.raises(ModelError, match="got 3"):
        Approach.parse(3)


def test_strings_become_enums_and_lists_tuples_at_construction():
    opts = CertificationOptions(approaches=["A", "B"], kinds=["tube", "barrier"], domain="assumed", rho="free",
                                measurement_model="paper", kappa=[0.9, 1])
    assert opts.approaches == (Approach.A, Approach.B) and all(isinstance(a, Approach) for a in opts.approaches)
    assert opts.kinds == (CertificateKind.TUBE, CertificateKind.BARRIER)
    assert opts.domain is DomainMode.ASSUMED and opts.rho is RhoMode.FREE
    assert opts.kappa == (0.9, 1.0) and opts.kappa_values == (0.9, 1.0)
    assert replace(opts, domain="strict").domain is DomainMode.STRICT  # replace validates too


def test_one_search_reads_its_kind_and_decay_and_a_grid_must_be_narrowed_first():
    opts = CertificationOptions(kinds=("barrier", "time-varying"), kappa=(0.9, 0.99))
    with pytest.raises(ValueError, match="grid"):
        opts.decay
    with pytest.raises(ValueError, match="several"):
        opts.kind
    one = opts.for_search(kind="time-varying", decay=0.99)
    assert one.kind is CertificateKind.TIME_VARYING and one.decay == 0.99 and one.kinds == (one.kind,)
    assert opts.for_search(kind="barrier").decay == 0.9  # the first value of the grid
    default = CertificationOptions()
    assert default.kind is CertificateKind.BARRIER and default.decay == 0.95 and default.alpha == 0.0


@pytest.mark.parametrize("field, value, expected", [
    ("degree", 3, "an even integer >= 2 and <= 20"),
    ("degree", 22, "an even integer >= 2 and <= 20"),
    ("degree", 4.0, "an even integer"),
    ("degree", True, "an even integer"),
    ("multiplier_degree", -2, "an even integer >= 0"),
    ("kappa", 0.0, "a number in (0, 1]"),
    ("kappa", 1.5, "a number in (0, 1]"),
    ("kappa", math.nan, "a number in (0, 1]"),
    ("kappa", (), "a non-empty list"),
    ("kappa", tuple([0.5] * 101), "at most 100 values"),
    ("rho_bound", -1e-9, ">= 0"),
    ("alpha", math.inf, ">= 0"),
    ("unsafe_level", 0.0, "a positive number"),
    ("epsilon", -0.1, "a positive number"),
    ("margin_first", 0.0, "a positive number"),
    ("max_psi", -1.0, ">= 0"),
    ("horizon", 0, "an integer in 1.."),
    ("solver_tolerance", 1.0, "a number in [1e-14, 1e-3]"),
    ("solver_tolerance", math.nan, "a number in [1e-14, 1e-3]"),
    ("solver_max_iterations", 0, "an integer in 1..100000"),
    ("solver", "", "a backend name"),
    ("input_bounds", "yes", "true or false"),
    ("approaches", (), "a non-empty list"),
    ("approaches", ("A", "A"), "each at most once"),
    ("approaches", "A", "a non-empty list"),
    ("kinds", ("barrier", "grd"), "distinct kinds among barrier, time-varying, tube, grid"),
    ("grid_max_cells", 1, "an integer in 2..10000000"),
    ("grid_time_budget_s", 0.0, "a positive number"),
    ("strategy_inputs", 0, "an integer in 1..1000"),
    ("strategy_inputs", 2.5, "an integer in 1..1000"),
    ("domain", "loose", "'strict' or 'assumed'"),
    ("rho", None, "'bounded' or 'fixed' or 'free' or 'zero'"),
    ("synthesis_input_share", 1.0, "a number in [0, 1)"),
    ("synthesis_initial_error", "sometimes", '"zero" or "box"'),
    ("synthesis_kappa", (0.5, 2.0), "a number in (0, 1]"),
])
def test_every_bad_value_raises_naming_the_field_and_what_was_expected(field, value, expected):
    with pytest.raises(OptionError) as caught:
        CertificationOptions(**{field: value})
    assert caught.value.field == field and expected in caught.value.expected
    assert str(caught.value).startswith(f"{field} is ") and isinstance(caught.value, ValueError)


def test_the_options_round_trip_through_json():
    opts = CertificationOptions(approaches=("A", "B"), kinds=("tube",), kappa=(0.9, 0.95), domain="assumed",
                                synthesis_equilibrium=(1.25, 0.0), max_psi=0.0, margin_first=None)
    back = CertificationOptions(**json.loads(json.dumps(asdict(opts))))
    assert back == opts and hash(back) == hash(opts)


def test_every_field_is_documented_and_an_unknown_option_is_refused():
    with pytest.raises(TypeError, match="decay"):
        replace(CertificationOptions(), decay=0.9)  # the per-search decay is kappa narrowed, not a field
    assert replace(CertificationOptions(), degree=6).degree == 6
    doc = CertificationOptions.__doc__
    missing = [f.name for f in fields(CertificationOptions) if f"    {f.name} :" not in doc]
    assert not missing and "(default" in doc
