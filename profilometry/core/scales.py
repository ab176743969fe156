"""Physical scales shared by the experiment, the continuum models and the DEM.

One home for each rule (issue 13, point 3): gravity in the package's units,
the Froude number of a bulldozed dune, and the scales of lateral spreading
of the paper's section 4.2.2 (eq. ``scal``).  Pure functions of numbers or
arrays; lengths in mm, times in s, rates in rad/s unless a docstring says
otherwise (the DEM calls :func:`froude_number` with ``g = 1``, its
dimensionless units).

Rules
-----
Gravity
    ``G_MM_S2 = 9810`` mm/s^2 (9.81 m/s^2, the value every part of the package
    has always used).
Froude number
    ``Fr = |U_b| / sqrt(g (H + b))``: the paper's local Froude number (its
    section 4.1, ``U_b / sqrt(g (h + b))`` at the blade): the speed of the base
    relative to the blade against the speed of gravity waves on the depth above
    the plane at the blade, ``H`` (above the incoming layer, or above the blade's
    base) plus the layer's depth ``b`` (0 without a layer; NaN where
    ``H + b <= 0``).  On the rotating table ``|U_b| = |y| Omega``.  The same
    function for the experiment (``b`` its ``layer_mm``), the continuum model
    and the DEM (``b`` the measured level of the incoming layer, ``g = 1``).
Scales of lateral spreading (section 4.2.2)
    ``H0 = sqrt(2 mu V / y0)`` (:func:`depth_scale`),
    ``t0 = mu y0 / (|Omega| H0)`` (:func:`time_scale`),
    ``C = mu delta / H0`` (:func:`advection_number`), with ``V`` the volume of
    the grains, ``y0`` the position along the blade where the pile hit it,
    ``mu = tan(theta_M)`` and ``delta`` the offset of the rotation axis.

Examples
--------
>>> from profilometry.core.scales import froude_number, paper_scales
>>> round(float(froude_number(12.5, 50.0, layer=15.0)), 6)
0.015654
>>> sorted(paper_scales(mu=0.5, volume_mm3=6.0e5, y0_mm=250.0, omega_rad_s=0.05, delta_mm=20.0))
['C', 'H0_mm', 't0_s']
"""

from __future__ import annotations

import math

import numpy as np

from profilometry.core.errors import ParameterError
from profilometry.core.materials import Material, volume_mm3

__all__ = ["G_MM_S2", "PAPER_LAYER_MM", "froude_number", "froude_speed", "depth_scale", "time_scale", "advection_number",
           "paper_scales", "paper_scales_std", "experiment_scales"]

#: Gravity, mm/s^2.
G_MM_S2 = 9810.0
#: The paper's depth b of the incoming layer (section 2.1: its blade 15 +- 2 mm above the table), mm.
PAPER_LAYER_MM = 15.0


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, f"must be a positive number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(name, f"must be positive, got {value!r}")
    return v


def froude_number(speed, depth, *, layer, g: float = G_MM_S2):
    """The paper's local Froude number ``Fr = |U_b| / sqrt(g (H + b))`` (section 4.1).

    Parameters
    ----------
    speed : float or ndarray
        ``|U_b|``, the speed of the base relative to the blade, mm/s (on the
        rotating table ``|y| Omega``); its sign is ignored.
    depth : float or ndarray
        Depth at the blade H above the incoming layer, mm; broadcast against ``speed``.
    layer : float or ndarray
        Depth b of the incoming layer (the blade's base above the plane), mm; 0
        without a layer.  ``H + b`` is the depth above the plane, the paper's ``h + b``.
    g : float
        Gravity in the units of ``speed`` and ``depth`` (default mm/s^2; 1 in
        the DEM's dimensionless units).

    Returns
    -------
    float or ndarray
        Dimensionless, the broadcast shape of ``speed``, ``depth`` and ``layer``
        (a float for scalars); NaN where ``H + b <= 0`` or is NaN.

    Raises
    ------
    ParameterError
        If ``g`` is not a positive number, or ``layer`` is negative.
    """
    g = _positive("g", g)
    U = np.abs(np.asarray(speed, dtype=np.float64))
    b = np.asarray(layer, dtype=np.float64)
    if np.any(b < 0):
        raise ParameterError("layer", f"must be >= 0 (the depth of the incoming layer), got {layer!r}")
    D = np.asarray(depth, dtype=np.float64) + b
    with np.errstate(invalid="ignore", divide="ignore"):
        fr = np.where(D > 0, U / np.sqrt(g * np.where(D > 0, D, 1.0)), np.nan)
    return float(fr) if fr.ndim == 0 else fr



