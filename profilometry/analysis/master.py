"""Master curves of the perpendicular profiles (the paper's section 3.2) and the H(y0, t) series.

Pure functions on arrays (mm, s) plus :func:`master_curve`, the driver that
turns a :class:`~profilometry.io.profiles.ProfileSet` into a
:class:`~profilometry.io.master.MasterCurve`.

Rules
-----
Depth at the blade, H = h(0)
    The laser rarely reaches x = 0 cleanly (the blade shadows it), so H is a
    least-squares polynomial (degree 2 by default: a straight line would
    overestimate H by a fraction of a percent on curves that flatten at the
    blade) fitted to the near-blade points and evaluated at x = 0.  The
    window starts at the first valid point at least 3 mm from the blade, or
    as far as the stripe's blur reaches along the line there (the corner,
    where the blade's own laser line meets the dune's, is left out; see
    :func:`blade_skip_mm`)
    and spans 20 mm (or 80 pixels along the line, whichever is longer:
    :func:`blade_window_mm`) on a large dune, 50 % of its visible extent (at least
    5 mm) on a small one, so the fit
    never reaches the front; short windows use a straight line, a profile
    with no dune above the noise a constant (see :func:`blade_depth`).
Scaling and statistics, layer level, tip, theta_M (table 1), local slopes
    The rules shared with the continuum models and the DEM, in
    :mod:`profilometry.core.measures` (:func:`resample_scaled`,
    :func:`scaled_statistics`, :func:`master_measures`): each profile scaled
    to ``h / H`` against ``s = x / H`` on a common grid (NaN where it has no
    data), mean, standard deviation and count over the profiles; the tip
    where the fitted front meets the layer (the zero of a quadratic fitted to
    the front between 0.05 and 0.8 above the layer, the points chosen by
    their s, so that noise does not lengthen it: :func:`~profilometry.core.measures.tip_fit`),
    theta_M the angle of the straight
    line from (0, 1) to the tip, and ``-d(h/H)/d(x/H)`` from quadratic fits
    over the first and the last quarter of the curve.
Froude number
    ``Fr = y Omega / sqrt(g (H + b))`` (:func:`profilometry.core.scales.froude_number`
    of the table's speed: the paper's local Froude number, on the depth above the
    table with ``b`` the incoming layer's depth), per profile; the file's ``froude``
    is the mean over the profiles used, ``froude_layer_mm`` the ``b`` it used.
Automatic window
    The switch time t_s from rapid adjustment to slow spreading is the
    first frame after the breakpoint of a continuous fit to H(y0, t): linear
    before, quadratic after (least squares over candidate breakpoints at the
    frame times), using the series from the pile's contact with the blade
    up to the last frame where H is at least half its maximum
    (:func:`switch_time`).
    The scaled shape must also have stopped changing: the first frame after
    which every scaled profile lies within ``3 x`` the median RMS deviation
    of the later frames from their median curve.  The window starts at the
    later of the two plus a safety margin of 25 % of that time (the paper
    starts 15 s after contact with T_i ~ 12 s), then takes ``count``
    profiles (default 15) every ``every`` seconds (default ``0.2 / Omega``,
    i.e. 4 s at 0.05 rad/s as the paper's figure 7; 4 s when Omega is
    unknown) among the frames whose H is still at least half the series'
    maximum (later the dune may have spread or drifted away from y0).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import t as student_t

from profilometry.core.errors import ParameterError
from profilometry.core.files import check_allocation, software_string, utc_now
from profilometry.core.geometry import BLUR_SIGMAS, blur_reach_mm
from profilometry.core.measures import (
    master_measures,
    resample_scaled,
    scaled_statistics,
)
from profilometry.core.rig import rig_from_dict
from profilometry.core.scales import PAPER_LAYER_MM
from profilometry.core.scales import froude_number as froude_number_of_speed
from profilometry.core.types import MasterCurve

__all__ = [
    # the experiment's own rules (those shared with the models and the DEM: profilometry.core.measures, profilometry.core.scales)
    "blade_depth",
    "blade_depths",
    "blade_skip_mm",
    "blade_window_mm",
    "blade_options",
    "visible_extent_mm",
    "line_pixels_mm",
    "near_blade_height",
    "BLADE_WINDOW_PX",
    "BLADE_SKIP_MM",
    "froude_number",
    "switch_time",
    "CONTACT_FRACTION",
    "shape_settled_time",
    "select_profiles",
    "fixed_position_frames",
    "depth_series",
    "DepthSeries",
    "auto_window_start",
    "master_curve",
    "master_uncertainty",
    "bootstrap_std_factor",
    "MASTER_RESULTS",
]

# ----------------------------------------------------------------------------------------------
# depth at the blade
#: the least blade skip, mm (see blade_depth and blade_skip_mm)
BLADE_SKIP_MM = 3.0
#: the least largest fit window of blade_depth, mm, and the same in pixels along the line (see blade_window_mm; 36 px
#: left the coarse cameras' H 2.3-2.6 % rms per frame, 80 px 1.2-1.8 %)
BLADE_WINDOW_MM = 20.0
BLADE_WINDOW_PX = 80.0
#: the least extent of a dune beyond the first seen point of its line for its depth to be measured, mm, and the same in
#: pixels along the line (see visible_extent_mm)
VISIBLE_EXTENT_MM = 1.0
VISIBLE_EXTENT_PX = 2.0
#: stripe sigma (px) assumed when a profiles file does not say
_SIGMA_PX = 1.7


def _line_scale(attrs: dict, z_mm: float) -> tuple[float, float] | None:
    """``(mm per pixel along the line at the blade, stripe sigma px)`` from a profiles file's rig, or None."""
    text = attrs.get("rig") if isinstance(attrs, dict) else None
    if not text:
        return None
    try:
        rig = rig_from_dict(json.loads(text) if isinstance(text, str) else dict(text))
    except (ValueError, TypeError, KeyError, ParameterError):
        return None
    try:
        sigma = float(attrs.get("extract_line_sigma_px", _SIGMA_PX))
    except (TypeError, ValueError):
        sigma = _SIGMA_PX
    if not (math.isfinite(sigma) and sigma > 0):
        sigma = _SIGMA_PX
    along = blur_reach_mm(rig.camera, rig.laser_plane, 1.0 / BLUR_SIGMAS, z=float(z_mm) if math.isfinite(z_mm) else 0.0)
    return (along, sigma) if math.isfinite(along) and along > 0 else None


