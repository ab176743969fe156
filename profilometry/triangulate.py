"""From line pixels to heights on a uniform x grid.

- :func:`line_axis` and :func:`search_band`: from the rig (camera, sheet) and
  an expected range of heights, where the line can appear in the image, and
  whether to search per column (the line runs across the image) or per row.
- :func:`line_pixels` and :func:`pixels_to_sheet`: per-column sub-pixel
  positions to (u, v), undistorted rays intersected with the sheet
  (:func:`~profilometry.geometry.pixels_to_world_on_plane`).
- :func:`shifted_sheet` and :func:`sheet_y_at_origin`: a traverse moves the
  sheet along world y; the frame's y is where the sheet meets z = 0 at x = 0.
- :func:`smooth_resample`: speckle reduction along the line and resampling
  onto the x grid in one step, by an edge-preserving robust local linear
  regression (below).

Speckle smoothing
-----------------
Laser speckle on grains moves the apparent centre of the line by a large
fraction of a pixel, independently every few pixels along it.  At every grid
point ``x_g`` straight lines are fitted by least squares to the points in
three windows of length ``window_mm``: centred on ``x_g``, ending at ``x_g``
and starting at ``x_g``.  The estimate comes from the centred window, except
where its residual mean square (averaged over a quarter window) exceeds
``kink_factor`` = 2 times its median along the profile: there the window with
the smallest residual mean square is used, a one-sided one only if it fits
better by the factor ``side_penalty`` = 3.  (Choosing by residuals everywhere
would let their noise pick the noisier one-sided windows in smooth parts.)  Near a kink (the dune's toe
on the layer, the corner at the blade) or a steep front the centred window
straddles the kink and fits badly, while the window on the kink's side does
not, so kinks stay sharp instead of being rounded off over the window, as a
plain running mean or a LOWESS would.  Outliers (a speckle spike, a stray
peak) are removed first by a running median and MAD test.  The driver's
default window is 10 mm (``profilometry.extract.DEFAULT_SMOOTH_MM``: about 15
image columns at 0.67 mm/px, i.e. some five independent speckle grains, which
halves the speckle error; the curvature bias of a straight-line fit over
10 mm on a dune of H = 60 mm and length 100 mm is below 0.05 mm), settable
with ``--smooth-mm``; 0 turns smoothing off (plain linear interpolation).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import median_filter, uniform_filter1d

from .geometry import Camera, Plane, pixels_to_world_on_plane, project_points

__all__ = ["SearchBand", "line_axis", "search_band", "line_pixels", "pixels_to_sheet", "shifted_sheet",
           "sheet_y_at_origin", "smooth_resample"]


@dataclass(frozen=True)
class SearchBand:
    """Where the line can appear.

    Attributes
    ----------
    axis : int
        0: one search per image column (along v); 1: one search per image row (along u).
    lo, hi : ndarray of int, shape (n,)
        Inclusive band limits along the search axis for each column (axis 0) or
        row (axis 1); ``hi < lo`` where the band misses that column/row.
    start, stop : int
        The band's bounding range along the search axis (the region to process).
    """

    axis: int
    lo: np.ndarray
    hi: np.ndarray
    start: int
    stop: int

    @property
    def covered(self) -> np.ndarray:
        """Columns (or rows) that the band crosses."""
        return self.hi >= self.lo

    def fraction(self, image_size) -> float:
        """Fraction of the image's pixels inside the processed region."""
        W, H = image_size
        n = H if self.axis == 0 else W
        return (self.stop - self.start) / n


def shifted_sheet(sheet: Plane, y_offset: float) -> Plane:
    """The sheet translated by ``y_offset`` mm along world y (a traverse)."""
    return Plane(sheet.normal, sheet.d + sheet.normal[1] * float(y_offset))


def sheet_y_at_origin(sheet: Plane) -> float:
    """World y (mm) where the sheet meets z = 0 at x = 0."""
    return float(sheet.d / sheet.normal[1])


