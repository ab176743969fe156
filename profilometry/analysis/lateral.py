"""Lateral profiles H(y, t) along the blade and their edge tracks (the paper's section 3.3).

Pure functions on arrays (mm, s) plus :func:`lateral_profiles`, the driver
that turns a :class:`~profilometry.io.profiles.ProfileSet` whose frames move
along y (a traverse) into a :class:`~profilometry.io.lateral.LateralSet`.

Rules
-----
Sweeps
    Consecutive frames whose y moves monotonically (steps larger than
    ``still_mm`` in one direction) form a sweep; frames at rest (a fixed laser
    position, a pause at the end of the traverse) belong to none.  Sweeps
    with fewer than ``min_frames`` frames are dropped.
H(y) per sweep
    The depth at the blade of each frame from its whole cross-section
    (:func:`cross_section_depths`): the sweep's own master shape (its
    cross-sections at least half as deep as the deepest, scaled by the
    near-blade extrapolation :func:`profilometry.analysis.master.blade_depth`
    and averaged, :func:`sweep_shape`) fitted to every seen point of the
    frame (:func:`profilometry.core.measures.shape_depths`); 0 where the dune
    is too thin to be told from the layer beside the blind zone.  An
    extrapolation of points 3 mm or more from the blade has almost nothing
    to fit where the dune is a few mm deep; the whole cross-section has its
    front and the flat layer beyond it.  The depths are despiked and
    interpolated linearly onto a uniform y grid (step: the median step of the
    traverse), NaN outside the sweep.
Sweep time
    The time of the sweep's frame nearest to y_max (where H_max is measured).
Maximum and edges
    :func:`profilometry.core.measures.profile_maximum` (the largest maximum
    of a cubic fitted to the contiguous points with H >= 0.9 of the largest
    value) of the profile with its top brought to the sweep time
    (:func:`top_at_sweep_time`: a traverse sees each y at its own time, and a
    flat top decaying while it is swept tilts; the rate is that of the H_max
    track, :func:`sweep_rate`), and
    :func:`profilometry.core.measures.profile_edges` at the threshold
    ``edge_mm``: walking outward from y_max, the first grid points where H
    falls below it.  Because a dune thinner than about ``x_1 / s_tip`` (x_1
    the first x the laser sees near the blade) is invisible, the crossing is
    taken on a quadratic (a cubic where its cubic term is significant at 4
    standard errors) fitted to the whole seen flank, between 3 times the
    threshold and 0.95 H_max (many points: on the long, shallow flank of a
    flat-topped profile a fit of its foot alone turns the depths' noise into
    millimetres of edge), extrapolated outward to the threshold; the plain
    linear interpolation between the grid points when the flank has fewer
    than three points.  NaN when the sweep ends before H
    falls below the threshold, or when the edge lies more than two traverse
    steps beyond the frames that saw the dune.  The continuum models and the
    DEM measure their edges with the same function (without the flank fit:
    they have no blind zone).
Scales (paper section 4.2.2)
    :func:`profilometry.core.scales.paper_scales`: ``H0 = sqrt(2 mu V / y0)``,
    ``t0 = mu y0 / (Omega H0)``, ``C = mu delta / H0``, with ``V = m / rho``
    (rho the mean of table 1's loose and compacted densities) and
    ``mu = tan(theta_M)``.
"""

from __future__ import annotations

import logging
import math

import numpy as np
from scipy.ndimage import median_filter, uniform_filter1d

from profilometry.analysis.master import (
    BLADE_SKIP_MM,
    VISIBLE_EXTENT_MM,
    blade_depths,
    blade_options,
    near_blade_height,
    visible_extent_mm,
)
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import check_allocation, software_string, utc_now
from profilometry.core.materials import get_material
from profilometry.core.measures import (
    profile_edges,
    profile_maximum,
    resample_scaled,
    scaled_statistics,
    shape_depths,
    tip_position,
)
from profilometry.core.scales import experiment_scales
from profilometry.core.types import LateralSet

logger = logging.getLogger(__name__)

__all__ = [
    "split_sweeps",
    "grid_profile",
    "despike",
    "sweep_shape",
    "cross_section_depths",
    "sweep_rate",
    "top_at_sweep_time",
    "lateral_profiles",
    "sweep_uncertainty",
    "blade_depth_std",
]