def blade_skip_mm(attrs: dict, H_mm: float = 0.0) -> float:
    """The blade skip of :func:`blade_depth` for profiles extracted with a known rig, mm.

    The points nearer the blade than the stripe blur's reach (three stripe
    sigmas of ``attrs["extract_line_sigma_px"]`` times the mm per pixel along
    the line at the blade, from the rig in ``attrs["rig"]``;
    :func:`~profilometry.core.geometry.blur_reach_mm`) mix the blade's line
    with the dune's; ``BLADE_SKIP_MM`` is the least.  Without a rig,
    ``BLADE_SKIP_MM``.

    ``attrs`` and ``H_mm`` as in :func:`line_pixels_mm`.
    """
    return line_pixels_mm(attrs, H_mm, BLUR_SIGMAS, BLADE_SKIP_MM, in_sigmas=True)


def line_pixels_mm(attrs: dict, H_mm: float, pixels: float, least_mm: float, *, in_sigmas: bool = False) -> float:
    """A length of ``pixels`` pixels along the laser line at the blade, in mm, at least ``least_mm``.

    The one rule of the scales taken from the rig (issue 20): the mm per pixel
    along the line where it meets the blade at height ``H_mm``, from the rig in
    ``attrs["rig"]`` (:func:`~profilometry.core.geometry.blur_reach_mm`), the
    millimetre value a bound.  Without a rig, ``least_mm``.

    Parameters
    ----------
    attrs : dict
        A profiles file's root attributes.
    H_mm : float
        The height of the line at the blade (where the scale is taken), mm.
    pixels : float
        The length in pixels (in stripe sigmas of ``attrs["extract_line_sigma_px"]``
        with ``in_sigmas``).
    least_mm : float
        The least length, mm.
    """
    sc = _line_scale(attrs, H_mm)
    if sc is None:
        return float(least_mm)
    return max(float(least_mm), float(pixels) * (sc[1] if in_sigmas else 1.0) * sc[0])


def blade_window_mm(attrs: dict, H_mm: float = 0.0, window_mm: float = BLADE_WINDOW_MM) -> float:
    """The largest fit window of :func:`blade_depth` for profiles extracted with a known rig, mm.

    ``BLADE_WINDOW_PX`` pixels along the line at the blade (the rig in
    ``attrs["rig"]``), at least ``window_mm``: a coarse camera has fewer
    points per mm, and its H, extrapolated over a longer skip, needs as
    many pixels as a fine one's (on rendered 640x480 webcam frames, 20 mm
    gave H errors of 1.7 mm rms per frame, 42 mm 1.0 mm, without bias).
    80 pixels: over six seeds of the rendered coarse set-ups, 36 pixels gave
    H errors of 2.3 % (webcam) and 2.6 % (low angle) rms per frame, 80 pixels
    (on both, then limited by ``rel_window``, half the dune) 1.8 % and 1.2 %,
    mean -0.1 %, and theta_M -0.23 +- 0.23 / -0.35 +- 0.27 deg -> -0.14 +- 0.19
    / -0.24 +- 0.19 deg; at 1600x1200 (20 -> 42 mm) -0.20 +- 0.08 -> -0.19 +-
    0.04 deg, and the demo's theta_M is unchanged (23.29 deg).  ``attrs`` and
    ``H_mm`` as in :func:`line_pixels_mm`.
    """
    return line_pixels_mm(attrs, H_mm, BLADE_WINDOW_PX, window_mm)


def visible_extent_mm(attrs: dict, H_mm: float = 0.0) -> float:
    """The least extent of a dune beyond the first seen point of its line, for a fit of its depth, mm.

    ``VISIBLE_EXTENT_PX`` pixels along the line at the blade (the rig in
    ``attrs["rig"]``), at least ``VISIBLE_EXTENT_MM``: a dune whose tip lies
    nearer the first seen point than two pixels has no slope in the image
    (the ``min_extent`` of :func:`profilometry.core.measures.shape_depths`).
    Without a rig, ``VISIBLE_EXTENT_MM``.  ``attrs`` and ``H_mm`` as in
    :func:`line_pixels_mm`.
    """
    return line_pixels_mm(attrs, H_mm, VISIBLE_EXTENT_PX, VISIBLE_EXTENT_MM)