def _sheet_points(sheet: Plane, x, z):
    n = sheet.normal
    x, z = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(z, dtype=np.float64))
    y = (sheet.d - n[0] * x - n[2] * z) / n[1]
    return np.column_stack([x.ravel(), y.ravel(), z.ravel()])


def line_axis(camera: Camera, sheet: Plane, x_range=(0.0, 300.0)) -> int:
    """0 if the layer line (z = 0 on the sheet) runs more along u than v in the image, else 1."""
    uv = project_points(camera, _sheet_points(sheet, np.linspace(x_range[0], x_range[1], 50), 0.0))
    uv = uv[np.isfinite(uv).all(axis=1)]
    if len(uv) < 2:
        raise ValueError("sheet: the line z = 0 over x_range is not in front of the camera")
    d = np.abs(uv[-1] - uv[0])
    return 0 if d[0] >= d[1] else 1


def search_band(camera: Camera, sheet: Plane, *, x_range=(0.0, 300.0), z_range=(-5.0, 150.0), margin_px: int = 8,
                axis: int | None = None, samples: int = 400) -> SearchBand:
    """Image region where the sheet can show a surface with heights in ``z_range`` over ``x_range``.

    The quadrilateral ``x in x_range, z in z_range`` on the sheet is projected
    (its edges sampled densely, so distortion bends them correctly), filled,
    and dilated by ``margin_px``.

    Parameters
    ----------
    camera : Camera
    sheet : Plane
    x_range, z_range : (float, float)
        World mm.
    margin_px : int
        Extra pixels on every side (stripe half width, calibration error).
    axis : int, optional
        Force the search axis (default: :func:`line_axis`).

    Returns
    -------
    SearchBand
    """
    W, H = camera.image_size
    if axis is None:
        axis = line_axis(camera, sheet, x_range)
    xa, xb = float(x_range[0]), float(x_range[1])
    za, zb = float(z_range[0]), float(z_range[1])
    t = np.linspace(0.0, 1.0, samples)
    edges = np.concatenate([
        _sheet_points(sheet, xa + t * (xb - xa), za),
        _sheet_points(sheet, xb, za + t * (zb - za)),
        _sheet_points(sheet, xb - t * (xb - xa), zb),
        _sheet_points(sheet, xa, zb - t * (zb - za)),
    ])
    uv = project_points(camera, edges)
    uv = uv[np.isfinite(uv).all(axis=1)]
    mask = np.zeros((H, W), np.uint8)
    if len(uv) >= 3:
        # clip far-away points so that cv2's fixed-point arithmetic stays valid
        uv = np.clip(uv, -4 * max(W, H), 5 * max(W, H))
        cv2.fillPoly(mask, [np.rint(uv * 16).astype(np.int32).reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=4)
    if margin_px > 0:
        mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_RECT, (2 * margin_px + 1, 2 * margin_px + 1)))
    m = mask.astype(bool)
    if axis == 1:
        m = m.T
    n_search, n_other = m.shape
    any_ = m.any(axis=0)
    lo = np.where(any_, np.argmax(m, axis=0), 0)
    hi = np.where(any_, n_search - 1 - np.argmax(m[::-1], axis=0), -1)
    if any_.any():
        start, stop = int(lo[any_].min()), int(hi[any_].max()) + 1
    else:
        start, stop = 0, 0
    return SearchBand(int(axis), lo.astype(np.int64), hi.astype(np.int64), start, stop)


def line_pixels(pos: np.ndarray, axis: int) -> np.ndarray:
    """Per-column (axis 0) or per-row (axis 1) positions (n,) to pixel coordinates (n, 2) ``(u, v)``."""
    pos = np.asarray(pos, dtype=np.float64)
    k = np.arange(len(pos), dtype=np.float64)
    return np.column_stack([k, pos]) if axis == 0 else np.column_stack([pos, k])