def split_sweeps(y, *, still_mm: float = 1e-6, min_frames: int = 5) -> list[np.ndarray]:
    """Group frames into sweeps: runs of consecutive frames moving monotonically in y.

    Parameters
    ----------
    y : ndarray of shape (n,)
        Lateral position of each frame, in frame order, mm.
    still_mm : float
        Steps of at most this size count as standing still.
    min_frames : int
        Smallest sweep kept.

    Returns
    -------
    list of ndarray of int
        Frame indices of each sweep, in order.
    """
    y = np.asarray(y, dtype=np.float64)
    if len(y) < 2:
        return []
    d = np.diff(y)
    sign = np.where(d > still_mm, 1, np.where(d < -still_mm, -1, 0))
    sweeps = []
    k = 0
    n = len(sign)
    while k < n:
        if sign[k] == 0:
            k += 1
            continue
        j = k
        while j + 1 < n and sign[j + 1] == sign[k]:
            j += 1
        idx = np.arange(k, j + 2)
        if len(idx) >= min_frames:
            sweeps.append(idx)
        k = j + 1
    return sweeps


def grid_profile(y_frames, H_frames, y_grid) -> np.ndarray:
    """H at the frames' positions, interpolated linearly onto ``y_grid`` (NaN outside them).

    Parameters
    ----------
    y_frames, H_frames : ndarray of shape (n,)
        Positions (mm) and depths (mm, NaN allowed: dropped).
    y_grid : ndarray of shape (ny,)

    Returns
    -------
    ndarray of shape (ny,)
    """
    yf = np.asarray(y_frames, dtype=np.float64)
    Hf = np.asarray(H_frames, dtype=np.float64)
    ok = np.isfinite(yf) & np.isfinite(Hf)
    yf, Hf = yf[ok], Hf[ok]
    if len(yf) < 2:
        return np.full(len(y_grid), np.nan)
    order = np.argsort(yf, kind="stable")
    return np.interp(np.asarray(y_grid, dtype=np.float64), yf[order], Hf[order], left=np.nan, right=np.nan)


def despike(values, *, n_sigma: float = 4.0, floor: float = 1.0, max_fraction: float = 0.2) -> np.ndarray:
    """Replace isolated outliers along a sweep by NaN.

    A frame whose laser line was misread (a reflection, the blade's own line)
    gives one depth far from its neighbours'; a dune's profile along the blade
    never jumps like that between neighbouring frames.  Each value is compared
    with the mean of its nearest finite neighbours on either side; the worst
    value beyond ``n_sigma`` robust standard deviations (1.4826 MAD of those
    differences over the sweep, at least ``floor``) is removed, and the test
    is repeated, at most for ``max_fraction`` of the values.

    Parameters
    ----------
    values : ndarray of shape (n,)
        Depths in sweep order, mm (NaN allowed).
    n_sigma : float
        Threshold in robust standard deviations.
    floor : float
        Smallest scale, mm (so that smooth stretches do not flag noise).
    max_fraction : float
        Largest fraction of the values that may be removed.

    Returns
    -------
    ndarray of shape (n,)
    """
    v = np.asarray(values, dtype=np.float64).copy()
    for _ in range(int(max_fraction * len(v)) + 1):
        idx = np.flatnonzero(np.isfinite(v))
        if len(idx) < 5:
            break
        f = v[idx]
        d2 = f[1:-1] - 0.5 * (f[:-2] + f[2:])
        scale = max(1.4826 * float(np.median(np.abs(d2))), floor)
        k = int(np.argmax(np.abs(d2)))
        if abs(d2[k]) <= n_sigma * scale:
            break
        v[idx[k + 1]] = np.nan
    return v


