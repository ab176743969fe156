"""Measurements on DEM outputs: pure functions on arrays, plus :func:`analyse_slot` (reads a run folder).

Definitions (lengths in radii, speeds in sqrt(g r), forces in m g):

- **Solid fraction** ``phi`` on an (x, z) grid: each sphere's volume is spread
  over the bins by a quadrature of the unit ball (exact in the limit), divided by
  the bin volume ``dx dz W`` (W the slot width); time-averaged over frames.
- **Free surface** ``h(x)``: in each column, scanning up from the bottom, the
  first height where ``phi`` (averaged over one diameter along z) falls below
  ``fraction`` (1/2) of the bulk value (linear interpolation between bins).  The bulk value is the median of ``phi``
  over bins denser than half the maximum unless given.
- Without a layer, columns that never reach that threshold are the bare plane
  (``h = 0``).
- ``h_layer``: the level of the incoming layer (median of ``h`` over the last
  ``far`` radii before the periodic end of the domain; 0 without a layer): the
  DEM's h is measured from the plane under the layer, docs/spec.md's from the top of
  the layer, and this is where that top lies (the experiment gets it from
  the calibration of the table plane).
- **The master curve and its measures are the experiment's**
  (:mod:`profilometry.core.measures`): ``H = h(x_0) - h_layer`` with ``x_0``
  the first column (centre about one radius from the blade: the DEM sees the
  blade, where the experiment extrapolates into its blind zone; that column
  stands for the blade, x = 0), the curve
  ``(h - h_layer) / H`` against ``s = x / H`` on a common grid by
  :func:`~profilometry.core.measures.resample_scaled` (NaN where there is no
  data), and the tip, ``theta`` (theta_M: the straight line from the blade
  value 1 to the tip), ``slope_blade`` and ``slope_front``
  (``-d(h/H)/d(x/H)``, positive for a dune that falls away from the blade)
  by :func:`~profilometry.core.measures.master_measures`; the Froude number,
  the paper's local one ``|U_b| / sqrt(H + b)`` with ``b = h_layer`` (the depth
  above the plane at the blade, ``h(x_0)``), by
  :func:`profilometry.core.scales.froude_number` with g = 1.
- **Wedge mass** ``M_w = sum_j (u_j - U_b) / |U_b|`` (paper, figure 19) with
  ``U_b = -|U_b|`` the base velocity: 0 for grains moving with the base, 1 for
  grains at rest with the blade; ``mu_x, mu_z = |F_x|, |F_z| / (g M_w)`` with F
  the time-averaged force on the blade.
- **Edges** of lateral profiles and the run-out along the centre line: the
  experiment's :func:`~profilometry.core.measures.profile_edges` without its
  flank fit (the DEM has no blind zone), an empty column (NaN) being the bare
  plane (:func:`lateral_edges`).
- **Bagnold profile** (paper, equation B.5) in the blade frame with ``b`` the
  gap (0 without a layer) and ``D = h(x)`` the depth above the plane:
  ``u(z) = U_b - 5 (D - b) U_b / (3 D^{5/2}) [D^{3/2} - (D - z)^{3/2}]``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.optimize import least_squares

from models.dem import inputs as I
from models.dem.parse import iter_dump, parse_series_text, parse_throughput
from models.similarity import planar_extent, planar_hmax
from profilometry.core.measures import master_measures, profile_edges, resample_scaled
from profilometry.core.scales import froude_number

__all__ = [
    "ball_quadrature", "FieldAccumulator", "solid_fraction_xz", "free_surface", "wedge_mass", "blade_friction",
    "incoming_layer_height", "master_curve", "S_GRID", "MEASURES", "steady_measures", "bagnold_profile", "u_profiles", "SlotResult",
    "analyse_slot", "slot_edges", "surface_measures", "height_map_xy", "power_law_fit", "spread_series", "lateral_edges", "spread_edges",
    "quadratic_edges", "domain_check", "DOMAIN_FRACTION", "parabola_fit",
    "power_law_origin_fit", "planar_similarity", "similarity_ratios", "spread_fits", "analyse_spread",
    "steady_window", "STEADY_RULE", "copies_rms_offset", "joint_spread_fit", "wedge_mass_series", "spread_extra_fits", "PAPER_SPREAD",
    "SIMILARITY_SPREAD", "steady_attrs", "size_attrs", "throughput_attrs", "superseded_from",
]

#: The s = x / H grid of the steady master curves.
S_GRID = np.round(np.arange(0.0, 6.0 + 1e-9, 0.05), 10)
#: What measured the master curves, tips, slopes and edges (recorded in the files).
MEASURES = ("profilometry.core.measures: master curve by resample_scaled, s_tip/theta/slopes by master_measures, "
            "edges by profile_edges (flank=None, empty columns the bare plane); Froude |U_b|/sqrt(H + h_layer) by profilometry.core.scales.froude_number (g = 1)")


def ball_quadrature(n: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Points and weights of a midpoint quadrature of the unit ball.

    Returns
    -------
    points : ndarray of shape (k, 3)
    weights : ndarray of shape (k,)
        Equal weights summing to the ball's volume ``4 pi / 3``.
    """
    c = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    X, Y, Z = np.meshgrid(c, c, c, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    pts = pts[(pts ** 2).sum(1) <= 1.0]
    return pts, np.full(len(pts), 4.0 * math.pi / 3.0 / len(pts))


def _bin_index(v: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Uniform-bin index, -1 outside."""
    d = edges[1] - edges[0]
    k = np.floor((v - edges[0]) / d).astype(np.int64)
    k[(k < 0) | (k >= len(edges) - 1)] = -1
    return k


@dataclass
class FieldAccumulator:
    """Time average of solid fraction and velocity on an (x, z) grid.

    Parameters
    ----------
    x_edges, z_edges : ndarray
        Uniform bin edges (radii).  Positions are wrapped into
        ``[x_edges[0], x_edges[-1])`` (periodic in x) when ``periodic``.
    width : float
        Slot width (radii).
    """

    x_edges: np.ndarray
    z_edges: np.ndarray
    width: float
    periodic: bool = True
    quad_n: int = 6
    frames: int = 0
    _vol: np.ndarray = field(init=False, repr=False)
    _mu: np.ndarray = field(init=False, repr=False)
    _mw: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        self.x_edges = np.asarray(self.x_edges, float)
        self.z_edges = np.asarray(self.z_edges, float)
        shape = (len(self.x_edges) - 1, len(self.z_edges) - 1)
        self._vol = np.zeros(shape)
        self._mu = np.zeros(shape)
        self._mw = np.zeros(shape)
        self._pts, self._w = ball_quadrature(self.quad_n)

    def add(self, x: np.ndarray, z: np.ndarray, vx: np.ndarray | None = None, vz: np.ndarray | None = None) -> None:
        """Add one frame of particle centres (and velocities), arrays of shape (n,)."""
        x = np.asarray(x, float)[:, None] + self._pts[None, :, 0]
        z = np.asarray(z, float)[:, None] + self._pts[None, :, 2]
        if self.periodic:
            L = self.x_edges[-1] - self.x_edges[0]
            x = self.x_edges[0] + np.mod(x - self.x_edges[0], L)
        i = _bin_index(x.ravel(), self.x_edges)
        j = _bin_index(z.ravel(), self.z_edges)
        ok = (i >= 0) & (j >= 0)
        flat = (i * self._vol.shape[1] + j)[ok]
        w = np.broadcast_to(self._w, x.shape).ravel()[ok]
        size = self._vol.size
        self._vol += np.bincount(flat, weights=w, minlength=size).reshape(self._vol.shape)
        if vx is not None:
            wu = (w.reshape(-1) * np.broadcast_to(np.asarray(vx, float)[:, None], x.shape).ravel()[ok])
            self._mu += np.bincount(flat, weights=wu, minlength=size).reshape(self._vol.shape)
        if vz is not None:
            ww = (w.reshape(-1) * np.broadcast_to(np.asarray(vz, float)[:, None], x.shape).ravel()[ok])
            self._mw += np.bincount(flat, weights=ww, minlength=size).reshape(self._vol.shape)
        self.frames += 1

    @property
    def x(self) -> np.ndarray:
        return 0.5 * (self.x_edges[1:] + self.x_edges[:-1])

    @property
    def z(self) -> np.ndarray:
        return 0.5 * (self.z_edges[1:] + self.z_edges[:-1])

    def result(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``phi, u, w``, each of shape (nx, nz); velocities NaN where no grain passed."""
        if self.frames == 0:
            raise ValueError("no frames added")
        dv = (self.x_edges[1] - self.x_edges[0]) * (self.z_edges[1] - self.z_edges[0]) * self.width
        phi = self._vol / (dv * self.frames)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(self._vol > 0, self._mu / self._vol, np.nan)
            w = np.where(self._vol > 0, self._mw / self._vol, np.nan)
        return phi, u, w


def solid_fraction_xz(x: np.ndarray, z: np.ndarray, *, x_edges: np.ndarray, z_edges: np.ndarray, width: float,
                      periodic: bool = False) -> np.ndarray:
    """Solid fraction of one frame of spheres (radius 1) on an (x, z) grid.

    Parameters
    ----------
    x, z : ndarray of shape (n,)
        Centres (radii).
    x_edges, z_edges : ndarray of shape (nx + 1,), (nz + 1,)
    width : float
        Extent of the packing along y (radii).

    Returns
    -------
    ndarray of shape (nx, nz)
    """
    acc = FieldAccumulator(x_edges, z_edges, width, periodic=periodic)
    acc.add(x, z)
    return acc.result()[0]


def free_surface(phi: np.ndarray, z: np.ndarray, *, bulk: float | None = None, fraction: float = 0.5,
                 smooth: float = 2.0) -> np.ndarray:
    """Height where the solid fraction first falls below ``fraction * bulk``, scanning up.

    ``phi`` is first averaged along z over a window of about ``smooth`` radii
    (an odd number of bins; one diameter by default), which removes the
    layering of ordered packings (without it a lattice's gaps between layers
    would read as the surface).

    Parameters
    ----------
    phi : ndarray of shape (nx, nz)
    z : ndarray of shape (nz,)
        Bin centres, increasing, uniform.
    bulk : float, optional
        Bulk solid fraction; default the median of the smoothed ``phi`` over
        bins denser than half its maximum.
    fraction : float
        The surface is where ``phi`` falls to this fraction of ``bulk``.
    smooth : float
        Width of the z window (radii); 0 for none.

    Returns
    -------
    ndarray of shape (nx,)
        NaN for a column that never reaches the threshold.
    """
    phi = np.asarray(phi, float)
    if smooth > 0 and len(z) > 1:

        size = max(1, int(round(smooth / (z[1] - z[0]))))
        size += 1 - size % 2
        if size > 1:
            phi = uniform_filter1d(phi, size=size, axis=-1, mode="nearest")
    if bulk is None:
        top = np.nanmax(phi) if phi.size else 0.0
        dense = phi[phi > 0.5 * top]
        bulk = float(np.median(dense)) if dense.size else 0.0
    thr = fraction * bulk
    h = np.full(phi.shape[0], np.nan)
    if not thr > 0:
        return h
    for i, col in enumerate(phi):
        above = np.nonzero(col >= thr)[0]
        if above.size == 0:
            continue
        j = above[0]
        below = np.nonzero(col[j:] < thr)[0]
        if below.size == 0:
            h[i] = z[-1]
            continue
        k = j + below[0]  # first bin below threshold; k - 1 is at or above
        a, b = col[k - 1], col[k]
        h[i] = z[k - 1] + (a - thr) / (a - b) * (z[k] - z[k - 1])
    return h


def wedge_mass(vx_sum: np.ndarray, n_mobile: int, speed: float) -> np.ndarray:
    """``M_w = sum_j (u_j - U_b) / |U_b|`` with ``U_b = -speed``, from ``sum_j u_j``."""
    return (np.asarray(vx_sum, float) + n_mobile * speed) / speed


#: how :func:`steady_window` finds the steady part (stated in the files)
STEADY_RULE = ("models.dem.analysis.steady_window on M_w(t): the longest tail of the run in which every window of "
               "{window:g} passes (sliding by a quarter window) drifts by less than {tol:g} of the tail's mean "
               "(least-squares slope x window), at least {min_windows:g} windows long")


def steady_window(t: np.ndarray, y: np.ndarray, *, window: float, tol: float = 0.05,
                  min_windows: float = 2.0) -> tuple[float, float]:
    """The steady part ``[t_start, t_end]`` of a series: from where it stops trending to its end.

    Windows of length ``window`` slide back from the end by ``window / 4``;
    a window *trends* when the least-squares slope of ``y`` over it, times
    ``window``, exceeds ``tol`` times the mean of ``y`` over the last window.
    The steady part starts at the earliest window of the unbroken run of
    non-trending windows that ends at the end of the series, and must be at
    least ``min_windows * window`` long.

    Parameters
    ----------
    t : ndarray of shape (n,)
        Times, increasing.
    y : ndarray of shape (n,)
        The series (the wedge mass M_w, say); NaNs are ignored.
    window : float
        Window length, in the units of ``t`` (> 0).
    tol : float
        Relative drift allowed over one window.
    min_windows : float
        Shortest steady part, in windows.

    Returns
    -------
    (float, float)
        ``(t_start, t_end)``; ``t_start`` is NaN when the series never stops
        trending (or is too short to tell).
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    ok = np.isfinite(t) & np.isfinite(y)
    t, y = t[ok], y[ok]
    if not window > 0:
        raise ValueError(f"window must be > 0, got {window}")
    if t.size < 4:
        return math.nan, float(t[-1]) if t.size else math.nan
    t_end = float(t[-1])
    last = t >= t_end - window
    ref = abs(float(np.mean(y[last])))
    start = math.nan
    a = t_end - window
    while a >= t[0] - 1e-9 * window:
        m = (t >= a) & (t <= a + window)
        if m.sum() < 4:
            break
        slope = np.polyfit(t[m] - a, y[m], 1)[0]
        if abs(slope) * window > tol * ref:
            break
        start = a
        a -= window / 4.0
    if not np.isfinite(start) or t_end - start < min_windows * window * (1 - 1e-9):
        return math.nan, t_end
    return float(max(start, t[0])), t_end


def blade_friction(fx: float, fz: float, m_w: float) -> tuple[float, float]:
    """``(mu_x, mu_z) = (|F_x|, |F_z|) / (g M_w)`` (g = 1, unit mass)."""
    if not m_w > 0:
        return math.nan, math.nan
    return abs(fx) / m_w, abs(fz) / m_w


def incoming_layer_height(x: np.ndarray, h: np.ndarray, *, x_end: float, far: float = 15.0, layer: bool = True) -> float:
    """Height of the incoming layer above the plane: the median of ``h`` over ``x_end - far < x < x_end`` (0 without a layer), radii.

    The datum a DEM profile's depth is measured from: the slot's free surface
    where the layer enters, far ahead of the dune, in the run's own units.  Not
    the experiment's :func:`profilometry.core.measures.layer_level`, which
    measures something else: the small residual offset (a fraction of H, at
    most 3 %) of the flat layer ahead of the front in an already scaled master
    curve h/H, left by the laser sheet's calibration, and which is 0 when the
    curve does not show one.  The DEM knows where its layer comes in and how
    thick it is (tens of radii), so it takes that height directly.
    """
    if not layer:
        return 0.0
    m = (x > x_end - far) & (x < x_end) & np.isfinite(h)
    return float(np.median(h[m])) if m.any() else math.nan


def master_curve(x: np.ndarray, h: np.ndarray, *, h_layer: float, s_grid: np.ndarray | None = None):
    """Master curve ``(h - h_layer) / H`` against ``s = x / H`` for x >= 0.

    ``H = h(x_0) - h_layer`` with ``x_0`` the first x >= 0 (the first column,
    about one radius from the blade, stands for the blade: it is the profile's
    value at x = 0 too, so the curve is 1 for s <= x_0 / H).  On ``s_grid`` the
    curve is resampled by the experiment's
    :func:`profilometry.core.measures.resample_scaled` (NaN beyond the data).

    Parameters
    ----------
    x, h : ndarray of shape (nx,)
        Column centres and free surface above the plane (radii).
    h_layer : float
        Level of the incoming layer (:func:`incoming_layer_height`).
    s_grid : ndarray of shape (ns,), optional

    Returns
    -------
    H : float
    s : ndarray of shape (m,)
    hs : ndarray of shape (m,)
        On ``s_grid`` if given, else at ``x / H``.
    """
    x, h = np.asarray(x, float), np.asarray(h, float)
    m = x >= 0
    xs, hv = x[m], h[m]
    if xs.size == 0 or not np.isfinite(hv[0]):
        return math.nan, np.asarray(s_grid if s_grid is not None else []), np.full(len(s_grid) if s_grid is not None else 0, np.nan)
    H = float(hv[0] - h_layer)
    if s_grid is None:
        return H, xs / H, (hv - h_layer) / H
    s_grid = np.asarray(s_grid, float)
    if xs[0] > 0:
        xs, hv = np.r_[0.0, xs], np.r_[hv[0], hv]
    return H, s_grid, resample_scaled(xs, hv - h_layer, H, s_grid)[0]


def steady_measures(x: np.ndarray, h: np.ndarray, *, h_layer: float, speed: float,
                    s_grid: np.ndarray = S_GRID) -> tuple[np.ndarray, np.ndarray, dict]:
    """The master curve of a steady profile and what the experiment measures on one.

    Parameters
    ----------
    x, h : ndarray of shape (nx,)
        Column centres and the time-averaged free surface (radii).
    h_layer : float
        Level of the incoming layer (radii).
    speed : float
        |U_b| (sqrt(g r)).
    s_grid : ndarray of shape (ns,)
        Grid of the master curve.

    Returns
    -------
    s, hs : ndarray of shape (ns,)
        The master curve (:func:`master_curve`).
    measures : dict
        ``H``, ``froude`` (``|U_b| / sqrt(H + h_layer)``, the paper's local Froude number), ``s_tip``, ``theta_deg``
        (theta_M), ``slope_blade``, ``slope_front``
        (:func:`profilometry.core.measures.master_measures`).
    """
    H, s, hs = master_curve(x, h, h_layer=h_layer, s_grid=s_grid)
    mm = master_measures(s, hs)
    out = {"H": H, "froude": froude_number(speed, H, layer=h_layer, g=1.0), "s_tip": mm["s_tip"], "theta_deg": mm["theta_M_deg"],
           "slope_blade": mm["slope_blade"], "slope_front": mm["slope_front"]}
    return s, hs, out


def bagnold_profile(z: np.ndarray, depth: float, *, b: float, u_b: float) -> np.ndarray:
    """Bagnold profile (paper, equation B.5), NaN above the surface.

    Parameters
    ----------
    z : ndarray
        Height above the plane (radii).
    depth : float
        Surface height above the plane ``D = h(x)``.
    b : float
        Thickness of the layer (the gap; 0 without a layer).
    u_b : float
        Signed base velocity (``-|U_b|``).
    """
    z = np.asarray(z, float)
    D = float(depth)
    u = u_b - 5.0 * (D - b) * u_b / (3.0 * D ** 2.5) * (D ** 1.5 - np.clip(D - z, 0, None) ** 1.5)
    return np.where((z >= 0) & (z <= D), u, np.nan)


def u_profiles(x: np.ndarray, z: np.ndarray, u: np.ndarray, h: np.ndarray, stations: np.ndarray, *, b: float,
               u_b: float) -> tuple[np.ndarray, np.ndarray]:
    """DEM and Bagnold u(z) at the x stations (nearest columns); NaN above the surface.

    Returns
    -------
    dem, bagnold : ndarray of shape (len(stations), len(z))
    """
    dem = np.full((len(stations), len(z)), np.nan)
    bag = np.full_like(dem, np.nan)
    for k, xs in enumerate(stations):
        i = int(np.argmin(np.abs(x - xs)))
        if not np.isfinite(h[i]):
            continue
        dem[k] = np.where(z <= h[i], u[i], np.nan)
        bag[k] = bagnold_profile(z, h[i], b=b, u_b=u_b)
    return dem, bag


@dataclass
class SlotResult:
    """What :func:`analyse_slot` measured (arrays plus scalar summaries in ``attrs``)."""

    x: np.ndarray
    z: np.ndarray
    phi: np.ndarray
    u: np.ndarray
    w: np.ndarray
    h: np.ndarray
    s: np.ndarray
    master: np.ndarray
    time: np.ndarray
    fx: np.ndarray
    fz: np.ndarray
    m_w: np.ndarray
    stations: np.ndarray
    u_dem: np.ndarray
    u_bagnold: np.ndarray
    attrs: dict


def superseded_from(firsts: list) -> list[float]:
    """For each output part of a run (series or dump, in order), the step from which a later, resumed part supersedes
    it: the smallest first step of the parts after it (``inf`` if none; ``None`` marks an empty part)."""
    return [min((f for f in firsts[k + 1:] if f is not None), default=math.inf) for k in range(len(firsts))]


def slot_edges(p, *, dx: float = 2.0, dz: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The (x, z) bin edges of a slot's averaged fields: x over the periodic box, z from the plane to the blade's top (radii)."""
    box = I.slot_box(p)
    x_edges = np.arange(box[0], box[1] + 1e-9, dx)
    if abs(x_edges[-1] - box[1]) > 1e-6:
        x_edges = np.linspace(box[0], box[1], int(round((box[1] - box[0]) / dx)) + 1)
    return x_edges, np.arange(0.0, p.blade_height + dz / 2, dz)


def surface_measures(phi: np.ndarray, x: np.ndarray, z: np.ndarray, p) -> tuple:
    """The free surface of an averaged solid fraction and what the experiment measures on it.

    :func:`free_surface`, then (without a layer) an empty column as the bare
    plane, :func:`incoming_layer_height` over the last 15 radii of the box, and
    :func:`steady_measures`.

    Parameters
    ----------
    phi : ndarray of shape (nx, nz)
    x, z : ndarray of shape (nx,), (nz,)
        Bin centres (radii).
    p : SlotParams

    Returns
    -------
    h : ndarray of shape (nx,)
    h_layer : float
    s, hs : ndarray
        The master curve.
    measures : dict
        :func:`steady_measures`' ``H``, ``froude``, ``s_tip``, ``theta_deg``, ``slope_blade``, ``slope_front``.
    """
    h = free_surface(phi, z)
    if not p.layer:
        # no layer: a column that never reaches half the bulk fraction is the bare plane, h = 0 (a measurement)
        h[np.isnan(h)] = 0.0
    hl = incoming_layer_height(x, h, x_end=I.slot_box(p)[1], layer=p.layer)
    s, hs, measured = steady_measures(x, h, h_layer=hl, speed=p.speed)
    return h, hl, s, hs, measured


def analyse_slot(workdir: str | os.PathLike, params, *, steady_fraction: float = 0.5, dx: float = 2.0, dz: float = 1.0,
                 frame_every: int = 1) -> SlotResult:
    """Analyse a finished slot run folder (series and dumps from :func:`models.dem.run.run_slot`).

    The steady window is the last ``steady_fraction`` of the run (in steps).
    """

    wd = Path(workdir)
    p = params
    nparts = len(list(wd.glob("series.*.txt")))
    parts = [parse_series_text((wd / f"series.{k}.txt").read_text()) for k in range(nparts)]
    # a resumed part supersedes the rows of earlier parts from its restart step on
    ends = superseded_from([int(s[0, 0]) if s.size else None for s in parts])
    keep = [s[s[:, 0] < end] for s, end in zip(parts, ends) if s.size]
    series = np.concatenate(keep) if keep else np.zeros((0, 5))
    if series.size == 0:
        raise ValueError(f"{wd}: no series data")
    dt = p.contact.dt
    step_end = series[-1, 0]
    m_w = wedge_mass(series[:, 4], p.particles, p.speed)
    pass_time = p.length / p.speed
    t0, t1 = steady_window(series[:, 0] * dt, m_w, window=STEADY_WINDOW_PASSES * pass_time, tol=STEADY_TOL)
    found = bool(np.isfinite(t0))
    step0 = t0 / dt if found else step_end * (1.0 - steady_fraction)
    steady = series[:, 0] >= step0
    acc = FieldAccumulator(*slot_edges(p, dx=dx, dz=dz), p.width)
    dumps = [wd / f"dump.{k}.slot" for k in range(nparts) if (wd / f"dump.{k}.slot").exists()]
    stops = superseded_from([next((fr.step for fr in iter_dump(f)), None) for f in dumps])
    for f, stop in zip(dumps, stops):
        for fr in iter_dump(f, every=frame_every, min_step=int(math.ceil(step0 - 1e-6))):
            if fr.step >= stop:
                break
            acc.add(fr["x"], fr["z"], fr["vx"], fr["vz"])
    phi, u, w = acc.result()
    x, z = acc.x, acc.z
    h, hl, s, hs, measured = surface_measures(phi, x, z, p)
    H = measured["H"]
    fx, fz = series[:, 1], series[:, 3]
    mw_mean = float(np.mean(m_w[steady]))
    mu_x, mu_z = blade_friction(float(np.mean(fx[steady])), float(np.mean(fz[steady])), mw_mean)
    b = p.gap if p.layer else 0.0
    stations = np.array([0.25, 0.5, 1.0, 1.5]) * (H if np.isfinite(H) else 10.0)
    u_dem, u_bag = u_profiles(x, z, u, h, stations, b=b, u_b=-p.speed)
    h0 = float(h[np.nonzero(x >= 0)[0][0]])
    attrs = {
        "speed": p.speed, "layer": p.layer, "particles": p.particles,
        "h_blade": h0, "h_layer": hl,
        "M_w": mw_mean, "M_w_std": float(np.std(m_w[steady])),
        "F_x": float(np.mean(fx[steady])), "F_z": float(np.mean(fz[steady])), "mu_x": mu_x, "mu_z": mu_z,
        "steps_run": int(step_end), "time_run": float(step_end * dt), "passes_run": float(step_end * dt * p.speed / p.length),
        "steady_from_time": float(step0 * dt), "frames_averaged": acc.frames,
        **steady_attrs(t0, t1, speed=p.speed, length=p.length), **size_attrs(p),
        "bulk_phi": float(np.median(phi[phi > 0.5 * np.nanmax(phi)])),
        **measured, "measures": MEASURES,
    }
    # the step ranges of the output parts (a resumed part supersedes earlier ones from its restart step)
    attrs["parts_steps"] = [[int(s_[0, 0]), int(s_[-1, 0])] for s_ in parts if s_.size]
    attrs["params"] = p.as_dict()
    attrs["lammps_inputs"] = {f.name: f.read_text() for f in sorted(wd.glob("in.*.slot"))}
    attrs["lammps_version"] = _log_version(wd / "log.0.lammps")
    attrs.update(throughput_attrs(wd))
    return SlotResult(x, z, phi, u, w, h, s, hs, series[:, 0] * dt, fx, fz, m_w, stations, u_dem, u_bag, attrs)


#: window of :func:`steady_window` on a slot's M_w(t), in passes of the base, and the drift allowed per window
STEADY_WINDOW_PASSES = 0.5
STEADY_TOL = 0.05


def steady_attrs(t0: float, t1: float, *, speed: float, length: float) -> dict:
    """The attributes that state a slot run's steady window (found by :func:`steady_window` on M_w(t)).

    ``steady_from_data`` is False when the run never stopped trending (the
    averages are then over a fixed last fraction and are not steady values).
    """
    found = bool(np.isfinite(t0))
    return {
        "steady_from_data": found,
        "steady_window_time": [float(t0), float(t1)],
        "steady_window_passes": float((t1 - t0) * speed / length) if found else 0.0,
        "steady_rule": STEADY_RULE.format(window=STEADY_WINDOW_PASSES, tol=STEADY_TOL, min_windows=2.0),
    }


def size_attrs(p) -> dict:
    """The size of a slot run as the files state it: grains, slot (DELTA and radii), blade gap."""
    return {
        "slot_nx": int(p.nx), "slot_ny": int(p.ny), "slot_length": float(p.length), "slot_width": float(p.width),
        "slot": f"{p.nx} x {p.ny} DELTA ({p.length:.1f} x {p.width:.1f} radii), {p.particles} grains, "
                + (f"blade {p.gap:g} radii up" if p.layer else "blade at the plane"),
    }


def throughput_attrs(workdir: str | os.PathLike) -> dict:
    """Steps, wall time, MPI ranks and atom-steps/s of a run folder's logs (settling included, stated apart).

    Ranks are those of the last part; ``atom_steps_per_s`` is over all parts of the run (not the settling).
    """
    wd = Path(workdir)
    logs = sorted(wd.glob("log.*.lammps"), key=lambda f: int(f.name.split(".")[1]) if f.name.split(".")[1].isdigit() else -1)
    parts = [parse_throughput(f.read_text()) for f in logs if f.name.split(".")[1].isdigit()]
    steps = sum(x["steps"] for x in parts)
    secs = sum(x["seconds"] for x in parts)
    work = sum(x["steps"] * x["atoms"] for x in parts)
    out = {"run_steps": int(steps), "run_seconds": float(secs), "ranks": int(parts[-1]["ranks"]) if parts else 1,
           "atom_steps_per_s": float(work / secs) if secs > 0 else math.nan,
           "run_finished": bool(parts and parts[-1]["finished"] and (wd / "restart.slot.final").exists())}
    settle = wd / "settle" / "log.settle.lammps"
    info = wd / "run.json"
    meta = json.loads(info.read_text()) if info.exists() else {}
    out["settle_steps"] = int(meta.get("settle_steps", 0))
    if settle.exists():
        st = parse_throughput(settle.read_text())
        out["settle_steps"], out["settle_seconds"] = st["steps"], st["seconds"]
    return out


def _log_version(log: Path) -> str:
    """The ``LAMMPS (22 Jul 2025 ...)`` banner of a log file, or "unknown"."""
    try:
        with open(log) as f:
            for line in f:
                if line.startswith("LAMMPS ("):
                    return line.strip()
    except OSError:
        pass
    return "unknown"


# ----------------------------------------------------------------- lateral spreading

def height_map_xy(x: np.ndarray, y: np.ndarray, z: np.ndarray, *, x_edges: np.ndarray, y_edges: np.ndarray,
                  dz: float = 1.0, z_max: float = 200.0, bulk: float | None = None) -> np.ndarray:
    """Free surface ``h(x, y)`` of one frame: per (x, y) column, as :func:`free_surface`.

    Each sphere's volume is spread by the ball quadrature over (x, y, z) bins.

    Returns
    -------
    ndarray of shape (nx, ny)
    """
    pts, wts = ball_quadrature(4)
    z_edges = np.arange(0.0, z_max + dz, dz)
    X = (np.asarray(x)[:, None] + pts[None, :, 0]).ravel()
    Y = (np.asarray(y)[:, None] + pts[None, :, 1]).ravel()
    Z = (np.asarray(z)[:, None] + pts[None, :, 2]).ravel()
    i, j, k = _bin_index(X, x_edges), _bin_index(Y, y_edges), _bin_index(Z, z_edges)
    ok = (i >= 0) & (j >= 0) & (k >= 0)
    nx, ny, nz = len(x_edges) - 1, len(y_edges) - 1, len(z_edges) - 1
    vol = np.bincount((i * ny + j)[ok] * nz + k[ok], weights=np.broadcast_to(wts, (len(x), len(wts))).ravel()[ok],
                      minlength=nx * ny * nz).reshape(nx * ny, nz)
    phi = vol / ((x_edges[1] - x_edges[0]) * (y_edges[1] - y_edges[0]) * dz)
    zc = 0.5 * (z_edges[1:] + z_edges[:-1])
    return free_surface(phi, zc, bulk=bulk).reshape(nx, ny)


def power_law_fit(t: np.ndarray, v: np.ndarray, *, t_min: float = 0.0) -> tuple[float, float]:
    """Least-squares fit of ``v = A t^p`` in log-log over ``t > t_min``; returns ``(A, p)``."""
    t, v = np.asarray(t, float), np.asarray(v, float)
    m = (t > t_min) & (t > 0) & np.isfinite(v) & (v > 0)
    if m.sum() < 2:
        return math.nan, math.nan
    p, logA = np.polyfit(np.log(t[m]), np.log(v[m]), 1)
    return float(math.exp(logA)), float(p)


def lateral_edges(y: np.ndarray, H: np.ndarray, *, level: float, bare: float = 0.0) -> tuple[float, float]:
    """Edges ``y-, y+`` of a DEM profile: the experiment's rule, an empty column being the bare plane.

    :func:`profilometry.core.measures.profile_edges` without its flank fit
    (the DEM sees the thin edges the laser misses): walking out from the
    maximum to the first cell below ``level``, the crossing interpolated
    linearly; NaN when the profile never rises above ``level`` or does not
    fall below it before the end of the domain on that side.  A column with no
    grains (NaN in a height map) is the bare plane, at height ``bare``.

    Parameters
    ----------
    y, H : ndarray of shape (n,)
        Cell centres (radii, increasing) and heights above the layer (radii; NaN: no grains).
    level : float
        Edge threshold (radii).
    bare : float
        Height of the bare plane in the units of ``H`` (``-h_layer``; 0 without a layer).
    """
    H = np.asarray(H, float)
    return profile_edges(y, np.where(np.isfinite(H), H, bare), threshold=level, flank=None)


def quadratic_edges(y: np.ndarray, H: np.ndarray, x: np.ndarray, h: np.ndarray, *, level: float) -> tuple[float, float, float]:
    """The paper's edges (figure dem-similarity): the zeros of a second-order polynomial fitted to the surface.

    ``p(x, y) = c0 + a1 x + a2 x^2 + b1 y + b2 y^2`` is fitted by least squares
    to the lateral profile ``H(y) = h(0, y)`` (at x = 0) and the centre row
    ``h(x, 0)`` together, each over its cells above ``level`` (the mound, not
    the bare layer); ``Y`` and ``X`` are where ``p(0, Y) = p(X, 0) = 0``.  On
    these two lines the surface's ``x y`` term vanishes, so the fit on them is
    the paper's polynomial restricted to what the spreading files store (the
    lateral profile and the centre row, not the whole height map).

    Parameters
    ----------
    y, H : ndarray of shape (ny,)
        Lateral cell centres from the mound's centre and the lateral profile above the layer (radii; NaN: no grains).
    x, h : ndarray of shape (nx,)
        Cell centres along x and the centre row above the layer (radii; NaN: no grains).
    level : float
        Only cells above it are fitted (radii).

    Returns
    -------
    (y_minus, y_plus, X) : tuple of float
        The zeros of ``p(0, y)`` (NaN when the lateral fit is no cap: fewer than
        4 cells, ``b2 >= 0`` or no real zero) and the first zero of ``p(x, 0)``
        at x > 0 (NaN when fewer than 4 cells or none), radii.
    """
    y, H, x, h = (np.asarray(a, float) for a in (y, H, x, h))
    ml = np.isfinite(H) & (H > level)
    mc = np.isfinite(h) & (h > level) & (x >= 0)
    if ml.sum() < 4 or mc.sum() < 4:
        return math.nan, math.nan, math.nan
    # columns c0, a1, a2, b1, b2: the lateral rows at x = 0, the centre rows at y = 0
    A = np.zeros((int(ml.sum() + mc.sum()), 5))
    nl = int(ml.sum())
    A[:, 0] = 1.0
    A[:nl, 3], A[:nl, 4] = y[ml], y[ml] ** 2
    A[nl:, 1], A[nl:, 2] = x[mc], x[mc] ** 2
    c0, a1, a2, b1, b2 = np.linalg.lstsq(A, np.r_[H[ml], h[mc]], rcond=None)[0]
    ym = yp = X = math.nan
    disc = b1 * b1 - 4.0 * b2 * c0
    if b2 < 0 and disc > 0:
        r = np.sort(np.roots([b2, b1, c0]).real)
        ym, yp = float(r[0]), float(r[1])
    roots = np.roots([a2, a1, c0]) if a2 != 0 else (np.array([-c0 / a1]) if a1 != 0 else np.array([]))
    pos = [float(r.real) for r in roots if abs(r.imag) < 1e-12 and r.real > 0]
    if pos:
        X = min(pos)
    return ym, yp, X


def spread_edges(y: np.ndarray, H_lateral: np.ndarray, x: np.ndarray, h_centre: np.ndarray, *, edge_level: float,
                 h_layer: float = 0.0) -> dict:
    """Edges of the lateral profiles and run-out along the centre line, frame by frame, by two rules.

    The threshold rule (the experiment's, :func:`lateral_edges`): where the
    profiles fall below ``edge_level``.  The paper's rule (:func:`quadratic_edges`):
    the zeros of a quadratic fitted to the cells above ``edge_level``.

    Parameters
    ----------
    y : ndarray of shape (ny,)
        Lateral cell centres, from the mound's centre (radii).
    H_lateral : ndarray of shape (nt, ny)
        Lateral profiles along the blade above the layer (radii; NaN: no grains).
    x : ndarray of shape (nx,)
        Cell centres along x (radii).
    h_centre : ndarray of shape (nt, nx)
        The centre row of cells above the layer (radii; NaN: no grains).
    edge_level : float
        Edge threshold (radii).
    h_layer : float
        Level of the layer (radii): the bare plane lies at ``-h_layer``.

    Returns
    -------
    dict
        ``y_minus``, ``y_plus``, ``Y = (y_plus - y_minus) / 2`` and ``X`` (the
        outer edge of the centre row) by the threshold, and ``y_minus_quad``,
        ``y_plus_quad``, ``Y_quad``, ``X_quad`` by the paper's rule, ndarrays of shape (nt,).
    """
    lat = np.atleast_2d(np.asarray(H_lateral, float))
    row = np.atleast_2d(np.asarray(h_centre, float))
    ym, yp = np.array([lateral_edges(y, r, level=edge_level, bare=-h_layer) for r in lat]).reshape(-1, 2).T
    X = np.array([lateral_edges(x, r, level=edge_level, bare=-h_layer)[1] for r in row])
    qm, qp, qX = np.array([quadratic_edges(y, a, x, b, level=edge_level) for a, b in zip(lat, row)]).reshape(-1, 3).T
    return {"y_minus": ym, "y_plus": yp, "Y": 0.5 * (yp - ym), "X": X,
            "y_minus_quad": qm, "y_plus_quad": qp, "Y_quad": 0.5 * (qp - qm), "X_quad": qX}


#: The domain rule of a spreading run: every frame's edges within this fraction of the periodic half-width.
DOMAIN_FRACTION = 0.9


def domain_check(time: np.ndarray, edges: dict, *, half_width: float, fraction: float = DOMAIN_FRACTION,
                 joint: dict | None = None) -> dict:
    """Whether a spreading run's mound stayed clear of its periodic lateral boundaries, to its last frame.

    The outermost edge of each frame (the larger of ``|y_minus|``, ``y_plus``
    by the threshold rule and by the paper's quadratic rule, :func:`spread_edges`)
    over the half-width of the periodic domain (where the mound meets its
    image).  A frame passes when its threshold edges are found (a profile that
    does not fall below the level before the boundary has none) and the ratio
    is at most ``fraction``; a quadratic edge that is NaN (no cap) is left out.

    Parameters
    ----------
    time : ndarray of shape (nt,)
    edges : dict
        :func:`spread_edges`' output (``y_minus``, ``y_plus``, and ``*_quad`` when present).
    half_width : float
        Half the width of the periodic domain, from the mound's centre (radii).
    fraction : float
    joint : dict, optional
        ``{"": joint fit, "_quad": joint fit}`` (:func:`joint_spread_fit`): the time at which each
        fit's ``Y`` reaches the half-width is stated too.

    Returns
    -------
    dict
        ``domain_ok``, ``domain_ratio_last``, ``domain_ratio_max``, ``domain_first_failed_time``
        (NaN when none failed), ``domain_half_width``, ``domain_fraction``, ``domain_rule`` and,
        with ``joint``, ``domain_reach_time_joint{,_quad}`` (NaN when the fit does not grow).
    """
    t = np.asarray(time, float)
    thr = np.fmax(np.abs(np.asarray(edges["y_minus"], float)), np.abs(np.asarray(edges["y_plus"], float)))
    thr = np.where(np.isfinite(edges["y_minus"]) & np.isfinite(edges["y_plus"]), thr, np.nan)
    outer = thr
    if "y_minus_quad" in edges:
        q = np.fmax(np.abs(np.asarray(edges["y_minus_quad"], float)), np.abs(np.asarray(edges["y_plus_quad"], float)))
        outer = np.where(np.isfinite(thr), np.fmax(thr, q), np.nan)
    ratio = outer / float(half_width)
    ok = np.isfinite(ratio) & (ratio <= fraction)
    bad = np.flatnonzero(~ok)
    out = {"domain_ok": bool(ok.size and ok.all()), "domain_ratio_last": float(ratio[-1]) if ratio.size else math.nan,
           "domain_ratio_max": float(np.nanmax(ratio)) if np.isfinite(ratio).any() else math.nan,
           "domain_first_failed_time": float(t[bad[0]]) if bad.size else math.nan,
           "domain_half_width": float(half_width), "domain_fraction": float(fraction),
           "domain_rule": (f"models.dem.analysis.domain_check: every frame's outermost lateral edge (threshold and "
                           f"quadratic rules) found and within {fraction:g} of the periodic half-width")}
    for suffix, f in (joint or {}).items():
        y0, p1, t0 = f.get("Y0", math.nan), f.get("p1", math.nan), f.get("t0", math.nan)
        reach = t0 * ((half_width / y0) ** (1.0 / p1) - 1.0) if y0 > 0 and p1 > 0 and t0 > 0 else math.nan
        out[f"domain_reach_time_joint{suffix}"] = float(reach)
    return out


def parabola_fit(y: np.ndarray, H: np.ndarray, *, level: float) -> dict:
    """Fit ``H = H_max (1 - (y - y_c)^2 / Y^2)`` (the planar similarity shape) to the cells above ``level``.

    Returns ``H_max``, ``y_c`` and ``Y`` (radii; NaN when fewer than 4 cells
    or the fit is not a cap).
    """
    y, H = np.asarray(y, float), np.asarray(H, float)
    m = np.isfinite(H) & (H > level)
    nan = {"H_max": math.nan, "y_c": math.nan, "Y": math.nan}
    if m.sum() < 4:
        return nan
    c2, c1, c0 = np.polyfit(y[m], H[m], 2)
    if not c2 < 0:
        return nan
    yc = -c1 / (2 * c2)
    hm = c0 - c1**2 / (4 * c2)
    return {"H_max": float(hm), "y_c": float(yc), "Y": float(math.sqrt(hm / -c2)) if hm > 0 else math.nan}


#: the bound on the exponent of :func:`power_law_origin_fit`
_P_BOUND = 5.0


def power_law_origin_fit(t: np.ndarray, v: np.ndarray, *, t_min: float = 0.0) -> dict:
    """Fit ``v = A (t - t_v)^p`` with a virtual origin ``t_v < min(t)`` (least squares on log v).

    A similarity solution is reached only after a transient, from an initial
    mound of finite size: the power law holds in ``t - t_v``, not ``t``.

    Returns
    -------
    dict
        ``A``, ``p``, ``t_v`` and ``rms_log`` (residual RMS of log v); NaN when
        fewer than 4 usable points or the fit fails, and ``A``, ``p``, ``t_v`` NaN
        when the origin lies more than 10 spans of the data before them (or ``|p|``
        reaches its bound 5): over the data ``log(t - t_v)`` is then linear in t within
        0.005, and only the slope ``p / (min(t) - t_v)`` of log v is measured, not ``p``.
    """

    t, v = np.asarray(t, float), np.asarray(v, float)
    m = (t > t_min) & np.isfinite(v) & (v > 0) & np.isfinite(t)
    out = {"A": math.nan, "p": math.nan, "t_v": math.nan, "rms_log": math.nan}
    if m.sum() < 4:
        return out
    t, lv = t[m], np.log(v[m])
    span = t.max() - t.min()
    lo_tv = t.min() - 20.0 * span

    def res(q):
        return q[0] + q[1] * np.log(t - q[2]) - lv

    best = None
    for tv0 in (t.min() - 0.1 * span, t.min() - span, t.min() - 5 * span):
        p0, a0 = np.polyfit(np.log(t - tv0), lv, 1)
        try:
            r = least_squares(res, [a0, p0, tv0], bounds=([-np.inf, -_P_BOUND, lo_tv], [np.inf, _P_BOUND, t.min() - 1e-6 * span]))
        except ValueError:
            continue
        if best is None or r.cost < best.cost:
            best = r
    if best is None:
        return out
    a, p, tv = best.x
    rms = float(np.sqrt(np.mean(best.fun**2)))
    if t.min() - tv > 10.0 * span or abs(p) > _P_BOUND - 1e-6:
        return out | {"rms_log": rms}  # a straight line over the data: no power law identified
    return {"A": float(math.exp(a)), "p": float(p), "t_v": float(tv), "rms_log": rms}


def spread_series(frames, *, y_centre: float, h_layer: float, x_edges: np.ndarray, y_edges: np.ndarray,
                  dt: float, blade_cols: int = 2, edge_level: float = 2.0) -> dict:
    """H(0, t), Y(t), X(0, t) and the mound's volume of a spreading run, frame by frame.

    Per frame (objects with ``step`` and x, y, z columns) the height map
    ``h(x, y)`` above ``h_layer`` (:func:`height_map_xy`) gives:

    - ``H_lateral``: the lateral profile along the blade (mean of the first
      ``blade_cols`` x cells), and from it ``y_minus, y_plus`` where it falls
      below ``edge_level`` (:func:`spread_edges`), ``Y = (y_plus - y_minus)/2``,
      and the parabola fit ``H`` (its maximum), ``Y_fit``, ``y_c`` (:func:`parabola_fit`);
    - ``H0``: the lateral profile at the centre cell;
    - ``X``: the run-out along the centre line (where the centre row of cells
      falls below ``edge_level``), and ``h_centre``, that row;
    - ``V``: the mound's volume ``sum h dx dy`` (radii^3, over h > 0) and
      ``mu_eff = int H^2 dy / (2 V)``, the paper's volume relation (section 4)
      read backwards.

    Lengths in radii, ``time`` in the dimensionless unit (``step * dt``).
    """
    xc = 0.5 * (x_edges[1:] + x_edges[:-1])
    yc = 0.5 * (y_edges[1:] + y_edges[:-1]) - y_centre
    dxc, dyc = float(x_edges[1] - x_edges[0]), float(y_edges[1] - y_edges[0])
    jc = int(np.argmin(np.abs(yc)))
    keys = ("time", "H", "H0", "Y_fit", "y_c", "V", "mu_eff", "H_lateral", "h_centre")
    out = {k: [] for k in keys}
    for fr in frames:
        hmap = height_map_xy(fr["x"], fr["y"], fr["z"], x_edges=x_edges, y_edges=y_edges) - h_layer
        lat = _nanmean(hmap[:blade_cols], axis=0)
        par = parabola_fit(yc, lat, level=max(edge_level, 0.2 * np.nanmax(lat)) if np.isfinite(lat).any() else edge_level)
        row = _nanmean(hmap[:, max(jc - 1, 0):jc + 2], axis=1)
        V = float(np.nansum(np.clip(hmap, 0.0, None)) * dxc * dyc)
        I2 = float(np.nansum(np.clip(lat, 0.0, None) ** 2) * dyc)
        out["time"].append(fr.step * dt)
        out["H"].append(par["H_max"])
        out["H0"].append(float(lat[jc]))
        out["Y_fit"].append(par["Y"])
        out["y_c"].append(par["y_c"])
        out["V"].append(V)
        out["mu_eff"].append(I2 / (2 * V) if V > 0 else math.nan)
        out["H_lateral"].append(lat)
        out["h_centre"].append(row)
    out = {k: np.asarray(v) for k, v in out.items()}
    out.update(spread_edges(yc, out["H_lateral"].reshape(len(out["time"]), len(yc)), xc,
                            out["h_centre"].reshape(len(out["time"]), len(xc)), edge_level=edge_level, h_layer=h_layer))
    return out | {"y": yc, "x": xc}


def planar_similarity(t: np.ndarray, *, V: float, mu: float, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """The planar bulldozer's similarity solution (paper, equation 4.12): ``Y(t)``, ``H_max(t)``.

    ``V = int H^2 dy / (2 mu)`` is the mound's volume (radii^3 here) and
    ``t`` is measured from the solution's virtual origin; the formulas are
    those of :mod:`models.similarity`.
    """

    with np.errstate(invalid="ignore", divide="ignore"):
        return (planar_extent(t, volume=V, mu=mu, speed=speed), planar_hmax(t, volume=V, mu=mu, speed=speed))


def _nanmean(a: np.ndarray, axis: int) -> np.ndarray:
    """Mean over ``axis`` of the finite values, NaN (without a warning) where there are none."""
    a = np.asarray(a, float)
    ok = np.isfinite(a)
    n = ok.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.where(ok, a, 0.0).sum(axis=axis) / n, np.nan)


def similarity_ratios(t: np.ndarray, Y: np.ndarray, H: np.ndarray, *, V: float, mu: float, speed: float,
                      t_min: float = 0.0) -> dict:
    """Measured over predicted prefactors of the planar similarity solution, exponents fixed at 2/5 and -1/5.

    ``Y^(5/2)`` and ``H^-5`` are straight lines in ``t`` for the similarity
    solution (:func:`planar_similarity`); each is fitted by least squares over
    ``t > t_min``, giving its own virtual origin, and its slope is compared with
    the predicted one: ``Y_ratio = (slope / slope_sim)^(2/5)`` and
    ``H_ratio = (slope_sim / slope)^(1/5)`` (1 = the similarity solution).
    ``r2_Y, r2_H``: how straight the lines are.
    """
    t, Y, H = (np.asarray(a, float) for a in (t, Y, H))
    out = {}
    for key, v, power, sim in (("Y", Y, 2.5, math.sqrt(375.0 * V * speed**2 / (8.0 * mu))),
                               ("H", H, -5.0, 64.0 * abs(speed) / (45.0 * mu**3 * V**2))):
        m = (t > t_min) & np.isfinite(v) & (v > 0)
        if m.sum() < 3 or not (np.isfinite(sim) and sim > 0):
            out.update({f"{key}_ratio": math.nan, f"t_v_{key}_sim": math.nan, f"r2_{key}": math.nan})
            continue
        w = v[m] ** power
        slope, icpt = np.polyfit(t[m], w, 1)
        r2 = 1.0 - np.sum((w - (slope * t[m] + icpt)) ** 2) / np.sum((w - w.mean()) ** 2)
        ratio = (slope / sim) ** 0.4 if key == "Y" else (sim / slope) ** 0.2 if slope > 0 else math.nan
        out.update({f"{key}_ratio": float(ratio) if slope > 0 else math.nan, f"t_v_{key}_sim": float(-icpt / slope),
                    f"r2_{key}": float(r2)})
    return out


def copies_rms_offset(ids: np.ndarray, positions: np.ndarray, *, n_per_copy: int, width: float) -> float:
    """RMS distance (radii) between each grain of side-by-side slot copies and its twin in copy 0.

    Copies made by :func:`models.dem.inputs.replicate_y` are identical (0); after an
    evolution stage that decorrelates them the twins have moved apart (of order a
    grain or more).  y is compared modulo the copy's ``width``.

    Parameters
    ----------
    ids : ndarray of int, shape (n,)
        Atom ids, 1-based, copy-major (``copy * n_per_copy + j + 1``).
    positions : ndarray of shape (n, >=3)
        x, y, z of each id.
    """
    ids = np.asarray(ids, int) - 1
    pos = np.asarray(positions, float)
    order = np.argsort(ids)
    ids, pos = ids[order], pos[order]
    copies = len(ids) // n_per_copy
    if copies < 2 or not np.array_equal(ids, np.arange(copies * n_per_copy)):
        raise ValueError("ids must be 1..copies * n_per_copy")
    pos = pos[:, :3].reshape(copies, n_per_copy, 3)
    d = pos[1:] - pos[:1]
    d[..., 1] = (d[..., 1] + 0.5 * width) % width - 0.5 * width
    return float(np.sqrt(np.mean(np.sum(d ** 2, axis=-1))))


def joint_spread_fit(t: np.ndarray, Y: np.ndarray, X: np.ndarray, H: np.ndarray, *, speed: float,
                     t_min: float = 50.0) -> dict:
    """The paper's joint fit of a spreading run (figure dem-similarity): five parameters for three series.

    ``Y = Y0 (1 + t/t0)^p1``, ``X(0, t) = X0 (1 + t/t0)^p2``, ``H(0, t) = mu X(0, t)``
    with ``t0 = Y0^2 / (5 X0 |U_b|)`` (the theory's time scale), fitted by least
    squares on the logarithms of the three series over ``t > t_min`` (the paper: 50).
    The paper finds p1 = 0.34, p2 = -0.19 without a layer and 0.26, -0.22 with one
    (mu = 0.41); the similarity solution has p1 = 2/5, p2 = -1/5.

    Parameters
    ----------
    t, Y, X, H : ndarray of shape (n,)
        Time and the half-width, run-out and depth at the blade (radii); NaNs are left out.
    speed : float
        |U_b|.

    Returns
    -------
    dict
        ``Y0``, ``X0``, ``mu``, ``p1``, ``p2``, ``t0``, ``rms_log`` and ``n`` (points used);
        NaN when fewer than 4 times have all three series or the fit fails.
    """
    t, Y, X, H = (np.asarray(a, float) for a in (t, Y, X, H))
    m = (t > t_min) & np.isfinite(t) & (Y > 0) & (X > 0) & (H > 0)
    out = {k: math.nan for k in ("Y0", "X0", "mu", "p1", "p2", "t0", "rms_log")} | {"n": int(m.sum())}
    if m.sum() < 4:
        return out
    t, lY, lX, lH = t[m], np.log(Y[m]), np.log(X[m]), np.log(H[m])

    def model(q):
        lY0, lX0, lmu, p1, p2 = q
        t0 = math.exp(2 * lY0 - lX0) / (5.0 * speed)
        g = np.log1p(t / t0)
        return lY0 + p1 * g, lX0 + p2 * g, lmu + lX0 + p2 * g

    def res(q):
        a, b, c = model(q)
        return np.concatenate([a - lY, b - lX, c - lH])

    q0 = [lY[0], lX[0], float(np.mean(lH - lX)), 0.4, -0.2]
    try:
        r = least_squares(res, q0, bounds=([-np.inf, -np.inf, -np.inf, -2.0, -2.0], [np.inf, np.inf, np.inf, 2.0, 2.0]))
    except ValueError:
        return out
    lY0, lX0, lmu, p1, p2 = r.x
    return {"Y0": float(math.exp(lY0)), "X0": float(math.exp(lX0)), "mu": float(math.exp(lmu)), "p1": float(p1),
            "p2": float(p2), "t0": float(math.exp(2 * lY0 - lX0) / (5.0 * speed)),
            "rms_log": float(np.sqrt(np.mean(r.fun ** 2))), "n": int(m.sum())}


def wedge_mass_series(workdir: str | os.PathLike, n_mobile: int, speed: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(time, M_w)`` of a run folder's series parts (a resumed part supersedes earlier rows); :func:`wedge_mass`."""
    wd = Path(workdir)
    parts = [parse_series_text(f.read_text()) for f in sorted(wd.glob("series.*.txt"),
                                                               key=lambda f: int(f.name.split(".")[1]))]
    ends = superseded_from([p_[0, 0] if p_.size else None for p_ in parts])
    keep = [p_[p_[:, 0] < end] for p_, end in zip(parts, ends) if p_.size]
    ser = np.concatenate(keep) if keep else np.zeros((0, 5))
    return ser[:, 0] * dt, wedge_mass(ser[:, 4], n_mobile, speed)


def analyse_spread(workdir: str | os.PathLike, params, *, y_centre: float, h_layer: float, cell: float = 4.0,
                   t_min: float = 0.0, edge_level: float = 2.0) -> tuple[dict, dict]:
    """H(0, t), Y(t), X(0, t) of a spreading run folder, their power laws and the similarity comparison.

    Returns
    -------
    series : dict
        As :func:`spread_series`, time measured from the start of the run.
    fits : dict
        ``A_K, p_K, t_v_K`` for K in H, X, Y: ``K = A (t - t_v)^p`` fitted over
        t > ``t_min`` (:func:`power_law_origin_fit`; the planar similarity
        solution has p_Y = 2/5, p_H = -1/5); ``V`` and ``mu_eff`` (means over
        t > ``t_min``) and the prefactor ratios of :func:`similarity_ratios`.
    """

    wd = Path(workdir)
    box = I.slot_box(params)
    x_edges = np.arange(0.0, box[1] - 1e-9, cell)
    y_edges = np.linspace(box[2], box[3], max(2, int(round((box[3] - box[2]) / cell))) + 1)
    parts = [list(iter_dump(wd / f"dump.{k}.slot")) for k in range(len(list(wd.glob("dump.*.slot"))))]
    # a resumed part supersedes the frames of earlier parts from its restart step on (as the series do)
    ends = superseded_from([part[0].step if part else None for part in parts])
    frames = [f for part, end in zip(parts, ends) for f in part if f.step < end]
    ser = spread_series(frames, y_centre=y_centre, h_layer=h_layer, x_edges=x_edges, y_edges=y_edges,
                        dt=params.contact.dt, edge_level=edge_level)
    tm, mw = wedge_mass_series(wd, params.particles, params.speed, params.contact.dt)
    ser["M_w"] = np.interp(ser["time"], tm, mw, left=np.nan, right=np.nan) if tm.size else np.full(len(ser["time"]), np.nan)
    return ser, spread_fits(ser, speed=params.speed, t_min=t_min, edge_level=edge_level, h_layer=h_layer,
                            half_width=y_centre)


def spread_fits(series: dict, *, speed: float, t_min: float = 0.0, edge_level: float = 2.0, h_layer: float = 0.0,
                half_width: float | None = None) -> dict:
    """Power laws of H, X, Y and the similarity comparison of a spreading series (see :func:`analyse_spread`).

    Parameters
    ----------
    series : dict
        ``time``, ``H``, ``X``, ``Y``, ``V``, ``mu_eff`` (ndarrays of shape (nt,)),
        as :func:`spread_series` gives them.
    speed : float
        |U_b|.
    t_min : float
        Fits over t > ``t_min``.
    edge_level, h_layer : float
        Recorded with the fits (how the edges were measured).
    half_width : float, optional
        Half-width of the periodic domain (radii): with it, :func:`domain_check`.

    Returns
    -------
    dict
        ``A_K, p_K, t_v_K`` for K in H, X, Y (and X_quad, Y_quad, the paper's
        edges, when the series has them), ``V``, ``mu_eff``, the ratios of
        :func:`similarity_ratios`, ``edge_level``, ``h_layer``, ``t_min``,
        ``measures`` (what measured the edges) and the ``domain_*`` of :func:`domain_check`.
    """
    ser = series
    fits = {}
    for key in ("H", "X", "Y", "X_quad", "Y_quad"):
        if key not in ser:
            continue
        f = power_law_origin_fit(ser["time"], ser[key], t_min=t_min)
        fits[f"A_{key}"], fits[f"p_{key}"], fits[f"t_v_{key}"] = f["A"], f["p"], f["t_v"]
    late = ser["time"] > t_min
    V = float(np.nanmean(ser["V"][late])) if late.any() else math.nan
    mu = float(np.nanmean(ser["mu_eff"][late])) if late.any() else math.nan
    fits.update({"V": V, "mu_eff": mu, "edge_level": edge_level, "h_layer": h_layer, "t_min": t_min, "measures": MEASURES})
    fits.update(similarity_ratios(ser["time"], ser["Y"], ser["H"], V=V, mu=mu, speed=speed, t_min=t_min))
    fits.update(spread_extra_fits(ser, speed=speed, t_min=t_min))
    if half_width is not None:
        fits.update(domain_check(ser["time"], ser, half_width=half_width, joint=_joint_fits(fits)))
    return fits


def _joint_fits(fits: dict) -> dict:
    """The joint fits of :func:`spread_extra_fits`' output, by edge rule (``""`` threshold, ``"_quad"`` the paper's)."""
    out = {}
    for suffix, prefix in (("", "joint_"), ("_quad", "joint_quad_")):
        if f"{prefix}p1" in fits:
            out[suffix] = {k: fits[f"{prefix}{k}"] for k in ("Y0", "p1", "t0")}
    return out


#: the paper's exponents of spreading (figure dem-similarity) and the planar similarity solution's
PAPER_SPREAD = {"p_Y_nolayer": 0.34, "p_X_nolayer": -0.19, "p_Y_layer": 0.26, "p_X_layer": -0.22, "p_M_layer": -0.14}
SIMILARITY_SPREAD = {"p_Y": 0.4, "p_X": -0.2, "p_H": -0.2}


def spread_extra_fits(ser: dict, *, speed: float, t_min: float = 0.0, joint_t_min: float = 50.0) -> dict:
    """The joint fit (:func:`joint_spread_fit`, over t > max(joint_t_min, t_min)) and the wedge mass's power law.

    ``M_w`` (when the series has it): ``M_w = A (t - t_v)^p`` (:func:`power_law_origin_fit`) as
    ``A_M, p_M, t_v_M``, and ``M_w_ratio``, its last value over its first.  The keys of the joint
    fit are prefixed ``joint_`` (``joint_quad_`` for the same fit on the paper's edges ``Y_quad``,
    ``X_quad`` when the series has them); the paper's and the similarity solution's exponents ride along
    (``paper_*``, ``similarity_*``).
    """
    out = {f"joint_{k}": v for k, v in joint_spread_fit(ser["time"], ser["Y"], ser["X"], ser["H"], speed=speed,
                                                        t_min=max(joint_t_min, t_min)).items()}
    if "Y_quad" in ser and "X_quad" in ser:  # the same fit on the paper's edges (zeros of the fitted quadratic)
        out.update({f"joint_quad_{k}": v for k, v in joint_spread_fit(ser["time"], ser["Y_quad"], ser["X_quad"], ser["H"],
                                                                      speed=speed, t_min=max(joint_t_min, t_min)).items()})
    out["joint_t_min"] = max(joint_t_min, t_min)
    if "M_w" in ser and np.isfinite(ser["M_w"]).sum() >= 4:
        mw = np.asarray(ser["M_w"], float)
        f = power_law_origin_fit(ser["time"], mw, t_min=t_min)
        ok = np.isfinite(mw)
        out.update({"A_M": f["A"], "p_M": f["p"], "t_v_M": f["t_v"], "M_w_ratio": float(mw[ok][-1] / mw[ok][0])})
    out.update({f"paper_{k}": v for k, v in PAPER_SPREAD.items()})
    out.update({f"similarity_{k}": v for k, v in SIMILARITY_SPREAD.items()})
    return out
