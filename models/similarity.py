"""Similarity solutions of the lateral-spreading equations (paper, section 4.2).

Planar bulldozer, eqs. (pbsim1)-(pbsim2): H = H_max (1 - y^2/Y^2) on |y - yc| < Y with

    Y = (375 V U_b^2 t^2 / (8 mu))^(1/5),   H_max = (45 mu^3 V^2 / (64 t |U_b|))^(1/5).

Rotating bulldozer with delta = 0, eqs. (ssrot1)-(ssrot2): on 0 < y < Y

    H = mu/(Omega t) y^(1/3) (Y^(2/3) - y^(2/3)),   Y = (105 t^2 V Omega^2 / (4 mu))^(1/3),
    H_max = 2 mu Y / (3 sqrt(3) t Omega),            y_max = Y / (3 sqrt(3)).

V = int H^2 dy / (2 mu) is the volume of grains in the dune (each cross-section
is a wedge of slope mu and area H^2 / (2 mu)).  Any consistent units.  The dimensionless
forms used by :mod:`models.lateral` follow with ``mu = speed = omega = 1``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "planar_extent",
    "planar_hmax",
    "planar_profile",
    "rotating_extent",
    "rotating_hmax",
    "rotating_ymax",
    "rotating_profile",
]


def planar_extent(t, *, volume: float, mu: float, speed: float):
    """Half-width Y(t) of the planar similarity solution, eq. (pbsim2).

    Parameters
    ----------
    t : float or ndarray
        Time since the (virtual) point release.
    volume : float
        V = int H^2 dy / (2 mu).
    mu : float
        Perpendicular slope of the dune.
    speed : float
        |U_b|, the blade speed.
    """
    t = np.asarray(t, dtype=float)
    return (375.0 * volume * speed**2 * t**2 / (8.0 * mu)) ** 0.2


def planar_hmax(t, *, volume: float, mu: float, speed: float):
    """Maximum depth H_max(t) of the planar similarity solution, eq. (pbsim2)."""
    t = np.asarray(t, dtype=float)
    return (45.0 * mu**3 * volume**2 / (64.0 * t * abs(speed))) ** 0.2


def planar_profile(y, t, *, volume: float, mu: float, speed: float, centre: float = 0.0):
    """The planar similarity profile H(y, t), eq. (pbsim1).

    Parameters
    ----------
    y : ndarray of shape (n,)
        Positions along the blade.
    t : float
        Time.
    centre : float, optional
        The centre of the dune.

    Returns
    -------
    ndarray of shape (n,)
        H, zero outside |y - centre| < Y.
    """
    Y = planar_extent(t, volume=volume, mu=mu, speed=speed)
    hm = planar_hmax(t, volume=volume, mu=mu, speed=speed)
    xi = (np.asarray(y, dtype=float) - centre) / Y
    return np.where(np.abs(xi) < 1, hm * (1.0 - xi**2), 0.0)


def rotating_extent(t, *, volume: float, mu: float, omega: float):
    """Outer edge Y(t) of the rotating similarity solution (delta = 0), eq. (ssrot2)."""
    t = np.asarray(t, dtype=float)
    return (105.0 * t**2 * volume * omega**2 / (4.0 * mu)) ** (1.0 / 3.0)


def rotating_hmax(t, *, volume: float, mu: float, omega: float):
    """Maximum depth 2 mu Y / (3 sqrt(3) t Omega) of the rotating similarity solution."""
    t = np.asarray(t, dtype=float)
    return 2.0 * mu * rotating_extent(t, volume=volume, mu=mu, omega=omega) / (3.0 * math.sqrt(3.0) * t * omega)


def rotating_ymax(t, *, volume: float, mu: float, omega: float):
    """Position Y / (3 sqrt(3)) of the maximum of the rotating similarity solution."""
    return rotating_extent(t, volume=volume, mu=mu, omega=omega) / (3.0 * math.sqrt(3.0))


def rotating_profile(y, t, *, volume: float, mu: float, omega: float):
    """The rotating similarity profile H(y, t) for delta = 0, eq. (ssrot1) (zero outside 0 < y < Y)."""
    y = np.asarray(y, dtype=float)
    Y = rotating_extent(t, volume=volume, mu=mu, omega=omega)
    yy = np.clip(y, 0.0, None)
    H = mu / (omega * t) * np.cbrt(yy) * (Y ** (2.0 / 3.0) - yy ** (2.0 / 3.0))
    return np.where((y > 0) & (y < Y), H, 0.0)
