"""One frame pair -> a displacement field: a predictor pass, then passes on symmetrically deformed frames.

Part of :mod:`profilometry.analysis.piv` (see there).
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.interpolate import RectBivariateSpline

from profilometry.analysis.piv.correlation import correlate, fill_masked, masked_windows, window_centres, window_grid
from profilometry.analysis.piv.validation import replace_outliers, validate_displacements
from profilometry.core.errors import ParameterError

__all__ = ["PivField", "piv_pair"]

logger = logging.getLogger(__name__)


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
    ny, nx, oy, ox = window_grid(shape, window, step)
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

    Composes: mask fill -> predictor (a pass on windows of ``4 * window_px``
    where the frames hold them and ``passes >= 3``, else ``2 * window_px``, or
    the ``predictor`` given) -> validate and replace -> ``passes - 1`` times
    (deform both frames symmetrically by the field so far -> correlate on
    windows halved from the predictor's, the last at ``window_px`` -> add the
    residual -> validate and replace).  See :mod:`profilometry.analysis.piv`.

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
        n >= 2: the predictor pass then n - 1 deformed passes (3: windows of 4, 2 and 1 ``window_px``).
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
    first = window_px
    for grow in (4, 2):  # the predictor's windows: four times the final ones where the frames hold them and passes allow
        if passes > (2 if grow == 4 else 1) and grow * window_px <= min(H, W) // 2:
            first = grow * window_px
            break
    if window_px > min(H, W):
        raise ParameterError("window_px", f"must fit in the image ({W}x{H}), got {window_px}")
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != a.shape:
            raise ParameterError("mask", f"must have the frames' shape {a.shape}, got {mask.shape}")
        if mask.any():
            a, b = fill_masked([a, b], mask, window_px // 2)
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
        u, v = replace_outliers(u, v, hole, hole)
        off = np.zeros(u.shape, dtype=bool)
        bad = hole
    else:  # predictor pass: large windows side by side (a quarter of the cost of a pass), overlapping on small images
        fstep = step
        if first != window_px:
            fstep = first if min(H, W) >= 4 * first else max(first // 2, 2 * step)
        xc, yc = window_centres(a.shape, first, fstep)
        off = masked_windows(mask, a.shape, first, fstep, max_masked_fraction)
        u, v, s2n, ok = correlate(a, b, first, fstep, skip=off)
        u[off | ~ok], v[off | ~ok] = np.nan, np.nan
        bad = validate_displacements(u, v, s2n, **tests)
        logger.debug("PIV predictor pass (%d px): %d of %d vectors replaced", first, int(bad.sum()), bad.size)
        if passes > 1:
            u, v = replace_outliers(u, v, bad, off)
    # deformed passes, the windows halved down to the final one
    for p in range(1, passes):
        # halve the windows pass by pass down to window_px (the last pass at window_px), the overlap in proportion
        wp = max(window_px, first >> p) if p < passes - 1 else window_px
        sp = max(step * wp // window_px, 1)
        off = masked_windows(mask, a.shape, wp, sp, max_masked_fraction)
        su, sv = _spline(yc, xc, u), _spline(yc, xc, v)
        strips = _strips(off, a.shape, wp, sp)
        a2, b2 = _deform(a, b, _dense(yc, xc, u, a.shape, spline=su, regions=strips),
                         _dense(yc, xc, v, a.shape, spline=sv, regions=strips), final=(p == passes - 1), regions=strips)
        xn, yn = window_centres(a.shape, wp, sp)
        u_pre, v_pre = _resample(yc, xc, u, yn, xn, su), _resample(yc, xc, v, yn, xn, sv)
        du, dv, s2n, ok = correlate(a2, b2, wp, sp, skip=off)
        xc, yc = xn, yn
        u, v = u_pre + du, v_pre + dv
        u[off | ~ok], v[off | ~ok] = np.nan, np.nan
        bad = validate_displacements(u, v, s2n, **tests)
        logger.debug("PIV pass %d (%d px): %d of %d vectors replaced", p + 1, wp, int(bad.sum()), bad.size)
        u, v = replace_outliers(u, v, bad, off)
    if passes == 1:
        u, v = replace_outliers(u, v, bad, off)
    u_out, v_out = u.copy(), v.copy()
    u_out[off], v_out[off] = np.nan, np.nan
    return PivField(xc, yc, u_out, v_out, s2n, ~bad & ~off, off, window_px, overlap_px)
