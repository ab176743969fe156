"""Least-squares estimates of the models' parameters from measurements.

* :func:`fit_rotating` - mu and delta of the rotating lateral model from an
  experiment's edge tracks (below);
* :func:`fit_mu_i` - mu1, mu2 (and I0) of the perpendicular mu(I) model from
  master curves at several Froude numbers (at the end of the module).

The rotating model (:func:`models.lateral.rotating_model`) is run for trial
values of the perpendicular slope mu and the offset delta of the rotation
axis; its inner and outer edges y_-(t), y_+(t) and maximum depth H_max(t) are
compared with the measured ones at the measured times.  The residuals, in
units of the measurement uncertainties ``sigma_y_mm`` and ``sigma_H_mm``, are
minimised with :func:`scipy.optimize.least_squares`; the uncertainties of
the parameters come from the Jacobian at the optimum, (J^T J)^-1 scaled by
the reduced chi-square (so they do not rely on the sigmas being exact).

The model runs share one grid (a grid that changed with the parameters would
make the residuals jump).  The model's edges, defined by H = 2e-4 H0, move by
about one cell at a time, so the residuals are not smooth below the cell
size: the quoted uncertainties are statistical only and understate the error
unless the cells are much finer than the measurement uncertainty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from models import initial as _initial
from models.lateral import rotating_model
from models.perpendicular import inertia_number, perpendicular_profile
from profilometry.core.errors import InputError
from profilometry.core.scales import G_MM_S2, PAPER_LAYER_MM, froude_number, froude_speed
from profilometry.core.types import LateralSet

__all__ = ["FitResult", "fit_rotating", "MuIFit", "fit_mu_i", "master_model"]


@dataclass
class FitResult:
    """Fitted parameters and their one-sigma uncertainties.

    Attributes
    ----------
    mu, mu_err : float
        Perpendicular slope and its standard error.
    delta_mm, delta_err_mm : float
        Axis offset (mm) and its standard error (NaN error when not fitted).
    covariance : ndarray of shape (k, k)
        Covariance of the fitted parameters (mu[, delta]).
    chi2_reduced : float
        Sum of squared normalised residuals per degree of freedom.
    n_points : int
        Number of residuals used.
    model : LateralSet
        The best model, at the times of the data used.
    """

    mu: float
    mu_err: float
    delta_mm: float
    delta_err_mm: float
    covariance: np.ndarray
    chi2_reduced: float
    n_points: int
    model: LateralSet = field(repr=False)


def _tracks(lat: LateralSet, t_min: float):
    keep = np.isfinite(lat.time) & (lat.time >= t_min)
    return lat.time[keep], {k: getattr(lat, k)[keep] for k in ("y_minus", "y_plus", "H_max")}


def _smallest_mu(initial: str, *, volume_mm3: float, y0_mm: float, mu_s: float | None) -> float:
    """Smallest slope whose initial mound (of this volume at y0) stays clear of y = 0.

    A gentler slope spreads the same volume wider; below this value the model
    has no initial condition, so the fit must not try it.
    """

    if initial == "gaussian":
        return 1e-3

    def clear(mu):
        try:
            return _initial.half_width(initial, volume=volume_mm3, mu=mu, mu_s=mu_s) < 0.98 * y0_mm
        except (InputError, ValueError):
            return False

    lo, hi = 1e-3, 10.0
    if clear(lo):
        return lo
    if not clear(hi):
        raise InputError(f"the initial {initial} of volume {volume_mm3:g} mm^3 crosses y = 0 for every mu: y0 = {y0_mm:g} mm is too small")
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if clear(mid) else (mid, hi)
    return hi


def fit_rotating(
    data: LateralSet,
    *,
    omega_rad_s: float,
    volume_mm3: float,
    y0_mm: float,
    mu_start: float = 0.7,
    delta_start_mm: float = 10.0,
    fit_delta: bool = True,
    delta_mm: float = 0.0,
    initial: str = "limited-sandpile",
    mu_s: float | None = None,
    t_min_s: float = 0.0,
    sigma_y_mm: float = 2.0,
    sigma_H_mm: float = 2.0,
    use: tuple[str, ...] = ("y_minus", "y_plus", "H_max"),
    cells_per_width: int = 40,
    domain_factor: float = 1.5,
    cell_mm: float | None = None,
    domain_mm: float | None = None,
    edge_mm: float | None = None,
    table_radius_mm: float | None = None,
) -> FitResult:
    """Fit mu (and delta) of the rotating model to measured edge tracks and H_max(t).

    Parameters
    ----------
    data : LateralSet
        Measured ``time`` (s), ``y_minus``, ``y_plus`` (mm), ``H_max`` (mm);
        NaN entries are ignored.
    omega_rad_s, volume_mm3, y0_mm : float
        Known rotation rate, grain volume m / rho and initial centre.
    mu_start, delta_start_mm : float
        Starting values.
    fit_delta : bool
        Fit delta too; otherwise it is held at ``delta_mm``.
    initial, mu_s : str, float
        Initial shape of the model (see :mod:`models.initial`).
    t_min_s : float
        Ignore data before this time (the rapid initial adjustment).
    sigma_y_mm, sigma_H_mm : float
        Measurement uncertainties of the edge positions and of H_max.
    edge_mm : float, optional
        Edge threshold of the model's tracks, mm (default: the data's
        ``edge_mm`` attribute, so model and data edges are measured alike).
    use : tuple of str
        Which tracks enter the fit.
    cells_per_width : int
        Resolution of the model runs (cells across the initial half-width).
    domain_factor : float
        The fixed domain of the model runs is this factor times the domain
        that the starting values need.
    cell_mm, domain_mm : float, optional
        Fix the model grid explicitly instead.  The model's edges carry a
        discretisation error of about one cell: use cells well below the
        measurement uncertainty.
    table_radius_mm : float, optional
        The table ends there: the model's grains leave beyond the rim
        (:func:`models.lateral.rotating_model`).

    Returns
    -------
    FitResult
    """
    t, tracks = _tracks(data, t_min_s)
    for name in use:
        if name not in tracks:
            raise InputError(f"use: unknown track {name!r} (choose from y_minus, y_plus, H_max)")
    sig = {"y_minus": sigma_y_mm, "y_plus": sigma_y_mm, "H_max": sigma_H_mm}
    masks = {k: np.isfinite(tracks[k]) for k in use}
    n_pts = int(sum(m.sum() for m in masks.values()))
    k_par = 2 if fit_delta else 1
    if n_pts <= k_par:
        raise InputError(f"data: only {n_pts} finite track values after t_min_s={t_min_s}, need more than {k_par}")
    if np.any(np.diff(t) <= 0):
        raise InputError("data: times must be strictly increasing")
    if edge_mm is None:
        edge_mm = data.attrs.get("edge_mm")
    common = dict(omega_rad_s=omega_rad_s, volume_mm3=volume_mm3, y0_mm=y0_mm, times_s=t, initial=initial, mu_s=mu_s,
                  edge_mm=None if edge_mm is None else float(edge_mm), table_radius_mm=table_radius_mm)
    # one grid for every trial (a grid that moved with the parameters would make the residuals jump)
    if cell_mm is None or domain_mm is None:
        first = rotating_model(mu=mu_start, delta_mm=delta_start_mm if fit_delta else delta_mm,
                               cells_per_width=cells_per_width, **common)
        cell = float(first.y[1] - first.y[0]) if cell_mm is None else cell_mm
        domain = domain_factor * (first.y[-1] + cell / 2) if domain_mm is None else domain_mm
    else:
        cell, domain = cell_mm, domain_mm
    grid = dict(cell_mm=cell, domain_mm=domain)

    def model_for(p):
        delta = float(p[1]) if fit_delta else delta_mm
        return rotating_model(mu=float(p[0]), delta_mm=delta, **grid, **common)

    def residuals(p):
        model = model_for(p)
        return np.concatenate([(getattr(model, k)[masks[k]] - tracks[k][masks[k]]) / sig[k] for k in use])

    mu_lo = _smallest_mu(initial, volume_mm3=volume_mm3, y0_mm=y0_mm, mu_s=mu_s)
    p0 = [max(mu_start, 1.05 * mu_lo), delta_start_mm] if fit_delta else [max(mu_start, 1.05 * mu_lo)]
    lo = [mu_lo, 0.0] if fit_delta else [mu_lo]
    hi = [10.0, 0.5 * y0_mm] if fit_delta else [10.0]
    res = least_squares(residuals, p0, bounds=(lo, hi), diff_step=1e-2, x_scale="jac", xtol=1e-4, ftol=1e-6)
    J = res.jac
    dof = max(n_pts - k_par, 1)
    chi2 = float(np.sum(res.fun**2) / dof)
    try:
        cov = np.linalg.inv(J.T @ J) * chi2
    except np.linalg.LinAlgError:
        cov = np.full((k_par, k_par), np.nan)
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return FitResult(
        mu=float(res.x[0]), mu_err=float(err[0]),
        delta_mm=float(res.x[1]) if fit_delta else float(delta_mm),
        delta_err_mm=float(err[1]) if fit_delta else math.nan,
        covariance=cov, chi2_reduced=chi2, n_points=n_pts, model=model_for(res.x),
    )


# --------------------------------------------------------------------------------------------
# the mu(I) law of the perpendicular model, from master curves


@dataclass
class MuIFit:
    """The mu(I) law fitted to master curves, with one-sigma uncertainties.

    Attributes
    ----------
    mu1_deg, mu1_err_deg, mu2_deg, mu2_err_deg : float
        Friction angles of the law (B.9) at I = 0 and I -> infinity and their standard errors, degrees.
    I0, I0_err : float
        I0 and its standard error (NaN when I0 was held fixed).
    covariance : ndarray of shape (k, k)
        Covariance of (mu1_deg, mu2_deg[, I0]).
    chi2_reduced : float
        Sum of squared normalised residuals per degree of freedom (the
        covariance is scaled by it, so the errors do not rely on the sigmas being exact).
    n_points : int
        Number of residuals (master-curve points) used.
    b_mm, d_mm : float
        The layer depth and grain diameter the model was run with.
    H_mm, speed_mm_s, froude : ndarray of shape (ncurves,)
        The depth at the blade, |U_b| and Froude number of each master curve.
    model : list of ndarray of shape (ns,)
        The fitted model's h/H on each curve's s grid.
    fit_I0 : bool
        Whether I0 was fitted.
    dmu_dI, dmu_dI_err : float
        (tan mu2 - tan mu1) / I0, the slope of the law at I = 0, and its
        standard error: what curves that stay at I << I0 determine even when
        mu2 and I0 separately are not.
    I_max : float
        The largest inertia number (B.8) on the fitted profiles: I0 is
        determined only if the curves reach I of order I0.
    depth_scale, depth_scale_err : ndarray of shape (ncurves,) or None
        The fitted ratio of each curve's true depth at the blade to its
        measured one, and its standard error (None when not fitted).
    correlation_points : float
        Integrated autocorrelation length of the normalised residuals along s,
        in points: the covariance is multiplied by it (1 for independent points).
    """

    mu1_deg: float
    mu1_err_deg: float
    mu2_deg: float
    mu2_err_deg: float
    I0: float
    I0_err: float
    covariance: np.ndarray
    chi2_reduced: float
    n_points: int
    b_mm: float
    d_mm: float
    H_mm: np.ndarray
    speed_mm_s: np.ndarray
    froude: np.ndarray
    model: list = field(repr=False, default_factory=list)
    fit_I0: bool = False
    dmu_dI: float = math.nan
    dmu_dI_err: float = math.nan
    I_max: float = math.nan
    depth_scale: np.ndarray | None = None
    depth_scale_err: np.ndarray | None = None
    correlation_points: float = 1.0

    def as_dict(self) -> dict:
        """JSON-ready numbers (no model curves)."""
        return {"mu1_deg": self.mu1_deg, "mu1_err_deg": self.mu1_err_deg, "mu2_deg": self.mu2_deg, "mu2_err_deg": self.mu2_err_deg,
                "I0": self.I0, "I0_err": self.I0_err, "fit_I0": self.fit_I0, "covariance": self.covariance.tolist(),
                "chi2_reduced": self.chi2_reduced, "n_points": self.n_points, "b_mm": self.b_mm, "d_mm": self.d_mm,
                "H_mm": self.H_mm.tolist(), "speed_mm_s": self.speed_mm_s.tolist(), "froude": self.froude.tolist(),
                "dmu_dI": self.dmu_dI, "dmu_dI_err": self.dmu_dI_err, "I_max": self.I_max,
                "depth_scale": None if self.depth_scale is None else self.depth_scale.tolist(),
                "depth_scale_err": None if self.depth_scale_err is None else self.depth_scale_err.tolist(),
                "correlation_points": self.correlation_points}


#: Depth (over H) down to which :func:`master_model` follows a layer-less skirt.
SKIRT_FLOOR = 1e-4


def master_model(s, *, H_mm: float, speed_mm_s: float, mu1_deg: float, mu2_deg: float, I0: float, d_mm: float, b_mm: float,
                 g_mm_s2: float = G_MM_S2, n: int = 300) -> np.ndarray:
    """The perpendicular model's h/H at s = x/H (eq. B.10; 0 beyond its front).

    Parameters
    ----------
    s : ndarray of shape (ns,)
        x/H.
    H_mm, speed_mm_s : float
        Depth at the blade (mm) and |U_b| (mm/s).
    mu1_deg, mu2_deg, I0 : float
        The mu(I) law (degrees).
    d_mm, b_mm : float
        Grain diameter and layer depth, mm.

    Returns
    -------
    ndarray of shape (ns,)
        h/H; a front that overturns ends where it becomes vertical.  Without a
        layer the skirt is followed down to h = :data:`SKIRT_FLOOR` H, so that
        the step to 0 beyond it is far below any measurement's noise (a step
        that moved with the parameters would make the residuals jump).
    """
    floor = SKIRT_FLOOR * H_mm if b_mm == 0 else None
    prof = perpendicular_profile(H=H_mm, speed=speed_mm_s, mu1=math.tan(math.radians(mu1_deg)), mu2=math.tan(math.radians(mu2_deg)),
                                 I0=I0, d=d_mm, b=b_mm, g=g_mm_s2, n=n, allow_overturn=True, h_floor=floor)
    return np.interp(np.asarray(s, dtype=float), prof.x / H_mm, prof.h / H_mm, right=0.0)


def _curve_conditions(curves, speeds_mm_s, g_mm_s2):
    H, U = [], []
    for k, mc in enumerate(curves):
        h = float(np.nanmedian(mc.H)) if np.isfinite(mc.H).any() else math.nan
        if speeds_mm_s is not None:
            u = float(speeds_mm_s[k])
        elif mc.attrs.get("omega_rad_s") is not None and np.isfinite(mc.y).any():
            u = abs(float(mc.attrs["omega_rad_s"])) * float(np.nanmedian(np.abs(mc.y)))
        elif np.isfinite(mc.attrs.get("froude", math.nan)):
            b = float(mc.attrs.get("froude_layer_mm", PAPER_LAYER_MM))  # the b its Froude number was taken with
            u = froude_speed(float(mc.attrs["froude"]), h, layer=b, g=g_mm_s2)
        else:
            raise InputError(f"curves[{k}]: no speed (give speeds_mm_s, or a master curve with omega_rad_s or froude)")
        if not (math.isfinite(h) and h > 0 and math.isfinite(u) and u >= 0):
            raise InputError(f"curves[{k}]: needs a positive depth at the blade and a finite speed, got H = {h:g} mm, |U_b| = {u:g} mm/s")
        H.append(h)
        U.append(u)
    return np.array(H), np.array(U)


def fit_mu_i(
    curves,
    *,
    d_mm: float,
    b_mm: float,
    mu1_start_deg: float = 21.0,
    mu2_start_deg: float = 30.0,
    I0: float = 0.3,
    fit_I0: bool = False,
    fit_depth: bool = True,
    speeds_mm_s=None,
    sigma_floor: float = 0.005,
    g_mm_s2: float = G_MM_S2,
) -> MuIFit:
    """Fit mu1, mu2 (and I0) of the perpendicular model (B.10) to master curves at several Froude numbers.

    Each master curve is compared with the model run at its own depth at the
    blade (the median H of its profiles) and speed |U_b| (``omega_rad_s`` times
    the median |y| of its profiles, else its Froude number): the residuals
    are (model - mean) / sigma on the curve's s grid, sigma = std / sqrt(count)
    (at least ``sigma_floor``), minimised by :func:`scipy.optimize.least_squares`
    over mu1 and mu2 - mu1 >= 0 (and ln I0).  The uncertainties come from the
    Jacobian at the optimum, (J^T J)^-1 scaled by the reduced chi-square and
    by the residuals' correlation length.

    Two things a measured master curve has that a model-made one has not, and
    that the uncertainties must carry (a virtual-rig experiment, extracted
    from rendered frames, put mu1 20 standard errors from its truth without
    them):

    * Its points are not independent: the s grid is much finer than the
      extraction's smoothing and the speckle's correlation, so neighbouring
      residuals move together (over some 50-120 points of ds = 0.005).  The
      covariance is multiplied by the integrated autocorrelation length of the
      normalised residuals along s (``1 + 2 sum rho_k`` up to the first
      negative lag, averaged over the curves by their points).
    * Its depth at the blade H is extrapolated from the points the laser sees
      beside the blade, a few tenths of a percent off, alike for every point
      of the curve.  With ``fit_depth`` each curve's true depth is a fitted
      multiple ``a`` of the measured one (``h/H = a g(s / a)`` at depth
      ``a H``; ``a`` within 0.8-1.25), which the law's slope does not trade
      against: the intercept at the blade fixes ``a``, the slope mu1.

    At the small inertia numbers of bulldozing on a layer (I < 0.05 up to Fr ~ 0.5) the
    law is nearly mu1 + (mu2 - mu1) I / I0: mu1 is well determined, mu2 (with
    I0 fixed) only through that slope, and mu2 and I0 together hardly at all;
    the covariance says so.  Without a layer (b = 0) I grows without bound at
    the front, which pins mu2.  The slope of the law at I = 0,
    (tan mu2 - tan mu1) / I0, is reported with its error (``dmu_dI``), and
    the largest inertia number the curves reach (``I_max``).

    Parameters
    ----------
    curves : sequence of profilometry.core.types.MasterCurve
        ``s``, ``mean``, ``std``, ``count``, ``H`` (mm), ``y`` (mm) and
        ``attrs["omega_rad_s"]`` or ``attrs["froude"]``.
    d_mm, b_mm : float
        Grain diameter and depth of the layer, mm.
    mu1_start_deg, mu2_start_deg, I0 : float
        Starting values (I0: the held value unless ``fit_I0``).
    fit_I0 : bool
        Fit I0 too.
    fit_depth : bool
        Fit each curve's depth at the blade as a multiple of the measured one
        (off for master curves whose H is exact, e.g. a model's own).
    speeds_mm_s : sequence of float, optional
        |U_b| of each curve (overrides what the curves say).
    sigma_floor : float
        Smallest uncertainty of a point of h/H.

    Returns
    -------
    MuIFit
    """
    curves = list(curves)
    if not curves:
        raise InputError("curves: give at least one master curve")
    for name, v in (("d_mm", d_mm), ("I0", I0), ("sigma_floor", sigma_floor)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{name} must be a positive number, got {v!r}")
    if not (math.isfinite(b_mm) and b_mm >= 0):
        raise InputError(f"b_mm must be >= 0, got {b_mm!r}")
    if not 0 < mu1_start_deg <= mu2_start_deg < 90:
        raise InputError(f"the starting angles need 0 < mu1 <= mu2 < 90 degrees, got {mu1_start_deg!r}, {mu2_start_deg!r}")
    H, U = _curve_conditions(curves, speeds_mm_s, g_mm_s2)
    data = []
    for mc in curves:
        s, mean = np.asarray(mc.s, float), np.asarray(mc.mean, float)
        std = np.asarray(mc.std, float)
        count = np.maximum(np.asarray(mc.count, float), 1.0) if mc.count is not None else np.ones_like(s)
        sig = np.where(np.isfinite(std), std / np.sqrt(count), np.nan)
        ok = np.isfinite(mean) & np.isfinite(s)
        data.append((s[ok], mean[ok], np.maximum(np.nan_to_num(sig[ok], nan=sigma_floor), sigma_floor)))
    n_pts = sum(len(d[0]) for d in data)
    k_par = 3 if fit_I0 else 2
    n_depth = len(data) if fit_depth else 0
    if n_pts <= k_par + n_depth:
        raise InputError(f"curves: only {n_pts} finite master-curve points, need more than {k_par + n_depth}")

    def unpack(p):
        mu1 = float(p[0])
        mu2 = min(mu1 + float(p[1]), 89.9)
        i0 = math.exp(float(p[2])) if fit_I0 else I0
        scale = np.exp(np.asarray(p[k_par:], dtype=float)) if fit_depth else np.ones(len(data))
        return mu1, mu2, i0, scale

    def models(p):
        mu1, mu2, i0, scale = unpack(p)
        return [a * master_model(s / a, H_mm=a * h, speed_mm_s=u, mu1_deg=mu1, mu2_deg=mu2, I0=i0, d_mm=d_mm, b_mm=b_mm, g_mm_s2=g_mm_s2)
                for (s, _, _), h, u, a in zip(data, H, U, scale, strict=True)]

    def residuals(p):
        return np.concatenate([(m - mean) / sig for m, (_, mean, sig) in zip(models(p), data, strict=True)])

    p0 = [mu1_start_deg, mu2_start_deg - mu1_start_deg] + ([math.log(I0)] if fit_I0 else []) + [0.0] * n_depth
    lo = [0.5, 0.0] + ([math.log(1e-4)] if fit_I0 else []) + [math.log(0.8)] * n_depth
    hi = [85.0, 60.0] + ([math.log(1e2)] if fit_I0 else []) + [math.log(1.25)] * n_depth
    p0 = np.clip(p0, np.array(lo) + 1e-6, np.array(hi) - 1e-6)
    res = least_squares(residuals, p0, bounds=(lo, hi), x_scale="jac", diff_step=1e-4, xtol=1e-10, ftol=1e-10)
    dof = max(n_pts - k_par - n_depth, 1)
    chi2 = float(np.sum(res.fun**2) / dof)
    # the residuals' correlation length along s (points), averaged over the curves by their points
    bounds = np.cumsum([0] + [len(d[0]) for d in data])
    tau = float(sum(_correlation_length(res.fun[a:b]) * (b - a) for a, b in zip(bounds[:-1], bounds[1:])) / max(n_pts, 1))
    try:
        cov_full = np.linalg.inv(res.jac.T @ res.jac) * chi2 * tau
    except np.linalg.LinAlgError:
        cov_full = np.full((k_par + n_depth, k_par + n_depth), np.nan)
    cov_p = cov_full[:k_par, :k_par]
    mu1, mu2, i0, scale = unpack(res.x)
    # (mu1, mu2 - mu1, ln I0) -> (mu1, mu2, I0)
    T = np.eye(k_par)
    T[1, 0] = 1.0
    if fit_I0:
        T[2, 2] = i0
    cov = T @ cov_p @ T.T
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    scale_err = scale * np.sqrt(np.clip(np.diag(cov_full)[k_par:], 0.0, None)) if fit_depth else None
    t1, t2, rad = math.tan(math.radians(mu1)), math.tan(math.radians(mu2)), math.pi / 180.0
    slope = (t2 - t1) / i0
    grad = np.array([-(1 + t1**2) * rad / i0, (1 + t2**2) * rad / i0] + ([-slope / i0] if fit_I0 else []))
    slope_err = float(math.sqrt(max(float(grad @ cov @ grad), 0.0))) if np.all(np.isfinite(cov)) else math.nan
    i_max = 0.0
    for h, u in zip(H * scale, U, strict=True):
        lo = SKIRT_FLOOR * h if b_mm == 0 else 0.0
        hh = np.linspace(lo, h, 2001)
        i_max = max(i_max, float(np.max(inertia_number(hh, speed=u, b=b_mm, d=d_mm, g=g_mm_s2))))
    return MuIFit(mu1_deg=mu1, mu1_err_deg=float(err[0]), mu2_deg=mu2, mu2_err_deg=float(err[1]), I0=i0,
                  I0_err=float(err[2]) if fit_I0 else math.nan, covariance=cov, chi2_reduced=chi2, n_points=n_pts,
                  b_mm=float(b_mm), d_mm=float(d_mm), H_mm=H, speed_mm_s=U, froude=froude_number(U, H, layer=b_mm, g=g_mm_s2),
                  model=models(res.x), fit_I0=fit_I0, dmu_dI=slope, dmu_dI_err=slope_err, I_max=i_max,
                  depth_scale=scale if fit_depth else None, depth_scale_err=scale_err, correlation_points=tau)


def _correlation_length(r) -> float:
    """Integrated autocorrelation length of a residual series, in points: ``1 + 2 sum rho_k`` up to the first negative lag (>= 1)."""
    r = np.asarray(r, dtype=float)
    if len(r) < 3:
        return 1.0
    r = r - r.mean()
    var = float(np.dot(r, r))
    if var <= 0:
        return 1.0
    f = np.fft.rfft(r, 2 * len(r))
    rho = np.fft.irfft(f * np.conj(f))[: len(r)] / var
    neg = np.flatnonzero(rho[1:] < 0)
    m = int(neg[0]) + 1 if len(neg) else len(r)
    return max(1.0, 1.0 + 2.0 * float(np.sum(rho[1:m])))
