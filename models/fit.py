"""Least-squares estimates of the model's mu and delta from an experiment's edge tracks.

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
from profilometry.core.errors import InputError
from profilometry.core.types import LateralSet

__all__ = ["FitResult", "fit_rotating"]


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
                  edge_mm=None if edge_mm is None else float(edge_mm))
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
