"""From line pixels to heights on a uniform x grid.

- :func:`line_axis` and :func:`search_band`: from the rig (camera, sheet) and
  an expected range of heights, where the line can appear in the image, and
  whether to search per column (the line runs across the image) or per row.
- :func:`line_pixels` and :func:`pixels_to_sheet`: per-column sub-pixel
  positions to (u, v), undistorted rays intersected with the sheet
  (:func:`~profilometry.core.geometry.pixels_to_world_on_plane`).
- :func:`shifted_sheet` and :func:`sheet_y_at_origin`: a traverse moves the
  sheet along world y; the frame's y is where the sheet meets z = 0 at x = 0.
- :func:`smooth_resample`: speckle reduction along the line and resampling
  onto the x grid in one step, by an edge-preserving robust local polynomial
  regression (below).

Speckle smoothing
-----------------
Laser speckle and the grains' albedo move the apparent centre of the line by
a large fraction of a pixel (0.33 mm rms per image column in the benchmark
scene, correlated over about four columns), so heights are smoothed along the
line, without rounding off kinks (the dune's toe on the layer, the corner at
the blade) or fronts.  Two smoothers, by ``degree``:

``degree=2`` (the driver's default, ``window_mm`` = 32 mm,
``profilometry.extract.extractor.DEFAULT_SMOOTH_MM``): a least-squares parabola over the
centred window at every grid point.  A symmetric window's parabola is
unbiased for quadratic and cubic profiles, so the curved front near the toe
is not rounded off (a straight line over a window ``w`` is off by about
``curvature * w**2 / 24``: 0.25 mm over 14 mm at the benchmark's toe); its
variance is 9/4 of a straight line's over the same window, which is why the
window is long.  Kinks are found as the points where two straight lines
meeting there (over half windows on either side) fit better than one parabola
across, by more than ``kink_ratio`` = 32 times the median of that gain along
the profile (the median scales like the noise, whatever its correlation; a
smooth curve, however curved, is fitted better by the parabola), placed where
the two lines fit best; the windows near a kink are cut there and extended on
the other side, and within a quarter window of it a straight line over the
kink's side is used.

``degree=1`` (the earlier default, 10 mm): at every grid point straight lines
are fitted to the points in three windows of length ``window_mm``: centred on
``x_g``, ending at ``x_g`` and starting at ``x_g``.  The estimate comes from
the centred window, except where its residual mean square (averaged over a
quarter window) exceeds ``kink_factor`` = 2 times its median along the
profile: there the window with the smallest residual mean square is used, a
one-sided one only if it fits better by the factor ``side_penalty`` = 3.

In both, no window reaches across a hole in the points wider than the gap
(``max_gap_mm``; a dropout, a shadow): each run of points is smoothed on its
own, with one-sided windows at its ends, and the grid points in a hole stay
NaN beyond half a point spacing from its edges (the line's outer ends, half
the gap).  Outliers (a speckle spike, a stray peak) are removed first by a
running median (over at most 10 mm) and MAD test, and all window sums come
from cumulative sums of moments, so a profile costs about a millisecond.
Measured on the benchmark scene (``benchmarks/extract.py``, 8 frames, height
RMS error over the visible line): no smoothing 0.30 mm; straight lines over
10 mm 0.151 mm, over 14 mm 0.145 mm (the toe 0.27 mm); parabolas over 32 mm
0.126 mm (the toe 0.16 mm).  On a sharp kink with independent noise of
0.3 mm (tests), parabolas over 32 mm give 0.070 mm rms against 0.093 mm for
lines over 10 mm, with a bias at the kink of 0.1 to 0.2 mm for both.
``--smooth-mm 0`` turns smoothing off (plain linear interpolation).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from profilometry.core.errors import ParameterError
from profilometry.core.geometry import Camera, Plane, pixels_to_normalized, pixels_to_world_on_plane, project_points
from profilometry.extract._filters import running_max, running_mean, running_median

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
        raise ParameterError("sheet", "the line z = 0 over x_range is not in front of the camera")
    d = np.abs(uv[-1] - uv[0])
    return 0 if d[0] >= d[1] else 1


#: Pixel step of the grid of camera rays :func:`search_band` casts onto the sheet (the band is dilated by as much).
BAND_RAY_STEP_PX = 4


@functools.lru_cache(maxsize=4)
def _ray_grid(K_bytes: bytes, d_bytes: bytes, w: int, h: int, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel columns (nx,), rows (ny,) and their undistorted normalized coordinates (ny, nx, 2) every ``step`` px."""
    K = np.frombuffer(K_bytes, dtype=np.float64).reshape(3, 3)
    dist = np.frombuffer(d_bytes, dtype=np.float64)
    cam = Camera(K, dist, np.zeros(3), np.zeros(3), (w, h))
    us = np.unique(np.r_[np.arange(0, w, step), w - 1]).astype(np.float64)
    vs = np.unique(np.r_[np.arange(0, h, step), h - 1]).astype(np.float64)
    uu, vv = np.meshgrid(us, vs)
    xy = pixels_to_normalized(cam, np.column_stack([uu.ravel(), vv.ravel()])).reshape(len(vs), len(us), 2)
    for a in (us, vs, xy):
        a.setflags(write=False)
    return us, vs, xy