def sweep_shape(x, h, H, *, deep: float = 0.5, min_depth: float = 5.0, min_profiles: int = 5, ds: float = 0.01):
    """The perpendicular shape ``g(s) = h/H`` of a sweep's deep cross-sections (its own master curve).

    The cross-sections whose depth at the blade ``H`` (the near-blade
    extrapolation, :func:`profilometry.analysis.master.blade_depth`) is at
    least ``deep`` times the sweep's largest and ``min_depth`` are scaled and
    averaged (:func:`profilometry.core.measures.resample_scaled`,
    :func:`~profilometry.core.measures.scaled_statistics`); the mean is
    joined linearly to ``g(0) = 1`` across the blind zone, its gaps bridged,
    clipped at 0 and set to 0 from the tip on
    (:func:`~profilometry.core.measures.tip_position`).

    Parameters
    ----------
    x : ndarray of shape (nx,)
        Increasing x grid, mm.
    h : ndarray of shape (n, nx)
        The sweep's cross-sections, mm (NaN where not seen).
    H : ndarray of shape (n,)
        Their depths at the blade, mm.
    deep, min_depth : float
        Which cross-sections are deep enough (fraction of the largest H; mm).
    min_profiles : int
        Fewest deep cross-sections for a shape.
    ds : float
        Step of the s grid.

    Returns
    -------
    (s, g) : tuple of ndarray of shape (ns,), or None
        None when the sweep has too few deep cross-sections or no tip.
    """
    H = np.asarray(H, dtype=np.float64)
    fin = np.isfinite(H)
    if not fin.any():
        return None
    pick = np.flatnonzero(fin & (H >= max(deep * float(np.max(H[fin])), min_depth)))
    if len(pick) < min_profiles:
        return None
    x = np.asarray(x, dtype=np.float64)
    s_grid = np.arange(0.0, float(x[-1]) / float(np.min(H[pick])) + ds, ds)
    mean, _, count = scaled_statistics(resample_scaled(x, np.asarray(h)[pick], H[pick], s_grid))
    mean = np.where(count >= min(min_profiles, len(pick)), mean, np.nan)
    s_tip = tip_position(s_grid, mean)
    if not (np.isfinite(s_tip) and s_tip > 0):
        return None
    ok = np.isfinite(mean) & (s_grid < s_tip)
    if ok.sum() < 3:
        return None
    g = np.interp(s_grid, np.r_[0.0, s_grid[ok], s_tip], np.r_[1.0, mean[ok], 0.0])
    g = np.where(s_grid < s_tip, np.clip(g, 0.0, None), 0.0)
    end = min(int(np.searchsorted(s_grid, s_tip)) + 2, len(s_grid))
    return s_grid[:end], g[:end]


def cross_section_depths(x, h, *, window_mm: float = 20.0, degree: int = 2, skip_mm: float = BLADE_SKIP_MM,
                         min_extent_mm: float = VISIBLE_EXTENT_MM) -> np.ndarray:
    """Depth at the blade of each of a sweep's cross-sections, from the whole cross-section.

    The sweep's own shape (:func:`sweep_shape`, from the near-blade
    extrapolation of its deep cross-sections) fitted to every cross-section
    (:func:`profilometry.core.measures.shape_depths`, searched up to 1.3 times
    the larger of the extrapolated depth and the highest seen point, plus
    2 mm); the near-blade extrapolation itself
    (:func:`profilometry.analysis.master.blade_depth`) when the sweep has no
    shape (too few deep cross-sections).

    Parameters
    ----------
    x : ndarray of shape (nx,)
        Uniform x grid, mm.
    h : ndarray of shape (n, nx)
        Cross-sections, mm (NaN where not seen).
    window_mm, degree, skip_mm : float, int, float
        Near-blade extrapolation (:func:`profilometry.analysis.master.blade_depth`;
        :func:`~profilometry.analysis.master.blade_options` scales the window and
        the skip to the rig's pixels).
    min_extent_mm : float
        Least extent of a dune beyond the first seen point (``min_extent`` of
        :func:`~profilometry.core.measures.shape_depths`;
        :func:`~profilometry.analysis.master.visible_extent_mm` scales it to the
        rig's pixels).

    Returns
    -------
    ndarray of shape (n,)
        mm; 0 where the dune is too thin to be seen, NaN where nothing was seen.
    """
    h = np.atleast_2d(np.asarray(h, dtype=np.float64))
    H_blade = blade_depths(x, h, window_mm=window_mm, degree=degree, skip_mm=skip_mm)
    shape = sweep_shape(x, h, H_blade)
    if shape is None:
        return H_blade
    with np.errstate(invalid="ignore"):
        top = np.nanmax(np.where(np.isfinite(h), h, -np.inf), axis=1)
    top = np.where(np.isfinite(top), top, np.nan)
    H_hi = 1.3 * np.fmax(H_blade, top) + 2.0
    return shape_depths(x, h, *shape, H_hi=H_hi, min_extent=min_extent_mm)


