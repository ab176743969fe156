"""Initial lateral profiles H(y, 0) for the lateral-spreading models (paper, section 4.2).

Every shape is fixed by its volume V = int H^2 dy / (2 mu) (each cross-section
perpendicular to the blade is a wedge of slope ``mu`` and area H^2/(2 mu)),
its centre ``y0`` and, where it has one, a width.  Any consistent length
unit.  The pre-wetted film is added by the solver, not here.

* :func:`gaussian`    A exp(-(y - y0)^2 / w^2)
* :func:`parabola`    A (1 - (y - y0)^2 / w^2) on |y - y0| < w
* :func:`triangle`    A - mu |y - y0|, slopes of exactly mu (A = (3 mu^2 V)^(1/3))
* :func:`rearranged_sandpile`   a cone of slope ``mu_s`` centred at y0 whose
  material at each y is rearranged into a wedge of slope mu against the blade:
  H^2 / (2 mu) = A(eta), the cone's cross-section at eta = |y - y0|,
  A = mu_s [c R - eta^2 arccosh(R / eta)], c = sqrt(R^2 - eta^2),
  R = (3 V / (pi mu_s))^(1/3).
* :func:`limited_sandpile`  the same with its slopes steeper than mu replaced
  by straight flanks of slope mu (tangent to it), then scaled in y and H by the
  same factor (which keeps the slopes) to restore the volume.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.optimize import brentq

from profilometry.core.errors import InputError

__all__ = ["SHAPES", "gaussian", "parabola", "triangle", "rearranged_sandpile", "limited_sandpile", "initial_profile", "half_width"]


def _positive(**kw):
    for name, value in kw.items():
        if value is None or not (np.isfinite(value) and value > 0):
            raise InputError(f"{name} must be a positive number, got {value!r}")


def gaussian(y, *, volume: float, mu: float, y0: float = 0.0, width: float):
    """Gaussian A exp(-(y - y0)^2 / width^2) of volume ``volume``.

    Parameters
    ----------
    y : ndarray of shape (n,)
        Positions along the blade.
    volume, mu : float
        Volume int H^2 dy / (2 mu) and perpendicular slope.
    y0, width : float
        Centre and e-folding half-width.

    Returns
    -------
    ndarray of shape (n,)
    """
    _positive(volume=volume, mu=mu, width=width)
    amp = math.sqrt(2.0 * mu * volume / (width * math.sqrt(math.pi / 2.0)))
    return amp * np.exp(-((np.asarray(y, dtype=float) - y0) ** 2) / width**2)


def parabola(y, *, volume: float, mu: float, y0: float = 0.0, width: float):
    """Parabolic mound A (1 - (y - y0)^2 / width^2) on |y - y0| < width, of volume ``volume``."""
    _positive(volume=volume, mu=mu, width=width)
    amp = math.sqrt(2.0 * mu * volume * 15.0 / (16.0 * width))
    xi = (np.asarray(y, dtype=float) - y0) / width
    return amp * np.clip(1.0 - xi**2, 0.0, None)


def triangle(y, *, volume: float, mu: float, y0: float = 0.0):
    """Triangle with slopes mu, A - mu |y - y0|, of volume ``volume`` (A = (3 mu^2 V)^(1/3))."""
    _positive(volume=volume, mu=mu)
    amp = (3.0 * mu**2 * volume) ** (1.0 / 3.0)
    return np.clip(amp - mu * np.abs(np.asarray(y, dtype=float) - y0), 0.0, None)


def _cone_section(eta, R: float, mu_s: float):
    """Cross-section area A(eta) of a cone (radius R, slope mu_s) at distance eta from its axis."""
    eta = np.abs(np.asarray(eta, dtype=float))
    inside = eta < R
    e = np.where(inside, eta, R)
    c = np.sqrt(np.clip(R**2 - e**2, 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        log_term = np.where(e > 0, e**2 * np.arccosh(np.where(e > 0, R / np.where(e > 0, e, 1.0), 1.0)), 0.0)
    return np.where(inside, np.clip(mu_s * (c * R - log_term), 0.0, None), 0.0)


def rearranged_sandpile(y, *, volume: float, mu: float, y0: float = 0.0, mu_s: float | None = None):
    """A sandpile (cone of slope ``mu_s``, default ``mu``) rearranged into wedges of slope mu.

    Parameters
    ----------
    y : ndarray of shape (n,)
    volume, mu : float
        Volume of the pile and perpendicular slope of the wedges.
    y0 : float
        Centre of the pile.
    mu_s : float, optional
        Slope of the initial cone (the paper uses tan 33 deg for sand).

    Returns
    -------
    ndarray of shape (n,)
        H(y) = sqrt(2 mu A(|y - y0|)).
    """
    mu_s = mu if mu_s is None else mu_s
    _positive(volume=volume, mu=mu, mu_s=mu_s)
    R = (3.0 * volume / (math.pi * mu_s)) ** (1.0 / 3.0)
    return np.sqrt(2.0 * mu * _cone_section(np.asarray(y, dtype=float) - y0, R, mu_s))


@functools.lru_cache(maxsize=64)
def _tangent_point(R: float, mu: float, mu_s: float) -> float:
    """Distance from the axis beyond which the rearranged sandpile is steeper than mu."""

    def steepness(e):  # |dH/deta| - mu, with dA/deta = -2 mu_s eta arccosh(R/eta)
        e = np.asarray(e, dtype=float)
        h = np.sqrt(2.0 * mu * _cone_section(e, R, mu_s))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(h > 0, mu * 2.0 * mu_s * e * np.arccosh(R / e) / h - mu, np.inf)

    # the steepness rises from -mu at the axis to +infinity at the rim (like (R - eta)^(-1/4))
    grid = R * (1.0 - np.geomspace(1.0, 1e-9, 400))[1:]
    vals = steepness(grid)
    k = int(np.argmax(vals > 0))
    if not vals[k] > 0:  # pragma: no cover - the rim singularity guarantees a crossing
        raise InputError("limited sandpile: no flank steeper than mu was found")
    lo = grid[k - 1] if k > 0 else 1e-9 * R
    return brentq(lambda e: float(steepness(e)), lo, grid[k], xtol=1e-14 * R)


def _limited_shape(eta, *, R: float, mu: float, mu_s: float):
    """Rearranged sandpile with flanks of slope mu beyond the tangent point, unscaled; and its half-width."""
    e_star = _tangent_point(float(R), float(mu), float(mu_s))
    h_star = float(np.sqrt(2.0 * mu * _cone_section(e_star, R, mu_s)))
    eta = np.abs(np.asarray(eta, dtype=float))
    inner = np.sqrt(2.0 * mu * _cone_section(np.minimum(eta, e_star), R, mu_s))
    flank = np.clip(h_star - mu * (eta - e_star), 0.0, None)
    return np.where(eta < e_star, inner, flank), e_star + h_star / mu


def _limited_geometry(volume: float, mu: float, mu_s: float) -> tuple[float, float, float]:
    """(cone radius R, scale factor, unscaled half-width) of the slope-limited sandpile."""
    R = (3.0 * volume / (math.pi * mu_s)) ** (1.0 / 3.0)
    _, hw = _limited_shape(0.0, R=R, mu=mu, mu_s=mu_s)
    # volume of the unscaled shape by Gauss-Legendre panels on (0, hw), both sides
    nodes, weights = np.polynomial.legendre.leggauss(64)
    edges = np.linspace(0.0, hw, 65)
    half = 0.5 * np.diff(edges)[:, None]
    pts = 0.5 * (edges[1:, None] + edges[:-1, None]) + half * nodes[None, :]
    Hs, _ = _limited_shape(pts, R=R, mu=mu, mu_s=mu_s)
    v_shape = np.sum(half * weights[None, :] * Hs**2) / mu
    return R, (volume / v_shape) ** (1.0 / 3.0), hw


def limited_sandpile(y, *, volume: float, mu: float, y0: float = 0.0, mu_s: float | None = None):
    """The rearranged sandpile with slopes limited to mu, rescaled to the volume ``volume``.

    The flanks where the rearranged profile is steeper than mu are replaced by
    straight lines of slope mu tangent to it; the shape is then scaled by one
    factor in both y and H (slopes unchanged) so that its volume is ``volume``.
    Same parameters as :func:`rearranged_sandpile`.
    """
    mu_s = mu if mu_s is None else mu_s
    _positive(volume=volume, mu=mu, mu_s=mu_s)
    R, scale, _ = _limited_geometry(volume, mu, mu_s)
    Hy, _ = _limited_shape((np.asarray(y, dtype=float) - y0) / scale, R=R, mu=mu, mu_s=mu_s)
    return scale * Hy


#: Names accepted by :func:`initial_profile` (and ``--initial`` on the command line).
SHAPES = ("gaussian", "parabola", "triangle", "sandpile", "limited-sandpile")


def initial_profile(kind: str, y, *, volume: float, mu: float, y0: float = 0.0, width: float | None = None, mu_s: float | None = None):
    """Dispatch on the shape name (one of :data:`SHAPES`); ``width`` for gaussian/parabola, ``mu_s`` for the sandpiles."""
    if kind == "gaussian":
        return gaussian(y, volume=volume, mu=mu, y0=y0, width=width)
    if kind == "parabola":
        return parabola(y, volume=volume, mu=mu, y0=y0, width=width)
    if kind == "triangle":
        return triangle(y, volume=volume, mu=mu, y0=y0)
    if kind == "sandpile":
        return rearranged_sandpile(y, volume=volume, mu=mu, y0=y0, mu_s=mu_s)
    if kind == "limited-sandpile":
        return limited_sandpile(y, volume=volume, mu=mu, y0=y0, mu_s=mu_s)
    raise InputError(f"initial must be one of {', '.join(SHAPES)}, got {kind!r}")


def half_width(kind: str, *, volume: float, mu: float, width: float | None = None, mu_s: float | None = None) -> float:
    """Distance from y0 beyond which the shape is (numerically) zero: its support half-width."""
    if kind == "gaussian":
        return 6.0 * width
    if kind == "parabola":
        return width
    if kind == "triangle":
        return (3.0 * mu**2 * volume) ** (1.0 / 3.0) / mu
    mu_s = mu if mu_s is None else mu_s
    R = (3.0 * volume / (math.pi * mu_s)) ** (1.0 / 3.0)
    if kind == "sandpile":
        return R
    if kind == "limited-sandpile":
        _, scale, hw = _limited_geometry(volume, mu, mu_s)
        return hw * scale
    raise InputError(f"initial must be one of {', '.join(SHAPES)}, got {kind!r}")
