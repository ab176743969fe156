"""The similarity solutions of section 4.2 satisfy their equations and volume constraints."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad

from models import similarity as sim


def test_planar_volume_and_formulas():
    V, mu, U, t = 3.0, 0.6, 2.5, 7.0
    Y = sim.planar_extent(t, volume=V, mu=mu, speed=U)
    integral, _ = quad(lambda y: sim.planar_profile(y, t, volume=V, mu=mu, speed=U) ** 2, -Y, Y, epsabs=1e-13)
    assert integral / (2 * mu) == pytest.approx(V, rel=1e-10)
    assert sim.planar_profile(np.array([0.0]), t, volume=V, mu=mu, speed=U)[0] == pytest.approx(
        float(sim.planar_hmax(t, volume=V, mu=mu, speed=U)))


def test_rotating_volume_maximum_and_position():
    V, mu, om, t = 2.0, 0.7, 0.3, 11.0
    Y = float(sim.rotating_extent(t, volume=V, mu=mu, omega=om))
    integral, _ = quad(lambda y: sim.rotating_profile(y, t, volume=V, mu=mu, omega=om) ** 2, 0, Y, epsabs=1e-13)
    assert integral / (2 * mu) == pytest.approx(V, rel=1e-9)
    y = np.linspace(0, Y, 200001)
    H = sim.rotating_profile(y, t, volume=V, mu=mu, omega=om)
    assert H.max() == pytest.approx(float(sim.rotating_hmax(t, volume=V, mu=mu, omega=om)), rel=1e-8)
    assert y[np.argmax(H)] == pytest.approx(Y / (3 * math.sqrt(3)), abs=2 * (y[1] - y[0]))


def _residual(profile, y, t, *, dt, dy, rotating):
    q = lambda tt, yy: profile(yy, tt) ** 2  # noqa: E731
    H3 = lambda tt, yy: profile(yy, tt) ** 3  # noqa: E731
    q_t = (q(t + dt, y) - q(t - dt, y)) / (2 * dt)
    if rotating:  # (1/3)[y^2 (H^3/y)_y]_y
        flux = lambda yy: yy**2 * (H3(t, yy + dy) / (yy + dy) - H3(t, yy - dy) / (yy - dy)) / (2 * dy)  # noqa: E731
    else:  # (H^2 H_y)_y = (1/3) (H^3)_yy
        flux = lambda yy: (H3(t, yy + dy) - H3(t, yy - dy)) / (2 * dy)  # noqa: E731
    rhs = (flux(y + dy) - flux(y - dy)) / (2 * dy) / 3
    return q_t, rhs


def test_planar_profile_solves_eq_pb():
    """(H^2)_t = (|U_b|/mu) (H^2 H_y)_y = (|U_b|/(3 mu)) (H^3)_yy inside the dune."""
    V, mu, U, t = 1.0, 0.5, 2.0, 3.0
    prof = lambda y, tt: sim.planar_profile(y, tt, volume=V, mu=mu, speed=U)  # noqa: E731
    Y = float(sim.planar_extent(t, volume=V, mu=mu, speed=U))
    y = np.linspace(-0.8 * Y, 0.8 * Y, 9)
    q_t, rhs = _residual(prof, y, t, dt=1e-4, dy=1e-4, rotating=False)
    assert_allclose(q_t, U / mu * rhs, rtol=1e-4, atol=1e-7)


def test_rotating_profile_solves_eq_advectiondiffusion():
    """(mu/Omega)(H^2)_t = (1/3)[y^2 (H^3/y)_y]_y for delta = 0 inside the dune."""
    V, mu, om, t = 1.0, 0.5, 2.0, 3.0
    prof = lambda y, tt: sim.rotating_profile(y, tt, volume=V, mu=mu, omega=om)  # noqa: E731
    Y = float(sim.rotating_extent(t, volume=V, mu=mu, omega=om))
    y = np.linspace(0.1 * Y, 0.8 * Y, 8)
    q_t, rhs = _residual(prof, y, t, dt=1e-4, dy=1e-4, rotating=True)
    assert_allclose(mu / om * q_t, rhs, rtol=1e-4, atol=1e-7)
