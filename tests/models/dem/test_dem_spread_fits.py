"""The paper's joint fit of spreading Y0 (1 + t/t0)^p and the wedge-mass decay (pure)."""

import math

import numpy as np
import pytest

from models.dem.analysis import joint_spread_fit, spread_extra_fits


def _series(rng, *, Y0=40.0, X0=60.0, mu=0.41, p1=0.34, p2=-0.19, speed=1.0, noise=0.01):
    t = np.linspace(0.0, 2000.0, 120)
    t0 = Y0**2 / (5 * X0 * speed)
    g = 1.0 + t / t0
    jitter = lambda: np.exp(noise * rng.standard_normal(t.size))  # noqa: E731
    X = X0 * g**p2 * jitter()
    return t, Y0 * g**p1 * jitter(), X, mu * X0 * g**p2 * jitter(), t0


def test_joint_fit_recovers_the_five_parameters():
    rng = np.random.default_rng(11)
    t, Y, X, H, t0 = _series(rng)
    f = joint_spread_fit(t, Y, X, H, speed=1.0, t_min=50.0)
    assert f["p1"] == pytest.approx(0.34, abs=0.01) and f["p2"] == pytest.approx(-0.19, abs=0.01)
    assert f["mu"] == pytest.approx(0.41, rel=0.01) and f["Y0"] == pytest.approx(40.0, rel=0.05)
    assert f["t0"] == pytest.approx(t0, rel=0.1) and f["n"] == int((t > 50).sum())
    # t0 is tied to Y0 and X0 by the theory, not free: the similarity exponents come back from similarity data
    t, Y, X, H, _ = _series(rng, p1=0.4, p2=-0.2, speed=2.0)
    g = joint_spread_fit(t, Y, X, H, speed=2.0)
    assert g["p1"] == pytest.approx(0.4, abs=0.01) and g["p2"] == pytest.approx(-0.2, abs=0.01)


def test_joint_fit_needs_points():
    t = np.arange(5.0)
    assert math.isnan(joint_spread_fit(t, t + 1, t + 1, t + 1, speed=1.0, t_min=50.0)["p1"])


def test_wedge_mass_decay_exponent():
    rng = np.random.default_rng(12)
    t, Y, X, H, _ = _series(rng)
    mw = 5000.0 * (t + 30.0) ** -0.14 * np.exp(0.002 * rng.standard_normal(t.size))
    f = spread_extra_fits({"time": t, "Y": Y, "X": X, "H": H, "M_w": mw}, speed=1.0, t_min=0.0)
    assert f["p_M"] == pytest.approx(-0.14, abs=0.01)
    assert f["M_w_ratio"] == pytest.approx((2030.0 / 30.0) ** -0.14, rel=0.02)
    assert f["paper_p_M_layer"] == -0.14 and f["similarity_p_Y"] == 0.4 and f["joint_p1"] == pytest.approx(0.34, abs=0.01)
