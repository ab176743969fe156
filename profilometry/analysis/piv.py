"""Surface velocity by particle image velocimetry (the paper's outlook, figure of section 6).

Pure functions on arrays.  Input units are pixels and frames; output units
are mm and mm/s in the world frame (SPEC.md section 1).

Image side (:func:`piv_pair`), built on OpenPIV's array functions
(``openpiv.pyprocess.find_all_first_peaks``, the correlation of
``fft_correlate_images`` in place,
``openpiv.validation``, ``openpiv.filters.replace_outliers``) in plain
keyword arguments, without its settings object:

1. grey levels from the colour channel that sees least of the laser
   (:func:`grey_for_piv`), and a mask of the pixels not to correlate: the
   bright laser stripe (:func:`laser_line_mask`) and the blade with whatever
   lies behind it (:func:`blade_mask`); masked pixels are replaced by the
   local mean of the unmasked ones, and windows more than
   ``max_masked_fraction`` masked give no vector (nor are they correlated);
2. a predictor: an FFT cross-correlation pass on windows twice as large, side
   by side (or a given field, e.g. the previous pair's), then ``passes - 1``
   passes at ``window_px`` on frames deformed symmetrically by the current
   displacement field (half backwards in the first frame, half forwards in
   the second; Lanczos interpolation in the last pass), so that each
   displacement is that of the window's centre half-way in time and the
   residual that the correlation measures is sub-pixel; the peak's position
   to a fraction of a pixel by three-point Gaussian fits;
3. after every pass the standard validation: peak-to-peak signal-to-noise
   (``validation.sig2noise_val``), a global test (the largest displacement
   and ``validation.global_std``) and the normalized median test of
   Westerweel and Scarano (:func:`normalized_median_test`, the formula of
   ``validation.local_norm_median_val``, vectorized); outliers are replaced by
   the local mean of their valid neighbours (``filters.replace_outliers``)
   and flagged.

World side (:func:`world_velocity`): every window's centre and the points
half its displacement before and after are back-projected through the
camera onto the surface ``z = h(x, y)`` (:func:`rays_to_surface`: marching
along each ray, then regula falsi; the first hit), which gives the window's
velocity at its centre's surface point; the velocity at every node
``(x, y, h(x, y))`` of a world grid is interpolated linearly in world
coordinates between the three windows around the node's pixel (nodes hidden
from the camera, or next to masked windows, are NaN).  ``U_x, U_y`` are the
horizontal components (the velocity projected onto the table plane), ``U_z``
the vertical one and ``speed`` the length; ``U_x_surface, U_y_surface`` the
in-surface components along the local slope (arc length per second along
the surface's x and y lines, ``U_x sqrt(1 + h_x^2)``): as the paper notes,
on an inclined surface the velocity in the surface is not the horizontal
Cartesian one.  Heights come from a :class:`HeightGrid` (z = 0 where there
is none).
"""

from __future__ import annotations

import functools
import logging
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from openpiv import filters as piv_filters
from openpiv import pyprocess, validation
from scipy import fft as sp_fft
from scipy.interpolate import RectBivariateSpline
from scipy.ndimage import distance_transform_edt, map_coordinates, uniform_filter1d

from profilometry.core.colours import laser_bgr
from profilometry.core.errors import ParameterError
from profilometry.core.files import check_allocation
from profilometry.core.geometry import Camera, pixel_rays, project_points

__all__ = [
    "check_grid",
    "PivField",
    "HeightGrid",
    "SurfaceVelocity",
    "grey_for_piv",
    "laser_line_mask",
    "blade_mask",
    "piv_pair",
    "validate_displacements",
    "normalized_median_test",
    "rays_to_surface",
    "pixels_to_world_on_surface",
    "window_velocities",
    "window_footprint_mm",
    "world_velocity",
    "default_world_grid",
    "in_surface_components",
    "heights_from_profiles",
]

logger = logging.getLogger(__name__)

HeightFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


# ---------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------


@dataclass
class PivField:
    """Displacements of one frame pair on the grid of interrogation windows (image pixels).

    Attributes
    ----------
    x : ndarray of shape (nx,)
        Columns of the window centres, px (OpenCV convention: pixel centres at integers).
    y : ndarray of shape (ny,)
        Rows of the window centres, px.
    u, v : ndarray of shape (ny, nx)
        Displacement over the pair along columns (u, to the right) and rows
        (v, down), px, of the material at the window centre half-way between
        the frames; outliers replaced by the local mean of valid neighbours,
        NaN where masked.
    s2n : ndarray of shape (ny, nx)
        Peak-to-peak signal-to-noise ratio of the last pass (0 where it failed).
    valid : ndarray of bool, shape (ny, nx)
        Measured and passed every test.
    masked : ndarray of bool, shape (ny, nx)
        More than the allowed fraction of the window was masked (no vector).
    window_px, overlap_px : int
    """

    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    s2n: np.ndarray
    valid: np.ndarray
    masked: np.ndarray
    window_px: int
    overlap_px: int