def _sweep_time(y_frames, t_frames, y_ref: float) -> float:
    """Time of the sweep's frame nearest to ``y_ref`` (the middle of the sweep when ``y_ref`` is NaN)."""
    ref = y_ref if np.isfinite(y_ref) else float(np.mean(y_frames))
    return float(t_frames[int(np.argmin(np.abs(y_frames - ref)))])


def sweep_rate(times, H_max, k: int) -> float:
    """dH_max/dt at sweep ``k`` from the H_max track (central difference, one-sided at the ends; 0 without a neighbour).

    Parameters
    ----------
    times, H_max : ndarray of shape (nsweep,)
        Sweep times (s) and maximum depths (mm), NaN where not measured.
    k : int
        The sweep.

    Returns
    -------
    float
        mm/s.
    """
    t = np.asarray(times, dtype=np.float64)
    v = np.asarray(H_max, dtype=np.float64)
    ok = np.flatnonzero(np.isfinite(t) & np.isfinite(v))
    if k not in ok or len(ok) < 2:
        return 0.0
    j = int(np.searchsorted(ok, k))
    a, b = ok[max(j - 1, 0)], ok[min(j + 1, len(ok) - 1)]
    return float((v[b] - v[a]) / (t[b] - t[a])) if t[b] != t[a] else 0.0


def top_at_sweep_time(y, H, t_seen, t_sweep: float, rate: float) -> np.ndarray:
    """A lateral profile with its top brought to one time, for the maximum.

    A traverse sees each y at its own time, so a sweep's profile is not a
    snapshot: while the sweep crosses a flat top (a drop of a fraction of a
    millimetre over tens), the maximum depth decays by as much, tilting the
    plateau and moving a fitted maximum by several millimetres, one way in
    sweeps up and the other way in sweeps down.  Near the top the depth
    changes at the rate of the maximum (the slope there is 0), so
    ``H(y) - rate (t_seen(y) - t_sweep)`` is the top at ``t_sweep``.  (The
    edges keep the times they were seen at.)

    Parameters
    ----------
    y : ndarray of shape (ny,)
        Grid, mm.
    H : ndarray of shape (ny,)
        Depths as seen, mm.
    t_seen : ndarray of shape (ny,)
        Time each grid point was seen, s (the frames' times interpolated onto the grid).
    t_sweep : float
        The sweep's time, s.
    rate : float
        dH_max/dt, mm/s (:func:`sweep_rate`).

    Returns
    -------
    ndarray of shape (ny,)
    """
    H = np.asarray(H, dtype=np.float64)
    if not (np.isfinite(rate) and np.isfinite(t_sweep)) or rate == 0:
        return H
    return H - rate * (np.asarray(t_seen, dtype=np.float64) - t_sweep)


#: parametric bootstrap draws per sweep for the tracks' statistical part
SWEEP_DRAWS = 100


def _tracks(y_frames, H_frames, y_grid, edge_mm: float) -> np.ndarray:
    """(y_minus, y_plus, y_max, H_max) of one sweep's depths at the frames (core.measures' rules)."""
    Hg = grid_profile(y_frames, H_frames, y_grid)
    ym, hm = profile_maximum(y_grid, Hg)
    lo, hi = profile_edges(y_grid, Hg, threshold=edge_mm, y_max=ym)
    return np.array([lo, hi, ym, hm], dtype=np.float64)


def blade_depth_std(x, h_std, *, window_mm: float = 20.0) -> np.ndarray:
    """1-sigma (mm) of each frame's depth at the blade: the median 1-sigma of its heights within ``window_mm`` of the blade.

    Parameters
    ----------
    x : ndarray of shape (nx,), mm
    h_std : ndarray of shape (n, nx), mm

    Returns
    -------
    ndarray of shape (n,); NaN where no height there has one
    """
    near = (np.asarray(x) >= 0) & (np.asarray(x) <= window_mm)
    s = np.asarray(h_std, dtype=np.float64)[:, near]
    out = np.full(s.shape[0], np.nan)
    ok = np.isfinite(s).any(axis=1)
    out[ok] = np.nanmedian(s[ok], axis=1)
    return out