def search_band(camera: Camera, sheet: Plane, *, x_range=(0.0, 300.0), z_range=(-5.0, 150.0), margin_px: int = 8,
                axis: int | None = None, samples: int = 400) -> SearchBand:
    """Image region where the sheet can show a surface with heights in ``z_range`` over ``x_range``.

    Camera rays through a grid of pixels (every :data:`BAND_RAY_STEP_PX`,
    the image's last row and column included) are intersected with the
    sheet; the band is where a ray meets it in front of the camera with
    ``x`` in ``x_range`` and ``z`` in ``z_range``, dilated by ``margin_px``
    plus the grid step.  Going from the pixels to the sheet (rather than
    projecting the sheet's quadrilateral) keeps the band right however wide
    ``z_range`` is: parts of the sheet behind the camera, or beyond the
    field where the lens model folds back, are never in it.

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
    samples : int
        Unused (kept for callers of the earlier outline-projecting band).

    Returns
    -------
    SearchBand

    Raises
    ------
    ParameterError
        Naming ``z_range`` when no pixel sees that part of the sheet.
    """
    W, H = camera.image_size
    if axis is None:
        axis = line_axis(camera, sheet, x_range)
    xa, xb = sorted((float(x_range[0]), float(x_range[1])))
    za, zb = sorted((float(z_range[0]), float(z_range[1])))
    step = BAND_RAY_STEP_PX
    us, vs, xy = _ray_grid(np.ascontiguousarray(camera.camera_matrix, dtype=np.float64).tobytes(),
                           np.ascontiguousarray(camera.dist_coeffs, dtype=np.float64).ravel().tobytes(), int(W), int(H), step)
    d = np.concatenate([xy, np.ones(xy.shape[:2] + (1,))], axis=2) @ camera.R  # world directions (ny, nx, 3)
    c = camera.centre
    n = sheet.normal
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (sheet.d - float(n @ c)) / (d @ n)
        X = c + t[..., None] * d
    hit = np.isfinite(t) & (t > 0) & (X[..., 0] >= xa) & (X[..., 0] <= xb) & (X[..., 2] >= za) & (X[..., 2] <= zb)
    if not hit.any():
        raise ParameterError("z_range", f"no pixel sees the sheet in front of the camera at heights {za:g} to {zb:g} mm over x {xa:g} to "
                                        f"{xb:g} mm; give the heights the surface can have (default -5,150)")
    mask = np.zeros((H, W), np.uint8)
    iv, iu = np.nonzero(hit)
    mask[vs[iv].astype(np.int64), us[iu].astype(np.int64)] = 1
    r = int(margin_px) + step
    mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_RECT, (2 * r + 1, 2 * r + 1)))
    m = mask.astype(bool)
    if axis == 1:
        m = m.T
    n_search, n_other = m.shape
    any_ = m.any(axis=0)
    lo = np.where(any_, np.argmax(m, axis=0), 0)
    hi = np.where(any_, n_search - 1 - np.argmax(m[::-1], axis=0), -1)
    start, stop = int(lo[any_].min()), int(hi[any_].max()) + 1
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


_BINOM = np.array([[1, 0, 0, 0, 0], [1, 1, 0, 0, 0], [1, 2, 1, 0, 0], [1, 3, 3, 1, 0], [1, 4, 6, 4, 1]], dtype=np.float64)
#: the power of the shift in _BINOM's term (k, j): k - j (0 where the term is 0)
_SHIFT = np.clip(np.arange(5)[:, None] - np.arange(5)[None, :], 0, None)