@dataclass(frozen=True)
class HeightGrid:
    """Heights ``h(y, x)`` on a rectilinear world grid (mm), bilinear in between, 0 outside.

    A grid of one row is a surface uniform along y (what a single laser
    profile tells).  NaN heights count as 0 (z = 0 where nothing was seen).

    Parameters
    ----------
    x : ndarray of shape (nx,), increasing, mm
    y : ndarray of shape (ny,), increasing, mm
    h : ndarray of shape (ny, nx), mm
    """

    x: np.ndarray
    y: np.ndarray
    h: np.ndarray

    def __post_init__(self):
        x = np.asarray(self.x, dtype=np.float64).ravel()
        y = np.asarray(self.y, dtype=np.float64).ravel()
        h = np.asarray(self.h, dtype=np.float64)
        if h.ndim == 1:
            h = h[None, :]
        if h.shape != (len(y), len(x)):
            raise ParameterError("h", f"must have shape (len(y), len(x)) = ({len(y)}, {len(x)}), got {h.shape}")
        if len(x) < 2 or np.any(np.diff(x) <= 0):
            raise ParameterError("x", "must hold at least two increasing values")
        if np.any(np.diff(y) <= 0):
            raise ParameterError("y", "must be increasing")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "h", np.where(np.isfinite(h), h, 0.0))

    @classmethod
    def flat(cls) -> HeightGrid:
        """The layer alone: h = 0 everywhere."""
        return cls(np.array([-1e6, 1e6]), np.array([0.0]), np.zeros((1, 2)))

    @property
    def z_max(self) -> float:
        """The highest point, mm (>= 0)."""
        return float(max(np.max(self.h), 0.0))

    @property
    def z_min(self) -> float:
        """The lowest point, mm (<= 0)."""
        return float(min(np.min(self.h), 0.0))

    def _index(self, x, y):
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        ix = np.interp(x, self.x, np.arange(len(self.x)))
        out = (x < self.x[0]) | (x > self.x[-1])
        if len(self.y) == 1:
            iy = np.zeros_like(ix)
        else:
            iy = np.interp(y, self.y, np.arange(len(self.y)))
            out = out | (y < self.y[0]) | (y > self.y[-1])
        return np.broadcast_arrays(iy, ix, out)

    def _sample(self, table: np.ndarray, x, y) -> np.ndarray:
        iy, ix, out = self._index(x, y)
        shape = iy.shape
        vals = map_coordinates(table, [iy.ravel(), ix.ravel()], order=1, mode="nearest").reshape(shape)
        return np.where(out, 0.0, vals)

    def __call__(self, x, y) -> np.ndarray:
        """Height (mm) at world points ``(x, y)`` (mm, any broadcastable shapes); 0 outside the grid."""
        return self._sample(self.h, x, y)

    def smoothed(self, width_mm: float) -> HeightGrid:
        """The surface averaged over ``width_mm`` (a running mean along x, and y where the grid has rows).

        What a PIV window sees: its displacement is the mean over its footprint,
        so it is mapped onto the surface as smooth as the footprint (the noise of
        measured heights on the scale of a displacement would otherwise enter the
        velocity: a 0.3 mm ripple over the 2 mm a grain moves between frames tilts
        the mapped step by several per cent).  A width below two grid steps
        returns the grid itself.
        """
        out = self.h
        for axis, coords in ((1, self.x), (0, self.y)):
            if len(coords) < 3:
                continue
            n = int(round(width_mm / float(np.median(np.diff(coords))))) | 1  # odd: centred on each sample
            if n >= 3:
                out = uniform_filter1d(out, size=n, axis=axis, mode="nearest")
        return self if out is self.h else HeightGrid(self.x, self.y, out)

    def slopes(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """``(dh/dx, dh/dy)`` at world points (central differences on the grid, bilinear in between)."""
        hx = np.gradient(self.h, self.x, axis=1)
        hy = np.gradient(self.h, self.y, axis=0) if len(self.y) > 1 else np.zeros_like(self.h)
        return self._sample(hx, x, y), self._sample(hy, x, y)


@dataclass
class SurfaceVelocity:
    """The surface velocity of one frame pair on a world grid (mm, mm/s).

    Attributes
    ----------
    x : ndarray of shape (nx,), mm
    y : ndarray of shape (ny,), mm
    U_x, U_y : ndarray of shape (ny, nx)
        Horizontal components (the velocity projected onto the table plane), mm/s.
    U_z : ndarray of shape (ny, nx)
        Vertical component, mm/s.
    speed : ndarray of shape (ny, nx)
        ``|(U_x, U_y, U_z)|``, the speed of the surface material, mm/s.
    U_x_surface, U_y_surface : ndarray of shape (ny, nx)
        In-surface components along the local slope: arc length per second
        along the surface's x and y lines, ``U_x sqrt(1 + h_x^2)`` and
        ``U_y sqrt(1 + h_y^2)``, mm/s.
    h : ndarray of shape (ny, nx)
        Surface height used, mm.
    s2n : ndarray of shape (ny, nx)
        Signal-to-noise ratio of the nearest vector.
    valid : ndarray of bool, shape (ny, nx)
        Seen by the camera, not masked, and interpolated from vectors that passed validation.
    dt_s : float
        Time between the two frames, s.
    """

    x: np.ndarray
    y: np.ndarray
    U_x: np.ndarray
    U_y: np.ndarray
    U_z: np.ndarray
    speed: np.ndarray
    U_x_surface: np.ndarray
    U_y_surface: np.ndarray
    h: np.ndarray
    s2n: np.ndarray
    valid: np.ndarray
    dt_s: float


# ---------------------------------------------------------------------------
# images: grey levels and masks
# ---------------------------------------------------------------------------


def _laser_channel_order(laser_colour: str) -> np.ndarray:
    try:
        return laser_bgr(laser_colour)
    except ValueError:
        raise ParameterError("laser_colour", f"must be red, green, blue or white, got {laser_colour!r}") from None


def grey_for_piv(frame: np.ndarray, laser_colour: str = "red") -> np.ndarray:
    """Grey levels for correlation: the colour channel with the least laser light.

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3) (BGR) or (H, W)
    laser_colour : str
        ``red``, ``green``, ``blue`` or ``white`` (white: the usual grey, and
        the stripe must be masked).

    Returns
    -------
    ndarray of float32, shape (H, W)
    """
    img = np.asarray(frame)
    if img.ndim == 2:
        return img.astype(np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ParameterError("frame", f"must be (H, W) or (H, W, 3), got shape {img.shape}")
    w = _laser_channel_order(laser_colour)
    if np.ptp(w) < 1e-9:
        return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2GRAY).astype(np.float32)
    return img[..., int(np.argmin(w))].astype(np.float32)


def laser_line_mask(frames, laser_colour: str = "red", *, threshold: float = 20.0, width_px: int = 15,
                    dilate_px: int = 3, min_length_px: int = 60) -> np.ndarray:
    """Pixels of the laser stripe (a narrow bright line), dilated.

    A coloured laser: in each frame, the laser's excess over the other
    channels (``R - max(G, B)`` for a red one), which neutral grains do not
    have; the union over the frames.  A white laser (or grey frames): the
    minimum over the frames of their grey levels, where the grains, moving
    from frame to frame, leave their darkest value and the stripe, which
    stays, still adds its light (give several frames, over which the grains
    move by more than their size), keeping the pieces at least
    ``min_length_px`` long (bright grains leave short streaks).  Then the
    white top-hat of that signal with a disc of ``width_px`` (features
    narrower than the disc remain, slowly varying light does not), smoothed
    over 3 px, above ``threshold`` grey levels, dilated by ``dilate_px``.

    Parameters
    ----------
    frames : ndarray of shape (H, W, 3) (BGR) or (H, W), or a sequence of them
    laser_colour : str
    threshold : float
        Grey levels above the local background.
    width_px : int
        Diameter of the opening, px: wider than the stripe.
    dilate_px : int
        Growth of the mask on every side, px.
    min_length_px : int
        White laser: shortest piece of line kept, px.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    if not threshold > 0:
        raise ParameterError("threshold", f"must be positive, got {threshold}")
    if width_px < 3:
        raise ParameterError("width_px", f"must be at least 3, got {width_px}")
    if dilate_px < 0:
        raise ParameterError("dilate_px", f"must be >= 0, got {dilate_px}")
    stack = [np.asarray(frames)] if isinstance(frames, np.ndarray) else [np.asarray(f) for f in frames]
    if not stack:
        raise ParameterError("frames", "no frame")
    w = _laser_channel_order(laser_colour)
    coloured = np.ptp(w) >= 1e-9 and all(f.ndim == 3 for f in stack)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(width_px), int(width_px)))

    def line(signal):
        tophat = cv2.morphologyEx(signal, cv2.MORPH_TOPHAT, disc)
        return cv2.GaussianBlur(tophat, (0, 0), sigmaX=1.0) > threshold

    if coloured:
        k = int(np.argmax(w))
        o1, o2 = (c for c in range(3) if c != k)
        mask = np.zeros(stack[0].shape[:2], dtype=bool)
        for f in stack:
            mask |= line(f[..., k].astype(np.float32) - np.maximum(f[..., o1], f[..., o2]).astype(np.float32))
    else:
        grey = [f.astype(np.float32) if f.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_BGR2GRAY).astype(np.float32)
                for f in stack]
        mask = line(np.minimum.reduce(grey))
        # the stripe is long; what bright grains leave in the minimum is short
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
        extent = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT])
        long_ = extent >= min_length_px
        long_[0] = False  # the background
        mask = long_[labels]
    out = mask.astype(np.uint8)
    if dilate_px > 0:
        out = cv2.dilate(out, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1, 2 * dilate_px + 1)))
    return out.astype(bool)


def blade_mask(camera: Camera, height: HeightFn | None = None, *, margin_mm: float = 2.0) -> np.ndarray:
    """Pixels that see the blade or beyond it: their surface point has ``x < margin_mm``.

    The blade face is the plane x = 0; a ray that meets it (or the blade's
    top, or the table behind it) first reaches the surface ``z = h(x, y)`` at
    x < 0 when the blade is ignored, so one rule covers all three.  Rays that
    never reach the surface (above the horizon) are masked too.

    Parameters
    ----------
    camera : Camera
    height : callable, optional
        The surface (default: the flat layer z = 0).
    margin_mm : float
        Also mask the first ``margin_mm`` in front of the blade.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    W, H = camera.image_size
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    # every 4th pixel is plenty for a mask: the boundary is then refined by interpolation
    step = 4
    us, vs = u[::step, ::step], v[::step, ::step]
    P = pixels_to_world_on_surface(camera, np.column_stack([us.ravel(), vs.ravel()]), height or HeightGrid.flat())
    x = P[:, 0].reshape(us.shape)
    x = np.where(np.isfinite(x), x, -1e9)
    xf = cv2.resize(x.astype(np.float32), (us.shape[1] * step, us.shape[0] * step), interpolation=cv2.INTER_LINEAR)[:H, :W]
    if xf.shape != (H, W):
        xf = np.pad(xf, ((0, H - xf.shape[0]), (0, W - xf.shape[1])), mode="edge")
    return xf < margin_mm


# ---------------------------------------------------------------------------
# cross-correlation
# ---------------------------------------------------------------------------


def _fill_masked(frames: list[np.ndarray], mask: np.ndarray, size: int) -> list[np.ndarray]:
    """Masked pixels replaced by the mean of the unmasked ones in a ``size`` box around them.

    Pixels with no unmasked neighbour in the box (deep inside a masked area,
    where no window is used) take the frame's mean.  (The box sums are
    computed over the mask's bounding box grown by the box, once per frame;
    only the masked pixels are written.)
    """
    masked = np.flatnonzero(mask)
    if len(masked) == 0:
        return [np.array(img, dtype=np.float32, copy=True) for img in frames]
    H, W = mask.shape
    k = max(int(size), 3)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    sub = (slice(max(rows[0] - k, 0), min(rows[-1] + k + 1, H)), slice(max(cols[0] - k, 0), min(cols[-1] + k + 1, W)))
    inside = mask[sub]
    keep = (~inside).astype(np.float32)
    den = cv2.boxFilter(keep, -1, (k, k), normalize=False, borderType=cv2.BORDER_REFLECT)[inside]
    near = den > 0.5
    inv = 1.0 / np.maximum(den, 0.5)
    kept_count = max(float(H * W - len(masked)), 1.0)
    out = []
    for img in frames:
        filled = np.array(img, dtype=np.float32, copy=True)
        part = filled[sub]
        num = cv2.boxFilter(part * keep, -1, (k, k), normalize=False, borderType=cv2.BORDER_REFLECT)[inside]
        mean = (float(filled.sum(dtype=np.float64)) - float(filled.ravel()[masked].sum(dtype=np.float64))) / kept_count
        part[inside] = np.where(near, num * inv, np.float32(mean))
        out.append(filled)
    return out


def _grid(shape: tuple[int, int], window: int, step: int) -> tuple[int, int, int, int]:
    """Number of windows (rows, cols) and the offset (row, col) of the first, centring the grid."""
    H, W = shape
    ny = (H - window) // step + 1
    nx = (W - window) // step + 1
    oy = (H - ((ny - 1) * step + window)) // 2
    ox = (W - ((nx - 1) * step + window)) // 2
    return ny, nx, oy, ox


def _gaussian_peaks(corr: np.ndarray) -> tuple[np.ndarray, ...]:
    """Sub-pixel peak of each correlation map (N, n, m): row and column shifts, the integer peak (i, j), a success flag.

    Three-point Gaussian fit in each direction (the parabola where a value is
    not positive); peaks on the border of the map fail.
    """
    idx, _ = pyprocess.find_all_first_peaks(corr)
    k, i, j = idx[:, 0], idx[:, 1], idx[:, 2]
    n, m = corr.shape[1], corr.shape[2]
    ok = (i > 0) & (i < n - 1) & (j > 0) & (j < m - 1)
    ic, jc = np.clip(i, 1, n - 2), np.clip(j, 1, m - 2)
    c = corr[k, ic, jc]
    cl, cr = corr[k, ic - 1, jc], corr[k, ic + 1, jc]
    cd, cu = corr[k, ic, jc - 1], corr[k, ic, jc + 1]

    def fit(a, b, z):
        pos = (a > 0) & (b > 0) & (z > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            la, lb, lz = np.log(np.where(pos, a, 1.0)), np.log(np.where(pos, b, 1.0)), np.log(np.where(pos, z, 1.0))
            g = (la - lz) / (2.0 * la - 4.0 * lb + 2.0 * lz)
            p = (a - z) / (2.0 * a - 4.0 * b + 2.0 * z)
        s = np.where(pos, g, p)
        good = np.isfinite(s) & (np.abs(s) < 1.0)
        return np.where(good, s, 0.0), good

    si, gi = fit(cl, c, cr)
    sj, gj = fit(cd, c, cu)
    ok &= gi & gj
    di = i + si - n // 2
    dj = j + sj - m // 2
    return di.astype(np.float64), dj.astype(np.float64), i, j, ok


def _windows(img: np.ndarray, window: int, step: int, use: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The grid's interrogation windows where ``use`` (ny, nx) is True, zero-mean, (n, window, window), and their standard deviations.

    (The windows of ``openpiv.pyprocess.sliding_window_array`` on the centred
    grid, cut from a strided view, their means and variances from integral
    images: the normalization of ``openpiv.pyprocess.normalize_intensity``
    is completed on the correlation maps, several times faster.)
    """
    ny, nx, oy, ox = _grid(img.shape, window, step)
    s1, s2 = cv2.integral2(img, sdepth=cv2.CV_64F)
    R, C = np.nonzero(use)
    R, C = oy + R * step, ox + C * step

    def box(I):
        return I[R + window, C + window] - I[R, C + window] - I[R + window, C] + I[R, C]

    n = float(window * window)
    mean = box(s1) / n
    sd = np.sqrt(np.maximum(box(s2) / n - mean * mean, 0.0))
    view = np.lib.stride_tricks.sliding_window_view(img[oy:, ox:], (window, window))[::step, ::step][:ny, :nx]
    w = view[use]  # a C-ordered copy, (n, window, window)
    w -= mean[:, None, None].astype(np.float32)
    return w, sd


def _peak_to_peak(corr: np.ndarray, i: np.ndarray, j: np.ndarray, width: int = 2) -> np.ndarray:
    """Peak-to-peak signal-to-noise ratio of correlation maps (N, n, m) with first peaks at (i, j); ``corr`` is overwritten.

    The rules of ``openpiv.pyprocess.sig2noise_ratio`` (the loop version):
    the second peak is the largest value outside the (2 width + 1)^2 square
    around the first; 0 when the first peak is weak (< 1e-3) or on the map's
    border, or when the second lies on the border and exceeds half the first.
    (OpenPIV's ``vectorized_sig2noise_ratio`` also zeroes every ratio whose
    second peak merely lies on the border, which rejects a tenth of good
    vectors on textured grains; this is the loop version's rule, vectorized:
    the square is blanked in place, its indices clipped to the map, which
    keeps them inside the square.)
    """
    N, n, m = corr.shape
    k = np.arange(N)
    p1 = corr[k, i, j].copy()
    for di in range(-width, width + 1):
        ii = np.clip(i + di, 0, n - 1)
        for dj in range(-width, width + 1):
            corr[k, ii, np.clip(j + dj, 0, m - 1)] = -np.inf
    rest = corr.reshape(N, -1)
    flat = rest.argmax(axis=1)
    p2 = rest[k, flat]
    i2, j2 = flat // m, flat % m
    with np.errstate(divide="ignore", invalid="ignore"):
        s2n = np.where(p2 > 0, p1 / np.where(p2 > 0, p2, 1.0), np.inf)
    fail = (p1 < 1e-3) | (i == 0) | (i == n - 1) | (j == 0) | (j == m - 1)
    fail |= ((i2 == 0) | (i2 == n - 1) | (j2 == 0) | (j2 == m - 1)) & (p2 > 0.5 * p1)
    return np.where(fail, 0.0, s2n)


@functools.lru_cache(maxsize=8)
def _centring(n: int, m: int) -> np.ndarray:
    """``(-1)^(k1 + k2)`` on the half spectrum of an (n, m) real FFT (float32): the correlation's zero lag moved to (n // 2, m // 2)."""
    out = np.where((np.arange(n)[:, None] + np.arange(m // 2 + 1)[None, :]) % 2 == 0, 1.0, -1.0).astype(np.float32)
    out.flags.writeable = False
    return out


def _cross_correlation(wa: np.ndarray, wb: np.ndarray) -> np.ndarray:
    """Circular cross-correlation maps (N, n, m) of windows (N, n, m), zero lag at (n // 2, m // 2).

    What ``openpiv.pyprocess.fft_correlate_images(wa, wb, "circular",
    normalized_correlation=False)`` computes (n and m even), in place and with
    its ``fftshift`` done on the spectrum (a sign per frequency: one product less
    than the shift's copy).
    """
    n, m = wa.shape[-2:]
    fa = sp_fft.rfft2(wa, axes=(-2, -1))
    fb = sp_fft.rfft2(wb, axes=(-2, -1))
    np.conjugate(fa, out=fa)
    fa *= fb
    if n % 2 == 0 and m % 2 == 0:
        fa *= _centring(n, m)
        return sp_fft.irfft2(fa, s=(n, m), axes=(-2, -1), overwrite_x=True)
    return np.fft.fftshift(sp_fft.irfft2(fa, s=(n, m), axes=(-2, -1), overwrite_x=True), axes=(-2, -1))


def _correlate(a: np.ndarray, b: np.ndarray, window: int, step: int, skip: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """FFT cross-correlation of the windows of a grid, but those in ``skip``: (u, v, s2n, ok), each (ny, nx).

    Skipped windows come out NaN (s2n 0, not ok).
    """
    ny, nx, _, _ = _grid(a.shape, window, step)
    shape = (ny, nx)
    use = np.ones(shape, dtype=bool) if skip is None else ~skip
    u, v = np.full(shape, np.nan), np.full(shape, np.nan)
    s2n, ok = np.zeros(shape), np.zeros(shape, dtype=bool)
    if not use.any():
        return u, v, s2n, ok
    (wa, sa), (wb, sb) = _windows(a, window, step, use), _windows(b, window, step, use)
    corr = _cross_correlation(wa, wb)
    norm = sa * sb * (window * window)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(norm > 1e-9, 1.0 / norm, 0.0).astype(corr.dtype)
    corr *= scale[:, None, None]  # the normalized correlation coefficient
    dv, du, i, j, good = _gaussian_peaks(corr)
    u[use], v[use] = du, dv
    s2n[use], ok[use] = _peak_to_peak(corr, i, j), good
    return u, v, s2n, ok


def _centres(shape: tuple[int, int], window: int, step: int) -> tuple[np.ndarray, np.ndarray]:
    ny, nx, oy, ox = _grid(shape, window, step)
    return ox + np.arange(nx) * step + (window - 1) / 2.0, oy + np.arange(ny) * step + (window - 1) / 2.0


def _masked_windows(mask: np.ndarray | None, shape: tuple[int, int], window: int, step: int, max_fraction: float) -> np.ndarray:
    ny, nx, oy, ox = _grid(shape, window, step)
    if mask is None:
        return np.zeros((ny, nx), dtype=bool)
    integral = cv2.integral(mask.astype(np.uint8))  # (H+1, W+1)
    r0 = oy + np.arange(ny) * step
    c0 = ox + np.arange(nx) * step
    R0, C0 = np.meshgrid(r0, c0, indexing="ij")
    count = integral[R0 + window, C0 + window] - integral[R0, C0 + window] - integral[R0 + window, C0] + integral[R0, C0]
    return count > max_fraction * window * window


def normalized_median_test(u: np.ndarray, v: np.ndarray, *, eps_px: float = 0.1, size: int = 1) -> np.ndarray:
    """Normalized median residual of every vector (Westerweel and Scarano 2005), as OpenPIV computes it.

    ``r = |u - u_m| / (r_m + eps)`` per component and ``sqrt(r_u^2 + r_v^2)``
    returned, with ``u_m`` the median over the (2 size + 1)^2 square (the
    vector included, as in ``openpiv.validation.local_norm_median_val``) and
    ``r_m`` the median of the neighbours' residuals from their own median
    (the vector excluded); NaN vectors are ignored.  The very formula of
    OpenPIV's function, vectorized (that one calls a Python function for
    every vector: 0.2 s for a thousand vectors); a vector is an outlier when
    the result exceeds the threshold (2 in the paper).

    Parameters
    ----------
    u, v : ndarray of shape (ny, nx)
    eps_px : float
        Noise floor ``eps`` of the normalization, px.
    size : int
        Half-width of the neighbourhood, vectors.

    Returns
    -------
    ndarray of shape (ny, nx) (NaN where the vector or all its neighbours are NaN)
    """
    k = 2 * size + 1
    centre = (k * k) // 2
    out = []
    for f in (u, v):
        f = np.asarray(f, dtype=np.float64)
        nb = np.lib.stride_tricks.sliding_window_view(np.pad(f, size, constant_values=np.nan), (k, k))
        nb = nb.reshape(f.shape + (k * k,))
        fm = _nanmedian_last(nb)
        others = nb.copy()
        others[..., centre] = np.nan
        om = _nanmedian_last(others)
        rm = _nanmedian_last(np.abs(others - om[..., None]))
        out.append(np.abs(f - fm) / (rm + eps_px))
    return np.sqrt(out[0] ** 2 + out[1] ** 2)


def _nanmedian_last(a: np.ndarray) -> np.ndarray:
    """``numpy.nanmedian`` along the last axis (NaN where all are NaN, without a warning)."""
    srt = np.sort(a, axis=-1)  # NaN last
    n = np.isfinite(a).sum(axis=-1)
    lo = np.take_along_axis(srt, np.maximum((n - 1) // 2, 0)[..., None], axis=-1)[..., 0]
    hi = np.take_along_axis(srt, np.minimum(n // 2, a.shape[-1] - 1)[..., None], axis=-1)[..., 0]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan)


def validate_displacements(u: np.ndarray, v: np.ndarray, s2n: np.ndarray, *, s2n_threshold: float = 1.2,
                           max_displacement_px: float = np.inf, std_threshold: float = 5.0, median_threshold: float = 2.0,
                           median_eps_px: float = 0.1) -> np.ndarray:
    """The standard PIV validation (OpenPIV's tests): True where a vector is an outlier.

    - signal to noise: ``openpiv.validation.sig2noise_val`` (peak-to-peak below ``s2n_threshold``);
    - global: a displacement longer than ``max_displacement_px``, and
      ``openpiv.validation.global_std`` (a component more than ``std_threshold``
      standard deviations from the field's mean);
    - local: the normalized median test of Westerweel and Scarano (2005) over
      the 3 x 3 neighbours (:func:`normalized_median_test`, the formula of
      ``openpiv.validation.local_norm_median_val``), residual above
      ``median_threshold`` with noise floor ``median_eps_px``.

    NaN vectors (masked windows) are outliers and are ignored by the
    neighbours' medians.  (OpenPIV's ``global_val`` is not used: it switches
    off every warning of the process.)

    Parameters
    ----------
    u, v : ndarray of shape (ny, nx), px
    s2n : ndarray of shape (ny, nx)

    Returns
    -------
    ndarray of bool, shape (ny, nx)
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    bad = ~(np.isfinite(u) & np.isfinite(v))
    bad |= validation.sig2noise_val(np.asarray(s2n, dtype=np.float64), threshold=s2n_threshold)
    with np.errstate(invalid="ignore"):
        bad |= np.hypot(u, v) > max_displacement_px
    un, vn = np.where(bad, np.nan, u), np.where(bad, np.nan, v)
    if (~bad).sum() >= 3:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN neighbourhoods
            bad |= validation.global_std(un, vn, std_threshold=std_threshold)
        un, vn = np.where(bad, np.nan, u), np.where(bad, np.nan, v)
        with np.errstate(invalid="ignore"):
            bad |= normalized_median_test(un, vn, eps_px=median_eps_px) > median_threshold
    return bad


def _replace(u: np.ndarray, v: np.ndarray, bad: np.ndarray, off: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outliers replaced by the local mean of valid neighbours (``openpiv.filters.replace_outliers``).

    Masked windows (``off``) are given the nearest valid value first, so that
    the iterative replacement only works on the outliers; what it cannot reach
    takes the nearest value too.  The result has no NaN (a predictor field).
    """
    if (bad & ~off).all() or bad.all():
        return np.zeros_like(u), np.zeros_like(v)
    u = np.where(bad, np.nan, u)
    v = np.where(bad, np.nan, v)
    hole = bad & off
    if hole.any():
        _, (ii, jj) = distance_transform_edt(bad, return_indices=True)
        u[hole], v[hole] = u[ii[hole], jj[hole]], v[ii[hole], jj[hole]]
    flags = bad & ~off
    if flags.any():
        uf, vf = piv_filters.replace_outliers(u, v, flags, method="localmean", max_iter=10, tol=1e-3, kernel_size=2)
        u, v = np.asarray(np.ma.getdata(uf), dtype=np.float64), np.asarray(np.ma.getdata(vf), dtype=np.float64)
    hole = ~(np.isfinite(u) & np.isfinite(v))
    if hole.any():
        _, (ii, jj) = distance_transform_edt(hole, return_indices=True)
        u, v = u[ii, jj], v[ii, jj]
    return u, v


def _spline(yc: np.ndarray, xc: np.ndarray, field: np.ndarray) -> RectBivariateSpline | None:
    """Bicubic interpolating spline of a field on the window grid; None on a grid one centre wide.

    The grid gets two rings of ghost centres outside, linearly extrapolated, so that the spline extends the field linearly to the image
    border instead of holding its edge values (FITPACK's behaviour outside
    the data).
    """
    if len(yc) < 2 or len(xc) < 2:
        return None
    f = np.asarray(field, dtype=np.float64)
    f = np.vstack([3 * f[0] - 2 * f[1], 2 * f[0] - f[1], f, 2 * f[-1] - f[-2], 3 * f[-1] - 2 * f[-2]])
    f = np.hstack([3 * f[:, :1] - 2 * f[:, 1:2], 2 * f[:, :1] - f[:, 1:2], f, 2 * f[:, -1:] - f[:, -2:-1], 3 * f[:, -1:] - 2 * f[:, -2:-1]])
    y = np.concatenate([yc[0] - np.array([2.0, 1.0]) * (yc[1] - yc[0]), yc, yc[-1] + np.array([1.0, 2.0]) * (yc[-1] - yc[-2])])
    x = np.concatenate([xc[0] - np.array([2.0, 1.0]) * (xc[1] - xc[0]), xc, xc[-1] + np.array([1.0, 2.0]) * (xc[-1] - xc[-2])])
    return RectBivariateSpline(y, x, f, kx=3, ky=3)


def _resample(yc: np.ndarray, xc: np.ndarray, field: np.ndarray, rows: np.ndarray, cols: np.ndarray,
              spline: RectBivariateSpline | None = None) -> np.ndarray:
    """A field on the window grid evaluated on the grid ``rows x cols`` (px) (``spline``: its :func:`_spline`, if made)."""
    spline = spline if spline is not None else _spline(yc, xc, field)
    if spline is None:
        return np.full((len(rows), len(cols)), float(np.mean(field)))
    return spline(rows, cols)


def _dense(yc: np.ndarray, xc: np.ndarray, field: np.ndarray, shape: tuple[int, int], *, every: int = 4,
           spline: RectBivariateSpline | None = None, regions: list[tuple[slice, slice]] | None = None) -> np.ndarray:
    """A field on the window grid at every pixel (float32): the splines on every 4th pixel, bilinear in between.

    With ``regions`` ((rows, columns) each, :func:`_strips`) only there; 0 elsewhere.
    """
    H, W = shape
    rows = np.arange(0, H + every, every, dtype=np.float64)
    cols = np.arange(0, W + every, every, dtype=np.float64)
    coarse = _resample(yc, xc, field, rows, cols, spline).astype(np.float32)
    X, Y = _pixel_grid(shape, every)
    if regions is None:
        return cv2.remap(coarse, X, Y, cv2.INTER_LINEAR)
    out = np.zeros(shape, dtype=np.float32)
    for rs, cs in regions:
        out[rs, cs] = cv2.remap(coarse, X[rs, cs], Y[rs, cs], cv2.INTER_LINEAR)
    return out


@functools.lru_cache(maxsize=8)
def _pixel_grid(shape: tuple[int, int], every: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Column and row of every pixel divided by ``every`` (float32, read-only), for remapping."""
    X, Y = np.meshgrid(np.arange(shape[1], dtype=np.float32) / every, np.arange(shape[0], dtype=np.float32) / every)
    X.flags.writeable = False
    Y.flags.writeable = False
    return X, Y


def _strips(off: np.ndarray, shape: tuple[int, int], window: int, step: int) -> list[tuple[slice, slice]]:
    """The pixels the grid's windows that are not ``off`` cover, as bands of rows with their columns (rows, columns) each.

    One band per ``step`` rows of the grid, from the first to the last column
    of the windows overlapping it (the deformation is computed there only:
    next to the blade a quarter of the frame is no window's).
    """
    ny, nx, oy, ox = _grid(shape, window, step)
    used = ~off
    if not used.any():
        return []
    out = []
    top, bottom = oy, oy + (ny - 1) * step + window
    for r0 in range(top, bottom, step):
        r1 = min(r0 + step, bottom)
        rows = [i for i in range(ny) if oy + i * step < r1 and oy + i * step + window > r0]
        cols = np.flatnonzero(used[rows].any(axis=0)) if rows else np.array([], dtype=int)
        if len(cols):
            out.append((slice(r0, r1), slice(ox + int(cols[0]) * step, ox + int(cols[-1]) * step + window)))
    return out


def _deform(a: np.ndarray, b: np.ndarray, U: np.ndarray, V: np.ndarray, *, final: bool = True,
            regions: list[tuple[slice, slice]] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric window deformation: ``a`` sampled half a displacement back, ``b`` half forwards.

    The final pass interpolates with Lanczos (8 x 8) kernels, earlier ones
    bilinearly.  (On a shifted random texture OpenCV's bicubic kernel leaves a
    bias of 0.05 px, bilinear 0.03 px, Lanczos 0.01 px.)  Only the ``regions``
    ((rows, columns) each, :func:`_strips`) are computed; the rest of the output is 0.
    """
    X, Y = _pixel_grid(a.shape)
    how = cv2.INTER_LANCZOS4 if final else cv2.INTER_LINEAR
    if regions is None:
        regions = [(slice(0, a.shape[0]), slice(0, a.shape[1]))]
    a2, b2 = np.zeros_like(a), np.zeros_like(b)
    for rs, cs in regions:
        x, y, hu, hv = X[rs, cs], Y[rs, cs], 0.5 * U[rs, cs], 0.5 * V[rs, cs]
        if x.size:
            a2[rs, cs] = cv2.remap(a, x - hu, y - hv, how, borderMode=cv2.BORDER_REFLECT)
            b2[rs, cs] = cv2.remap(b, x + hu, y + hv, how, borderMode=cv2.BORDER_REFLECT)
    return a2, b2


def piv_pair(frame_a: np.ndarray, frame_b: np.ndarray, *, window_px: int = 32, overlap_px: int = 16, passes: int = 3,
             mask: np.ndarray | None = None, max_masked_fraction: float = 0.25, s2n_threshold: float = 1.2,
             median_threshold: float = 2.0, max_displacement_px: float | None = None, predictor: PivField | None = None) -> PivField:
    """Displacement field between two grey frames by multi-pass cross-correlation with window deformation.

    Composes: mask fill -> predictor (a pass on windows of ``2 * window_px``,
    or the ``predictor`` given) -> validate and replace -> ``passes - 1``
    times (deform both frames symmetrically -> correlate at ``window_px`` ->
    add the residual -> validate and replace).  See the module docstring.

    Parameters
    ----------
    frame_a, frame_b : ndarray of shape (H, W)
        Grey frames (:func:`grey_for_piv`), the second ``dt`` after the first.
    window_px : int
        Interrogation window side, px (>= 8).
    overlap_px : int
        Overlap of neighbouring windows, px (0 <= overlap < window); the grid
        step is ``window_px - overlap_px``.
    passes : int
        1: a single FFT pass at ``window_px`` (no predictor, no deformation);
        n >= 2: the predictor pass then n - 1 deformed passes.
    mask : ndarray of bool, shape (H, W), optional
        Pixels not to correlate (laser stripe, blade): :func:`laser_line_mask`, :func:`blade_mask`.
    max_masked_fraction : float
        Windows with more of their pixels masked give no vector.
    s2n_threshold : float
        Smallest peak-to-peak signal-to-noise ratio of a valid vector.
    median_threshold : float
        Threshold of the normalized median test.
    max_displacement_px : float, optional
        Longest valid displacement, px (default: half the predictor's window).
    predictor : PivField, optional
        A displacement field that takes the place of the predictor pass (the
        previous pair's, in a steady or slowly changing flow): then ``passes``
        counts it, and ``passes - 1`` deformed passes (at least one) refine it.

    Returns
    -------
    PivField

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> a = cv2.GaussianBlur(rng.random((128, 128)).astype(np.float32), (0, 0), 1.0)
    >>> b = np.roll(a, (1, 2), axis=(0, 1))  # content moves 2 px right, 1 px down
    >>> f = piv_pair(a, b, window_px=32, overlap_px=16)
    >>> f.u.shape, bool(abs(np.median(f.u) - 2.0) < 0.02 and abs(np.median(f.v) - 1.0) < 0.02)
    ((7, 7), True)
    """
    a = np.asarray(frame_a, dtype=np.float32)
    b = np.asarray(frame_b, dtype=np.float32)
    if a.ndim != 2:
        raise ParameterError("frame_a", f"must be a grey image (H, W), got shape {a.shape}")
    if b.shape != a.shape:
        raise ParameterError("frame_b", f"must have the shape of frame_a {a.shape}, got {b.shape}")
    window_px, overlap_px, passes = int(window_px), int(overlap_px), int(passes)
    if window_px < 8:
        raise ParameterError("window_px", f"must be at least 8, got {window_px}")
    if not 0 <= overlap_px < window_px:
        raise ParameterError("overlap_px", f"must satisfy 0 <= overlap < window ({window_px}), got {overlap_px}")
    least = 1 if predictor is None else 2
    if passes < least:
        raise ParameterError("passes", f"must be >= {least}{' with a predictor' if predictor is not None else ''}, got {passes}")
    if not 0.0 < max_masked_fraction <= 1.0:
        raise ParameterError("max_masked_fraction", f"must lie in (0, 1], got {max_masked_fraction}")
    H, W = a.shape
    step = window_px - overlap_px
    first = 2 * window_px if passes > 1 and 2 * window_px <= min(H, W) // 2 else window_px
    if window_px > min(H, W):
        raise ParameterError("window_px", f"must fit in the image ({W}x{H}), got {window_px}")
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != a.shape:
            raise ParameterError("mask", f"must have the frames' shape {a.shape}, got {mask.shape}")
        if mask.any():
            a, b = _fill_masked([a, b], mask, window_px // 2)
    max_d = float(max_displacement_px) if max_displacement_px is not None else first / 2.0
    tests = dict(s2n_threshold=s2n_threshold, median_threshold=median_threshold, max_displacement_px=max_d)

    if predictor is not None:  # the predictor pass given (e.g. the previous pair's field)
        xc, yc = np.asarray(predictor.x, dtype=np.float64), np.asarray(predictor.y, dtype=np.float64)
        u, v = np.asarray(predictor.u, dtype=np.float64), np.asarray(predictor.v, dtype=np.float64)
        if u.shape != (len(yc), len(xc)) or v.shape != u.shape:
            raise ParameterError("predictor", f"u and v must have the shape (len(y), len(x)) = ({len(yc)}, {len(xc)})")
        hole = ~(np.isfinite(u) & np.isfinite(v))
        if hole.all():
            raise ParameterError("predictor", "has no finite displacement")
        u, v = _replace(u, v, hole, hole)
        off = np.zeros(u.shape, dtype=bool)
        bad = hole
    else:  # predictor pass: large windows side by side (a quarter of the cost of a pass), overlapping on small images
        fstep = step
        if first != window_px:
            fstep = first if min(H, W) >= 4 * first else max(first // 2, 2 * step)
        xc, yc = _centres(a.shape, first, fstep)
        off = _masked_windows(mask, a.shape, first, fstep, max_masked_fraction)
        u, v, s2n, ok = _correlate(a, b, first, fstep, skip=off)
        u[off | ~ok], v[off | ~ok] = np.nan, np.nan
        bad = validate_displacements(u, v, s2n, **tests)
        logger.debug("PIV predictor pass (%d px): %d of %d vectors replaced", first, int(bad.sum()), bad.size)
        if passes > 1:
            u, v = _replace(u, v, bad, off)
    # deformed passes at the final window
    for p in range(1, passes):
        off = _masked_windows(mask, a.shape, window_px, step, max_masked_fraction)
        su, sv = _spline(yc, xc, u), _spline(yc, xc, v)
        strips = _strips(off, a.shape, window_px, step)
        a2, b2 = _deform(a, b, _dense(yc, xc, u, a.shape, spline=su, regions=strips),
                         _dense(yc, xc, v, a.shape, spline=sv, regions=strips), final=(p == passes - 1), regions=strips)
        xn, yn = _centres(a.shape, window_px, step)
        u_pre, v_pre = _resample(yc, xc, u, yn, xn, su), _resample(yc, xc, v, yn, xn, sv)
        du, dv, s2n, ok = _correlate(a2, b2, window_px, step, skip=off)
        xc, yc = xn, yn
        u, v = u_pre + du, v_pre + dv
        u[off | ~ok], v[off | ~ok] = np.nan, np.nan
        bad = validate_displacements(u, v, s2n, **tests)
        logger.debug("PIV pass %d (%d px): %d of %d vectors replaced", p + 1, window_px, int(bad.sum()), bad.size)
        u, v = _replace(u, v, bad, off)
    if passes == 1:
        u, v = _replace(u, v, bad, off)
    u_out, v_out = u.copy(), v.copy()
    u_out[off], v_out[off] = np.nan, np.nan
    return PivField(xc, yc, u_out, v_out, s2n, ~bad & ~off, off, window_px, overlap_px)


# ---------------------------------------------------------------------------
# world: rays onto the surface
# ---------------------------------------------------------------------------


def rays_to_surface(origin, directions, height: HeightFn, *, z_max_mm: float, z_min_mm: float = 0.0, steps: int = 16,
                    iterations: int = 8) -> np.ndarray:
    """First intersection of rays with the surface ``z = height(x, y)``, known to lie in ``z_min <= z <= z_max``.

    Marches each ray in ``steps`` equal steps from the plane ``z = z_max_mm``
    down to ``z = z_min_mm`` (the first sample below the surface brackets the
    hit: a surface that hides another is found first), then refines the
    bracket by ``iterations`` steps of regula falsi (Illinois variant), exact
    in one step on a plane and to far below a micrometre on smooth surfaces.

    Parameters
    ----------
    origin : ndarray of shape (3,)
        The rays' common origin (the camera centre), above ``z_max_mm``.
    directions : ndarray of shape (N, 3)
    height : callable
        Vectorised ``height(x, y) -> z`` in mm.
    z_max_mm, z_min_mm : float
        Bounds of the surface, mm.

    Returns
    -------
    ndarray of shape (N, 3)
        World points, mm; NaN for rays that do not go down.
    """
    C = np.asarray(origin, dtype=np.float64).reshape(3)
    D = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    out = np.full(D.shape, np.nan)
    if not z_max_mm >= z_min_mm:
        raise ParameterError("z_max_mm", f"must be >= z_min_mm ({z_min_mm:g}), got {z_max_mm:g}")
    if C[2] <= z_max_mm:
        raise ParameterError("origin", f"the camera must be above the surface (z_max_mm = {z_max_mm:g}), got z = {C[2]:g}")
    down = D[:, 2] < -1e-9
    if not down.any():
        return out
    Dx, Dy, Dz = (np.ascontiguousarray(D[down, k]) for k in range(3))
    s_top = (z_max_mm + 1e-6 - C[2]) / Dz
    s_bot = (z_min_mm - 1e-6 - C[2]) / Dz

    def gap(s):  # height of the ray above the surface at parameter s, mm
        return C[2] + s * Dz - np.asarray(height(C[0] + s * Dx, C[1] + s * Dy), dtype=np.float64)

    s_lo, f_lo = s_top.copy(), gap(s_top)
    s_hi, f_hi = s_bot.copy(), gap(s_bot)
    found = np.zeros(len(Dz), dtype=bool)
    for k in range(1, steps + 1):
        s = s_top + (s_bot - s_top) * (k / steps)
        f = gap(s) if k < steps else f_hi
        hit = ~found & (f <= 0.0)
        s_hi[hit], f_hi[hit] = s[hit], f[hit]
        found |= hit
        above = ~found
        s_lo[above], f_lo[above] = s[above], f[above]
    side = np.zeros(len(Dz), dtype=np.int8)
    for _ in range(iterations):
        denom = f_lo - f_hi
        s = np.where(denom > 0, (s_lo * -f_hi + s_hi * f_lo) / np.where(denom > 0, denom, 1.0), 0.5 * (s_lo + s_hi))
        f = gap(s)
        below = f <= 0.0
        s_hi, f_hi = np.where(below, s, s_hi), np.where(below, f, f_hi)
        s_lo, f_lo = np.where(below, s_lo, s), np.where(below, f_lo, f)
        # Illinois: halve the end kept twice in a row, so that neither end stalls
        f_lo = np.where(below & (side == 1), 0.5 * f_lo, f_lo)
        f_hi = np.where(~below & (side == -1), 0.5 * f_hi, f_hi)
        side = np.where(below, 1, -1).astype(np.int8)
    denom = f_lo - f_hi
    s = np.where(denom > 0, (s_lo * -f_hi + s_hi * f_lo) / np.where(denom > 0, denom, 1.0), 0.5 * (s_lo + s_hi))
    s = np.where(found, s, np.nan)
    out[down] = np.column_stack([C[0] + s * Dx, C[1] + s * Dy, C[2] + s * Dz])
    return out


def pixels_to_world_on_surface(camera: Camera, uv, height: HeightGrid | HeightFn, *, z_max_mm: float | None = None,
                               z_min_mm: float | None = None) -> np.ndarray:
    """Back-project pixels (N, 2) onto the surface ``z = h(x, y)``: world points (N, 3) in mm, NaN if none.

    Parameters
    ----------
    camera : Camera
    uv : ndarray of shape (N, 2)
        Pixels (u right, v down).
    height : HeightGrid or callable
        The surface; a callable needs ``z_max_mm`` (and ``z_min_mm`` if below 0).
    """
    if z_max_mm is None:
        if not isinstance(height, HeightGrid):
            raise ParameterError("z_max_mm", "is needed with a height function")
        z_max_mm = height.z_max
    if z_min_mm is None:
        z_min_mm = height.z_min if isinstance(height, HeightGrid) else 0.0
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    out = np.full((len(uv), 3), np.nan)
    ok = np.all(np.isfinite(uv), axis=1)
    if ok.any():
        o, D = pixel_rays(camera, uv[ok])
        out[ok] = rays_to_surface(o, D, height, z_max_mm=z_max_mm, z_min_mm=z_min_mm)
    return out


def in_surface_components(U_x, U_y, h_x, h_y) -> tuple[np.ndarray, np.ndarray]:
    """In-surface components along the local slope: ``(U_x sqrt(1 + h_x^2), U_y sqrt(1 + h_y^2))``.

    A grain moving with the horizontal velocity ``(U_x, U_y)`` on the surface
    ``z = h(x, y)`` has the velocity ``U_x (1, 0, h_x) + U_y (0, 1, h_y)``; its
    components along the unit tangents of the surface's x and y lines are
    the arc lengths per second along them.

    Examples
    --------
    >>> [float(c) for c in in_surface_components(3.0, 0.0, 4.0 / 3.0, 0.0)]  # 3 mm/s across a 53 deg slope
    [5.0, 0.0]
    """
    U_x, U_y = np.asarray(U_x, dtype=np.float64), np.asarray(U_y, dtype=np.float64)
    return U_x * np.sqrt(1.0 + np.asarray(h_x) ** 2), U_y * np.sqrt(1.0 + np.asarray(h_y) ** 2)


def default_world_grid(field: PivField, camera: Camera, height: HeightGrid, *, step_mm: float | None = None,
                       x_min_mm: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A world grid (x, y) covering the unmasked windows, at about their spacing.

    The window centres are back-projected onto the surface; the grid spans
    their x (from ``x_min_mm``, the blade by default) and y ranges, with the
    median distance between neighbouring centres (rounded to 0.5 mm) as step.

    Returns
    -------
    x, y : ndarray of shape (nx,), (ny,), mm
    """
    X, Y = np.meshgrid(field.x, field.y)
    keep = ~field.masked
    if not keep.any():
        raise ParameterError("field", "every window is masked: nothing to put on a world grid")
    P = pixels_to_world_on_surface(camera, np.column_stack([X.ravel(), Y.ravel()]), height).reshape(X.shape + (3,))
    if step_mm is None:
        dx = np.linalg.norm(np.diff(P, axis=1), axis=2)[keep[:, 1:] & keep[:, :-1]]
        dy = np.linalg.norm(np.diff(P, axis=0), axis=2)[keep[1:, :] & keep[:-1, :]]
        d = np.concatenate([dx.ravel(), dy.ravel()])
        d = d[np.isfinite(d)]
        step_mm = max(0.5 * round(float(np.median(d)) / 0.5), 0.5) if len(d) else 5.0
    if not step_mm > 0:
        raise ParameterError("step_mm", f"must be positive, got {step_mm}")
    pts = P[keep]
    pts = pts[np.all(np.isfinite(pts), axis=1) & (pts[:, 0] >= x_min_mm)]
    if len(pts) == 0:
        raise ParameterError("field", f"no unmasked window sees the surface at x >= {x_min_mm:g} mm")
    x0 = max(x_min_mm, step_mm * math.ceil(pts[:, 0].min() / step_mm))
    y0 = step_mm * math.ceil(pts[:, 1].min() / step_mm)
    check_grid((x0, float(pts[:, 0].max())), (y0, float(pts[:, 1].max())), step_mm, "step_mm")
    x = np.arange(x0, pts[:, 0].max() + 1e-9, step_mm)
    y = np.arange(y0, pts[:, 1].max() + 1e-9, step_mm)
    return x, y


#: Bytes a world-grid node costs while the velocities are mapped onto it (its arrays and temporaries).
GRID_NODE_BYTES = 256


def check_grid(x_range, y_range, step_mm: float, param: str) -> None:
    """Refuse a world grid whose extent over its step would not fit in memory, before it is made.

    Parameters
    ----------
    x_range, y_range : (float, float)
        The grid's extent (mm).
    step_mm : float
        Its spacing (mm).
    param : str
        The parameter to name (``step_mm``, ``x_range``...).

    Raises
    ------
    ParameterError
        ``PARAM: a world grid of NX x NY points would need ... of memory``.
    """
    nx = (float(x_range[1]) - float(x_range[0])) / step_mm + 1
    ny = (float(y_range[1]) - float(y_range[0])) / step_mm + 1
    check_allocation(nx * ny * GRID_NODE_BYTES, param, what=f"a world grid of {nx:.3g} x {ny:.3g} points at {step_mm:g} mm")


def window_velocities(field: PivField, camera: Camera, height: HeightGrid, *, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The world velocity of every window: its centre's surface point and ``(E - S) / dt_s``.

    ``S`` and ``E`` are the surface points of the centre minus and plus half the
    displacement (the displacement is that of the centre, half-way in time).
    Measured heights are best given smoothed over the windows' footprint
    (:func:`window_footprint_mm`, :meth:`HeightGrid.smoothed`).

    Returns
    -------
    M : ndarray of shape (ny, nx, 3)
        Surface points of the window centres, mm (NaN where the ray misses).
    V : ndarray of shape (ny, nx, 3)
        Velocities, mm/s (NaN where masked).
    """
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ParameterError("dt_s", f"must be positive, got {dt_s}")
    X, Y = np.meshgrid(field.x, field.y)
    c = np.column_stack([X.ravel(), Y.ravel()])
    d = np.column_stack([field.u.ravel(), field.v.ravel()])
    M = pixels_to_world_on_surface(camera, c, height)
    S = pixels_to_world_on_surface(camera, c - 0.5 * d, height)
    E = pixels_to_world_on_surface(camera, c + 0.5 * d, height)
    shape = X.shape + (3,)
    return M.reshape(shape), ((E - S) / dt_s).reshape(shape)


def window_footprint_mm(field: PivField, camera: Camera, height: HeightGrid) -> float:
    """The size of an interrogation window on the surface, mm (median over the windows; NaN if none is seen).

    The spacing of neighbouring window centres' surface points times
    ``window_px / (window_px - overlap_px)``.
    """
    X, Y = np.meshgrid(field.x, field.y)
    M = pixels_to_world_on_surface(camera, np.column_stack([X.ravel(), Y.ravel()]), height).reshape(X.shape + (3,))
    with np.errstate(invalid="ignore"):
        steps = [np.linalg.norm(np.diff(M, axis=a), axis=2).ravel() for a in (0, 1) if M.shape[a] > 1]
    steps = np.concatenate(steps) if steps else np.array([np.nan])
    if not np.isfinite(steps).any():
        return math.nan
    return float(np.nanmedian(steps)) * field.window_px / max(field.window_px - field.overlap_px, 1)


def _barycentric(P: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (N, 3) of points P (N, 2) in triangles A, B, C (N, 2 each); NaN if degenerate."""
    v0, v1, v2 = B - A, C - A, P - A
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    with np.errstate(divide="ignore", invalid="ignore"):
        wb = np.where(np.abs(den) > 1e-12, (d11 * d20 - d01 * d21) / den, np.nan)
        wc = np.where(np.abs(den) > 1e-12, (d00 * d21 - d01 * d20) / den, np.nan)
    return np.column_stack([1.0 - wb - wc, wb, wc])


def world_velocity(field: PivField, camera: Camera, height: HeightGrid, *, dt_s: float, x_mm, y_mm,
                   visibility_tol_mm: float = 0.5, max_edge_factor: float = 3.0) -> SurfaceVelocity:
    """The surface velocity of a :class:`PivField` on a world grid.

    Every window gives a velocity at its centre's surface point
    (:func:`window_velocities`).  Every node ``P = (x, y, h(x, y))`` of the grid
    is projected into the image (hidden, NaN, when the ray through its pixel
    meets the surface more than ``visibility_tol_mm`` away from it, or when it
    is outside the image); the cell of window centres around its pixel, cut
    into two triangles, gives three windows, and the node's velocity is
    interpolated linearly between their velocities *in world coordinates*
    (barycentric in x, y), exact for a velocity linear in x and y such as the
    table's rotation even where the perspective and the surface make the
    image displacements vary non-linearly.  NaN next to a masked window and
    where a triangle's corners lie more than ``max_edge_factor`` times the
    median spacing of the window centres apart on the surface (an occlusion
    edge between them).

    Parameters
    ----------
    field : PivField
    camera : Camera
    height : HeightGrid
    dt_s : float
        Time between the two frames, s.
    x_mm, y_mm : ndarray of shape (nx,), (ny,)
        The world grid (mm), e.g. from :func:`default_world_grid`.

    Returns
    -------
    SurfaceVelocity
    """
    xg = np.asarray(x_mm, dtype=np.float64).ravel()
    yg = np.asarray(y_mm, dtype=np.float64).ravel()
    if len(xg) == 0 or len(yg) == 0:
        raise ParameterError("x_mm", "the world grid is empty")
    M, Vw = window_velocities(field, camera, height, dt_s=dt_s)
    X, Y = np.meshgrid(xg, yg)
    Z = height(X, Y)
    nodes = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    p = project_points(camera, nodes)
    W, H = camera.image_size
    inside = np.all(np.isfinite(p), axis=1) & (p[:, 0] >= 0) & (p[:, 0] <= W - 1) & (p[:, 1] >= 0) & (p[:, 1] <= H - 1)
    seen = pixels_to_world_on_surface(camera, np.where(inside[:, None], p, np.nan), height)
    with np.errstate(invalid="ignore"):
        visible = inside & (np.linalg.norm(seen - nodes, axis=1) < visibility_tol_mm)
    # the cell of window centres around each node's pixel, and the triangle of it that holds the pixel
    ny, nx = field.u.shape
    sx = field.x[1] - field.x[0] if nx > 1 else 1.0
    sy = field.y[1] - field.y[0] if ny > 1 else 1.0
    fi = np.where(visible, (p[:, 1] - field.y[0]) / sy, -1.0)
    fj = np.where(visible, (p[:, 0] - field.x[0]) / sx, -1.0)
    within = visible & (fi >= 0) & (fi <= ny - 1) & (fj >= 0) & (fj <= nx - 1) & (nx > 1) & (ny > 1)
    i0 = np.clip(np.floor(fi).astype(int), 0, max(ny - 2, 0))
    j0 = np.clip(np.floor(fj).astype(int), 0, max(nx - 2, 0))
    ti, tj = fi - i0, fj - j0
    upper = (ti + tj) <= 1.0  # triangle (i0, j0), (i0, j0+1), (i0+1, j0); else (i0+1, j0+1), (i0+1, j0), (i0, j0+1)
    ia = np.where(upper, i0, i0 + 1)
    ja = np.where(upper, j0, j0 + 1)
    ib, jb = np.where(upper, i0, i0 + 1), np.where(upper, j0 + 1, j0)
    ic, jc = np.where(upper, i0 + 1, i0), np.where(upper, j0, j0 + 1)
    ia, ib, ic = (np.clip(k, 0, ny - 1) for k in (ia, ib, ic))
    ja, jb, jc = (np.clip(k, 0, nx - 1) for k in (ja, jb, jc))
    A, B, C = M[ia, ja, :2], M[ib, jb, :2], M[ic, jc, :2]
    w = _barycentric(nodes[:, :2], A, B, C)
    # a triangle stretched across an occlusion edge (its corners far apart on the surface) gives nothing
    with np.errstate(invalid="ignore"):
        spacing = np.concatenate([np.linalg.norm(np.diff(M, axis=0), axis=2).ravel(), np.linalg.norm(np.diff(M, axis=1), axis=2).ravel()])
        spacing = float(np.nanmedian(spacing)) if np.isfinite(spacing).any() else np.inf
        edge = np.maximum.reduce([np.linalg.norm(B - A, axis=1), np.linalg.norm(C - A, axis=1), np.linalg.norm(C - B, axis=1)])
        within &= edge < max_edge_factor * spacing
    Vel = w[:, 0:1] * Vw[ia, ja] + w[:, 1:2] * Vw[ib, jb] + w[:, 2:3] * Vw[ic, jc]
    good = (w[:, 0] * field.valid[ia, ja] + w[:, 1] * field.valid[ib, jb] + w[:, 2] * field.valid[ic, jc])
    near = np.argmax(w, axis=1)
    s2n_c = np.stack([field.s2n[ia, ja], field.s2n[ib, jb], field.s2n[ic, jc]], axis=1)[np.arange(len(w)), near]
    use = within & np.all(np.isfinite(Vel), axis=1)
    Vel[~use] = np.nan
    shape = X.shape
    U_x, U_y, U_z = (Vel[:, k].reshape(shape) for k in range(3))
    speed = np.sqrt(U_x**2 + U_y**2 + U_z**2)
    h_x, h_y = height.slopes(X, Y)
    Us_x, Us_y = in_surface_components(U_x, U_y, h_x, h_y)
    valid = (use & (good > 0.5)).reshape(shape)
    s2n = np.where(use, s2n_c, np.nan).reshape(shape)
    return SurfaceVelocity(xg, yg, U_x, U_y, U_z, speed, Us_x, Us_y, Z, s2n, valid, float(dt_s))


# ---------------------------------------------------------------------------
# heights
# ---------------------------------------------------------------------------


def heights_from_profiles(x, time, h, y, *, t: float) -> HeightGrid:
    """The surface at time ``t`` from laser profiles (``profiles.h5``: h(time, x) at y(time)).

    A single laser position (all y within 1e-6 mm): the profile nearest in
    time, taken as uniform along y.  A traverse: for every distinct y (bins of
    half the median step) the profile nearest in time to ``t``, 0 outside the
    swept y range.  A gap inside a profile (the line lost over a few grains)
    is bridged linearly along x, the unseen strip between the blade (x = 0) and
    a profile's first seen point is held at that point's height; NaN heights
    beyond a profile's last seen point (and behind the blade) count as 0 (the layer).

    Parameters
    ----------
    x : ndarray of shape (nx,), mm
    time : ndarray of shape (nt,), s
    h : ndarray of shape (nt, nx), mm
    y : ndarray of shape (nt,), mm
    t : float
        Time of the surface wanted, s.
    """
    x = np.asarray(x, dtype=np.float64)
    time = np.asarray(time, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64).reshape(len(time), len(x))
    y = np.asarray(y, dtype=np.float64).reshape(len(time))
    if len(time) == 0:
        raise ParameterError("time", "no profiles")
    ok = np.isfinite(time) & np.isfinite(y)
    if not ok.any():
        raise ParameterError("time", "no profile has a finite time and y")
    time, h, y = time[ok], h[ok], y[ok]
    if np.ptp(y) <= 1e-6:
        k = int(np.argmin(np.abs(time - t)))
        return HeightGrid(x, np.array([float(y[k])]), _bridge_gaps(x, h[k])[None, :])
    steps = np.abs(np.diff(y))
    steps = steps[steps > 1e-6]
    bin_mm = 0.5 * float(np.median(steps)) if len(steps) else 1.0
    keys = np.round(y / bin_mm).astype(np.int64)
    rows_y, rows_h = [], []
    for key in np.unique(keys):
        idx = np.flatnonzero(keys == key)
        k = idx[np.argmin(np.abs(time[idx] - t))]
        rows_y.append(y[k])
        rows_h.append(_bridge_gaps(x, h[k]))
    order = np.argsort(rows_y)
    return HeightGrid(x, np.asarray(rows_y)[order], np.asarray(rows_h)[order])


def _bridge_gaps(x: np.ndarray, h: np.ndarray) -> np.ndarray:
    """``h`` (nx,) with its NaN between the first and last finite values interpolated linearly along ``x``, and
    those between the blade face (x = 0) and the first finite value held at that value.

    The extraction leaves the few mm at the blade unmeasured where the blade's
    own line and the stripe's blur meet (issue 20): the dune fills them, and
    counting them as the layer would put a cliff beside the blade that the
    windows' footprint averaging (:meth:`HeightGrid.smoothed`) spreads over the
    first windows.
    """
    seen = np.isfinite(h)
    if seen.sum() < 2:
        return h
    first, last = np.flatnonzero(seen)[[0, -1]]
    out = h.copy()
    k = np.arange(len(h))
    inner = ~seen & (k > first) & (k < last)
    out[inner] = np.interp(x[inner], x[seen], h[seen])
    out[(k < first) & (x >= 0.0)] = h[first]
    return out
