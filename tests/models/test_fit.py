"""Least-squares mu and delta from edge tracks and H_max(t), on synthetic data with known truth."""

import math

import numpy as np
import pytest

from models.fit import fit_rotating
from models.lateral import rotating_model
from profilometry.core.errors import InputError
from profilometry.core.types import LateralSet

GRID = dict(cell_mm=5.0, domain_mm=1200.0)  # one grid for the synthetic data and the fit


@pytest.fixture(scope="module")
def synthetic():
    mu, delta, V, y0, om = math.tan(math.radians(36)), 20.0, 6.45e5, 250.0, 0.05
    t = np.linspace(5.0, 30.0, 6)
    truth = rotating_model(mu=mu, omega_rad_s=om, delta_mm=delta, volume_mm3=V, y0_mm=y0, times_s=t, **GRID)
    rng = np.random.default_rng(7)
    noisy = LateralSet(truth.y, truth.time, truth.H,
                       truth.y_minus + rng.normal(0, 2.0, t.size),
                       truth.y_plus + rng.normal(0, 2.0, t.size),
                       truth.y_max, truth.H_max + rng.normal(0, 1.0, t.size), {})
    return dict(data=noisy, mu=mu, delta=delta, V=V, y0=y0, om=om)


def test_fit_recovers_mu_and_delta(synthetic):
    s = synthetic
    r = fit_rotating(s["data"], omega_rad_s=s["om"], volume_mm3=s["V"], y0_mm=s["y0"], mu_start=0.65,
                     delta_start_mm=10.0, **GRID)
    # the model's edges move cell by cell (5 mm here), which the statistical errors do not
    # capture: the tolerances below allow for it (see the module docstring of models.fit)
    assert abs(r.mu / s["mu"] - 1) < 0.03
    assert abs(r.delta_mm - s["delta"]) < 2.0
    assert 0 < r.mu_err < 0.05 and 0 < r.delta_err_mm < 5
    assert r.covariance.shape == (2, 2) and r.n_points == 18
    assert r.chi2_reduced < 3
    np.testing.assert_allclose(r.model.time, s["data"].time)


def test_fit_needs_data(synthetic):
    s = synthetic
    empty = LateralSet(s["data"].y, s["data"].time, s["data"].H, *(np.full(6, np.nan) for _ in range(4)), {})
    with pytest.raises(InputError, match="finite track values"):
        fit_rotating(empty, omega_rad_s=s["om"], volume_mm3=s["V"], y0_mm=s["y0"])


@pytest.mark.slow
def test_delta_on_its_bound_is_reported_undetermined():
    """Issue 27: the demo reported delta = 1.5e-12 +- 5.0 mm (its lower bound; truth 5 mm).  Tracks made with delta = 0:
    the fit puts delta on its bound 0 (seed 0), and the result says it is undetermined instead of giving the bound."""
    mu, V, y0, om = math.tan(math.radians(36)), 6.45e5, 250.0, 0.05
    t = np.linspace(5.0, 30.0, 6)
    truth = rotating_model(mu=mu, omega_rad_s=om, delta_mm=0.0, volume_mm3=V, y0_mm=y0, times_s=t, **GRID)
    rng = np.random.default_rng(0)
    noisy = LateralSet(truth.y, truth.time, truth.H, truth.y_minus + rng.normal(0, 2.0, t.size), truth.y_plus + rng.normal(0, 2.0, t.size),
                       truth.y_max, truth.H_max + rng.normal(0, 1.0, t.size), {})
    r = fit_rotating(noisy, omega_rad_s=om, volume_mm3=V, y0_mm=y0, mu_start=0.65, delta_start_mm=10.0, **GRID)
    d = r.as_dict()
    assert not r.parameters["delta_mm"].determined and "lower bound 0 mm" in r.parameters["delta_mm"].reason
    assert d["delta_mm"] is None and d["delta_err_mm"] is None and d["delta_mm_undetermined"].startswith("on its lower bound")
    assert r.parameters["mu"].determined and abs(d["mu"] / mu - 1) < 0.03
