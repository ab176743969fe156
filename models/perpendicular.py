"""The depth-averaged perpendicular profile of a bulldozed dune (paper, section 4.1).

The free surface h(x) in front of the blade (h = H at x = 0, the blade; the
dune in x > 0) obeys eq. (B.10) of Sauret et al.,

    dh/dx = -mu_b(I) / {1 + U_b^2 / (4 g (h+b)) [1 - 5 b^2 / (h+b)^2]},

with the inertia number I = 5 d h |U_b| / (2 sqrt(g) (h+b)^(5/2)) (B.8) and
the friction law mu_b(I) = mu1 + (mu2 - mu1) I / (I0 + I) (B.9).  Here b is
the depth of the incoming layer (the table lies at z = -b, the base of the
blade at z = 0, h is measured from z = 0) and d the grain diameter.

The profile is computed by quadrature of x as a function of h,

    x(h) = int_h^H {bracket(h') / mu_b(I(h'))} dh',

with composite Gauss-Legendre rules in the variable s = ln(h + b), which
removes the 1/h singularity of the b = 0 integrand.

* b = 0: the bracket grows like U_b^2/(4 g h) as h -> 0, so the surface
  flattens into a skirt whose length diverges logarithmically; the profile
  stops at a floor ``h_floor`` (default: one grain diameter d).
* b > 0: the bracket is smallest at the front, 1 - U_b^2/(g b).  Where the
  bracket reaches zero (at depth ``h_vertical``) the front is vertical; for
  |U_b| >= sqrt(g b) the model predicts that the front overturns.  The profile
  is then returned down to ``h_vertical`` only, with ``overturned=True``
  (or :class:`OverturningError` is raised, the default).

Units: any consistent set; the drivers take mm, mm/s and degrees and use
g = 9810 mm/s^2 (:data:`profilometry.core.scales.G_MM_S2`, re-exported here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import check_allocation
from profilometry.core.scales import G_MM_S2, froude_number, froude_speed

__all__ = [
    "FRONT_BAND",
    "perpendicular_summary",
    "G_MM_S2",
    "OverturningError",
    "PerpendicularProfile",
    "friction_coefficient",
    "inertia_number",
    "inertial_bracket",
    "surface_slope",
    "perpendicular_profile",
    "perpendicular_profile_for",
]

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)


class OverturningError(InputError):
    """The front of the modelled profile becomes vertical and would overturn (|U_b| >= sqrt(g b))."""


def friction_coefficient(inertia, *, mu1: float, mu2: float, I0: float):
    """Basal friction mu_b(I) = mu1 + (mu2 - mu1) I / (I0 + I), eq. (B.9).

    Parameters
    ----------
    inertia : float or ndarray
        Inertia number I >= 0 (dimensionless).
    mu1, mu2 : float
        Friction coefficients (tangents of the angles) at I = 0 and I -> infinity.
    I0 : float
        The inertia number at which mu_b is half-way between mu1 and mu2.

    Returns
    -------
    float or ndarray
        mu_b, same shape as ``inertia``.
    """
    inertia = np.asarray(inertia, dtype=float)
    return mu1 + (mu2 - mu1) * inertia / (I0 + inertia)


def inertia_number(h, *, speed: float, b: float, d: float, g: float):
    """Basal inertia number of the Bagnold profile, eq. (B.8).

    Parameters
    ----------
    h : float or ndarray
        Local depth above the base of the blade (length).
    speed : float
        |U_b|, the speed of the table relative to the blade (length/time).
    b, d : float
        Depth of the incoming layer and grain diameter (length).
    g : float
        Gravity (length/time^2).

    Returns
    -------
    float or ndarray
        I = 5 d h |U_b| / (2 sqrt(g) (h + b)^(5/2)).
    """
    h = np.asarray(h, dtype=float)
    return 5.0 * d * h * abs(speed) / (2.0 * math.sqrt(g) * (h + b) ** 2.5)


def inertial_bracket(h, *, speed: float, b: float, g: float):
    """The inertial factor {1 + U_b^2/(4 g (h+b)) [1 - 5 b^2/(h+b)^2]} of eq. (B.10)."""
    h = np.asarray(h, dtype=float)
    s = h + b
    return 1.0 + speed**2 / (4.0 * g * s) * (1.0 - 5.0 * b**2 / s**2)


def surface_slope(h, *, speed: float, b: float, d: float, g: float, mu1: float, mu2: float, I0: float):
    """Local slope dh/dx of the free surface at depth ``h``, eq. (B.10) (negative: h falls with x)."""
    mu = friction_coefficient(inertia_number(h, speed=speed, b=b, d=d, g=g), mu1=mu1, mu2=mu2, I0=I0)
    return -mu / inertial_bracket(h, speed=speed, b=b, g=g)


@dataclass
class PerpendicularProfile:
    """A computed perpendicular profile.

    Attributes
    ----------
    x : ndarray of shape (n,)
        Distance from the blade, increasing (length).
    h : ndarray of shape (n,)
        Surface height above the base of the blade, decreasing from ``H``.
    overturned : bool
        True when the front becomes vertical at ``h_vertical`` > 0 (or at the
        front for exactly |U_b| = sqrt(g b)); the profile then ends there.
    h_vertical : float
        Depth where the bracket of (B.10) vanishes (NaN when it does not).
    froude : float
        |U_b| / sqrt(g (H + b)) (:func:`profilometry.core.scales.froude_number`).
    floor : float
        The depth where the profile stops (``h_floor`` for b = 0, 0 for b > 0,
        ``h_vertical`` when overturned).
    """

    x: np.ndarray
    h: np.ndarray
    overturned: bool
    h_vertical: float
    froude: float
    floor: float


def _vertical_depth(*, speed: float, b: float, g: float, H: float) -> float:
    """Depth in [0, H] where the bracket vanishes (NaN if it stays positive)."""
    if b <= 0:
        return math.nan
    f0 = float(inertial_bracket(0.0, speed=speed, b=b, g=g))
    if f0 > 0:
        return math.nan  # the bracket is smallest at h = 0 on (0, (sqrt(15)-1) b)
    # the bracket rises from h = 0 to its maximum at h = (sqrt(15) - 1) b
    top = min(H, (math.sqrt(15.0) - 1.0) * b)
    if float(inertial_bracket(top, speed=speed, b=b, g=g)) <= 0:
        return top if top >= H else math.nan
    if f0 == 0:
        return 0.0
    return brentq(lambda hh: float(inertial_bracket(hh, speed=speed, b=b, g=g)), 0.0, top, xtol=1e-14 * max(b, 1.0), rtol=1e-14)


def perpendicular_profile(
    *,
    H: float,
    speed: float,
    mu1: float,
    mu2: float,
    I0: float,
    d: float,
    b: float = 0.0,
    g: float = G_MM_S2,
    h_floor: float | None = None,
    n: int = 400,
    allow_overturn: bool = False,
) -> PerpendicularProfile:
    """The free surface h(x) from the blade (h = H) to the front, eq. (B.10) by quadrature.

    Parameters
    ----------
    H : float
        Depth at the blade (length, e.g. mm).
    speed : float
        |U_b| (length/time, e.g. mm/s); for a rotating table Omega * y.
    mu1, mu2, I0 : float
        The mu(I) law (B.9); mu1, mu2 are friction coefficients (tangents).
    d : float
        Grain diameter (length).
    b : float, optional
        Depth of the incoming layer (length), >= 0.
    g : float, optional
        Gravity in the same units (default 9810 mm/s^2).
    h_floor : float, optional
        For b = 0 only: the depth where the (infinite) skirt is cut
        (default ``min(d, H/10)``).
    n : int, optional
        Number of quadrature panels (8 Gauss points each); also the number of
        profile points minus one.
    allow_overturn : bool, optional
        When the front becomes vertical, return the profile down to that depth
        with ``overturned=True`` instead of raising :class:`OverturningError`.

    Returns
    -------
    PerpendicularProfile
        ``x`` increasing from 0, ``h`` decreasing from ``H``.
    """
    for name, value in (("H", H), ("mu1", mu1), ("mu2", mu2), ("I0", I0), ("d", d), ("g", g)):
        if not (np.isfinite(value) and value > 0):
            raise InputError(f"{name} must be a positive number, got {value!r}")
    if not (np.isfinite(b) and b >= 0):
        raise InputError(f"b must be >= 0, got {b!r}")
    if not np.isfinite(speed):
        raise InputError(f"speed must be a finite number, got {speed!r}")
    if int(n) < 2:
        raise InputError(f"n must be >= 2, got {n!r}")
    speed = abs(float(speed))
    froude = froude_number(speed, H, layer=b, g=g)
    h_vert = _vertical_depth(speed=speed, b=b, g=g, H=H)
    overturned = bool(np.isfinite(h_vert))
    if overturned and not allow_overturn:
        raise OverturningError(
            f"the front becomes vertical at h = {h_vert:.4g} and overturns: |U_b| = {speed:.4g} >= sqrt(g b) = {math.sqrt(g * b):.4g}"
        )
    if b > 0:
        floor = h_vert if overturned else 0.0
    else:
        floor = min(d, H / 10.0) if h_floor is None else float(h_floor)
        if not (0 < floor < H):
            raise InputError(f"h_floor must lie in (0, H), got {h_floor!r}")
    # panels uniform in s = ln(h + b): dx = -bracket/mu dh = -(h+b) bracket/mu ds
    s = np.linspace(math.log(H + b), math.log(floor + b), int(n) + 1)
    mid = 0.5 * (s[1:] + s[:-1])
    half = 0.5 * (s[1:] - s[:-1])
    nodes = mid[:, None] + half[:, None] * _GL_NODES[None, :]
    hh = np.exp(nodes) - b
    integrand = np.exp(nodes) * inertial_bracket(hh, speed=speed, b=b, g=g) / friction_coefficient(
        inertia_number(hh, speed=speed, b=b, d=d, g=g), mu1=mu1, mu2=mu2, I0=I0
    )
    panel = -(half * (integrand @ _GL_WEIGHTS))  # half < 0: each panel adds a positive dx
    x = np.concatenate([[0.0], np.cumsum(panel)])
    h = np.exp(s) - b
    h[0], h[-1] = H, floor
    return PerpendicularProfile(x=x, h=h, overturned=overturned, h_vertical=float(h_vert), froude=froude, floor=float(floor))


def perpendicular_profile_for(
    *,
    H_mm: float,
    speed_mm_s: float | None = None,
    mu1_deg: float,
    mu2_deg: float,
    I0: float,
    d_mm: float,
    b_mm: float = 0.0,
    froude: float | None = None,
    g_mm_s2: float = G_MM_S2,
    h_floor_mm: float | None = None,
    n: int = 400,
    allow_overturn: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Perpendicular profile in physical units, angles in degrees.

    Give either ``speed_mm_s`` (|U_b| = Omega y) or ``froude`` = |U_b|/sqrt(g (H + b)) (:func:`profilometry.core.scales.froude_number`).

    Returns
    -------
    x_mm, h_mm : ndarray of shape (n + 1,)
        Distance from the blade and surface height, mm.

    Raises
    ------
    OverturningError
        When the front overturns and ``allow_overturn`` is False.
    """
    if (speed_mm_s is None) == (froude is None):
        raise InputError("give exactly one of speed_mm_s and froude")
    _check_inputs(H_mm=H_mm, speed_mm_s=speed_mm_s, mu1_deg=mu1_deg, mu2_deg=mu2_deg, I0=I0, d_mm=d_mm, b_mm=b_mm,
                  froude=froude, g_mm_s2=g_mm_s2, h_floor_mm=h_floor_mm, n=n)
    if froude is not None:
        speed_mm_s = froude_speed(froude, H_mm, layer=b_mm, g=g_mm_s2)
    prof = perpendicular_profile(
        H=H_mm, speed=speed_mm_s, mu1=math.tan(math.radians(mu1_deg)), mu2=math.tan(math.radians(mu2_deg)),
        I0=I0, d=d_mm, b=b_mm, g=g_mm_s2, h_floor=h_floor_mm, n=n, allow_overturn=allow_overturn,
    )
    if not (np.isfinite(prof.x).all() and np.isfinite(prof.h).all()):
        raise ParameterError("H_mm", f"the profile is not finite for H = {H_mm:g} mm, |U_b| = {abs(speed_mm_s):g} mm/s: values out of the model's range")
    return prof.x, prof.h