def _moment_sums(x, z, wt, degree, scale):
    """Cumulative sums (with a leading 0) of the moments used by :func:`_local_fits` (x centred; z centred).

    Returns ``(CX, CZ, CZZ)``: sums of ``w x^k`` (k < 2 degree + 1), of
    ``w z x^k`` (k <= degree) and of ``w z^2``, of shapes (2 degree + 1, n + 1),
    (degree + 1, n + 1) and (n + 1,).
    """
    xs = x / scale
    p = degree + 1
    pw = xs[None, :] ** np.arange(2 * p - 1)[:, None] * wt[None, :]
    zero = np.zeros((2 * p - 1, 1))
    CX = np.concatenate([zero, np.cumsum(pw, axis=1)], axis=1)
    CZ = np.concatenate([zero[:p], np.cumsum(pw[:p] * z[None, :], axis=1)], axis=1)
    CZZ = np.concatenate([[0.0], np.cumsum(wt * z * z)])
    return CX, CZ, CZZ


@dataclass(frozen=True)
class _Runs:
    """The runs of points between holes, smoothed each on its own but all in the same array operations.

    The points are sorted along x, so a run is a block ``[start, stop)`` of them; every grid point smoothed belongs to
    one run, and a window's points are those of its run only (the searches are clipped to the block).  Abscissae are
    centred on their run's mean (the moment sums' conditioning, as for a run alone).
    """

    x: np.ndarray  # (n,) sorted abscissae of the points, mm
    xc: np.ndarray  # (n,) the same, centred on their run's mean
    xg: np.ndarray  # (m,) the grid points smoothed, mm
    g: np.ndarray  # (m,) the same, centred on their run's mean
    start: np.ndarray  # (m,) first point of the grid point's run
    stop: np.ndarray  # (m,) one past its last point
    gid: np.ndarray  # (m,) rank of the grid point's run among those smoothed (non-decreasing)
    k: int  # runs smoothed

    def take(self, sel: np.ndarray) -> _Runs:
        """The same runs with only the grid points ``sel``."""
        return _Runs(self.x, self.xc, self.xg[sel], self.g[sel], self.start[sel], self.stop[sel], self.gid[sel], self.k)


def _group_median(values: np.ndarray, gid: np.ndarray, k: int, use: np.ndarray) -> np.ndarray:
    """Median (k,) of ``values[use]`` per group ``gid`` (0..k-1; NaN for an empty group), as :func:`numpy.median`."""
    v, gr = values[use], gid[use]
    out = np.full(k, np.nan)
    if not len(v):
        return out
    o = np.lexsort((v, gr))
    v, gr = v[o], gr[o]
    count = np.bincount(gr, minlength=k)
    first = np.concatenate([[0], np.cumsum(count)[:-1]])
    has = count > 0
    lo = first[has] + (count[has] - 1) // 2
    hi = first[has] + count[has] // 2
    out[has] = 0.5 * (v[lo] + v[hi])
    return out


def _filter_runs(values: np.ndarray, gid: np.ndarray, size: int, fn) -> np.ndarray:
    """A 1-D filter ``fn(array, size)`` of ``mode="nearest"`` applied to each group's block of ``values`` on its own:
    the blocks are laid out with ``size`` copies of their end values between them."""
    if not len(values) or gid[0] == gid[-1]:
        return fn(values, size)
    ends = np.flatnonzero(np.diff(gid)) + 1  # where each block after the first begins
    shift = np.zeros(len(values), dtype=np.int64)
    shift[ends] = 2 * size
    pos = np.arange(len(values)) + np.cumsum(shift)
    laid = np.empty(len(values) + 2 * size * len(ends))
    laid[pos] = values
    pad = np.arange(2 * size)
    laid[(pos[ends] - 2 * size)[:, None] + pad] = np.where(pad < size, values[ends - 1][:, None], values[ends][:, None])
    return fn(laid, size)[pos]