def pixels_to_sheet(camera: Camera, uv: np.ndarray, sheet: Plane) -> np.ndarray:
    """World points (n, 3) in mm of line pixels (n, 2) on the sheet; NaN rows stay NaN."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    out = np.full((len(uv), 3), np.nan)
    ok = np.isfinite(uv).all(axis=1)
    if ok.any():
        out[ok] = pixels_to_world_on_plane(camera, uv[ok], sheet)
    return out


def _window_sums(cs: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return cs[b] - cs[a]


def smooth_resample(
    x: np.ndarray,
    z: np.ndarray,
    x_grid: np.ndarray,
    *,
    window_mm: float = 10.0,
    max_gap_mm: float | None = None,
    side_penalty: float = 3.0,
    kink_factor: float = 2.0,
    outlier_mad: float = 5.0,
    outlier_floor_mm: float = 1.0,
    min_points: int = 3,
    values: np.ndarray | None = None,
    weights: np.ndarray | None = None,
    scales: int = 1,
    small_penalty: float = 2.0,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Edge-preserving robust local linear regression of scattered ``(x, z)`` onto ``x_grid``.

    Parameters
    ----------
    x, z : ndarray of shape (n,)
        Points along the line (mm); NaN entries are ignored; any order.
    x_grid : ndarray of shape (m,)
        Uniform output grid (mm).
    window_mm : float
        Length of each regression window (mm); 0 for plain linear interpolation.
    max_gap_mm : float, optional
        Grid points farther than this from every data point are NaN; default
        ``max(1.5 * grid step, 3 * median point spacing)``.
    side_penalty : float
        A one-sided window replaces the centred one only if its residual mean
        square is smaller by this factor.
    kink_factor : float
        ... and only where the centred window's residual mean square exceeds
        this factor times its median along the profile (a kink or a front).
    outlier_mad : float
        Points farther than this many robust standard deviations (MAD) from
        the running median, and farther than ``outlier_floor_mm``, are
        dropped first; 0 disables.
    outlier_floor_mm : float
        Smallest deviation (mm) that counts as an outlier (speckle errors are
        correlated along the line, which makes the MAD of a running median small).
    min_points : int
        Fewest points for a window's fit.
    values : ndarray of shape (n,), optional
        A second quantity (e.g. amplitude) linearly interpolated onto the grid.
    scales : int
        2 adds windows of half the length as candidates (penalised by
        ``small_penalty``); 1 (default) uses the three windows only.
    small_penalty : float
        Penalty factor on the residual mean square of the half-length windows.
    weights : ndarray of shape (n,), optional
        Weights of the points in the fits (e.g. the stripe's amplitude: a
        bright column's centre is less disturbed by speckle and noise).

    Returns
    -------
    z_grid : ndarray of shape (m,)
        NaN where there is no data.
    values_grid : ndarray of shape (m,) or None
    """
    x = np.asarray(x, dtype=np.float64).ravel()
    z = np.asarray(z, dtype=np.float64).ravel()
    xg = np.asarray(x_grid, dtype=np.float64).ravel()
    ok = np.isfinite(x) & np.isfinite(z)
    v = None if values is None else np.asarray(values, dtype=np.float64).ravel()
    if v is not None:
        ok &= np.isfinite(v)
    wt = None if weights is None else np.asarray(weights, dtype=np.float64).ravel()
    if wt is not None:
        ok &= np.isfinite(wt) & (wt > 0)
        wt = wt[ok]
    x, z = x[ok], z[ok]
    v = None if v is None else v[ok]
    m = len(xg)
    if len(x) < 2:
        return np.full(m, np.nan), (None if v is None else np.full(m, np.nan))
    order = np.argsort(x, kind="stable")
    x, z = x[order], z[order]
    v = None if v is None else v[order]
    wt = np.ones_like(x) if wt is None else wt[order]
    spacing = float(np.median(np.diff(x))) if len(x) > 1 else 1.0
    step = float(np.median(np.diff(xg))) if m > 1 else 1.0
    gap = max_gap_mm if max_gap_mm is not None else max(1.5 * step, 3.0 * spacing)
    if outlier_mad > 0 and len(x) >= 7:
        k = int(max(5, 2 * (round(max(window_mm, 3 * spacing) / max(spacing, 1e-9)) // 2) + 1))
        med = median_filter(z, size=k, mode="nearest")
        r = z - med
        mad = 1.4826 * np.median(np.abs(r))
        keep = np.abs(r) <= max(outlier_mad * mad, outlier_floor_mm)
        x, z, wt = x[keep], z[keep], wt[keep]
        v = None if v is None else v[keep]
    # NaN where no data is near
    j = np.clip(np.searchsorted(x, xg), 1, len(x) - 1)
    near = np.minimum(np.abs(xg - x[j - 1]), np.abs(x[j] - xg))
    inside = (xg >= x[0] - gap / 2) & (xg <= x[-1] + gap / 2)
    # a grid point inside a hole in the data: farther than gap/2 from both neighbours
    hole = (x[j] - x[j - 1] > gap) & (near > gap / 2)
    valid = inside & ~hole & (near <= gap)
    vg = None
    if v is not None:
        vg = np.where(valid, np.interp(xg, x, v), np.nan)
    if window_mm <= 0:
        zg = np.interp(xg, x, z)
        return np.where(valid, zg, np.nan), vg
    # cumulative sums, x centred on the data's mean for conditioning
    x_ref = float(x.mean())
    xc = x - x_ref
    wt = wt / np.mean(wt)
    cs = [np.concatenate([[0.0], np.cumsum(a)]) for a in (np.ones_like(xc), wt, wt * xc, wt * xc * xc, wt * z, wt * xc * z, wt * z * z)]
    g = xg - x_ref
    w = float(window_mm)
    candidates = [(-w / 2, w / 2, 1.0), (-w, 0.0, side_penalty), (0.0, w, side_penalty)]
    if scales > 1:
        q = w / 2
        candidates += [(-q / 2, q / 2, small_penalty), (-q, 0.0, small_penalty * side_penalty), (0.0, q, small_penalty * side_penalty)]
    ests, rmss = [], []
    for a_off, b_off, pen in candidates:
        a = np.searchsorted(x, xg + a_off, side="left")
        b = np.searchsorted(x, xg + b_off, side="right")
        n, sw, sx, sxx, sz, sxz, szz = (_window_sums(c, a, b) for c in cs)
        with np.errstate(invalid="ignore", divide="ignore"):
            mx = sx / sw
            mz = sz / sw
            vxx = sxx - sw * mx * mx
            cxz = sxz - sw * mx * mz
            vzz = szz - sw * mz * mz
            slope = np.where(vxx > 1e-12, cxz / vxx, 0.0)
            est = mz + slope * (g - mx)
            rss = np.maximum(vzz - slope * cxz, 0.0)
            rms = rss / sw * n / np.maximum(n - 2, 1) * pen
        good = (n >= min_points) & (vxx > 1e-12) & np.isfinite(est)
        ests.append(np.where(good, est, np.nan))
        rmss.append(np.where(good, rms, np.inf))
    E = np.array(ests)
    R = np.array(rmss)
    # the centred window unless it fits clearly worse than is usual along this profile (a kink, a front):
    # choosing by residuals everywhere would let their noise pick one-sided windows, which are noisier
    rc = R[0]
    finite = np.isfinite(rc)
    level = float(np.median(rc[finite])) if finite.any() else np.inf
    # the centred residual, averaged over a quarter window: a kink raises it over a whole window, noise does not
    span = max(int(round(w / 4 / max(step, 1e-9))), 1)
    rc_s = uniform_filter1d(np.where(finite, rc, level), span, mode="nearest") if span > 1 else rc
    k = np.argmin(R, axis=0)
    best_z = E[k, np.arange(m)]
    centred = finite & (rc_s <= kink_factor * level)
    best_z = np.where(centred, E[0], best_z)
    # too few points for a fit (sparse data): interpolate
    fill = valid & ~np.isfinite(best_z)
    if fill.any():
        best_z[fill] = np.interp(xg[fill], x, z)
    return np.where(valid, best_z, np.nan), vg