def sweep_uncertainty(y_frames, H_frames, y_grid, *, edge_mm: float, H_std_stat=None, H_sys=None, draws: int = SWEEP_DRAWS,
                      seed: int = 0) -> dict:
    """Statistical and systematic 1-sigma of one sweep's y_minus, y_plus, y_max and H_max (mm).

    Statistical: a parametric bootstrap (seeded): the frames' depths redrawn
    with their 1-sigma ``H_std_stat`` (independent between frames) about the
    sweep's shape (a running median of 5 frames, then a running mean of 5),
    the tracks measured again
    with the same rules; their standard deviation.
    Systematic: the tracks of ``H_sys`` (the depths of the heights moved by
    their calibration 1-sigma, :func:`~profilometry.analysis.master.blade_depths`)
    minus those of ``H_frames``, in absolute value.

    Returns
    -------
    dict
        ``NAME_std_stat``, ``NAME_std_sys``, ``NAME_std`` (floats; NaN where not known).
    """
    names = ("y_minus", "y_plus", "y_max", "H_max")
    base = _tracks(y_frames, H_frames, y_grid, edge_mm)
    stat = np.full(4, np.nan)
    if H_std_stat is not None and np.isfinite(H_std_stat).any():
        rng = np.random.default_rng(seed)
        sig = np.nan_to_num(np.asarray(H_std_stat, dtype=np.float64), nan=0.0)
        # the draws scatter about the sweep's noise-free shape (a running median of 5 frames, then a running mean of 5),
        # not about its noisy values: the maximum and the edges are not linear in the depths, and noise added to noise
        # overstates them (the median alone keeps about half the noise: on the parabolic sweeps of
        # tests/profilometry/test_master_uncertainty.py the tracks' sigma was 1.12-1.29x their scatter, 1.05-1.13x with the mean)
        Hf = np.asarray(H_frames, dtype=np.float64)
        fin = np.isfinite(Hf)
        shape = Hf.copy()
        if fin.sum() >= 5:
            shape[fin] = uniform_filter1d(median_filter(Hf[fin], size=5, mode="nearest"), 5, mode="nearest")
        runs = np.array([_tracks(y_frames, shape + rng.normal(0.0, 1.0, len(sig)) * sig, y_grid, edge_mm) for _ in range(int(draws))])
        for k in range(4):
            v = runs[:, k][np.isfinite(runs[:, k])]
            if len(v) >= 10:
                stat[k] = float(np.std(v, ddof=1))
    sys = np.abs(_tracks(y_frames, H_sys, y_grid, edge_mm) - base) if H_sys is not None else np.full(4, np.nan)
    out = {}
    for k, name in enumerate(names):
        out[f"{name}_std_stat"] = float(stat[k])
        out[f"{name}_std_sys"] = float(sys[k])
        out[f"{name}_std"] = float(np.hypot(stat[k], sys[k])) if np.isfinite(sys[k]) else float(stat[k])
    return out