def _local_fits(runs: _Runs, sums, lo, hi, degree, scale, return_rss=False):
    """Least-squares polynomial of ``degree`` (1 or 2) over the points of its run in ``[xg + lo, xg + hi]``, per grid point.

    Window sums come from cumulative sums of the moments of the (centred and
    scaled) abscissa (:func:`_moment_sums`); they are shifted to each grid
    point with the binomial theorem and the small normal equations are
    solved in closed form, so that a whole profile costs a few array
    operations.  ``lo``, ``hi`` broadcast against the grid points (m,).

    Returns ``est`` (value at ``xg``), ``rms`` (residual mean square per degree
    of freedom) and ``n`` (points in the window), each of shape (m,).
    """
    CX, CZ, CZZ = sums
    p = degree + 1
    CX, CZ = CX[:2 * p - 1], CZ[:p]
    a = np.clip(np.searchsorted(runs.x, runs.xg + lo, side="left"), runs.start, runs.stop)
    b = np.clip(np.searchsorted(runs.x, runs.xg + hi, side="right"), runs.start, runs.stop)
    n = (b - a).astype(np.float64)
    Sx = CX[:, b] - CX[:, a]
    Sz = CZ[:, b] - CZ[:, a]
    Szz = CZZ[b] - CZZ[a]
    # moments about the grid point: sum w (xs - g)^k = sum_j C(k, j) (-g)^(k - j) sum w xs^j
    K = 2 * p - 1
    G = (-runs.g / scale)[None, :] ** np.arange(K)[:, None]
    T = _BINOM[:K, :K, None] * G[_SHIFT[:K, :K]]  # (k, j, m): C(k, j) (-g)^(k - j), 0 for j > k
    m = np.einsum("kjm,j...m->k...m", T, Sx)
    r = np.einsum("kjm,j...m->k...m", T[:p, :p], Sz)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        if degree == 1:
            det = m[0] * m[2] - m[1] * m[1]
            scale_det = m[0] * m[2]
            c0 = (m[2] * r[0] - m[1] * r[1]) / det
            c1 = (m[0] * r[1] - m[1] * r[0]) / det
            fit = c0 * r[0] + c1 * r[1]
        else:
            A, B, C, D, E = m
            k00, k01, k02 = C * E - D * D, C * D - B * E, B * D - C * C
            k11, k12, k22 = A * E - C * C, B * C - A * D, A * C - B * B
            det = A * k00 + B * k01 + C * k02
            scale_det = A * C * E
            c0 = (k00 * r[0] + k01 * r[1] + k02 * r[2]) / det
            c1 = (k01 * r[0] + k11 * r[1] + k12 * r[2]) / det
            c2 = (k02 * r[0] + k12 * r[1] + k22 * r[2]) / det
            fit = c0 * r[0] + c1 * r[1] + c2 * r[2]
        # well-posed: det / prod(diagonal) is 1 for orthogonal moments and 0 for points all at one x
        good = (n >= p + 1) & (m[0] > 0) & (det > 1e-9 * np.abs(scale_det)) & np.isfinite(c0)
        rss = np.maximum(Szz - fit, 0.0)
        rms = rss / m[0] * n / np.maximum(n - p, 1)
    if return_rss:
        return np.where(good, c0, np.nan), np.where(good, rms, np.inf), n, np.where(good, rss, np.nan)
    return np.where(good, c0, np.nan), np.where(good, rms, np.inf), n


def _edge_preserving(runs: _Runs, z, wt, w, *, step, side_penalty, kink_factor, min_points, scales, small_penalty):
    """Straight-line fits over a centred and two one-sided windows of length ``w``; see :func:`smooth_resample`.

    Returns the estimate on the grid points of ``runs`` (NaN where no window fits) and
    where the centred window was kept (False: a kink or front was detected).
    """
    m = len(runs.g)
    scale = max(w / 2, 1e-6)
    candidates = [(-w / 2, w / 2, 1.0), (-w, 0.0, side_penalty), (0.0, w, side_penalty)]
    if scales > 1:
        q = w / 2
        candidates += [(-q / 2, q / 2, small_penalty), (-q, 0.0, small_penalty * side_penalty), (0.0, q, small_penalty * side_penalty)]
    sums = _moment_sums(runs.xc, z, wt, 1, scale)
    lo = np.array([[c[0]] for c in candidates])
    hi = np.array([[c[1]] for c in candidates])
    pen = np.array([[c[2]] for c in candidates])
    E, R, n = _local_fits(runs, sums, lo, hi, 1, scale)  # every candidate window in one call: (candidates, m)
    good = (n >= max(min_points, 3)) & np.isfinite(E)
    E = np.where(good, E, np.nan)
    R = np.where(good, R * pen, np.inf)
    # the centred window unless it fits clearly worse than is usual along this run (a kink, a front):
    # choosing by residuals everywhere would let their noise pick one-sided windows, which are noisier
    rc = R[0]
    finite = np.isfinite(rc)
    level = _group_median(rc, runs.gid, runs.k, finite)
    level = np.where(np.isfinite(level), level, np.inf)[runs.gid]  # (a run without a fit: inf, as np.median of none)
    # the centred residual, averaged over a quarter window: a kink raises it over a whole window, noise does not
    span = max(int(round(w / 4 / max(step, 1e-9))), 1)
    # (a run with no finite residual keeps none of it: 0 stands in, its points are not centred whatever it gives)
    filler = np.where(np.isfinite(level), level, 0.0)
    rc_s = _filter_runs(np.where(finite, rc, filler), runs.gid, span, running_mean) \
        if span > 1 else rc
    k = np.argmin(R, axis=0)
    best_z = E[k, np.arange(m)]
    centred = finite & (rc_s <= kink_factor * level)
    return np.where(centred, E[0], best_z), centred | ~finite


