"""Issue 26: the tip (and theta_M) of a master curve does not move with the height noise (core.measures.tip_fit)."""

import math

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from profilometry.core.measures import master_measures, theta_from_tip, tip_fit, tip_position

S = np.arange(0.0, 4.0, 0.005)


def _shape(kind, mu):
    u = S * mu
    if kind == "wedge":  # the paper's wedge: a straight slope at theta_M ending at the layer
        return np.clip(1.0 - u, 0.0, None)
    if kind == "bent":  # the synthetic dune's master shape (b = 0.15): flatter at the blade, steeper at the front
        return np.where(u <= 1.0, 1.0 - u + 0.15 * u * (1.0 - u), 0.0)
    r = 0.02  # a rounded toe (softplus of the wedge, radius 0.02 H): the tip is where its straight front meets the layer
    return r * np.logaddexp(0.0, (1.0 - u) / r)


def _noise(rng, sigma, corr):
    w = rng.standard_normal(len(S))
    if corr > 1:
        w = gaussian_filter1d(w, corr / 2.0)
    return sigma * w / w.std()


def _tips(kind, theta, sigma, corr, seeds, rule):
    mu = math.tan(math.radians(theta))
    rng = np.random.default_rng(7)
    return [rule(S, _shape(kind, mu) + _noise(rng, sigma, corr)) for _ in range(seeds)]


@pytest.mark.parametrize("kind", ["wedge", "bent", "round"])
@pytest.mark.parametrize("theta", [23.4, 33.0])
def test_noiseless_tip_is_the_truth(kind, theta):
    mu = math.tan(math.radians(theta))
    got = tip_position(S, _shape(kind, mu))
    assert got == pytest.approx(1.0 / mu, rel=2e-3 if kind == "round" else 1e-9)


@pytest.mark.parametrize("kind, theta", [("wedge", 33.0), ("bent", 23.4), ("round", 33.0)])
@pytest.mark.parametrize("corr", [1, 5])
def test_tip_is_unbiased_at_five_percent_noise(kind, theta, corr):
    """sigma_h = 5 % of H, correlated over 1 or 5 samples of the s grid: the mean tip over 200 seeds within 1.5 % of the
    truth and the mean theta_M within 0.3 deg (the former rule, points chosen by their noisy value, gave
    +6 to +45 % on these curves)."""
    mu = math.tan(math.radians(theta))
    tips = np.array([t["s_tip"] for t in _tips(kind, theta, 0.05, corr, 200, tip_fit)])
    assert np.isfinite(tips).all()
    assert abs(tips.mean() * mu - 1.0) < 0.015
    theta_err = np.degrees(np.arctan(1.0 / tips)) - theta
    assert abs(theta_err.mean()) < 0.3


@pytest.mark.parametrize("sigma, corr", [(0.02, 1), (0.02, 5), (0.05, 1)])
def test_tip_uncertainty_covers_the_truth(sigma, corr):
    """The stated 1-sigma (fit residuals and their correlation): the truth within 2 sigma in 85-100 % of 150 seeds."""
    theta = 23.4
    fits = _tips("bent", theta, sigma, corr, 150, tip_fit)
    z = np.array([(f["s_tip"] * math.tan(math.radians(theta)) - 1.0) / math.tan(math.radians(theta)) / f["s_tip_std"] for f in fits])
    inside = np.mean(np.abs(z) < 2.0)
    assert 0.85 <= inside <= 1.0, inside


def test_master_measures_state_the_tip_and_theta_uncertainty():
    rng = np.random.default_rng(3)
    m = master_measures(S, _shape("wedge", 0.5) + _noise(rng, 0.02, 1))
    assert m["theta_M_deg"] == theta_from_tip(m["s_tip"])
    assert 0 < m["s_tip_fit_std"] < 0.05
    # d theta / d s_tip = 1 / (1 + s^2) rad
    assert m["theta_M_fit_std_deg"] == pytest.approx(math.degrees(m["s_tip_fit_std"] / (1 + m["s_tip"] ** 2)))


def test_short_or_missing_front():
    assert math.isnan(tip_fit(S, np.full_like(S, np.nan))["s_tip"])
    s = np.arange(0.0, 3.0, 0.5)  # six points: too few to fit, the first crossing of the layer
    assert tip_position(s, 1 - s / 2.2) == pytest.approx(2.2, rel=1e-9)
    assert math.isnan(tip_fit(s, 1 - s / 2.2)["s_tip_std"])