def froude_speed(froude, depth, *, layer, g: float = G_MM_S2):
    """The speed ``|U_b| = Fr sqrt(g (H + b))`` of a Froude number: the inverse of :func:`froude_number`.

    Parameters
    ----------
    froude : float or ndarray
        Fr (dimensionless).
    depth, layer, g
        As in :func:`froude_number` (mm, mm, mm/s^2).

    Returns
    -------
    float or ndarray
        mm/s (the units of ``sqrt(g depth)``); NaN where ``H + b <= 0``.
    """
    g = _positive("g", g)
    D = np.asarray(depth, dtype=np.float64) + np.asarray(layer, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        u = np.where(D > 0, np.asarray(froude, dtype=np.float64) * np.sqrt(g * np.where(D > 0, D, 1.0)), np.nan)
    return float(u) if u.ndim == 0 else u

def depth_scale(*, mu: float, volume_mm3: float, y0_mm: float) -> float:
    """The paper's depth scale ``H0 = sqrt(2 mu V / y0)``, mm.

    Parameters
    ----------
    mu : float
        Perpendicular slope tan(theta_M), > 0.
    volume_mm3 : float
        Volume of the grains V = m / rho, mm^3, > 0.
    y0_mm : float
        Position along the blade where the pile hit it, mm, > 0.

    Raises
    ------
    ParameterError
        If a parameter is not a positive number.
    """
    mu, V, y0 = _positive("mu", mu), _positive("volume_mm3", volume_mm3), _positive("y0_mm", y0_mm)
    return math.sqrt(2.0 * mu * V / y0)


def time_scale(*, mu: float, y0_mm: float, omega_rad_s: float, H0_mm: float) -> float:
    """The paper's time scale ``t0 = mu y0 / (|Omega| H0)``, s.

    Parameters
    ----------
    mu : float
        Perpendicular slope tan(theta_M), > 0.
    y0_mm : float
        Position along the blade where the pile hit it, mm, > 0.
    omega_rad_s : float
        Rotation rate of the table, rad/s (its magnitude is used; not 0).
    H0_mm : float
        Depth scale (:func:`depth_scale`), mm, > 0.
    """
    mu, y0, H0 = _positive("mu", mu), _positive("y0_mm", y0_mm), _positive("H0_mm", H0_mm)
    omega = _positive("omega_rad_s", abs(omega_rad_s) if omega_rad_s is not None else None)
    return mu * y0 / (omega * H0)


def advection_number(*, mu: float, delta_mm: float, H0_mm: float) -> float:
    """The paper's advection parameter ``C = mu delta / H0`` (dimensionless).

    Parameters
    ----------
    mu : float
        Perpendicular slope tan(theta_M), > 0.
    delta_mm : float
        Offset of the rotation axis in front of the blade, mm (finite; may be 0).
    H0_mm : float
        Depth scale (:func:`depth_scale`), mm, > 0.
    """
    mu, H0 = _positive("mu", mu), _positive("H0_mm", H0_mm)
    try:
        delta = float(delta_mm)
    except (TypeError, ValueError):
        raise ParameterError("delta_mm", f"must be a number, got {delta_mm!r}") from None
    if not math.isfinite(delta):
        raise ParameterError("delta_mm", f"must be finite, got {delta_mm!r}")
    return mu * delta / H0


def paper_scales_std(scales: dict, *, mu: float, mu_std: float, volume_mm3: float, volume_std_mm3: float) -> dict:
    """1-sigma of the scales of :func:`paper_scales` from those of mu and V (linear propagation, mm, s, 1).

    ``H0 = sqrt(2 mu V / y0)`` goes as ``mu**0.5 V**0.5``, ``t0 = mu y0 / (Omega H0)``
    and ``C = mu delta / H0`` as ``mu**0.5 V**-0.5``: each has the relative
    1-sigma ``0.5 * hypot(mu_std / mu, volume_std_mm3 / volume_mm3)`` (y0,
    Omega and delta taken as exact).  Both parts come from table 1 (the
    material's theta_M and its density range): they are systematic, the same
    for every sweep and experiment of a material.

    Parameters
    ----------
    scales : dict
        What :func:`paper_scales` returned (``H0_mm``, ``t0_s``, ``C``, those present).
    mu, mu_std : float
        tan(theta_M) and its 1-sigma.
    volume_mm3, volume_std_mm3 : float
        The pile's volume and its 1-sigma, mm^3.

    Returns
    -------
    dict
        ``NAME_std`` and ``NAME_std_sys`` (equal) for each scale of ``scales``.

    Examples
    --------
    >>> sc = paper_scales(mu=0.5, volume_mm3=6.0e5, y0_mm=250.0)
    >>> round(paper_scales_std(sc, mu=0.5, mu_std=0.05, volume_mm3=6.0e5, volume_std_mm3=0.0)["H0_mm_std"] / sc["H0_mm"], 3)
    0.05
    """
    for name, v in (("mu", mu), ("volume_mm3", volume_mm3)):
        if not (np.isfinite(v) and v > 0):
            raise ParameterError(name, f"must be a positive number, got {v!r}")
    for name, v in (("mu_std", mu_std), ("volume_std_mm3", volume_std_mm3)):
        if not (np.isfinite(v) and v >= 0):
            raise ParameterError(name, f"must be a finite number >= 0, got {v!r}")
    rel = 0.5 * float(np.hypot(mu_std / mu, volume_std_mm3 / volume_mm3))
    out = {}
    for key in ("H0_mm", "t0_s", "C"):
        if key in scales:
            out[f"{key}_std"] = out[f"{key}_std_sys"] = rel * abs(float(scales[key]))
    return out


def paper_scales(*, mu: float, volume_mm3: float, y0_mm: float, omega_rad_s: float | None = None,
                 delta_mm: float | None = None) -> dict:
    """The scales of lateral spreading of the paper's section 4.2.2, those that the inputs determine.

    Parameters
    ----------
    mu : float
        Leading-order perpendicular slope tan(theta_M).
    volume_mm3 : float
        Volume of the pile V = m / rho, mm^3.
    y0_mm : float
        Lateral position where the pile hit the blade, mm.
    omega_rad_s, delta_mm : float, optional
        Rotation rate (rad/s) and blade offset (mm); a scale that needs one
        is left out when it is None or not finite (or, for Omega, not positive:
        an unknown rate).

    Returns
    -------
    dict
        ``H0_mm`` (:func:`depth_scale`); with Omega ``t0_s``
        (:func:`time_scale`); with delta ``C`` (:func:`advection_number`).

    Raises
    ------
    ParameterError
        If ``mu``, ``volume_mm3`` or ``y0_mm`` is not a positive number.
    """
    H0 = depth_scale(mu=mu, volume_mm3=volume_mm3, y0_mm=y0_mm)
    out = {"H0_mm": H0}
    if omega_rad_s is not None and np.isfinite(omega_rad_s) and omega_rad_s > 0:
        out["t0_s"] = time_scale(mu=mu, y0_mm=y0_mm, omega_rad_s=omega_rad_s, H0_mm=H0)
    if delta_mm is not None and np.isfinite(delta_mm):
        out["C"] = advection_number(mu=mu, delta_mm=delta_mm, H0_mm=H0)
    return out


def experiment_scales(*, mass_g: float | None, y0_mm: float | None, material: Material | None = None, mu: float | None = None,
                      rho_g_cm3: float | None = None, omega_rad_s: float | None = None, delta_mm: float | None = None) -> dict:
    """An experiment's volume and scales of lateral spreading with their 1-sigma: the one assembly of them.

    ``mu`` and ``rho_g_cm3`` given are taken as exact; those left out come from
    the table-1 ``material`` (tan(theta_M) and the middle of the loose-compacted
    density range) with its errors (:attr:`Material.mu_M_std`, :attr:`Material.rho_std_g_cm3`).
    ``V = m / rho`` (:func:`~profilometry.core.materials.volume_mm3`), then
    :func:`paper_scales` and, where a material is known, :func:`paper_scales_std`.

    Parameters
    ----------
    mass_g : float or None
        Mass of the pile, g.
    y0_mm : float or None
        Lateral position where the pile hit the blade, mm.
    material : Material, optional
    mu, rho_g_cm3 : float, optional
        tan(theta_M) and the bulk density (g/cm^3), overriding the material's.
    omega_rad_s, delta_mm : float, optional
        As for :func:`paper_scales`.

    Returns
    -------
    dict
        Empty when the mass, y0, mu or the density is unknown; else ``mu``,
        ``mu_source`` ("given" or the table-1 material), ``volume_mm3`` and
        :func:`paper_scales`'s ``H0_mm`` (and ``t0_s``, ``C``); with a material
        also ``volume_mm3_std`` and :func:`paper_scales_std`'s ``NAME_std``,
        ``NAME_std_sys`` (mm^3, mm, s, 1).

    Examples
    --------
    >>> from profilometry.core.materials import get_material
    >>> sc = experiment_scales(mass_g=900.0, y0_mm=250.0, material=get_material("sand"), omega_rad_s=0.2, delta_mm=20.0)
    >>> sorted(k for k in sc if not k.endswith(("_std", "_sys")))
    ['C', 'H0_mm', 'mu', 'mu_source', 't0_s', 'volume_mm3']
    """
    mu_given, rho_given = mu is not None, rho_g_cm3 is not None
    if not mu_given and material is not None:
        mu = material.mu_M
    if not rho_given and material is not None:
        rho_g_cm3 = material.rho_g_cm3
    if not mass_g or not y0_mm or mu is None or rho_g_cm3 is None:
        return {}
    V = volume_mm3(mass_g, rho_g_cm3)
    out = {"mu": float(mu), "mu_source": "given" if mu_given else f"tan(theta_M) of {material.key} in table 1", "volume_mm3": V}
    sc = paper_scales(mu=float(mu), volume_mm3=V, y0_mm=float(y0_mm), omega_rad_s=omega_rad_s, delta_mm=delta_mm)
    out.update(sc)
    if material is not None:  # table 1's errors (a mu or density given is taken as exact)
        out["volume_mm3_std"] = 0.0 if rho_given else material.volume_std_mm3(mass_g)
        out.update(paper_scales_std(sc, mu=float(mu), mu_std=0.0 if mu_given else material.mu_M_std, volume_mm3=V,
                                    volume_std_mm3=out["volume_mm3_std"]))
    return out