def _parabolas_with_kinks(runs: _Runs, z, wt, w, *, step, kink_ratio, min_points):
    """Centred local parabolas over ``w``, with windows cut at kinks; see :func:`smooth_resample`."""
    scale = max(w / 2, 1e-6)
    s2 = _moment_sums(runs.xc, z, wt, 2, scale)
    s1 = (s2[0][:3], s2[1][:2], s2[2])  # the straight lines' sums are among the parabolas'
    quad, _, n, rss_q = _local_fits(runs, s2, -w / 2, w / 2, 2, scale, return_rss=True)
    # the straight lines over the half windows on either side, in one call
    _, _, nlr, rss_lr = _local_fits(runs, s1, np.array([[-w / 2], [0.0]]), np.array([[0.0], [w / 2]]), 1, scale, return_rss=True)
    nl, nr = nlr
    rss_l, rss_r = rss_lr
    # kink score: how much better two straight lines meeting at g fit than one parabola across g.  A smooth
    # curve (even a strongly curved front) is fitted better by the parabola; a kink by the two lines.  It is
    # compared with its median along the run, which scales like the noise whatever its correlation.
    gain = rss_q - rss_l - rss_r
    ok = np.isfinite(gain) & (nl >= 4) & (nr >= 4)
    g = runs.xg
    best = np.where(n >= max(min_points, 4), quad, np.nan)
    tested = (np.bincount(runs.gid[ok], minlength=runs.k) >= 5)[runs.gid]  # runs with enough points to tell
    if not (ok & tested).any():
        return best
    # (floor: a noise-free profile's gains are rounding errors, (1e-5 mm)^2 per point)
    level = np.maximum(_group_median(np.abs(gain), runs.gid, runs.k, ok), 1e-10 * _group_median(n, runs.gid, runs.k, ok))[runs.gid]
    score = np.where(ok, gain, -np.inf)
    half = max(int(round(w / 4 / max(step, 1e-9))), 1)
    peak_level = _filter_runs(score, runs.gid, 2 * half + 1, running_max)
    peak = np.flatnonzero(ok & tested & (score >= peak_level) & (score > kink_ratio * level))
    if not len(peak):
        return best
    # the kink itself: where the two lines fit best, near the peak of the gain (within the peak's run)
    two = np.where(ok, rss_l + rss_r, np.inf)
    first = np.searchsorted(runs.gid, runs.gid[peak], side="left")
    last = np.searchsorted(runs.gid, runs.gid[peak], side="right") - 1
    near = peak[:, None] + np.arange(-half, half + 1)[None, :]
    inside = (near >= np.maximum(peak - half, first)[:, None]) & (near <= last[:, None])
    at = near[np.arange(len(peak)), np.argmin(np.where(inside, two[np.clip(near, 0, len(two) - 1)], np.inf), axis=1)]
    kinks, where_ = np.unique(g[at], return_index=True)
    kink_run = runs.gid[at][where_]
    # windows of length w that do not cross a kink of their run: cut at the kink, extended on the other side
    ib = np.searchsorted(kinks, g)
    before = np.clip(ib - 1, 0, len(kinks) - 1)
    after = np.clip(ib, 0, len(kinks) - 1)
    lo_b = np.where((ib > 0) & (kink_run[before] == runs.gid), kinks[before], -np.inf)
    hi_b = np.where((ib < len(kinks)) & (kink_run[after] == runs.gid), kinks[after], np.inf)
    cut = np.flatnonzero((np.maximum(g - w / 2, lo_b) > g - w / 2) | (np.minimum(g + w / 2, hi_b) < g + w / 2))
    if not len(cut):
        return best
    sub = runs.take(cut)
    g, lo_b, hi_b = g[cut], lo_b[cut], hi_b[cut]
    lo = np.maximum(g - w / 2, lo_b)
    hi = np.minimum(g + w / 2, hi_b)
    hi2 = np.minimum(np.where(lo > g - w / 2, lo + w, hi), hi_b)
    lo2 = np.maximum(np.where(hi < g + w / 2, hi - w, lo), lo_b)
    # near the kink the cut window's far end is w away: a parabola extrapolated to its end is noisy,
    # so within w/4 of a kink a straight line over the cut window's nearer half is used
    est_q, _, nq = _local_fits(sub, s2, lo2 - g, hi2 - g, 2, scale)
    d = np.minimum(g - lo_b, hi_b - g)
    lo3 = np.where(g - lo_b < hi_b - g, lo_b, np.maximum(hi_b - w / 2, lo_b))
    hi3 = np.where(g - lo_b < hi_b - g, np.minimum(lo_b + w / 2, hi_b), hi_b)
    est_l, _, nl3 = _local_fits(sub, s1, lo3 - g, hi3 - g, 1, scale)
    best[cut] = np.where((d < w / 4) & (nl3 >= max(min_points, 3)) & np.isfinite(est_l), est_l,
                         np.where(nq >= max(min_points, 4), est_q, np.nan))
    return best


