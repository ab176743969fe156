"""The rule that says when a fitted value is undetermined (models.estimate): bounds, errors, profiles, and the reports."""

import math

import pytest

from models.estimate import FitParameter, fit_parameter, undetermined_reason


def test_a_value_clear_of_its_bounds_with_a_small_error_is_determined():
    p = fit_parameter("mu", 0.438, 0.051, 0.01, 10.0)
    assert p.determined and p.reported() == (0.438, 0.051)
    assert p.as_dict("mu", "mu_err") == {"mu": 0.438, "mu_err": 0.051, "mu_undetermined": None}
    assert p.text() == "0.438 ± 0.051"


@pytest.mark.parametrize("value,err,active,expected", [
    (1.5e-12, 5.0, 0, "on its lower bound 0 mm"),       # the demo's delta: a bound value is not a measurement
    (3.0, 0.5, -1, "on its lower bound 0 mm"),          # the solver holds it there
    (150.0 - 1e-9, 5.0, 0, "on its upper bound 150 mm"),
    (20.0, math.nan, 0, "no finite standard error"),
    (20.0, 0.0, 0, "no finite standard error"),
    (75.0, 200.0, 0, "exceeds its allowed range"),
    (8.0, 5.0, 0, "2 standard errors (5 mm each) reach past its lower bound 0 mm"),
])
def test_undetermined_values_say_why(value, err, active, expected):
    p = fit_parameter("delta_mm", value, err, 0.0, 150.0, unit="mm", active=active)
    assert not p.determined and expected in p.reason
    assert p.reported() == (None, None)
    d = p.as_dict("delta_mm", "delta_err_mm")
    assert d["delta_mm"] is None and d["delta_err_mm"] is None and expected in d["delta_mm_undetermined"]
    assert p.text().startswith("undetermined (")


def test_a_profile_replaces_the_linear_interval():
    # the linear error says 74 +- 9.5 is clear of mu1 = 21, the chi-square says mu2 = mu1 is only 2 up: undetermined
    why = undetermined_reason(74.0, 9.5, 21.0, 81.0, profile=(2.0, 5.0), lo_text="mu1")
    assert why is not None and "do not exclude its lower bound mu1" in why
    assert undetermined_reason(74.0, 9.5, 21.0, 81.0, profile=(5.0, 4.5)) is None
    # without a profile the 2-sigma interval decides
    assert undetermined_reason(30.0, 5.0, 21.0, 81.0) is not None and undetermined_reason(30.0, 5.0, 19.0, 81.0) is None


def test_the_dataclass_holds_the_raw_value_but_never_reports_it():
    p = FitParameter("mu2_deg", 23.3, math.nan, 23.3, 83.3, "deg", "on its lower bound mu1")
    assert p.value == 23.3 and p.as_dict()["mu2_deg"] is None and p.as_dict()["mu2_deg_err"] is None
