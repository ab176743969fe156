"""The ``extract`` driver: frames of a laser line -> heights h(time, x) in ``profiles.h5``.

Scripts call :func:`extract`; the command line (``profilometry extract``) is a
thin layer over it.  Per frame (:class:`LineExtractor`): the laser signal
(colour excess, reference and local background removed) inside the search
band predicted by the rig (only its rows and columns are touched), the
sub-pixel centre per column (or row), undistorted through a per-pixel table of
the band and intersected with the laser sheet (shifted along y by the
traverse), and the edge-preserving speckle smoothing onto the x grid.  Frames
are read in the calling thread and processed in a small thread pool (OpenCV,
NumPy and the JPEG decoder release the GIL), or, for long sources, in worker
processes (forked from a server that imported this module once), a few frames
per task; an MJPG video's frames are handed over still compressed and decoded
in the workers, and only down to the search band's last row, so that decoding,
the largest cost, uses every core and is done only where it is needed.  A bounded number of frames is in flight, so memory
stays at a few frames whatever the video's length; rows are written in chunks
to a partial file that ``resume=True`` continues, renamed onto the output
when complete.  Frame times are ``index / fps - t0``, or a frames log's
capture times (:mod:`profilometry.io.sources`).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import sys
import threading
import time as _time
from collections import deque
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.ndimage import median_filter

from profilometry.core.errors import InputError
from profilometry.core.files import progress, require_file
from profilometry.core.geometry import intersect_rays_plane, pixels_to_normalized, project_points
from profilometry.core.rig import Rig
from profilometry.extract.line import METHODS, band_mask, detect_line, estimate_sigma, subpixel_com
from profilometry.extract.signal import laser_signal, reference_background, remove_local_background
from profilometry.extract.triangulate import (
    SearchBand,
    line_pixels,
    pixels_to_sheet,
    search_band,
    sheet_y_at_origin,
    shifted_sheet,
    smooth_resample,
)
from profilometry.io.frames import read_frame_column
from profilometry.io.profiles import ProfileWriter
from profilometry.io.rig import load_rig, rig_json
from profilometry.io.sources import FrameSource, VideoSource, decode_jpeg, decode_jpeg_rows, open_source

__all__ = ["LineExtractor", "ExtractResult", "extract", "plain_baseline", "drop_blade_points", "read_traverse", "traverse_offsets", "parse_meta",
           "DEFAULT_METHOD", "DEFAULT_SMOOTH_MM", "DEFAULT_SMOOTH_DEGREE", "auto_smooth_mm",
           "smooth_degree_for"]

#: default sub-pixel detector, chosen by the error measured on rendered speckled frames (see profilometry.extract.line)
DEFAULT_METHOD = "com"
#: default speckle-smoothing window along the line: "auto" = 0.3 of the dune's visible extent in x,
#: between AUTO_SMOOTH_MIN_MM and MAX_SMOOTH_MM (edge-preserving; see triangulate.smooth_resample)
DEFAULT_SMOOTH_MM = "auto"
#: the largest automatic window, mm: on the benchmark's large dune, parabolas over 32 mm gave the lowest error
MAX_SMOOTH_MM = 32.0
AUTO_SMOOTH_FRACTION = 0.3
AUTO_SMOOTH_MIN_MM = 4.0
#: degree of the local polynomials of the speckle smoothing: None = automatic, parabolas (2) for windows of at least
#: PARABOLA_MIN_MM, straight lines (1) for shorter ones (a parabola over a few mm is only noisier)
DEFAULT_SMOOTH_DEGREE = None
PARABOLA_MIN_MM = 12.0


def auto_smooth_mm(x, z, *, fraction: float = AUTO_SMOOTH_FRACTION, lo: float = AUTO_SMOOTH_MIN_MM,
                   hi: float = MAX_SMOOTH_MM, flat_mm: float = 2.0) -> float:
    """The automatic smoothing window for one profile, mm.

    A fixed window in mm is too wide for a small dune (it rounds the front
    off and biases theta_M) and needlessly narrow for a large one, so the
    window is ``fraction`` of the dune's visible extent (from the first point
    to the last one above a tenth of the profile's height), clipped to
    ``[lo, hi]``; a profile with nothing above ``flat_mm`` (the flat layer)
    gets ``hi``.

    Parameters
    ----------
    x, z : ndarray of shape (n,)
        Raw line points in world mm (NaN where none).

    Returns
    -------
    float
        Window, mm.
    """
    x = np.asarray(x, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(z)
    if ok.sum() < 10:
        return float(hi)
    order = np.argsort(x[ok])
    xx, zz = x[ok][order], z[ok][order]

    top = float(np.max(median_filter(zz, size=5, mode="nearest")))  # a robust maximum: lone outliers do not count
    if top < flat_mm:
        return float(hi)
    extent = float(xx[zz > 0.1 * top].max() - max(xx.min(), 0.0))
    return float(np.clip(fraction * extent, lo, hi))


def smooth_degree_for(smooth_mm: float, smooth_degree: int | None = None) -> int:
    """The smoothing's polynomial degree: ``smooth_degree`` if given, else 2 for ``smooth_mm >= PARABOLA_MIN_MM``, else 1."""
    if smooth_degree is None:
        return 2 if float(smooth_mm) >= PARABOLA_MIN_MM else 1
    return int(smooth_degree)