def _sorted_points(x, z, values, weights):
    """The finite points (and their values and positive weights, ones by default), sorted by x."""
    x = np.asarray(x, dtype=np.float64).ravel()
    z = np.asarray(z, dtype=np.float64).ravel()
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
    order = np.argsort(x, kind="stable")
    x, z = x[order], z[order]
    v = None if v is None else v[order]
    wt = np.ones_like(x) if wt is None else wt[order]
    return x, z, v, wt


def _not_outliers(z, window_mm: float, spacing: float, outlier_mad: float, outlier_floor_mm: float) -> np.ndarray:
    """Points within ``outlier_mad`` robust standard deviations (or ``outlier_floor_mm``) of the running median,
    taken over at most 10 mm (a longer one would cut across fronts)."""
    wm = min(window_mm, 10.0) if window_mm > 0 else 0.0
    k = int(max(5, 2 * (round(max(wm, 3 * spacing) / max(spacing, 1e-9)) // 2) + 1))
    r = z - running_median(z, k)
    mad = 1.4826 * np.median(np.abs(r))
    return np.abs(r) <= max(outlier_mad * mad, outlier_floor_mm)


def _near_data(x, xg, gap: float, reach: float | None = None) -> np.ndarray:
    """Grid points with data near: within ``gap`` of a point, not past the data's ends by more than ``gap / 2``,
    and not inside a hole wider than ``gap`` by more than ``reach`` (default ``gap / 2``) from the nearest point
    (a dropout is not filled)."""
    reach = gap / 2 if reach is None else min(reach, gap / 2)
    j = np.clip(np.searchsorted(x, xg), 1, len(x) - 1)
    near = np.minimum(np.abs(xg - x[j - 1]), np.abs(x[j] - xg))
    inside = (xg >= x[0] - gap / 2) & (xg <= x[-1] + gap / 2)
    # a grid point inside a hole in the data: farther than reach from both neighbours
    hole = (x[j] - x[j - 1] > gap) & (near > reach)
    return inside & ~hole & (near <= gap)


def smooth_resample(
    x: np.ndarray,
    z: np.ndarray,
    x_grid: np.ndarray,
    *,
    window_mm: float = 10.0,
    degree: int = 1,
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
    kink_ratio: float = 32.0,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Edge-preserving robust local polynomial regression of scattered ``(x, z)`` onto ``x_grid``.

    Parameters
    ----------
    x, z : ndarray of shape (n,)
        Points along the line (mm); NaN entries are ignored; any order.
    x_grid : ndarray of shape (m,)
        Uniform output grid (mm).
    window_mm : float
        Length of each regression window (mm); 0 for plain linear interpolation.
    degree : {1, 2}
        Degree of the local polynomial.  1 (straight lines) rounds a curved
        profile by about ``curvature * window_mm**2 / 24``; 2 (parabolas) is
        unbiased up to cubic terms at a window's centre, at 9/4 of the
        variance of a straight line over the same window, so it needs a
        window about 2.25 times as long for the same noise (the driver uses
        32 mm with degree 2).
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
    weights : ndarray of shape (n,), optional
        Weights of the points in the fits (e.g. inverse variances).
    scales : int
        2 adds windows of half the length as candidates (penalised by
        ``small_penalty``); 1 (default) uses the three windows only.
    small_penalty : float
        Penalty factor on the residual mean square of the half-length windows.
    kink_ratio : float
        With ``degree=2``: a kink is where two straight lines meeting there
        fit better than one parabola, by more than this factor times the
        median of that gain along the profile (see the module docstring).

    Returns
    -------
    z_grid : ndarray of shape (m,)
        NaN where there is no data.
    values_grid : ndarray of shape (m,) or None
    """
    if degree not in (1, 2):
        raise ParameterError("degree", f"must be 1 or 2, got {degree!r}")
    xg = np.asarray(x_grid, dtype=np.float64).ravel()
    m = len(xg)
    x, z, v, wt = _sorted_points(x, z, values, weights)
    if len(x) < 2:
        return np.full(m, np.nan), (None if v is None else np.full(m, np.nan))
    spacing = float(np.median(np.diff(x))) if len(x) > 1 else 1.0
    step = float(np.median(np.diff(xg))) if m > 1 else 1.0
    gap = max_gap_mm if max_gap_mm is not None else max(1.5 * step, 3.0 * spacing)
    if outlier_mad > 0 and len(x) >= 7:
        keep = _not_outliers(z, window_mm, spacing, outlier_mad, outlier_floor_mm)
        x, z, wt = x[keep], z[keep], wt[keep]
        v = None if v is None else v[keep]
    # into a hole (a dropout), a grid point is kept only within half a point spacing (or grid step) of the data
    valid = _near_data(x, xg, gap, 0.5 * max(spacing, step) + 1e-9)
    vg = None
    if v is not None:
        vg = np.where(valid, np.interp(xg, x, v), np.nan)
    if window_mm <= 0:
        zg = np.interp(xg, x, z)
        return np.where(valid, zg, np.nan), vg
    # no window reaches across a hole wider than the gap (a dropout, a shadow): each run of points between holes is
    # smoothed on its own, its ends as ends (one-sided windows), onto the grid points nearer to it than to the next run;
    # all runs in the same array operations (_Runs)
    breaks = np.flatnonzero(np.diff(x) > gap) + 1
    run_of = np.searchsorted(0.5 * (x[breaks - 1] + x[breaks]), xg) if len(breaks) else np.zeros(m, dtype=np.int64)
    bounds = np.concatenate([[0], breaks, [len(x)]])
    length = np.diff(bounds)
    of_point = np.repeat(np.arange(len(length)), length)
    # x centred on the run's mean, z on its mean (conditioning of the moment sums); weights of mean 1 per run
    x_ref = np.bincount(of_point, x) / length
    z_ref = np.bincount(of_point, z) / length
    wr = wt / (np.bincount(of_point, wt) / length)[of_point]
    on = np.flatnonzero(valid & (length[run_of] >= 2))
    best_z = np.full(m, np.nan)
    w = float(window_mm)
    if len(on):
        r = run_of[on]
        used = np.unique(r)
        runs = _Runs(x, x - x_ref[of_point], xg[on], xg[on] - x_ref[r], bounds[r], bounds[r + 1],
                     np.searchsorted(used, r), len(used))
        zc = z - z_ref[of_point]
        if degree == 1:
            est, _ = _edge_preserving(runs, zc, wr, w, step=step, side_penalty=side_penalty, kink_factor=kink_factor,
                                      min_points=min_points, scales=scales, small_penalty=small_penalty)
        else:
            est = _parabolas_with_kinks(runs, zc, wr, w, step=step, kink_ratio=kink_ratio, min_points=min_points)
        best_z[on] = est + z_ref[r]
    # too few points for a fit (sparse data): interpolate
    fill = valid & ~np.isfinite(best_z)
    if fill.any():
        best_z[fill] = np.interp(xg[fill], x, z)
    return np.where(valid, best_z, np.nan), vg