def _float_attr(attrs, key):
    v = attrs.get(key)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def lateral_profiles(
    ps,
    *,
    edge_mm: float = 1.0,
    dy: float | None = None,
    mu: float | None = None,
    y0: float | None = None,
    min_frames: int = 5,
    window_mm: float = 20.0,
    degree: int = 2,
):
    """Lateral profiles and edge tracks from the traverse sweeps of a profile set.

    Its length (about 80 lines) is the composition of the named steps (split into sweeps,
    depth at the blade per frame, despike, grid, edges and maximum per sweep, scales),
    with the attributes each step records.

    Parameters
    ----------
    ps : ProfileSet
        Profiles whose frames move along y (``ps.y``, mm).
    edge_mm : float
        Edge threshold, mm.
    dy : float, optional
        Step of the y grid, mm (default: the median step of the traverse).
    mu : float, optional
        Perpendicular slope for the scales (default tan(theta_M) of the
        material in table 1, when the file names one).
    y0 : float, optional
        Lateral position of the initial pile, mm (default the file's
        ``y0_mm``, else ``r0_mm``).
    min_frames : int
        Smallest sweep kept.
    window_mm, degree : float, int
        Near-blade extrapolation (:func:`profilometry.analysis.master.blade_depth`); skip and window scaled to the
        rig in ``ps.attrs`` (:func:`profilometry.analysis.master.blade_options`).

    Returns
    -------
    LateralSet

    Raises
    ------
    ParameterError
        Naming ``edge_mm``, ``dy``, ``mu`` or ``y0`` (not positive or not
        finite, ``dy`` larger than the swept range or so small that the grid
        would not fit in memory), or ``ps`` when the profiles hold no sweep or
        no sweep with a measurable depth.  A sweep whose edges could not be
        found is logged as a warning (the depths are kept).
    """

    if not (math.isfinite(edge_mm) and edge_mm > 0):
        raise ParameterError("edge_mm", f"must be a positive number of mm, got {edge_mm:g}")
    if mu is not None and not (math.isfinite(mu) and 0 < mu <= 100):
        raise ParameterError("mu", f"must be a slope in (0, 100], got {mu:g}")
    if y0 is not None and not math.isfinite(y0):
        raise ParameterError("y0", f"must be a finite position, got {y0:g}")
    sweeps = split_sweeps(ps.y, min_frames=min_frames)
    if not sweeps:
        raise ParameterError("ps", f"no traverse sweep (at least {min_frames} consecutive frames moving along y) in the profiles")
    steps = np.concatenate([np.abs(np.diff(ps.y[s])) for s in sweeps])
    allsw = np.concatenate(sweeps)
    y_lo, y_hi = float(np.min(ps.y[allsw])), float(np.max(ps.y[allsw]))
    if dy is None:
        dy = float(np.median(steps))
    if not (math.isfinite(dy) and dy > 0):
        raise ParameterError("dy", f"must be a positive number of mm, got {dy:g}")
    if dy > y_hi - y_lo:
        raise ParameterError("dy", f"{dy:g} mm is larger than the swept range ({y_hi - y_lo:g} mm)")
    n_y = math.floor((y_hi - y_lo) / dy + 1e-9) + 1
    check_allocation(8.0 * 3 * n_y * (len(sweeps) + 2), "dy", what=f"a y grid in steps of {dy:g} mm")
    y_grid = y_lo + dy * np.arange(n_y)
    n = len(sweeps)
    Hgrid = np.full((n, len(y_grid)), np.nan)
    times, ym, hm, yminus, yplus = (np.full(n, np.nan) for _ in range(5))
    seen_range = np.full((n, 2), np.nan)
    std: dict[str, np.ndarray] = {}
    blade = blade_options(ps, window_mm)  # skip and window scaled to the rig's pixels (issue 20)
    blade["min_extent_mm"] = visible_extent_mm(ps.attrs, near_blade_height(ps))
    for k, idx in enumerate(sweeps):
        Hf = despike(cross_section_depths(ps.x, ps.h[idx], degree=degree, **blade), floor=max(1.0, 2.0 * edge_mm))
        Hgrid[k] = grid_profile(ps.y[idx], Hf, y_grid)
        ym[k], hm[k] = profile_maximum(y_grid, Hgrid[k])
        times[k] = _sweep_time(ps.y[idx], ps.time[idx], ym[k])
        seen = ps.y[idx][np.isfinite(Hf)]
        if len(seen):
            seen_range[k] = seen.min(), seen.max()
        if ps.h_std_stat is not None:
            H_sys = None
            if ps.h_std_sys is not None:
                moved = ps.h[idx] + np.nan_to_num(ps.h_std_sys[idx], nan=0.0)
                H_sys = np.where(np.isfinite(Hf), cross_section_depths(ps.x, moved, degree=degree, **blade), np.nan)
            u = sweep_uncertainty(ps.y[idx], Hf, y_grid, edge_mm=edge_mm, H_std_stat=blade_depth_std(ps.x, ps.h_std_stat[idx]),
                                  H_sys=H_sys, seed=k)
            for name, v in u.items():
                std.setdefault(name, np.full(n, np.nan))[k] = v
    # the maximum of each profile at its sweep's time (top_at_sweep_time), then the edges walking out from it
    for k, idx in enumerate(sweeps):
        Hc = top_at_sweep_time(y_grid, Hgrid[k], grid_profile(ps.y[idx], ps.time[idx], y_grid), times[k], sweep_rate(times, hm, k))
        ym[k], hm[k] = profile_maximum(y_grid, Hc)
        times[k] = _sweep_time(ps.y[idx], ps.time[idx], ym[k])
        yminus[k], yplus[k] = profile_edges(y_grid, Hgrid[k], threshold=edge_mm, y_max=ym[k])
        # an edge extrapolated far beyond the swept range is not a measurement
        if not (yminus[k] >= seen_range[k, 0] - 2 * dy):
            yminus[k] = np.nan
        if not (yplus[k] <= seen_range[k, 1] + 2 * dy):
            yplus[k] = np.nan
    if not np.isfinite(Hgrid).any():
        raise ParameterError("ps", f"none of the {n} sweeps has a measurable depth at the blade (every height NaN or flat?)")
    empty = [k for k in range(n) if not np.isfinite(Hgrid[k]).any()]
    if empty:
        logger.warning("%d of %d sweeps have no measurable depth (sweeps %s): NaN in H", len(empty), n,
                       ", ".join(str(k) for k in empty[:10]) + (", ..." if len(empty) > 10 else ""))
    complete = np.isfinite(yminus) & np.isfinite(yplus)
    if not complete.any():
        logger.warning("no sweep crossed both edges (H below %g mm on both sides): y_minus, y_plus are NaN", edge_mm)
    elif not complete.all():
        logger.warning("%d of %d sweeps did not cross both edges: NaN in y_minus or y_plus", int((~complete).sum()), n)
    attrs = {
        "software": software_string(),
        "created": utc_now(),
        "kind": "experiment",
        "source": str(ps.attrs.get("source", "")),
        "edge_mm": float(edge_mm),
        "sweep_time": "time of the sweep's frame nearest to y_max",
        "maximum_rule": "cubic fitted to the top (H >= 0.9 H_max) of the profile brought to the sweep time with the H_max track's rate",
        "H_rule": ("fit of the sweep's own master shape (its deep cross-sections scaled by the near-blade extrapolation) to each whole cross-section; 0 where too thin to be seen "
                  f"(its tip within {blade['min_extent_mm']:.3g} mm of the first seen point, two pixels along the line, or not told from noise)"),
        "H_extrapolation": f"degree-{degree} polynomial fit to the near-blade points (points {blade['skip_mm']:.3g} mm or more from the blade, window <= {blade['window_mm']:.3g} mm or 50% of the dune), evaluated at x = 0",
    }
    for key in ("material", "mass_g", "r0_mm", "omega_rad_s", "delta_mm", "rig_sha256", "rig_file"):
        if key in ps.attrs:
            attrs[key] = ps.attrs[key]
    if y0 is None:
        y0 = _float_attr(ps.attrs, "y0_mm") or _float_attr(ps.attrs, "r0_mm")
    if y0 is not None:
        attrs["y0_mm"] = float(y0)
    material = None
    if "material" in ps.attrs:

        try:
            material = get_material(str(ps.attrs["material"]))
        except InputError:
            material = None
    mass = _float_attr(ps.attrs, "mass_g")
    sc = experiment_scales(mass_g=mass, y0_mm=y0, material=material, mu=mu, omega_rad_s=_float_attr(ps.attrs, "omega_rad_s"),
                           delta_mm=_float_attr(ps.attrs, "delta_mm")) if material is not None else {}
    if sc:
        attrs.update(sc)
    elif mu is not None:
        attrs["mu"], attrs["mu_source"] = float(mu), "given"
    elif material is not None:
        attrs["mu"], attrs["mu_source"] = material.mu_M, f"tan(theta_M) of {material.key} in table 1"
    if std:
        attrs["uncertainty"] = (f"NAME_std_stat: parametric bootstrap of each frame's depth at the blade ({SWEEP_DRAWS} draws per sweep, "
                                "seeded by the sweep's index); NAME_std_sys: the heights moved by their h_std_sys")
        # an edge the sweep did not measure has no uncertainty
        for name in ("y_minus", "y_plus"):
            for part in ("_std", "_std_stat", "_std_sys"):
                std[name + part][~np.isfinite(yminus if name == "y_minus" else yplus)] = np.nan
    return LateralSet(y=y_grid, time=times, H=Hgrid, y_minus=yminus, y_plus=yplus, y_max=ym, H_max=hm, attrs=attrs, std=std)
