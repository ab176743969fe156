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
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares

from models import initial as _initial
from models.estimate import fit_parameter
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
    parameters : dict of str to models.estimate.FitParameter
        ``"mu"`` and (when fitted) ``"delta_mm"`` with whether the data
        determine them (a value on its bound, or with an error larger than
        its range, is undetermined): what the reports show.  The fields above
        are the solver's raw values.
    """

    mu: float
    mu_err: float
    delta_mm: float
    delta_err_mm: float
    covariance: np.ndarray
    chi2_reduced: float
    n_points: int
    model: LateralSet = field(repr=False)
    parameters: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """The ``fit.json`` mapping: ``mu``, ``mu_err``, ``delta_mm``, ``delta_err_mm`` (None where undetermined), each with
        its ``*_undetermined`` reason (None: determined), ``delta_held``, ``chi2_reduced``, ``n_points``."""
        out = self.parameters["mu"].as_dict("mu", "mu_err")
        if "delta_mm" in self.parameters:
            out.update(self.parameters["delta_mm"].as_dict("delta_mm", "delta_err_mm"), delta_held=False)
        else:
            out.update(delta_mm=self.delta_mm, delta_err_mm=None, delta_mm_undetermined=None, delta_held=True)
        return {**out, "chi2_reduced": self.chi2_reduced, "n_points": self.n_points}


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
    dof = max(n_pts - k_par, 1)
    chi2 = float(np.sum(res.fun**2) / dof)
    active = _at_bounds(res, lo, hi)
    cov = _covariance(res.jac, chi2, free=active == 0)
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    pars = {"mu": fit_parameter("mu", res.x[0], err[0], lo[0], hi[0], active=active[0])}
    if fit_delta:
        pars["delta_mm"] = fit_parameter("delta_mm", res.x[1], err[1], lo[1], hi[1], unit="mm", active=active[1])
    return FitResult(
        mu=float(res.x[0]), mu_err=float(err[0]),
        delta_mm=float(res.x[1]) if fit_delta else float(delta_mm),
        delta_err_mm=float(err[1]) if fit_delta else math.nan,
        covariance=cov, chi2_reduced=chi2, n_points=n_pts, model=model_for(res.x), parameters=pars,
    )


def _at_bounds(res, lo, hi) -> np.ndarray:
    """-1 / +1 where the solution sits on its lower / upper bound (the solver's flag, or within 1e-9 of the range), else 0."""
    x, lo, hi = np.asarray(res.x, float), np.asarray(lo, float), np.asarray(hi, float)
    tol = 1e-9 * (hi - lo)
    flag = np.asarray(getattr(res, "active_mask", np.zeros(x.size)), dtype=int).copy()
    flag[(flag == 0) & (x - lo <= tol)] = -1
    flag[(flag == 0) & (hi - x <= tol)] = 1
    return flag


def _covariance(J, scale: float, *, free) -> np.ndarray:
    """(J^T J)^-1 * scale over the free parameters; NaN rows and columns for those held on a bound (or all when singular)."""
    free = np.asarray(free, dtype=bool)
    k = J.shape[1]
    cov = np.full((k, k), np.nan)
    if not free.any():
        return cov
    Jf = np.asarray(J)[:, free]
    try:
        sub = np.linalg.inv(Jf.T @ Jf) * scale
    except np.linalg.LinAlgError:
        return cov
    cov[np.ix_(free, free)] = sub
    return cov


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
    model_s : list of ndarray of shape (ns,)
        The s grid of each curve's ``model`` (its finite points: a measured
        curve has none in the blind zone beside the blade).
    parameters : dict of str to models.estimate.FitParameter
        ``"mu1_deg"``, ``"mu2_deg"`` and (when fitted) ``"I0"`` with whether the
        curves determine them: what the reports show (the fields above are
        the solver's raw values; mu2 on its bound mu1 is mu2 = mu1).
    froude_scan : list of dict
        With ``scan_froude``: the fit repeated on the curves up to each
        Froude number in turn (``froude_max``, ``n_curves`` and the
        :meth:`reported` values).
    determined_from_froude : dict of str to float or None
        With ``scan_froude``: for each parameter, the smallest largest Froude
        number of the pooled curves from which it is determined and stays so
        as curves of higher Fr join (None: not determined by all the curves).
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
    model_s: list = field(repr=False, default_factory=list)
    parameters: dict = field(default_factory=dict)
    froude_scan: list = field(default_factory=list)
    determined_from_froude: dict = field(default_factory=dict)

    def reported(self) -> dict:
        """``mu1_deg``, ``mu1_err_deg``, ``mu2_deg``, ``mu2_err_deg``, ``I0``, ``I0_err``, each with its ``*_undetermined``
        reason: None where the curves do not determine it (I0 held: its value, no error, no reason)."""
        out = {**self.parameters["mu1_deg"].as_dict("mu1_deg", "mu1_err_deg"),
               **self.parameters["mu2_deg"].as_dict("mu2_deg", "mu2_err_deg")}
        if "I0" in self.parameters:
            out.update(self.parameters["I0"].as_dict("I0", "I0_err"))
        else:
            out.update(I0=self.I0, I0_err=None, I0_undetermined=None)
        return out

    def text(self) -> str:
        """``"mu1 = 21.00 ± 0.024 deg, mu2 = undetermined (on its lower bound mu1), I0 = 0.3 held"``."""
        p = self.parameters
        i0 = f"I0 = {p['I0'].text('.3g')}" if "I0" in p else f"I0 = {self.I0:g} held"
        return f"mu1 = {p['mu1_deg'].text('.2f')}, mu2 = {p['mu2_deg'].text('.2f')}, {i0}"

    def as_dict(self) -> dict:
        """JSON-ready numbers (no model curves); values the curves do not determine are None with the reason."""
        return {**self.reported(), "fit_I0": self.fit_I0, "covariance": self.covariance.tolist(),
                "chi2_reduced": self.chi2_reduced, "n_points": self.n_points, "b_mm": self.b_mm, "d_mm": self.d_mm,
                "H_mm": self.H_mm.tolist(), "speed_mm_s": self.speed_mm_s.tolist(), "froude": self.froude.tolist(),
                "dmu_dI": self.dmu_dI, "dmu_dI_err": self.dmu_dI_err, "I_max": self.I_max,
                "depth_scale": None if self.depth_scale is None else self.depth_scale.tolist(),
                "depth_scale_err": None if self.depth_scale_err is None else self.depth_scale_err.tolist(),
                "correlation_points": self.correlation_points, "froude_scan": self.froude_scan,
                "determined_from_froude": self.determined_from_froude}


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
    scan_froude: bool = False,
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
    scan_froude : bool
        Repeat the fit on the curves pooled from the lowest Froude number up
        to each in turn, and say from which Fr each parameter is determined
        (``froude_scan``, ``determined_from_froude``; one more fit per curve).

    Returns
    -------
    MuIFit
        Its ``parameters`` say which of mu1, mu2 (I0) the curves determine
        (:mod:`models.estimate`): a value on its bound, with an error larger
        than its range, or whose bound the data do not exclude (the scaled
        chi-square rises by less than 1 with the parameter held at the bound
        and the others refitted: mu2 at mu1 or at mu1 + 60 deg, I0 at 1e-4 or
        1e2) is undetermined, and I0 whenever mu2 is (I0 is where the law
        turns from mu1 to mu2).  The covariance of the others is that of the
        fit with those on a bound held there.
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
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    p0 = np.clip(p0, lo + 1e-6, hi - 1e-6)
    res = least_squares(residuals, p0, bounds=(lo, hi), x_scale="jac", diff_step=1e-4, xtol=1e-10, ftol=1e-10)
    dof = max(n_pts - k_par - n_depth, 1)
    chi2 = float(np.sum(res.fun**2) / dof)
    # the residuals' correlation length along s (points), averaged over the curves by their points
    bounds = np.cumsum([0] + [len(d[0]) for d in data])
    tau = float(sum(_correlation_length(res.fun[a:b]) * (b - a) for a, b in zip(bounds[:-1], bounds[1:])) / max(n_pts, 1))
    active = _at_bounds(res, lo, hi)
    cov_full = _covariance(res.jac, chi2 * tau, free=active == 0)
    cov_p = cov_full[:k_par, :k_par]
    # does the chi-square exclude the bounds of mu2 - mu1 (and ln I0)? (scaled as the covariance is)
    s_opt = float(np.sum(res.fun**2))
    prof = {i: tuple(None if active[i] == side else _profile(residuals, res.x, i, b, lo, hi, s_opt, chi2 * tau)
                     for side, b in ((-1, lo[i]), (1, hi[i]))) for i in range(1, k_par)}
    mu1, mu2, i0, scale = unpack(res.x)
    # (mu1, mu2 - mu1, ln I0) -> (mu1, mu2, I0)
    T = np.eye(k_par)
    T[1, 0] = 1.0
    if fit_I0:
        T[2, 2] = i0
    held = ~np.isfinite(np.diag(cov_p))  # on a bound: held there, no variance of its own
    cov = T @ np.where(np.isfinite(cov_p), cov_p, 0.0) @ T.T
    cov[held, :] = cov[:, held] = np.nan
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    if held.any() and np.isfinite(err[0]) and err[0] > 0:
        # mu2 held at mu1: mu1 then also takes up the rate dependence that mu2 could carry; its error is the profile's
        # (the others, mu2 included, refitted within their bounds), not the one given mu2 = mu1
        err[0] = max(err[0], _profile_error(residuals, res.x, 0, err[0], lo, hi, s_opt, chi2 * tau))
    scale_err = scale * np.sqrt(np.clip(np.diag(cov_full)[k_par:], 0.0, None)) if fit_depth else None
    t1, t2, rad = math.tan(math.radians(mu1)), math.tan(math.radians(mu2)), math.pi / 180.0
    slope = (t2 - t1) / i0
    grad = np.array([-(1 + t1**2) * rad / i0, (1 + t2**2) * rad / i0] + ([-slope / i0] if fit_I0 else []))
    # a parameter held on its bound adds no variance: the slope's error is the one given it (the slope is what the curves tell)
    cov0 = np.where(np.isfinite(cov), cov, 0.0)
    slope_err = float(math.sqrt(max(float(grad @ cov0 @ grad), 0.0))) if np.isfinite(cov0).all() and not held.all() else math.nan
    i_max = 0.0
    for h, u in zip(H * scale, U, strict=True):
        h_lo = SKIRT_FLOOR * h if b_mm == 0 else 0.0
        hh = np.linspace(h_lo, h, 2001)
        i_max = max(i_max, float(np.max(inertia_number(hh, speed=u, b=b_mm, d=d_mm, g=g_mm_s2))))
    pars = {"mu1_deg": fit_parameter("mu1_deg", mu1, err[0], lo[0], hi[0], unit="deg", active=active[0]),
            "mu2_deg": fit_parameter("mu2_deg", mu2, err[1], mu1 + lo[1], mu1 + hi[1], unit="deg", active=active[1], profile=prof[1],
                                     lo_text="mu1", hi_text=f"mu1 + {hi[1]:g} deg")}
    if fit_I0:
        pars["I0"] = fit_parameter("I0", i0, err[2], math.exp(lo[2]), math.exp(hi[2]), active=active[2], profile=prof[2])
        if not pars["mu2_deg"].determined and pars["I0"].determined:
            # I0 is where the law turns from mu1 to mu2: without mu2 it is only the other half of the slope (tan mu2 - tan mu1) / I0
            pars["I0"] = replace(pars["I0"], reason="not separable from mu2, which is undetermined: the curves give the slope of "
                                                    "the law at I = 0 only")
    fit = MuIFit(mu1_deg=mu1, mu1_err_deg=float(err[0]), mu2_deg=mu2, mu2_err_deg=float(err[1]), I0=i0,
                 I0_err=float(err[2]) if fit_I0 else math.nan, covariance=cov, chi2_reduced=chi2, n_points=n_pts,
                 b_mm=float(b_mm), d_mm=float(d_mm), H_mm=H, speed_mm_s=U, froude=froude_number(U, H, layer=b_mm, g=g_mm_s2),
                 model=models(res.x), fit_I0=fit_I0, dmu_dI=slope, dmu_dI_err=slope_err, I_max=i_max,
                 depth_scale=scale if fit_depth else None, depth_scale_err=scale_err, correlation_points=tau,
                 model_s=[d[0] for d in data], parameters=pars)
    if scan_froude:
        kw = dict(d_mm=d_mm, b_mm=b_mm, mu1_start_deg=mu1_start_deg, mu2_start_deg=mu2_start_deg, I0=I0, fit_I0=fit_I0,
                  fit_depth=fit_depth, sigma_floor=sigma_floor, g_mm_s2=g_mm_s2)
        _scan_froude(fit, curves, None if speeds_mm_s is None else list(speeds_mm_s), kw)
    return fit


def _profile(residuals, x, i: int, value: float, lo, hi, s_opt: float, scale: float) -> float:
    """Increase of the scaled chi-square with parameter ``i`` held at ``value`` and the others refitted (>= 0)."""
    keep = np.arange(x.size) != i

    def held(q):
        p = np.array(x, dtype=float)
        p[keep], p[i] = q, value
        return residuals(p)

    q0 = np.clip(x[keep], lo[keep] + 1e-6, hi[keep] - 1e-6)
    res = least_squares(held, q0, bounds=(lo[keep], hi[keep]), x_scale="jac", diff_step=1e-4, xtol=1e-8, ftol=1e-8)
    return max(float(np.sum(res.fun**2)) - s_opt, 0.0) / scale


def _profile_error(residuals, x, i: int, err0: float, lo, hi, s_opt: float, scale: float) -> float:
    """The standard error of parameter ``i`` from its profile: the larger distance, either side, at which the scaled
    chi-square (the others refitted) has risen by 1, searched in steps doubling from ``err0``; a side whose bound comes
    first gives the distance to that bound."""
    out = 0.0
    for side, bound in ((-1.0, lo[i]), (1.0, hi[i])):
        d0 = r0 = 0.0
        sigma = abs(bound - x[i])
        for k in (1.0, 2.0, 4.0, 8.0, 16.0):
            v = x[i] + side * k * err0
            at_bound = side * (v - bound) >= 0
            v = bound if at_bound else v
            d, r = abs(v - x[i]), math.sqrt(_profile(residuals, x, i, v, lo, hi, s_opt, scale))
            if r >= 1.0:
                sigma = d0 + (1.0 - r0) * (d - d0) / (r - r0)
                break
            if at_bound:
                break
            d0, r0 = d, r
        else:
            sigma = d0
        out = max(out, sigma)
    return out


def _scan_froude(fit: MuIFit, curves, speeds, kw) -> None:
    """Fill ``fit.froude_scan`` and ``fit.determined_from_froude``: the fit on the curves up to each Froude number in turn."""
    order = np.argsort(fit.froude, kind="stable")
    scan = []
    for k in range(1, len(order) + 1):
        sub = fit if k == len(order) else fit_mu_i(
            [curves[j] for j in order[:k]], speeds_mm_s=None if speeds is None else [speeds[j] for j in order[:k]], **kw)
        row = {"froude_max": float(fit.froude[order[k - 1]]), "n_curves": k, **sub.reported()}
        scan.append((row, {n: p.determined for n, p in sub.parameters.items()}))
    fit.froude_scan = [row for row, _ in scan]
    fit.determined_from_froude = {}
    for name in fit.parameters:
        since = None
        for row, det in reversed(scan):
            if not det[name]:
                break
            since = row["froude_max"]
        fit.determined_from_froude[name] = since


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