class LineExtractor:
    """Everything needed to turn one frame into one height profile.

    Parameters
    ----------
    rig : Rig
    x_grid : ndarray of shape (nx,)
        Output x grid, mm.
    z_range : (float, float)
        Expected heights (mm) that set the search band.
    method : {"com", "gauss", "steger"}
        Sub-pixel detector.
    smooth_mm : float or "auto"
        Speckle-smoothing window along the line (mm); 0 = none; "auto"
        (default): per profile, see :func:`auto_smooth_mm`.
    smooth_degree : {1, 2} or None
        Degree of the local polynomials of the smoothing
        (:func:`~profilometry.extract.triangulate.smooth_resample`); with 1 a window
        of about 10 mm gives the same noise as 32 mm with 2, but rounds curved
        profiles off.  None (default): 2 for windows of at least 12 mm, else 1.
    line_sigma_px : float, optional
        Stripe sigma across the line (px); estimated from the first frame when None.
    background : {"local", "none"}
        Remove each profile's lower envelope (tinted ambient light, moving texture).
    reference : ndarray, optional
        Reference frame (the flat layer before the dune arrives).
    margin_px : int
        Extra pixels around the predicted band.
    """

    def __init__(self, rig: Rig, x_grid, *, z_range=(-5.0, 150.0), method: str = DEFAULT_METHOD, smooth_mm: float | str = DEFAULT_SMOOTH_MM,
                 line_sigma_px: float | None = None, background: str = "local", reference: np.ndarray | None = None, margin_px: int = 10,
                 smooth_degree: int | None = DEFAULT_SMOOTH_DEGREE):
        if method not in METHODS:
            raise InputError(f"--method: must be one of {', '.join(METHODS)}, got {method!r}")
        if background not in ("local", "none"):
            raise InputError(f"--background: must be 'local' or 'none', got {background!r}")
        self.smooth_auto = isinstance(smooth_mm, str)
        if self.smooth_auto:
            if smooth_mm != "auto":
                raise InputError(f"--smooth-mm: must be 'auto' or a number of mm >= 0, got {smooth_mm!r}")
            smooth_mm = MAX_SMOOTH_MM
        if not smooth_mm >= 0:
            raise InputError(f"--smooth-mm: must be >= 0, got {smooth_mm}")
        self._user_degree = smooth_degree
        if line_sigma_px is not None and not line_sigma_px > 0:
            raise InputError(f"--line-sigma: must be positive, got {line_sigma_px}")
        if smooth_degree not in (None, 1, 2):
            raise InputError(f"--smooth-degree: must be 1 or 2, got {smooth_degree!r}")
        self.smooth_degree = smooth_degree_for(smooth_mm, smooth_degree)
        self.rig = rig
        self.camera = rig.camera
        self.x_grid = np.asarray(x_grid, dtype=np.float64)
        self.x_range = (float(self.x_grid[0]), float(self.x_grid[-1]))
        self.z_range = (float(z_range[0]), float(z_range[1]))
        self.method = method
        self.smooth_mm = float(smooth_mm)
        self.background = background
        self.margin_px = int(margin_px)
        self.line_sigma_px = line_sigma_px
        self._bands: dict[float, SearchBand] = {}
        self._masks: dict = {}
        self._tables: dict = {}
        self.weight_power = 0.0
        self._decode_buffers = threading.local()
        self._ref = None
        if reference is not None:
            W, H = self.camera.image_size
            if reference.shape[:2] != (H, W):
                raise InputError(f"--reference: image is {reference.shape[1]}x{reference.shape[0]}, the rig's image_size is {W}x{H}")
            self._ref = reference
            self._ref_bg: dict[int, np.ndarray] = {}

    # -- set-up -----------------------------------------------------------
    def band(self, y_offset: float = 0.0) -> SearchBand:
        """The search band for a traverse offset (cached)."""
        key = round(float(y_offset), 3)
        b = self._bands.get(key)
        if b is None:
            sheet = shifted_sheet(self.rig.laser_plane, key)
            b = search_band(self.camera, sheet, x_range=self.x_range, z_range=self.z_range, margin_px=self.margin_px)
            self._bands[key] = b
        return b

    @property
    def smooth_px(self) -> float:
        s = self.line_sigma_px if self.line_sigma_px is not None else 1.7
        return float(np.clip(s, 1.0, 4.0))

    def _stripe_length(self) -> int:
        return int(2 * np.ceil(6 * self.smooth_px) + 1)

    def prepare(self, frame: np.ndarray, y_offset: float = 0.0) -> None:
        """Estimate the stripe's sigma from one frame (when not given)."""
        if self.line_sigma_px is not None:
            return
        S, b = self._signal(frame, y_offset, 1.5)
        S = S.astype(np.float32)
        sm = cv2.GaussianBlur(S, (0, 0), sigmaX=1.5, borderType=cv2.BORDER_REPLICATE)
        c0, c1 = self._span(b)
        fit = detect_line(S, lo=(b.lo - b.start)[c0:c1], hi=(b.hi - b.start)[c0:c1], method="com", smooth_px=1.5, smoothed=sm)
        ok = fit.peak >= 0
        s = estimate_sigma(sm, fit.peak, ok, 1.5)
        self.line_sigma_px = float(s) if s is not None else 1.7

    def _reference_bg(self, axis: int, length: int) -> np.ndarray:
        """The reference's signal with its own laser line (on the flat layer, z = 0) removed.

        Near the predicted layer line the reference is replaced by its lower
        envelope (:func:`~profilometry.extract.signal.reference_background`); elsewhere it
        is kept as it is, so that small fixed features (a reflection, hot pixels)
        are subtracted from every frame.
        """
        bg = self._ref_bg.get(axis)
        if bg is None:
            raw = laser_signal(self._ref, self.rig.laser_colour)
            env = reference_background(self._ref, self.rig.laser_colour, axis=axis, length=length)
            W, H = self.camera.image_size
            xs = np.linspace(self.x_range[0], self.x_range[1], 400)
            n = self.rig.laser_plane.normal
            pts = np.column_stack([xs, (self.rig.laser_plane.d - n[0] * xs) / n[1], np.zeros_like(xs)])
            uv = project_points(self.camera, pts)
            uv = uv[np.isfinite(uv).all(axis=1)]
            near = np.zeros((H, W), np.uint8)
            if len(uv) >= 2:
                uv = np.clip(uv, -4 * max(W, H), 5 * max(W, H))
                cv2.polylines(near, [np.rint(uv * 16).astype(np.int32).reshape(-1, 1, 2)], False, 1,
                              thickness=int(2 * np.ceil(3 * self.smooth_px) + 1), lineType=cv2.LINE_8, shift=4)
            bg = np.where(near > 0, env, raw).astype(np.float32)
            self._ref_bg[axis] = bg
        return bg

    @staticmethod
    def _span(b: SearchBand) -> tuple[int, int]:
        """The range of columns (axis 0) or rows (axis 1) that the band crosses: only those are processed."""
        cov = np.flatnonzero(b.covered)
        return (int(cov[0]), int(cov[-1]) + 1) if len(cov) else (0, 0)

    def _signal(self, frame: np.ndarray, y_offset: float, smooth_px: float):
        b = self.band(y_offset)
        c0, c1 = self._span(b)
        roi = frame[b.start:b.stop, c0:c1] if b.axis == 0 else frame[c0:c1, b.start:b.stop]
        u8 = roi.dtype == np.uint8
        S = laser_signal(roi, self.rig.laser_colour, dtype=np.uint8 if u8 else np.float32)
        length = int(2 * np.ceil(6 * smooth_px) + 1)
        if self._ref is not None:
            bg = self._reference_bg(b.axis, length)
            bg = bg[b.start:b.stop, c0:c1] if b.axis == 0 else bg[c0:c1, b.start:b.stop]
            if u8:
                S = cv2.subtract(S, np.ascontiguousarray(np.clip(np.rint(bg), 0, 255).astype(np.uint8)))
            else:
                S = np.maximum(S - bg, 0.0, dtype=np.float32)
        if self.background == "local":
            S = remove_local_background(S, axis=b.axis, length=length)
        if b.axis == 1:
            S = np.ascontiguousarray(S.T)
        return S, b

    def _mask(self, b: SearchBand, shape) -> np.ndarray:
        key = (id(b), shape)
        m = self._masks.get(key)
        if m is None:
            c0, c1 = self._span(b)
            m = (band_mask(shape, (b.lo - b.start)[c0:c1], (b.hi - b.start)[c0:c1]).astype(np.uint8) * 255)
            self._masks[key] = m
        return m

    #: node spacing (px) of the undistortion table along the search axis, and node rows filled at a time
    _GRID_STEP = 6
    _GRID_BLOCK = 5

    def _grid(self, axis: int, first: float, last: float) -> np.ndarray:
        """Undistorted normalized coordinates of every column (or row) at nodes every ``_GRID_STEP`` px along the search axis.

        Shape (n_nodes, n_other, 2), indexed by (node along the search axis,
        column or row across it): node ``q`` is at ``(q - 1) * _GRID_STEP`` px
        (one node beyond each edge of the image, for the cubic interpolation
        there).  Node rows around ``first..last`` (px) are filled, lazily in
        blocks, so a frame touches only the rows its line visits and a
        traverse, whose band moves, fills each once.  Sub-pixel line positions
        are undistorted by cubic interpolation between the nodes along the
        search axis (:meth:`_undistort`) instead of OpenCV's iterative
        inversion per point and frame: the distortion is smooth, so the error
        stays below 1e-3 px even for strong distortion (tested), and the table
        costs 1/6 of a per-pixel one to build (each worker process builds its own).
        """
        W, H = self.camera.image_size
        n_search, n_other = (H, W) if axis == 0 else (W, H)
        s = self._GRID_STEP
        entry = self._tables.get(axis)
        if entry is None:
            ns = -(-(n_search - 1) // s) + 3
            nb = -(-ns // self._GRID_BLOCK)
            entry = (np.empty((ns, n_other, 2)), np.zeros(nb, dtype=bool))
            self._tables[axis] = entry
        table, filled = entry
        B = self._GRID_BLOCK
        ns = table.shape[0]
        k0 = int(np.clip(np.floor(first / s), 0, ns - 1)) // B
        k1 = int(np.clip(np.floor(last / s) + 3, 0, ns - 1)) // B
        for k in range(k0, k1 + 1):
            if filled[k]:
                continue
            rows = (np.arange(k * B, min((k + 1) * B, ns), dtype=np.float64) - 1.0) * s
            ss, oo = np.meshgrid(rows, np.arange(n_other, dtype=np.float64), indexing="ij")
            uv = np.column_stack([oo.ravel(), ss.ravel()]) if axis == 0 else np.column_stack([ss.ravel(), oo.ravel()])
            table[k * B:k * B + len(rows)] = pixels_to_normalized(self.camera, uv).reshape(len(rows), n_other, 2)
            filled[k] = True
        return table

    def _undistort(self, axis: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Normalized undistorted coordinates (n, 2) of pixels at ``i`` (along the search axis, sub-pixel) and integer ``j`` (across it).

        ``i`` must lie inside the image (0 .. size - 1).  Catmull-Rom cubic
        interpolation between the table's nodes along the search axis.
        """
        s = float(self._GRID_STEP)
        i = np.asarray(i, float)
        j = np.asarray(j, np.int64)
        T = self._grid(axis, float(np.min(i)), float(np.max(i)))
        ns, no = T.shape[:2]
        a = i / s + 1.0
        a0 = np.clip(np.floor(a).astype(np.int64), 1, ns - 3)
        t = a - a0
        t2, t3 = t * t, t * t * t
        w = 0.5 * np.column_stack([-t3 + 2 * t2 - t, 3 * t3 - 5 * t2 + 2, -3 * t3 + 4 * t2 + t, t3 - t2])
        flat = T.reshape(-1, 2)
        idx = (a0[:, None] + np.arange(-1, 3)) * no + j[:, None]  # (n, 4) rows of the flat table
        return np.column_stack([np.einsum("nk,nk->n", flat[idx, 0], w), np.einsum("nk,nk->n", flat[idx, 1], w)])

    def _to_sheet(self, pos: np.ndarray, b: SearchBand, sheet) -> np.ndarray:
        """World points (n, 3) of per-column positions ``pos`` (band coordinates, NaN where none) of the span."""
        c0, _ = self._span(b)
        out = np.full((len(pos), 3), np.nan)
        ok = np.isfinite(pos)
        if not ok.any():
            return out
        W, H = self.camera.image_size
        n_search = H if b.axis == 0 else W
        j = np.flatnonzero(ok) + c0
        i = np.clip(pos[ok] + b.start, 0.0, n_search - 1.0)
        xy = self._undistort(b.axis, i, j)
        D = np.column_stack([xy, np.ones(len(xy))]) @ self.camera.R
        out[ok] = intersect_rays_plane(self.camera.centre, D, sheet)
        return out

    # -- one frame ----------------------------------------------------------
    def rows_needed(self, y_offset: float = 0.0) -> int:
        """How many rows from the top of a frame the extraction reads (the search band's last row + 1)."""
        b = self.band(y_offset)
        if b.axis == 0:
            return int(b.stop)
        return self._span(b)[1]

    def decode(self, data: np.ndarray, y_offset: float = 0.0) -> np.ndarray | None:
        """Decode a compressed frame (JPEG bytes) only as far down as the search band reaches.

        The rows below the band are not decoded
        (:func:`~profilometry.io.sources.decode_jpeg_rows`; the image is a buffer
        of this thread's, decoded over by its next frame, and its rows below
        the band are left from earlier frames: only the band is read): on the benchmark's
        frames, whose band ends at 52 % of the height, decoding costs about
        40 % less (a band at the bottom of the image saves nothing: JPEG is
        coded from the top).  Falls back to decoding the whole frame; None
        when it cannot be decoded.
        """
        W, H = self.camera.image_size
        buf = getattr(self._decode_buffers, "frame", None)  # one per thread: a frame is used, then decoded over
        if buf is None or buf.shape != (H, W, 3):
            buf = self._decode_buffers.frame = np.empty((H, W, 3), np.uint8)
        img = decode_jpeg_rows(data, self.rows_needed(y_offset), out=buf)
        return img if img is not None else decode_jpeg(data)

    def check_frame(self, frame: np.ndarray, where: str) -> None:
        W, H = self.camera.image_size
        if frame.shape[0] != H or frame.shape[1] != W:
            raise InputError(f"{where}: frame is {frame.shape[1]}x{frame.shape[0]}, the rig's image_size is {W}x{H}")

    def line_points(self, frame: np.ndarray, y_offset: float = 0.0):
        """World points (n, 3) of the line (one per column or row; NaN where none) and their amplitudes (n,)."""
        S, b = self._signal(frame, y_offset, self.smooth_px)
        c0, c1 = self._span(b)
        n = len(b.lo)
        P = np.full((n, 3), np.nan)
        amp = np.full(n, np.nan)
        if c1 <= c0:
            return P, amp
        fit = detect_line(S, lo=(b.lo - b.start)[c0:c1], hi=(b.hi - b.start)[c0:c1], method=self.method, smooth_px=self.smooth_px,
                          mask=self._mask(b, S.shape))
        sheet = shifted_sheet(self.rig.laser_plane, y_offset)
        P[c0:c1] = self._to_sheet(fit.pos, b, sheet)
        amp[c0:c1] = fit.amplitude
        return P, amp

    def process(self, frame: np.ndarray, y_offset: float = 0.0):
        """One frame -> ``(h (nx,), amplitude (nx,), y)``: heights in mm on the x grid (NaN where no line)."""
        P, amp = self.line_points(frame, y_offset)
        P = drop_blade_points(P)
        window, degree = self.smooth_mm, self.smooth_degree
        if self.smooth_auto:
            window = auto_smooth_mm(P[:, 0], P[:, 2])
            degree = smooth_degree_for(window, self._user_degree)
        h, a = smooth_resample(P[:, 0], P[:, 2], self.x_grid, window_mm=window, degree=degree, values=amp,
                               weights=None if self.weight_power == 0 else amp**self.weight_power)
        return h.astype(np.float32), a.astype(np.float32), sheet_y_at_origin(shifted_sheet(self.rig.laser_plane, y_offset))


def drop_blade_points(P: np.ndarray, *, near_mm: float = 2.5, fit_mm: float = 10.0, tolerance_mm: float = 1.0) -> np.ndarray:
    """Set to NaN the points of the short line on the blade face (x ~ 0, above the dune's surface).

    Columns (or rows) near the blade can catch the sheet's line on the blade
    face instead of the dune.  Such points sit at x < ``near_mm`` and above
    the straight line fitted to the dune points in ``[near_mm, fit_mm]``,
    extrapolated, by more than ``tolerance_mm``.

    Parameters
    ----------
    P : ndarray of shape (n, 3)
        World points (mm); NaN rows are ignored.

    Returns
    -------
    ndarray of shape (n, 3)
        A copy with the blade points set to NaN.
    """
    P = np.array(P, dtype=np.float64, copy=True)
    x, z = P[:, 0], P[:, 2]
    ok = np.isfinite(x) & np.isfinite(z)
    near = ok & (x < near_mm)
    if not near.any():
        return P
    ref = ok & (x >= near_mm) & (x <= fit_mm)
    if ref.sum() >= 3:
        a, b = np.polyfit(x[ref], z[ref], 1)
        expect = a * x[near] + b
    else:
        expect = np.full(near.sum(), np.nanmedian(z[near]))
    bad = np.flatnonzero(near)[z[near] > expect + tolerance_mm]
    P[bad] = np.nan
    return P


def plain_baseline(frame: np.ndarray, rig: Rig, x_grid, *, y_offset: float = 0.0, half: int = 6):
    """The plain baseline of issue 4: full-frame colour excess, per-column centre of mass in
    +-``half`` px around the brightest pixel, the same triangulation, linear interpolation.

    Returns ``(h (nx,), amplitude (nx,))``.
    """
    S = laser_signal(frame, rig.laser_colour)
    idx = np.argmax(S, axis=0)
    amp = S[idx, np.arange(S.shape[1])]
    pos = subpixel_com(S, idx, half=half)
    pos = np.where(amp > 10, pos, np.nan)
    sheet = shifted_sheet(rig.laser_plane, y_offset)
    P = pixels_to_sheet(rig.camera, line_pixels(pos, 0), sheet)
    h, a = smooth_resample(P[:, 0], P[:, 2], np.asarray(x_grid, dtype=np.float64), window_mm=0.0, outlier_mad=0.0, values=amp)
    return h, a


def read_traverse(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a traverse CSV with columns ``frame,y_offset_mm`` -> (frames (n,), offsets (n,) mm), sorted."""
    p = require_file(path, "traverse file")
    f, o = read_frame_column(p, "y_offset_mm", what="a traverse file")
    if not len(f):
        raise InputError(f"{p}: no rows")
    order = np.argsort(f, kind="stable")
    if np.any(np.diff(f[order]) == 0):
        raise InputError(f"{p}: a frame is listed twice")
    if not np.all(np.isfinite(o)):
        raise InputError(f"{p}: y_offset_mm must be finite")
    return f[order], o[order]


def traverse_offsets(indices, traverse: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """y offsets (mm) of frame indices: linear between listed frames, held constant beyond them; 0 without a traverse."""
    idx = np.asarray(indices, dtype=np.float64)
    if traverse is None:
        return np.zeros_like(idx)
    f, o = traverse
    return np.interp(idx, f.astype(np.float64), o)


def parse_meta(items) -> dict:
    """``["material=sand", "mass_g=1000"]`` -> ``{"material": "sand", "mass_g": 1000}`` (numbers parsed)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise InputError(f"--meta: expected key=value, got {item!r}")
        k, v = item.split("=", 1)
        k = k.strip()
        if not k or not k.replace("_", "").isalnum():
            raise InputError(f"--meta: bad key {k!r} (letters, digits, _)")
        if k in ("format", "source", "rig", "software", "created"):
            raise InputError(f"--meta: key {k!r} is reserved")
        v = v.strip()
        try:
            out[k] = int(v)
        except ValueError:
            try:
                out[k] = float(v)
            except ValueError:
                out[k] = v
    return out


@dataclass
class ExtractResult:
    """What :func:`extract` did."""

    path: Path
    frames: int
    failed: list = field(default_factory=list)
    resumed_from: int = 0
    seconds: float = 0.0
    line_sigma_px: float = float("nan")


def _rig_digest(rig: Rig) -> str:
    """Digest of the rig's geometry (not of its creation time)."""
    cam = rig.camera
    parts = [cam.camera_matrix, cam.dist_coeffs, cam.rvec, cam.tvec, np.asarray(cam.image_size, float), rig.laser_plane.normal,
             np.asarray([rig.laser_plane.d])]
    h = hashlib.sha1(np.concatenate([np.ravel(p).astype(np.float64) for p in parts]).tobytes())
    h.update(rig.laser_colour.encode())
    return h.hexdigest()


def _file_digest(p: Path) -> str:
    h = hashlib.sha1()
    with open(p, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


#: sources with at least this many frames are processed in worker processes (true parallelism: the
#: per-profile work holds Python's GIL, so threads gave about 1.2 of 2 cores); shorter ones in threads,
#: which start at once
PROCESS_MIN_FRAMES = 600
_WORKER: dict = {}


def _in_daemon_process() -> bool:
    """True inside a daemonic process (e.g. a Dask worker), which may not start processes of its own."""

    return bool(mp.current_process().daemon)


def _worker_context():
    """The multiprocessing context of the worker processes.

    ``forkserver`` where the platform has it: its server imports this module
    once (about 0.4 s of CPU) and forks every worker from itself, where
    ``spawn`` would import it again in each worker; plain ``fork`` is avoided
    (OpenCV's thread pool does not survive it).  ``spawn`` elsewhere.
    """

    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload([__name__])
        return ctx
    return mp.get_context("spawn")


def _init_worker(kwargs: dict) -> None:
    cv2.setNumThreads(1)
    _WORKER["ex"] = LineExtractor(**kwargs)


def _extract_frame(ex: LineExtractor, fr, off: float, src_name: str):
    """One frame: decode (if compressed: only down to the search band), check its size, extract; None if undecodable."""
    img = fr.image if fr.image is not None or fr.encoded is None else ex.decode(fr.encoded, off)
    if img is None:
        return None
    ex.check_frame(img, f"{src_name} ({fr.name})")
    return ex.process(img, off)


def _work_in_process(batch, src_name: str):
    """:func:`_extract_frame` on a batch of ``(frame, offset)`` in a worker process, with its own extractor."""
    return [_extract_frame(_WORKER["ex"], fr, off, src_name) for fr, off in batch]


def _work_in_thread(ex: LineExtractor, batch, src_name: str):
    return [_extract_frame(ex, fr, off, src_name) for fr, off in batch]


#: frames per task handed to a worker process (fewer, larger messages between the processes)
PROCESS_BATCH = 4


def extract(
    source,
    rig,
    output,
    *,
    reference=None,
    fps: float | None = None,
    t0: float = 0.0,
    x_range=(0.0, 300.0),
    dx: float = 0.5,
    z_range=(-5.0, 150.0),
    traverse=None,
    meta: dict | None = None,
    method: str = DEFAULT_METHOD,
    smooth_mm: float | str = DEFAULT_SMOOTH_MM,
    line_sigma_px: float | None = None,
    background: str = "local",
    smooth_degree: int | None = DEFAULT_SMOOTH_DEGREE,
    resume: bool = False,
    quiet: bool = False,
    chunk: int = 32,
    threads: int = 2,
    max_frames: int | None = None,
) -> ExtractResult:
    """Extract height profiles from a video, image folder or glob into ``profiles.h5``.

    Parameters
    ----------
    source : str or path or FrameSource
        Video file, folder of images or glob pattern.
    rig : Rig or path
        The rig (or its ``rig.json``).
    output : path
        The profiles file (SPEC section 4).
    reference : path or ndarray, optional
        Reference frame: the flat layer before the dune arrives.
    fps : float, optional
        Frame rate (s^-1); the video's own rate when None (required for images,
        except a folder with a frames log, ``frames.csv`` of ``profilometry
        acquire``, whose ``t_capture_s`` then gives the frame times, with gaps
        where frames were dropped).
    t0 : float
        Time (s into the source) of t = 0.
    x_range : (float, float)
        x grid limits (mm), inclusive.
    dx : float
        x grid step (mm).
    z_range : (float, float)
        Expected heights (mm): sets the search band.
    traverse : path or (frames, offsets), optional
        Traverse CSV ``frame,y_offset_mm`` (SPEC section 7).
    meta : dict, optional
        Experiment metadata stored as root attributes.
    method, smooth_mm, smooth_degree, line_sigma_px, background
        See :class:`LineExtractor`.
    resume : bool
        Continue an interrupted run (its ``<output>.partial`` file).
    quiet : bool
        No progress bar.
    chunk : int
        Frames per write.
    threads : int
        Workers processing frames.  With two or more (and as many cores) an
        MJPG video's frames are decoded in the workers too; other sources are
        decoded in the calling thread.  Sources of ``PROCESS_MIN_FRAMES``
        frames or more use worker processes, shorter ones threads.  OpenCV's
        own threading is turned off meanwhile.
    max_frames : int, optional
        Stop after this many frames.

    Returns
    -------
    ExtractResult
    """
    t_start = _time.perf_counter()
    if not isinstance(rig, Rig):
        rig = load_rig(rig)
    src = source if isinstance(source, FrameSource) else open_source(source)
    if isinstance(src, VideoSource) and int(threads) >= 2 and (os.cpu_count() or 1) >= 2:
        # MJPG: the reading thread hands the compressed frames to the workers, which decode them
        # (cv2.imdecode, about FFmpeg's CPU time per frame) and process them: decoding, the largest cost,
        # then runs on all cores instead of one
        src.encoded = True
    try:
        x0, x1 = float(x_range[0]), float(x_range[1])
    except (TypeError, ValueError, IndexError):
        raise InputError(f"--x-range: expected two numbers, got {x_range!r}") from None
    if not (np.isfinite(x0) and np.isfinite(x1) and x1 > x0):
        raise InputError(f"--x-range: need X0 < X1, got {x0},{x1}")
    if not dx > 0 or dx > (x1 - x0):
        raise InputError(f"--dx: must be positive and below the x range, got {dx}")
    if not z_range[1] > z_range[0]:
        raise InputError(f"--z-range: need Z0 < Z1, got {z_range}")
    x_grid = x0 + dx * np.arange(int(np.floor((x1 - x0) / dx + 1e-9)) + 1)
    rate = fps if fps is not None else src.fps
    if rate is None:
        raise InputError(f"{src.name}: an image folder or glob has no frame rate; give --fps")
    if not rate > 0:
        raise InputError(f"--fps: must be positive, got {rate}")
    ref_img = None
    ref_digest = ""
    if reference is not None:
        if isinstance(reference, np.ndarray):
            ref_img = reference
            ref_digest = hashlib.sha1(np.ascontiguousarray(reference).tobytes()).hexdigest()
        else:
            rp = require_file(reference, "reference image")
            ref_img = cv2.imread(str(rp), cv2.IMREAD_COLOR)
            if ref_img is None:
                raise InputError(f"{rp}: reference image cannot be decoded")
            ref_digest = _file_digest(rp)
    trav = None
    trav_digest = ""
    if traverse is not None:
        if isinstance(traverse, (str, os.PathLike)):
            trav = read_traverse(traverse)
        else:
            trav = (np.asarray(traverse[0]), np.asarray(traverse[1], dtype=np.float64))
        trav_digest = hashlib.sha1(np.concatenate([trav[0].astype(np.float64), trav[1]]).tobytes()).hexdigest()
    ex = LineExtractor(rig, x_grid, z_range=z_range, method=method, smooth_mm=smooth_mm, line_sigma_px=line_sigma_px,
                       background=background, reference=ref_img, smooth_degree=smooth_degree)
    rj = rig_json(rig)
    src_path = Path(src.name)
    fingerprint = json.dumps({
        "source": str(src_path.resolve()) if src_path.exists() else src.name, "count": src.count,
        "rig": _rig_digest(rig), "x": [x0, x1, float(dx)], "z_range": list(map(float, z_range)),
        "fps": float(rate), "t0": float(t0), "method": method, "smooth_mm": smooth_mm if isinstance(smooth_mm, str) else float(smooth_mm), "smooth_degree": ex.smooth_degree, "line_sigma_px": line_sigma_px,
        "background": background, "reference": ref_digest, "traverse": trav_digest,
        "times": "" if src.times is None else hashlib.sha1(np.asarray(src.times, np.float64).tobytes()).hexdigest(),
    }, sort_keys=True)
    # the stripe width from the first decodable frame (always the same frame, so a resumed run matches)
    first = src.frames(0)
    try:
        for fr in first:
            img = fr.decoded()
            if img is not None:
                ex.check_frame(img, f"{src.name} ({fr.name})")
                ex.prepare(img, float(traverse_offsets([fr.index], trav)[0]))
                break
            if fr.index >= 50:
                break
    finally:
        first.close()
    src.failed.clear()
    attrs = {"source": str(src.name), "rig": rj, "extract_method": method, "extract_smooth_mm": smooth_mm if isinstance(smooth_mm, str) else float(smooth_mm),
             "extract_smooth_degree": "auto" if ex.smooth_auto and ex._user_degree is None else ex.smooth_degree,
             "extract_line_sigma_px": float(ex.line_sigma_px or np.nan), "fps": float(rate), "t0_s": float(t0),
             "frame_times": src.times_from or "index / fps"}
    attrs.update(meta or {})
    writer = ProfileWriter(output, x_grid, attrs, resume=resume, fingerprint=fingerprint)
    start = writer.frames_done
    total = src.count
    if max_frames is not None:
        total = min(total, int(max_frames)) if total is not None else int(max_frames)
    if total is not None and start >= total:
        return ExtractResult(writer.finish(), start, [], start, _time.perf_counter() - t_start, ex.line_sigma_px)
    nx = len(x_grid)
    failed: list[int] = []
    buf_t, buf_h, buf_y, buf_a = [], [], [], []

    def flush():
        if buf_t:
            writer.append(np.asarray(buf_t), np.asarray(buf_h), np.asarray(buf_y), np.asarray(buf_a))
            buf_t.clear(), buf_h.clear(), buf_y.clear(), buf_a.clear()

    n_done = start
    # our own workers run the frames in parallel: OpenCV's internal threads would only compete with them
    cv_threads = cv2.getNumThreads()
    if int(threads) >= 2:
        cv2.setNumThreads(1)
    src_name = str(src.name)
    use_processes = (int(threads) >= 2 and (os.cpu_count() or 1) >= 2 and (total or 0) - start >= PROCESS_MIN_FRAMES
                     and not _in_daemon_process())
    if use_processes:
        kwargs = dict(rig=rig, x_grid=x_grid, z_range=z_range, method=method, smooth_mm=smooth_mm,
                      line_sigma_px=ex.line_sigma_px, background=background, reference=ref_img, smooth_degree=smooth_degree)
        pool = ProcessPoolExecutor(max_workers=int(threads), mp_context=_worker_context(),
                                   initializer=_init_worker, initargs=(kwargs,))

        batch = PROCESS_BATCH

        def submit(group):
            return pool.submit(_work_in_process, group, src_name)
    else:
        pool = ThreadPoolExecutor(max_workers=max(1, int(threads)))
        batch = 1

        def submit(group):
            return pool.submit(_work_in_thread, ex, group, src_name)
    pending: deque = deque()
    group: list = []
    in_flight = 2 * max(1, int(threads)) + 1  # batches queued or being processed
    ok = False

    def collect_one():
        nonlocal n_done
        n_done = _collect(pending.popleft(), rate, t0, trav, nx, failed, buf_t, buf_h, buf_y, buf_a, rig, src.times)
        if len(buf_t) >= chunk:
            flush()

    try:
        frames = progress(src.frames(start), total=(None if total is None else total - start), desc="extract", quiet=quiet, unit="frame")
        for fr in frames:
            if max_frames is not None and fr.index >= max_frames:
                break
            group.append((fr, float(traverse_offsets([fr.index], trav)[0])))
            if len(group) >= batch:
                pending.append(([f.index for f, _ in group], [o for _, o in group], submit(group)))
                group = []
            while len(pending) > in_flight:
                collect_one()
        if group:
            pending.append(([f.index for f, _ in group], [o for _, o in group], submit(group)))
            group = []
        while pending:
            collect_one()
        flush()
        ok = True
    finally:
        cv2.setNumThreads(cv_threads)
        if not ok:
            # keep what was already processed for --resume: the frames in flight, in order, up to a failure
            try:
                while pending:
                    item = pending.popleft()
                    if item[2].cancelled() or item[2].exception() is not None:
                        break
                    _collect(item, rate, t0, trav, nx, failed, buf_t, buf_h, buf_y, buf_a, rig, src.times)
                flush()
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
                writer.close()
        else:
            pool.shutdown(wait=True)
    for i in failed:
        print(f"profilometry extract: frame {i} of {src.name} could not be decoded (stored as NaN)", file=sys.stderr)
    n = writer.frames_done
    path = writer.finish({"failed_frames": [int(i) for i in failed] if failed else "none"})
    return ExtractResult(path, n, failed, start, _time.perf_counter() - t_start, ex.line_sigma_px)


def _collect(item, rate, t0, trav, nx, failed, buf_t, buf_h, buf_y, buf_a, rig, times=None):
    """Append one finished batch ``(indices, offsets, future)`` to the buffers; returns the next frame index."""
    indices, offs, fut = item
    for index, off, res in zip(indices, offs, fut.result()):
        buf_t.append((times[index] if times is not None and index < len(times) else index / rate) - t0)
        if res is None:
            failed.append(index)
            buf_h.append(np.full(nx, np.nan, np.float32))
            buf_a.append(np.full(nx, np.nan, np.float32))
            buf_y.append(sheet_y_at_origin(shifted_sheet(rig.laser_plane, off)))
        else:
            h, a, y = res
            buf_h.append(h)
            buf_a.append(a)
            buf_y.append(y)
    return indices[-1] + 1
