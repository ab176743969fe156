"""FFT cross-correlation of interrogation windows on a centred grid, sub-pixel peaks and their signal-to-noise ratio.

Part of :mod:`profilometry.analysis.piv` (see there).
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
from openpiv import pyprocess
from scipy import fft as sp_fft

__all__ = ["fill_masked", "window_grid", "correlate", "window_centres", "masked_windows"]


def fill_masked(frames: list[np.ndarray], mask: np.ndarray, size: int) -> list[np.ndarray]:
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


def window_grid(shape: tuple[int, int], window: int, step: int) -> tuple[int, int, int, int]:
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
    ny, nx, oy, ox = window_grid(img.shape, window, step)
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

    The rules of ``openpiv.pyprocess.sig2noise_ratio`` (the loop version): the
    second peak is the largest value outside the square around the first; 0
    when the first peak is weak (< 1e-3) or on the map's border, or when the
    second lies on the border and exceeds half the first.  One change: the
    square's half-side is the first peak's own reach, not a fixed ``width``
    (OpenPIV's 2 px): :func:`_peak_reach`, the distance along the row and the
    column through the peak to where the correlation falls below half of it,
    plus one (at least ``width``).  Grains of many pixels make a broad
    peak whose shoulder, 3 px out, still holds most of its height; a fixed
    square takes that shoulder for a second peak, and the ratio of a correct
    vector falls to about 1.05, below every threshold (2 % of the vectors
    valid on grains of 14 px).  (OpenPIV's ``vectorized_sig2noise_ratio`` also
    zeroes every ratio whose second peak merely lies on the border, which
    rejects a tenth of good vectors on textured grains: the loop version's rule
    is kept.)
    """
    N, n, m = corr.shape
    k = np.arange(N)
    p1 = corr[k, i, j].copy()
    reach = np.maximum(_peak_reach(corr, i, j, p1), width)
    rows = np.arange(n)[None, :, None]
    cols = np.arange(m)[None, None, :]
    lobe = (np.abs(rows - i[:, None, None]) <= reach[:, None, None]) & (np.abs(cols - j[:, None, None]) <= reach[:, None, None])
    corr[lobe] = -np.inf
    rest = corr.reshape(N, -1)
    flat = rest.argmax(axis=1)
    p2 = rest[k, flat]
    i2, j2 = flat // m, flat % m
    with np.errstate(divide="ignore", invalid="ignore"):
        s2n = np.where(p2 > 0, p1 / np.where(p2 > 0, p2, 1.0), np.inf)
    fail = (p1 < 1e-3) | (i == 0) | (i == n - 1) | (j == 0) | (j == m - 1)
    fail |= ((i2 == 0) | (i2 == n - 1) | (j2 == 0) | (j2 == m - 1)) & (p2 > 0.5 * p1)
    return np.where(fail, 0.0, s2n)


def _peak_reach(corr: np.ndarray, i: np.ndarray, j: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Per map (N, n, m): the distance (px) from the peak (i, j) to where the correlation along its row and column
    first falls below half the peak ``p1``, the largest of the four directions, plus one (a quarter of the map at most)."""
    N, n, m = corr.shape
    k = np.arange(N)
    most = max(min(n, m) // 4, 1)
    reach = np.full(N, most)
    open_ = np.ones((N, 4), dtype=bool)  # still above half the peak in each direction
    half = 0.5 * p1
    for d in range(1, most + 1):
        vals = np.stack([corr[k, np.clip(i - d, 0, n - 1), j], corr[k, np.clip(i + d, 0, n - 1), j],
                         corr[k, i, np.clip(j - d, 0, m - 1)], corr[k, i, np.clip(j + d, 0, m - 1)]], axis=1)
        open_ &= vals >= half[:, None]
        done = ~open_.any(axis=1) & (reach == most)
        reach[done] = d
        if not open_.any():
            break
    return reach + 1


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


def correlate(a: np.ndarray, b: np.ndarray, window: int, step: int, skip: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """FFT cross-correlation of the windows of a grid, but those in ``skip``: (u, v, s2n, ok), each (ny, nx).

    Skipped windows come out NaN (s2n 0, not ok).
    """
    ny, nx, _, _ = window_grid(a.shape, window, step)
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


def window_centres(shape: tuple[int, int], window: int, step: int) -> tuple[np.ndarray, np.ndarray]:
    ny, nx, oy, ox = window_grid(shape, window, step)
    return ox + np.arange(nx) * step + (window - 1) / 2.0, oy + np.arange(ny) * step + (window - 1) / 2.0


def masked_windows(mask: np.ndarray | None, shape: tuple[int, int], window: int, step: int, max_fraction: float) -> np.ndarray:
    ny, nx, oy, ox = window_grid(shape, window, step)
    if mask is None:
        return np.zeros((ny, nx), dtype=bool)
    integral = cv2.integral(mask.astype(np.uint8))  # (H+1, W+1)
    r0 = oy + np.arange(ny) * step
    c0 = ox + np.arange(nx) * step
    R0, C0 = np.meshgrid(r0, c0, indexing="ij")
    count = integral[R0 + window, C0 + window] - integral[R0, C0 + window] - integral[R0 + window, C0] + integral[R0, C0]
    return count > max_fraction * window * window