def blade_depth(x, h, *, window_mm: float = 20.0, rel_window: float = 0.5, degree: int = 2, skip_mm: float = BLADE_SKIP_MM) -> float:
    """Depth at the blade ``H = h(x = 0)`` by extrapolating the near-blade points.

    The noise ``sigma`` of the line is estimated from second differences
    (median absolute value, robust to slopes).  The fit window starts at the
    first valid point ``x_1`` and spans ``min(window_mm, rel_window * (x_f - x_1))``
    but at least 5 mm, where ``x_f`` is the first point where h falls below
    ``max(0.1 h_1, 3 sigma)`` (``h_1`` the median of the first five points):
    the fit never reaches the front.  The polynomial degree is lowered to 1
    with fewer than 24 points in the window and to 0 when no dune rises
    above the noise (``h_1 < 3 sigma``: H is then the mean height near the
    blade, about 0).

    Parameters
    ----------
    x : ndarray of shape (nx,)
        Uniform x grid, mm (x > 0 in front of the blade).
    h : ndarray of shape (nx,)
        Heights, mm; NaN where the line was not seen.
    window_mm : float
        Largest fit window, mm.
    rel_window : float
        Largest fit window as a fraction of the dune's visible extent.
    degree : int
        Largest polynomial degree.
    skip_mm : float
        Points closer than this to the blade are left out of the fit: there
        the blade's own laser line meets the dune's, the stripe is cut by the
        corner and smoothing windows are one-sided (on rendered frames with
        speckle, leaving out 3 mm halved the RMS error of H); scale it to
        the rig with :func:`blade_skip_mm`.

    Returns
    -------
    float
        H in mm; NaN when fewer than two valid points lie in the window.
    """
    x = np.asarray(x, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    ok = np.isfinite(h) & (x >= max(skip_mm, 0.0))
    if ok.sum() < 2:
        return math.nan
    xv, hv = x[ok], h[ok]
    if len(hv) >= 5:
        d2 = hv[2:] - 2.0 * hv[1:-1] + hv[:-2]
        sigma = 1.4826 * float(np.median(np.abs(d2))) / math.sqrt(6.0)
    else:
        sigma = 0.0
    x1 = xv[0]
    h1 = float(np.median(hv[:5]))
    visible = h1 > 3.0 * sigma
    if visible:
        low = np.flatnonzero(hv < max(0.1 * h1, 3.0 * sigma))
        x_front = xv[low[0]] if len(low) else xv[-1]
        width = min(window_mm, max(rel_window * (x_front - x1), 5.0))
    else:
        width = window_mm
    sel = xv <= x1 + width + 1e-9
    xs, hs = xv[sel], hv[sel]
    if len(xs) < 2:
        return math.nan
    if not visible:
        deg = 0
    elif len(xs) < 24:
        deg = min(degree, 1)
    else:
        deg = degree
    deg = int(max(0, min(deg, len(xs) - 2)))
    coef = np.polynomial.polynomial.polyfit(xs, hs, deg)
    return float(coef[0])


def blade_depths(x, h, **kw) -> np.ndarray:
    """:func:`blade_depth` of each row of ``h`` (shape (n, nx)); returns shape (n,), mm."""
    h = np.atleast_2d(np.asarray(h, dtype=np.float64))
    return np.array([blade_depth(x, row, **kw) for row in h])


# ----------------------------------------------------------------------------------------------
# the Froude number on the rotating table
def froude_number(y_mm, H_mm, omega_rad_s: float, *, layer_mm: float) -> np.ndarray:
    """Local Froude number on the rotating table: :func:`profilometry.core.scales.froude_number` of ``|U_b| = |y| Omega``.

    Parameters
    ----------
    y_mm : float or ndarray of shape (n,)
        Radial position of each profile, mm.
    H_mm : float or ndarray of shape (n,)
        Depth at the blade above the incoming layer, mm.
    omega_rad_s : float
        Rotation rate, rad/s.
    layer_mm : float
        Depth b of the incoming layer, mm (the Froude number's depth is ``H + b``).

    Returns
    -------
    ndarray of shape (n,)
        Dimensionless; NaN where H + b <= 0.
    """
    return np.asarray(froude_number_of_speed(np.abs(np.asarray(y_mm, dtype=np.float64)) * omega_rad_s, H_mm, layer=layer_mm))


# ----------------------------------------------------------------------------------------------
# time series and the quasi-steady window
#: Frames at the start of a depth series whose H is below this fraction of its maximum come before the pile
#: touches the blade: they are not part of the rapid adjustment.
CONTACT_FRACTION = 0.25


def switch_time(t, H, *, min_points: int = 4) -> float:
    """Switch from rapid adjustment to slow spreading in the series H(y0, t): the first frame of the slow phase.

    The breakpoint ``t_b`` of the continuous least-squares fit
    ``H = a + b t + c (t - t_b)_+ + d (t - t_b)_+^2`` (linear before, quadratic
    after) is searched over the frame times with at least 3 frames up to it
    and ``min_points`` after it; frames up to ``t_b`` follow the rapid adjustment's
    line, so the true switch lies between ``t_b`` and the next frame, which
    is returned: the first frame that the slow phase describes, within one
    frame spacing after the switch.  (Returning ``t_b`` itself put the
    switch of the sample, T_i = 5.54 s, at 4.0 s and 5.0 s.)

    Only the series from the first frame where H reaches
    :data:`CONTACT_FRACTION` of its maximum (before, the pile has not yet
    touched the blade) up to the last where it is at least half its maximum
    is used (later the dune may have drifted past y0).

    Parameters
    ----------
    t, H : ndarray of shape (n,)
        Times (s) and depths at the blade (mm); NaN entries are ignored.

    Returns
    -------
    float
        The switch, s; NaN with too few points.
    """
    t = np.asarray(t, dtype=np.float64)
    H = np.asarray(H, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(H)
    t, H = t[ok], H[ok]
    order = np.argsort(t)
    t, H = t[order], H[order]
    if len(H):
        # only up to the last frame where H is still at least half its maximum:
        # later the dune may have drifted past y0 and the series says nothing on the switch
        keep = np.flatnonzero(H >= 0.5 * np.max(H))
        t, H = t[: keep[-1] + 1], H[: keep[-1] + 1]
        first = int(np.argmax(H >= CONTACT_FRACTION * np.max(H)))
        t, H = t[first:], H[first:]
    if len(t) < min_points + 3:
        return math.nan
    best, best_k = np.inf, -1
    for k in range(2, len(t) - min_points):  # a line through at least 3 frames before, min_points after
        r = np.maximum(t - t[k], 0.0)
        A = np.column_stack([np.ones_like(t), t - t[0], r, r * r])
        coef, *_ = np.linalg.lstsq(A, H, rcond=None)
        sse = float(np.sum((A @ coef - H) ** 2))
        if sse < best:
            best, best_k = sse, k
    return float(t[best_k + 1]) if best_k >= 0 else math.nan


def shape_settled_time(t, hs, *, factor: float = 3.0, smooth: int = 5) -> float:
    """First time after which every scaled profile stays close to the late median curve.

    Parameters
    ----------
    t : ndarray of shape (n,)
        Times, s (ascending).
    hs : ndarray of shape (n, ns)
        Scaled profiles on a common s grid (NaN gaps).
    factor : float
        Tolerance as a multiple of the median RMS deviation of the later half.
    smooth : int
        Frames in the running median applied to the deviations first (odd;
        1 = none), so that isolated outlying frames do not count.

    Returns
    -------
    float
        The time, s; NaN with fewer than four profiles.
    """
    t = np.asarray(t, dtype=np.float64)
    hs = np.atleast_2d(np.asarray(hs, dtype=np.float64))
    n = len(t)
    if n < 4:
        return math.nan
    late = hs[n // 2 :]
    with np.errstate(invalid="ignore"):
        cols = np.isfinite(late).sum(axis=0) > 0
        ref = np.full(hs.shape[1], np.nan)
        ref[cols] = np.nanmedian(late[:, cols], axis=0)
    dev = np.full(n, np.nan)
    for k in range(n):
        d = hs[k] - ref
        d = d[np.isfinite(d)]
        if len(d):
            dev[k] = math.sqrt(float(np.mean(d * d)))
    if not np.isfinite(dev[n // 2 :]).any():
        return math.nan
    tol = factor * float(np.nanmedian(dev[n // 2 :]))
    # a running median over `smooth` frames: isolated bad frames (a burst of speckle, a
    # dropout) late in the run must not push the settled time past them
    half = max(int(smooth) // 2, 0)
    if half:
        dev = np.array([np.nanmedian(dev[max(0, k - half): k + half + 1]) if np.isfinite(dev[max(0, k - half): k + half + 1]).any() else np.nan for k in range(n)])
    bad = np.flatnonzero(~(dev <= tol))
    if len(bad) == 0:
        return float(t[0])
    if bad[-1] + 1 >= n:
        return math.nan
    return float(t[bad[-1] + 1])


def select_profiles(time, *, start: float | None = None, count: int | None = None, every: float | None = None) -> np.ndarray:
    """Indices of the profiles chosen by ``--start/--count/--every``.

    Parameters
    ----------
    time : ndarray of shape (n,)
        Profile times, s (ascending).
    start : float, optional
        First time, s (default the first profile).
    count : int, optional
        Number of profiles (default all that follow).
    every : float, optional
        Spacing, s: the first profile at or after ``start + k * every`` for k = 0, 1, ...
        (default: every profile).

    Raises
    ------
    ParameterError
        Naming ``time`` (no profiles), ``start`` (not finite, or beyond the last
        profile), ``count`` or ``every`` (not positive, not finite).

    Notes
    -----
    The cost is one step per profile chosen, whatever ``every`` is (a spacing of
    1e-300 s, or a start at -1e300 s, is not a loop over targets).
    """
    time = np.asarray(time, dtype=np.float64)
    if len(time) == 0:
        raise ParameterError("time", "no profiles to choose from")
    if count is not None and not (isinstance(count, (int, np.integer)) and count >= 1):
        raise ParameterError("count", f"must be at least 1, got {count}")
    if every is not None and not (math.isfinite(every) and every > 0):
        raise ParameterError("every", f"must be a positive number of seconds, got {every:g}")
    if start is not None and not math.isfinite(start):
        raise ParameterError("start", f"must be a finite time, got {start:g}")
    t_start = float(time[0]) if start is None else float(start)
    if t_start > time[-1]:
        raise ParameterError("start", f"{t_start:g} s is beyond the last profile (t = {time[-1]:g} s)")
    tol = 1e-9
    if every is None:
        idx = np.flatnonzero(time >= t_start - tol)
    else:
        # the profiles at or after t_start + k * every, k = 0, 1, ...: from each chosen profile jump to the
        # first target beyond it (one step per profile, not per target)
        chosen: list[int] = []
        j = int(np.searchsorted(time, t_start - tol))
        while j < len(time) and (count is None or len(chosen) < count):
            chosen.append(j)
            steps = (time[j] + tol - t_start) / every
            target = t_start + (math.floor(steps) + 1.0) * every if math.isfinite(steps) else math.nan
            if not math.isfinite(target):  # a spacing far below the frame spacing: every profile
                j += 1
                continue
            if target > time[-1] + tol:
                break
            j = max(int(np.searchsorted(time, target - tol)), j + 1)
        idx = np.asarray(chosen, dtype=np.int64)
    if count is not None:
        idx = idx[:count]
    return idx


def fixed_position_frames(y, *, y0: float | None = None, tol_mm: float = 1.0, time=None) -> tuple[np.ndarray, float]:
    """Frames taken with the laser at one lateral position.

    Parameters
    ----------
    y : ndarray of shape (n,)
        Lateral position of each frame in frame order, mm.
    y0 : float, optional
        The position wanted (default: the position where the laser was held
        longest, summing the durations of the runs of consecutive frames at
        rest there, to ``tol_mm``; frames of a traverse passing through y0
        are included too).
    time : ndarray of shape (n,), optional
        Frame times, s (for the durations; default one unit per frame).
    tol_mm : float
        Tolerance, mm.

    Returns
    -------
    idx : ndarray of int
        Indices of the frames within ``tol_mm`` of ``y0``.
    y0 : float
        The position used, mm.

    Raises
    ------
    ParameterError
        ``y`` when no position is finite; ``y0`` when it is not finite.
    """
    y = np.asarray(y, dtype=np.float64)
    if y0 is not None and not math.isfinite(y0):
        raise ParameterError("y0", f"must be a finite position, got {y0:g}")
    if y0 is None:
        if not np.isfinite(y).any():
            raise ParameterError("y", "no frame has a finite y position")
        t = np.arange(len(y), dtype=np.float64) if time is None else np.asarray(time, dtype=np.float64)
        # runs of consecutive frames at rest; the position held longest wins
        held: dict[float, float] = {}
        start = 0
        for k in range(1, len(y) + 1):
            if k == len(y) or not (abs(y[k] - y[start]) <= tol_mm):
                if np.isfinite(y[start]):
                    key = float(np.round(y[start] / tol_mm))
                    held[key] = held.get(key, 0.0) + (t[k - 1] - t[start]) + (k - start) * 1e-9
                start = k
        best = max(held, key=held.get)
        fin = np.isfinite(y)
        y0 = float(np.median(y[fin & (np.round(np.where(fin, y, 0) / tol_mm) == best)]))
    idx = np.flatnonzero(np.abs(y - y0) <= tol_mm)
    return idx, float(y0)


@dataclass
class DepthSeries:
    """The time series H(y0, t) of the depth at the blade (the paper's figure 4).

    Attributes
    ----------
    time : ndarray of shape (n,)
        s.
    H : ndarray of shape (n,)
        mm.
    y0 : float
        Lateral position, mm.
    t_switch : float
        Switch from rapid adjustment to slow lateral spreading, s.
    index : ndarray of shape (n,)
        Indices of these frames in the profile set.
    """

    time: np.ndarray
    H: np.ndarray
    y0: float
    t_switch: float
    index: np.ndarray


def near_blade_height(ps) -> float:
    """The typical height of the lines of a profile set near the blade, where the rig's scales are taken.

    Parameters
    ----------
    ps : ProfileSet
        Profiles on the x grid ``ps.x`` (nx,), heights ``ps.h`` (n, nx), mm.

    Returns
    -------
    float
        The median of the seen heights at 0 <= x <= 20 mm, mm (0 if none).
    """
    h_near = ps.h[:, (ps.x >= 0) & (ps.x <= 20.0)]
    return float(np.nanmedian(h_near)) if np.isfinite(h_near).any() else 0.0


def blade_options(ps, window_mm: float = BLADE_WINDOW_MM, skip_mm: float | None = None) -> dict:
    """``skip_mm`` and ``window_mm`` of :func:`blade_depth` for the profiles of ``ps`` (a ProfileSet), from its rig.

    :func:`blade_skip_mm` (unless ``skip_mm`` is given) and :func:`blade_window_mm`
    at the typical height of the lines near the blade; the master curve and the
    lateral profiles both take H this way.
    """
    z0 = near_blade_height(ps)
    return {"skip_mm": blade_skip_mm(ps.attrs, z0) if skip_mm is None else float(skip_mm),
            "window_mm": blade_window_mm(ps.attrs, z0, window_mm)}


def depth_series(ps, *, y0: float | None = None, tol_mm: float = 1.0, **blade_kw) -> DepthSeries:
    """H(y0, t) from the frames of ``ps`` (a ProfileSet) taken at the fixed position y0.

    Raises
    ------
    ParameterError
        ``y0`` when no frame was taken there; ``ps`` when no frame has a finite y.
    """
    if len(ps.time) == 0:
        raise ParameterError("ps", "no profiles in the file")
    try:
        idx, y0 = fixed_position_frames(ps.y, y0=y0, tol_mm=tol_mm, time=ps.time)
    except ParameterError as exc:
        if exc.param != "y":
            raise
        raise ParameterError("ps", exc.problem) from None
    if len(idx) == 0:
        raise ParameterError("y0", f"no frame at y = {y0:g} mm")
    idx = idx[np.argsort(ps.time[idx], kind="stable")]
    blade_kw.update(blade_options(ps, blade_kw.get("window_mm", BLADE_WINDOW_MM), blade_kw.get("skip_mm")))
    H = blade_depths(ps.x, ps.h[idx], **blade_kw)
    return DepthSeries(ps.time[idx], H, y0, switch_time(ps.time[idx], H), idx)


def auto_window_start(t, H, hs, *, margin: float = 0.25) -> tuple[float, float, float]:
    """Start of the quasi-steady window (module docstring), with its two ingredients.

    Parameters
    ----------
    t : ndarray of shape (n,)
        Times of the fixed-position frames, s (ascending).
    H : ndarray of shape (n,)
        Their depths at the blade, mm.
    hs : ndarray of shape (n, ns)
        Their scaled profiles on a common grid.
    margin : float
        Safety margin as a fraction of the detected time.

    Returns
    -------
    start, t_switch, t_settled : float
        s.
    """
    t = np.asarray(t, dtype=np.float64)
    H = np.asarray(H, dtype=np.float64)
    ts = switch_time(t, H)
    big = np.isfinite(H) & (H >= 0.5 * np.nanmax(H))
    after = (t >= (ts if np.isfinite(ts) else t[0])) & (t <= t[big][-1])
    tset = shape_settled_time(t[after], np.asarray(hs)[after]) if after.sum() >= 4 else math.nan
    cands = [v for v in (ts, tset) if np.isfinite(v)]
    if not cands:
        raise ParameterError("ps", "too few profiles at the fixed position to find the quasi-steady window automatically; give its start")
    t_det = max(cands)
    return t_det + margin * max(t_det, 0.0), ts, tset


# ----------------------------------------------------------------------------------------------
# the driver
def _omega(attrs) -> float | None:
    """Omega (rad/s) from file attributes, None if absent or not a positive number."""
    v = attrs.get("omega_rad_s")
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) and v > 0 else None


#: the master curve's scalar results that carry an uncertainty (master.h5 attributes NAME_std, NAME_std_stat, NAME_std_sys)
MASTER_RESULTS = ("theta_M_deg", "s_tip", "slope_blade", "slope_front", "H_mean_mm")
#: bootstrap resamples of the profiles for the statistical part
BOOTSTRAP = 200
#: the normal distribution's two-sided 95 % quantile: a result's 95 % interval is +-Z95 NAME_std
Z95 = 1.959963984540054


def bootstrap_std_factor(n: int) -> float:
    """The small-sample factor of a bootstrap over ``n`` profiles: ``sqrt(n / (n - 1)) t_{0.975, n-1} / Z95``.

    The standard deviation over resamples of ``n`` profiles is the plug-in
    one, ``(n - 1) / n`` of the unbiased variance, and it is itself estimated
    from ``n`` profiles, so the 95 % interval of a result is Student's
    ``t_{0.975, n-1}`` of it, not 1.96.  The stated 1-sigma is the bootstrap
    standard deviation times this factor, so that ``+-1.96 NAME_std`` is that
    interval (1.096 for 20 profiles, 1.58 for 5; NaN below 2).  On the
    synthetic sets of ``tests/profilometry/test_master_uncertainty.py`` (20
    profiles), theta_M's interval covered the truth in 92.5 % of 120 seeds
    with long wobbles (90.8 % with the bare bootstrap standard deviation) and
    99 % with speckle-like errors (95 %).

    Parameters
    ----------
    n : int
        Number of profiles resampled.

    Returns
    -------
    float
    """
    if n < 2:
        return math.nan
    return math.sqrt(n / (n - 1.0)) * float(student_t.ppf(0.975, n - 1)) / Z95


def _results(s_grid, hs, H) -> dict:
    """The results of :data:`MASTER_RESULTS` of scaled profiles ``hs`` (n, ns) with depths ``H`` (n,) (core.measures' rules)."""
    mean, _, _ = scaled_statistics(hs)
    out = master_measures(s_grid, mean)
    out["H_mean_mm"] = float(np.mean(H))
    return {k: float(out[k]) for k in MASTER_RESULTS}


def master_uncertainty(x, h, H, s_grid, *, h_std_sys=None, n_boot: int = BOOTSTRAP, seed: int = 0, window_mm: float = 20.0,
                       degree: int = 2, skip_mm: float = BLADE_SKIP_MM) -> dict:
    """Statistical and systematic 1-sigma of the master curve's results (:data:`MASTER_RESULTS`).

    Statistical: the standard deviation over ``n_boot`` bootstrap resamples
    (seeded) of the profiles, each resample's curve measured with the same
    rules (:func:`~profilometry.core.measures.master_measures`), times the
    small-sample factor :func:`bootstrap_std_factor` (so that +-1.96 of it is
    the 95 % interval with Student's t for ``n`` profiles).
    Systematic: the calibration's height error is correlated between
    frames, so it does not average away: every profile is moved by its
    ``h_std_sys`` at once (the 1-sigma shift), its depth at the blade taken
    again (:func:`blade_depth`), and the change of each result is its
    systematic 1-sigma (linearisation; NaN without ``h_std_sys``).

    Parameters
    ----------
    x : ndarray of shape (nx,), mm
    h : ndarray of shape (n, nx)
        The profiles used, mm.
    H : ndarray of shape (n,)
        Their depths at the blade, mm.
    s_grid : ndarray of shape (ns,)
    h_std_sys : ndarray of shape (n, nx), optional
        Systematic 1-sigma of h, mm.
    n_boot, seed : int
        Bootstrap resamples and the seed of their generator.
    window_mm, degree, skip_mm :
        As for :func:`blade_depth`: those that gave ``H`` (:func:`blade_options`
        of the profiles' rig in :func:`master_curve`).

    Returns
    -------
    dict
        ``NAME_std_stat``, ``NAME_std_sys``, ``NAME_std`` (their root sum of
        squares, or the statistical part alone without a systematic one) for
        every NAME of :data:`MASTER_RESULTS`, and ``mean_std_stat``,
        ``mean_std_sys`` (ns,): the same for the mean curve on ``s_grid``.
    """
    h = np.atleast_2d(np.asarray(h, dtype=np.float64))
    H = np.asarray(H, dtype=np.float64)
    hs = resample_scaled(x, h, H, s_grid)
    base = _results(s_grid, hs, H)
    n = len(H)
    rng = np.random.default_rng(seed)
    boots = {k: [] for k in MASTER_RESULTS}
    curves = []
    for _ in range(int(n_boot) if n >= 2 else 0):
        pick = rng.integers(0, n, n)
        for k, v in _results(s_grid, hs[pick], H[pick]).items():
            boots[k].append(v)
        curves.append(scaled_statistics(hs[pick])[0])
    out = {"mean_std_stat": np.full(len(s_grid), np.nan), "mean_std_sys": np.full(len(s_grid), np.nan)}
    factor = bootstrap_std_factor(n)
    if len(curves) >= 10:
        c = np.array(curves)
        enough = np.isfinite(c).sum(axis=0) >= 10
        out["mean_std_stat"][enough] = [factor * float(np.std(col[np.isfinite(col)], ddof=1)) for col in c[:, enough].T]
    sys = {k: math.nan for k in MASTER_RESULTS}
    if h_std_sys is not None:
        d = np.nan_to_num(np.atleast_2d(np.asarray(h_std_sys, dtype=np.float64)), nan=0.0)
        h1 = h + d
        H1 = blade_depths(x, h1, window_mm=window_mm, degree=degree, skip_mm=skip_mm)
        if np.all(np.isfinite(H1) & (H1 > 0)):
            hs1 = resample_scaled(x, h1, H1, s_grid)
            moved = _results(s_grid, hs1, H1)
            sys = {k: abs(moved[k] - base[k]) for k in MASTER_RESULTS}
            out["mean_std_sys"] = np.abs(scaled_statistics(hs1)[0] - scaled_statistics(hs)[0])
    for k in MASTER_RESULTS:
        b = np.asarray(boots[k], dtype=np.float64)
        b = b[np.isfinite(b)]
        stat = factor * float(np.std(b, ddof=1)) if len(b) >= 10 else math.nan
        out[f"{k}_std_stat"] = stat
        out[f"{k}_std_sys"] = sys[k]
        out[f"{k}_std"] = float(np.hypot(stat, sys[k])) if math.isfinite(sys[k]) else stat
    return out


def master_curve(
    ps,
    *,
    start: float | None = None,
    count: int | None = None,
    every: float | None = None,
    y0: float | None = None,
    tol_mm: float = 1.0,
    ds: float = 0.005,
    window_mm: float = 20.0,
    degree: int = 2,
    skip_mm: float | None = None,
    layer_mm: float | None = None,
):
    """Master curve of the perpendicular profiles at the fixed laser position.

    Parameters
    ----------
    ps : ProfileSet
        Profiles h(time, x) in mm.
    start, count, every : optional
        Selection (see :func:`select_profiles`).  Without ``start`` the window
        is chosen automatically (module docstring) with ``count = 15`` and
        ``every = 0.2 / Omega`` (4 s when Omega is unknown) unless given.
    y0 : float, optional
        Lateral position of the profiles to use, mm (default: where the laser was held longest).
    tol_mm : float
        Tolerance on the lateral position, mm.
    ds : float
        Step of the common s grid.
    window_mm, degree : float, int
        Near-blade extrapolation (see :func:`blade_depth`); with a rig in
        ``ps.attrs`` the window is at least ``BLADE_WINDOW_PX`` pixels long
        (:func:`blade_window_mm`).
    skip_mm : float, optional
        Blade skip of :func:`blade_depth`; default from the rig in
        ``ps.attrs`` (:func:`blade_skip_mm`).
    layer_mm : float, optional
        Depth b of the incoming layer for the Froude number (:func:`froude_number`);
        default ``ps.attrs['layer_mm']``, else the paper's
        :data:`profilometry.core.scales.PAPER_LAYER_MM`.

    Returns
    -------
    MasterCurve
    """

    if not (math.isfinite(ds) and 0 < ds <= 1.0):
        raise ParameterError("ds", f"must be a step of x/H in (0, 1], got {ds:g}")
    blade = blade_options(ps, window_mm, skip_mm)
    skip_mm, window_used = blade["skip_mm"], blade["window_mm"]
    series = depth_series(ps, y0=y0, tol_mm=tol_mm, window_mm=window_mm, degree=degree, skip_mm=skip_mm)
    t_all, H_all, idx_all = series.time, series.H, series.index
    good = np.isfinite(H_all) & (H_all > 0)
    if good.sum() == 0:
        raise ParameterError("ps", f"no profile at y = {series.y0:g} mm has a measurable depth at the blade (every height NaN or flat?)")
    t_all, H_all, idx_all = t_all[good], H_all[good], idx_all[good]
    # common grid: up to 1.5 x the largest extent of the data in s
    s_max = float(np.nanmax((ps.x[-1]) / H_all))
    s_max = min(s_max, 20.0)
    if not s_max > 0:
        raise ParameterError("ps", "the profiles lie behind the blade (x <= 0): no master curve")
    # every profile on the s grid (the automatic window scales them all), float64, a few temporaries
    check_allocation(8.0 * 4 * (s_max / ds + 1) * (len(H_all) + 4), "ds", what=f"a grid of x/H in steps of {ds:g}")
    s_grid = np.arange(0.0, s_max + ds / 2, ds)
    selection = "manual"
    t_switch, t_settled = series.t_switch, math.nan
    if start is None:
        selection = "auto"
        hs_all = resample_scaled(ps.x, ps.h[idx_all], H_all, s_grid)
        start, t_switch, t_settled = auto_window_start(t_all, H_all, hs_all)
        count = 15 if count is None else count
        if every is None:
            omega_known = _omega(ps.attrs)
            every = 4.0 if omega_known is None else 0.2 / omega_known
        # the quasi-steady profiles: H still at least half its maximum
        big = H_all >= 0.5 * np.max(H_all)
        t_all, H_all, idx_all = t_all[big], H_all[big], idx_all[big]
        if start > t_all[-1]:
            raise ParameterError(
                "ps", f"the quasi-steady phase (from t = {start:g} s) begins after the last profile (t = {t_all[-1]:g} s); give the window's start"
            )
    sel = select_profiles(t_all, start=start, count=count, every=every)
    if len(sel) == 0:
        raise ParameterError("start", "the selection of profiles is empty")
    t, H, idx = t_all[sel], H_all[sel], idx_all[sel]
    hs = resample_scaled(ps.x, ps.h[idx], H, s_grid)
    mean, std, cnt = scaled_statistics(hs)
    last = np.flatnonzero(cnt > 0)
    keep = slice(0, int(last[-1]) + 1 if len(last) else len(s_grid))
    s_grid, mean, std, cnt = s_grid[keep], mean[keep], std[keep], cnt[keep]
    measures = master_measures(s_grid, mean)
    s_tip, theta, sb, sf = (measures[k] for k in ("s_tip", "theta_M_deg", "slope_blade", "slope_front"))
    attrs = {
        "software": software_string(),
        "created": utc_now(),
        "source": str(ps.attrs.get("source", "")),
        "theta_M_deg": theta,
        "s_tip": s_tip,
        "slope_blade": sb,
        "slope_front": sf,
        "material": str(ps.attrs.get("material", "unknown")),
        "y0_mm": series.y0,
        "selection": selection,
        "window_start_s": float(t[0]),
        "window_end_s": float(t[-1]),
        "switch_time_s": t_switch,
        "H_extrapolation": f"degree-{degree} polynomial fit to the near-blade points (points {skip_mm:.3g} mm or more from the blade, window <= {window_used:.3g} mm or 50% of the dune), evaluated at x = 0",
    }
    if np.isfinite(t_settled):
        attrs["shape_settled_s"] = t_settled
    for key in ("mass_g", "r0_mm", "omega_rad_s", "delta_mm", "rig_sha256", "rig_file", "fps"):
        if key in ps.attrs:
            attrs[key] = ps.attrs[key]
    attrs["H_mean_mm"] = float(np.mean(H))
    sys_h = None if ps.h_std_sys is None else ps.h_std_sys[idx]
    # the moved profiles' depths taken as H was (the rig's skip and window)
    unc = master_uncertainty(ps.x, ps.h[idx], H, s_grid, h_std_sys=sys_h, window_mm=window_used, degree=degree, skip_mm=skip_mm)
    mean_std_stat, mean_std_sys = unc.pop("mean_std_stat"), unc.pop("mean_std_sys")
    attrs.update(unc)
    attrs["uncertainty"] = (f"NAME_std_stat: bootstrap over the {len(H)} profiles ({BOOTSTRAP} resamples, seed 0), its standard deviation "
                            f"times {bootstrap_std_factor(len(H)):.4g} (sqrt(n/(n-1)) t_0.975,n-1 / 1.96: +-1.96 NAME_std is the 95 % interval); NAME_std_sys: "
                            "every profile moved by its h_std_sys at once (the calibration's error, correlated between frames)")
    fr = np.full(len(H), np.nan)
    omega = _omega(ps.attrs)
    if omega is not None:
        b = float(layer_mm if layer_mm is not None else ps.attrs.get("layer_mm", PAPER_LAYER_MM))
        fr = froude_number(ps.y[idx], H, omega, layer_mm=b)
        attrs["froude"] = float(np.nanmean(fr))
        attrs["froude_layer_mm"] = b
    return MasterCurve(s=s_grid, mean=mean, std=std, count=cnt, H=H, time=t, y=ps.y[idx], froude=fr, attrs=attrs, scaled=hs[:, keep],
                       mean_std_stat=mean_std_stat, mean_std_sys=mean_std_sys if sys_h is not None else None)