#: Bounds of the drivers' inputs (mm, mm/s, mm/s^2): a lab's dunes and tables, with a wide margin.
MAX_LENGTH_MM = 1e6
MAX_SPEED_MM_S = 1e7
MAX_G_MM_S2 = 1e8
MAX_I0 = 1e6
#: Bytes held per quadrature panel (8 Gauss nodes, about a dozen float64 temporaries).
BYTES_PER_PANEL = 8 * 8 * 12


def _check_inputs(*, H_mm, speed_mm_s, mu1_deg, mu2_deg, I0, d_mm, b_mm, froude, g_mm_s2, h_floor_mm, n) -> None:
    """Validate :func:`perpendicular_profile_for`'s inputs: finite, in range, a profile that fits in memory."""

    def number(name, v):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
            raise ParameterError(name, f"must be a finite number, got {v!r}")

    for name, v, hi in (("H_mm", H_mm, MAX_LENGTH_MM), ("d_mm", d_mm, MAX_LENGTH_MM), ("I0", I0, MAX_I0), ("g_mm_s2", g_mm_s2, MAX_G_MM_S2)):
        number(name, v)
        if not 0 < v <= hi:
            raise ParameterError(name, f"must be a positive number up to {hi:g}, got {v!r}")
    number("b_mm", b_mm)
    if not 0 <= b_mm <= MAX_LENGTH_MM:
        raise ParameterError("b_mm", f"must be >= 0 (and at most {MAX_LENGTH_MM:g}), got {b_mm!r}")
    if speed_mm_s is not None:
        number("speed_mm_s", speed_mm_s)
        if abs(speed_mm_s) > MAX_SPEED_MM_S:
            raise ParameterError("speed_mm_s", f"must be at most {MAX_SPEED_MM_S:g} in magnitude, got {speed_mm_s!r}")
    if froude is not None:
        number("froude", froude)
        if not 0 <= froude <= 1e3:
            raise ParameterError("froude", f"must lie in [0, 1000], got {froude!r}")
    for name, val in (("mu1_deg", mu1_deg), ("mu2_deg", mu2_deg)):
        number(name, val)
        if not (0 < val < 90):
            raise ParameterError(name, f"must be an angle in (0, 90) degrees, got {val!r}")
    if mu2_deg < mu1_deg:
        raise ParameterError("mu2_deg", f"({mu2_deg}) must be >= mu1_deg ({mu1_deg})")
    if h_floor_mm is not None:
        number("h_floor_mm", h_floor_mm)
        if not 0 < h_floor_mm < H_mm:
            raise ParameterError("h_floor_mm", f"must lie in (0, H), got {h_floor_mm!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ParameterError("n", f"must be a whole number >= 2, got {n!r}")
    check_allocation(float(n) * BYTES_PER_PANEL, "n", what=f"a profile of {n} points")


#: Depth band of the front (a fraction of H above the profile's last point) over which its angle is measured.
FRONT_BAND = 0.1


def perpendicular_summary(x_mm, h_mm, *, H_mm: float, speed_mm_s: float, y_mm: float, parameters) -> dict:
    """What ``perpendicular_model.json`` says of the model's profile: its parameters, with their origins, and its front.

    ``front_angle_deg`` is the mean slope angle of the profile over its lowest
    :data:`FRONT_BAND` H (a skirt at b = 0 gives a small angle, a front that
    steepens with b > 0 one above mu2); ``overturned`` is True when the profile
    stops where the front becomes vertical (b > 0, |U_b| near or above sqrt(g b)).
    """
    x, h = np.asarray(x_mm, float), np.asarray(h_mm, float)
    band = h <= h[-1] + FRONT_BAND * H_mm
    x_a = float(np.interp(h[-1] + FRONT_BAND * H_mm, h[::-1], x[::-1])) if band.any() else float(x[-1])
    run_mm = float(x[-1]) - x_a
    angle = math.degrees(math.atan2(FRONT_BAND * H_mm, run_mm))
    b = parameters.b_mm
    return {"H_mm": H_mm, "speed_mm_s": speed_mm_s, "y_mm": y_mm, "froude": float(froude_number(speed_mm_s, H_mm, layer=parameters.b_mm)),
            "sqrt_g_b_mm_s": math.sqrt(G_MM_S2 * b), "front_x_mm": float(x[-1]), "front_h_mm": float(h[-1]),
            "front_angle_deg": angle, "overturned": bool(b > 0 and h[-1] > 0), **parameters.as_dict()}
