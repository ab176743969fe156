"""Sub-pixel centre of a laser stripe, one position per image column.

Every function works on a signal array whose **axis 0 is the search
direction** (rows for a line running along the image's columns; transpose the
image for a line running down the image) and returns one sub-pixel position
per column, NaN where no line is found.  Positions are in pixels of axis 0,
with the origin at the centre of the first pixel (OpenCV's convention).

Detectors (``method``):

``"com"``
    Centre of mass of the raw signal in a window of +-``half`` pixels around
    the peak, above the window's minimum, recentred once on its result.
``"gauss"``
    Three-point Gaussian fit (parabola through the logarithms of the peak
    pixel and its neighbours) on the raw signal; centre of mass of the plateau
    where the peak is saturated (flat top).
``"steger"``
    Steger's curvilinear detector (Steger 1998, IEEE PAMI 20(2)): the image is
    smoothed with a Gaussian of ``smooth_px`` (matched to the stripe width);
    at the peak pixel the Hessian's eigenvector of largest magnitude gives the
    line's normal n, the centre is ``p + t n`` with
    ``t = -(n . grad) / (n^T H n)``, and that point is moved along the line's
    tangent back onto the pixel's column.

Choice of the default (``profilometry.extract.defaults.DEFAULT_METHOD = "com"``),
measured with ``benchmarks/extract.py --table`` (1600x1200 MJPG, 0.67 mm of
height per pixel, speckle contrast 0.7, grain texture, tinted ambient light;
4 frames, height RMS error over the visible line):

=========  ============  ===============  ===============  =================
method     no smoothing  lines, 10 mm     lines, 14 mm     parabolas, 32 mm
=========  ============  ===============  ===============  =================
com        0.32 mm       0.168 mm         0.165 mm         0.139 mm
gauss      0.32 mm       0.171 mm         0.168 mm         0.143 mm
steger     0.27 mm       0.227 mm         0.204 mm         0.167 mm
=========  ============  ===============  ===============  =================

(the smoothing along the line: :func:`profilometry.extract.triangulate.smooth_resample`).
Steger is best per column (its 2-D smoothing already averages speckle along
the line) but that averaging makes its errors correlated along the line, so
the smoothing that follows gains less; the centre of mass (recentred once on
its own result) plus that smoothing is best overall.  Also tried and dropped
(worse per column on these frames, 0.35 to 0.43 mm against 0.30 mm): a
least-squares log-parabola (Gaussian) fit over +-1.5 to +-3 sigma, free or
with the stripe's width fixed, uniform or amplitude weighted; a
Gaussian-weighted centroid; a centre of mass above a threshold of 10 to 30 %
of the peak; windows of +-5 to +-11 px (+-7 is best).  Neither the stripe's
amplitude, width nor skewness predicts a column's error, so weighting the
smoothing by them gains nothing.  The plain baseline of issue 4 gets 0.35 mm
there (x >= 5 mm; 0.70 mm with the blade corner).

Peaks: the brightest pixel of the smoothed signal inside a search band per
column; a column whose peak is far from the running median of its neighbours
(a reflection, the blade face, a second peak) is searched again near that
median and left NaN if nothing bright enough is there.

Ends: where the line fades out (a dropout, a shadow, its far end) the stripe
is blurred past its end by the same sigma as across it, and those columns
show the end's position at the wrong x; :func:`trim_line_ends` fits the fade
and drops them (on a rendered 640x480 webcam a 15 mm dropout went from 7 %
to 97 % NaN).
"""

from __future__ import annotations

import cv2
import numpy as np

from profilometry.core.errors import ParameterError
from profilometry.extract._filters import running_median
from profilometry.extract.defaults import METHODS  # (defined there)

__all__ = ["METHODS", "LineFit", "band_mask", "column_peaks", "consistent_peaks", "subpixel_com", "subpixel_gauss",
           "subpixel_steger", "estimate_sigma", "detect_line", "trim_line_ends", "END_LEVEL"]

#: a line's end is where its stripe has fallen to this fraction of the amplitude just inside it (see trim_line_ends)
END_LEVEL = 0.5


class LineFit:
    """Result of :func:`detect_line` for one frame.

    Attributes
    ----------
    pos : ndarray of shape (W,)
        Sub-pixel position along axis 0 per column, NaN where no line.
    amplitude : ndarray of shape (W,)
        Stripe peak of the raw signal, grey levels (NaN where no line).
    peak : ndarray of int, shape (W,)
        Integer peak row (-1 where none).
    """

    __slots__ = ("pos", "amplitude", "peak")

    def __init__(self, pos, amplitude, peak):
        self.pos, self.amplitude, self.peak = pos, amplitude, peak


def band_mask(shape: tuple[int, int], lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Boolean mask (H, W) that is True for ``lo[j] <= i <= hi[j]`` in column j."""
    i = np.arange(shape[0])[:, None]
    return (i >= np.asarray(lo)[None, :]) & (i <= np.asarray(hi)[None, :])


def column_peaks(smoothed: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Row of the maximum of each column (inside ``mask``) and its value (float64; -inf for an empty column)."""
    if mask is None:
        g = smoothed
    elif smoothed.dtype == np.uint8:
        g = cv2.bitwise_and(smoothed, mask.view(np.uint8) * np.uint8(255) if mask.dtype == bool else mask)
    else:
        g = np.where(mask, smoothed, -np.inf)
    if g.dtype == np.uint8 or g.dtype == np.float32:
        idx = cv2.reduceArgMax(np.ascontiguousarray(g), 0).ravel().astype(np.int64)  # first maximum, as np.argmax
    else:
        idx = np.argmax(g, axis=0)
    val = g[idx, np.arange(g.shape[1])].astype(np.float64)
    if mask is not None:
        val = np.where(mask[idx, np.arange(g.shape[1])] != 0, val, -np.inf)
    return idx, val


def consistent_peaks(smoothed: np.ndarray, idx: np.ndarray, val: np.ndarray, ok: np.ndarray, *, window: int = 31,
                     tolerance: float = 8.0, threshold: float = 0.0, mask: np.ndarray | None = None):
    """Re-search columns whose peak strays from its neighbours' running median.

    Parameters
    ----------
    smoothed : ndarray of shape (H, W)
    idx, val : ndarray of shape (W,)
        First-pass peak rows and values.
    ok : ndarray of bool, shape (W,)
        Columns with a peak above threshold.
    window : int
        Columns in the running median.
    tolerance : float
        Largest distance (px) from the median track accepted.
    threshold : float
        Smallest smoothed peak accepted in the re-search.

    Returns
    -------
    idx, val, ok : updated copies
    """
    idx, val, ok = idx.copy(), val.copy(), ok.copy()
    if ok.sum() < 3:
        return idx, val, ok
    cols = np.arange(len(idx))
    track = np.interp(cols, cols[ok], idx[ok].astype(np.float64))
    med = running_median(track, window)
    bad = np.flatnonzero(ok & (np.abs(idx - med) > tolerance))
    if not len(bad):
        return idx, val, ok
    # every stray column searched again at once: rows a..b-1 around its median track (a window of the same length for
    # all, the rows past b or outside the image masked)
    H = smoothed.shape[0]
    a = np.maximum(0, np.floor(med[bad] - tolerance)).astype(np.int64)
    b = np.minimum(H, np.ceil(med[bad] + tolerance) + 1).astype(np.int64)
    rows = a[None, :] + np.arange(int(np.max(b - a)) if len(b) else 0)[:, None]
    inside = rows < b[None, :]
    rows = np.minimum(rows, H - 1)
    col = smoothed[rows, bad[None, :]].astype(np.float64)
    if mask is not None:
        inside &= mask[rows, bad[None, :]] != 0
    col = np.where(inside, col, -np.inf)
    if col.shape[0] == 0:
        ok[bad] = False
        return idx, val, ok
    k = np.argmax(col, axis=0)
    best = col[k, np.arange(len(bad))]
    found = best > threshold
    idx[bad[found]] = a[found] + k[found]
    val[bad[found]] = best[found]
    ok[bad[~found]] = False
    return idx, val, ok


def _window(signal, idx, half):
    H, W = signal.shape
    rows = idx[None, :] + np.arange(-half, half + 1)[:, None]
    inside = (rows >= 0) & (rows < H)
    vals = np.take_along_axis(signal, np.clip(rows, 0, H - 1), axis=0).astype(np.float32)
    if not inside.all():
        vals = np.where(inside, vals, np.float32(np.nan))
    return rows, vals


def subpixel_com(signal: np.ndarray, idx: np.ndarray, *, half: int = 6, recentre: int = 0) -> np.ndarray:
    """Centre of mass in +-``half`` px around row ``idx`` of each column, above the window minimum.

    ``recentre`` > 0 moves the window onto the rounded result and repeats
    (that many times), so that the estimate does not depend on where the
    integer peak fell inside the stripe.
    """
    pos = None
    H = signal.shape[0]
    for _ in range(int(recentre) + 1):
        if pos is not None:
            idx = np.where(np.isfinite(pos), np.clip(np.rint(np.nan_to_num(pos)), 0, H - 1), idx).astype(np.int64)
        rows, vals = _window(signal, idx, half)
        if vals.dtype == np.float32 and rows.min() >= 0 and rows.max() < H:  # no window past the image: no NaN
            w = vals - vals.min(axis=0, keepdims=True)
        else:
            w = vals - np.nanmin(vals, axis=0, keepdims=True)
            w = np.where(np.isfinite(w), w, np.float32(0.0))
        s = w.sum(axis=0, dtype=np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            pos = np.where(s > 0, (w * rows).sum(axis=0, dtype=np.float64) / s, np.nan)
    return pos


def subpixel_gauss(signal: np.ndarray, idx: np.ndarray, *, saturation: float | None = None, half: int = 6) -> np.ndarray:
    """Three-point Gaussian (log-parabola) fit around row ``idx``; plateau centre where saturated."""
    H, W = signal.shape
    j = np.arange(W)
    i0 = np.clip(idx, 1, H - 2)
    a = signal[i0 - 1, j].astype(np.float64)
    b = signal[i0, j].astype(np.float64)
    c = signal[i0 + 1, j].astype(np.float64)
    eps = 0.5
    la, lb, lc = np.log(np.maximum(a, eps)), np.log(np.maximum(b, eps)), np.log(np.maximum(c, eps))
    den = la - 2 * lb + lc
    with np.errstate(invalid="ignore", divide="ignore"):
        off = np.where(den < 0, 0.5 * (la - lc) / den, np.nan)
    pos = i0 + np.where(np.abs(off) <= 1.0, off, np.nan)
    flat = (a >= b) | (c >= b)
    if saturation is not None:
        flat |= b >= saturation
    if flat.any():
        cm = subpixel_com(signal, idx, half=half)
        pos = np.where(flat, cm, pos)
    return pos


def subpixel_steger(smoothed: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Steger's centre from the Hessian of the smoothed signal at the peak pixel, back onto its column.

    Derivatives are central differences of the Gaussian-smoothed signal (i.e.
    Gaussian derivatives to second order in the pixel size).
    """
    H, W = smoothed.shape
    j = np.arange(W)
    jl, jr = np.clip(j - 1, 0, W - 1), np.clip(j + 1, 0, W - 1)
    i = np.clip(idx, 1, H - 2)
    g = smoothed.astype(np.float64, copy=False)
    f00 = g[i, j]
    fu, fd = g[i - 1, j], g[i + 1, j]  # along axis 0 (the search axis)
    fl, fr = g[i, jl], g[i, jr]
    gi = 0.5 * (fd - fu)
    gj = 0.5 * (fr - fl) * np.where((j > 0) & (j < W - 1), 1.0, 2.0)
    hii = fd - 2 * f00 + fu
    hjj = np.where((j > 0) & (j < W - 1), fr - 2 * f00 + fl, 0.0)
    hij = 0.25 * (g[i + 1, jr] - g[i + 1, jl] - g[i - 1, jr] + g[i - 1, jl])
    # eigenvector of the eigenvalue of largest magnitude (most negative for a bright line)
    tr2 = 0.5 * (hii + hjj)
    disc = np.sqrt(np.maximum((0.5 * (hii - hjj)) ** 2 + hij**2, 0.0))
    lam = tr2 - disc  # the most negative eigenvalue
    # (H - lam I) n = 0 gives n = (hij, lam - hii) or (lam - hjj, hij): take the better conditioned
    n1i, n1j = hij, lam - hii
    n2i, n2j = lam - hjj, hij
    use2 = np.hypot(n2i, n2j) > np.hypot(n1i, n1j)
    ni = np.where(use2, n2i, n1i)
    nj = np.where(use2, n2j, n1j)
    norm = np.hypot(ni, nj)
    norm = np.where(norm > 0, norm, 1.0)
    ni, nj = ni / norm, nj / norm
    with np.errstate(invalid="ignore", divide="ignore"):
        t = -(ni * gi + nj * gj) / lam
        di, dj = t * ni, t * nj
        # move back along the tangent (-nj, ni) to the column: dj + s * ni = 0
        s = np.where(np.abs(ni) > 0.2, -dj / ni, np.nan)
        off = di + s * (-nj)
    ok = (lam < 0) & (np.abs(t) <= 1.0) & np.isfinite(off) & (np.abs(off) <= 1.5)
    return np.where(ok, i + off, np.nan)


def estimate_sigma(smoothed: np.ndarray, idx: np.ndarray, ok: np.ndarray, smooth_px: float) -> float | None:
    """Stripe sigma (px) across the line from the peak curvature of the smoothed signal.

    For a Gaussian stripe smoothed by a Gaussian of ``smooth_px``, at the peak
    ``-g''/g = 1 / (sigma**2 + smooth_px**2)``.  Returns the median over the
    columns in ``ok`` (None when too few).
    """
    H, W = smoothed.shape
    j = np.flatnonzero(ok & (idx > 0) & (idx < H - 1))
    if len(j) < 10:
        return None
    i = idx[j]
    f0 = smoothed[i, j].astype(np.float64)
    d2 = smoothed[i + 1, j] + smoothed[i - 1, j] - 2 * f0
    good = (d2 < 0) & (f0 > 0)
    if good.sum() < 10:
        return None
    st2 = np.median(-f0[good] / d2[good])
    s2 = st2 - smooth_px**2
    return float(np.sqrt(s2)) if s2 > 0.04 else 0.2


def _percentile(a: np.ndarray, q: float) -> float:
    """``np.percentile(a, q)`` (linear) of a 1-D array by a partition (without np.percentile's overhead and imports)."""
    pos = (len(a) - 1) * q / 100.0
    lo = int(np.floor(pos))
    hi = min(lo + 1, len(a) - 1)
    v = np.partition(a, [lo, hi])
    t = pos - lo
    return float(v[lo] + t * (v[hi] - v[lo])) if t < 0.5 else float(v[hi] - (v[hi] - v[lo]) * (1.0 - t))


def detect_line(
    signal: np.ndarray,
    *,
    lo: np.ndarray | None = None,
    hi: np.ndarray | None = None,
    method: str = "steger",
    smooth_px: float = 1.7,
    min_amplitude: float = 6.0,
    relative_threshold: float = 0.15,
    noise_factor: float = 8.0,
    saturation: float | None = 250.0,
    tolerance_px: float | None = None,
    half: int | None = None,
    smoothed: np.ndarray | None = None,
    mask: np.ndarray | None = None,
) -> LineFit:
    """Find the laser line's sub-pixel centre in each column of ``signal``.

    Parameters
    ----------
    signal : ndarray of shape (H, W)
        Background-free laser signal (grey levels), axis 0 the search axis.
    lo, hi : ndarray of int, shape (W,), optional
        Search band per column (inclusive rows); the whole column when None.
        A column with ``hi < lo`` is not searched.
    method : {"steger", "gauss", "com"}
        Sub-pixel detector (see the module docstring).
    smooth_px : float
        Sigma (px) of the Gaussian used for peak finding and by Steger's
        detector; match it to the stripe's sigma.
    min_amplitude : float
        Smallest smoothed peak (grey levels) accepted as a line.
    relative_threshold : float
        Also reject peaks below this fraction of the 90th percentile of the
        frame's column peaks (dropouts and shadows become NaN).
    noise_factor : float
        Also reject peaks below the band's median plus this many robust
        standard deviations of the smoothed signal.
    saturation : float, optional
        Raw signal at or above which a peak counts as saturated (flat top).
    tolerance_px : float, optional
        Largest jump (px) from the neighbours' median track; default
        ``max(6, 4 * smooth_px)``.
    half : int, optional
        Half window of ``"com"``; default ``max(3, ceil(3 * smooth_px))``.
    smoothed : ndarray, optional
        Precomputed Gaussian-smoothed signal (saves one filter).
    mask : ndarray of bool or uint8 (0/255), shape (H, W), optional
        Precomputed :func:`band_mask` of ``lo, hi`` (saves building it per frame).

    A uint8 ``signal`` is smoothed and searched in 8 bits (fast); the
    sub-pixel fits use the raw values.

    Returns
    -------
    LineFit
    """
    if method not in METHODS:
        raise ParameterError("method", f"must be one of {', '.join(METHODS)}, got {method!r}")
    S = np.ascontiguousarray(signal)
    if S.dtype != np.uint8 or method == "steger":
        S = S.astype(np.float32, copy=False)  # Steger's derivatives need the smoothed signal unquantised
    H, W = S.shape
    if smoothed is None:
        if smooth_px <= 0:
            smoothed = S
        elif S.dtype == np.uint8:  # peak finding only: a box filter of about the same width is enough, and fast
            k = 2 * int(round(1.2 * smooth_px)) + 1
            smoothed = cv2.GaussianBlur(S, (k, k), sigmaX=smooth_px, borderType=cv2.BORDER_REPLICATE)
        else:
            smoothed = cv2.GaussianBlur(S, (0, 0), sigmaX=smooth_px, borderType=cv2.BORDER_REPLICATE)
    if mask is None and lo is not None:
        mask = band_mask((H, W), lo, hi)
    idx, val = column_peaks(smoothed, mask)
    good_val = val[np.isfinite(val)]
    top = _percentile(good_val, 90.0) if good_val.size else 0.0
    # noise of the smoothed signal inside the band (a sparse sample), robust
    sample = smoothed[::3, ::7] if mask is None else smoothed[::3, ::7][mask[::3, ::7] != 0]
    if sample.size > 20:
        med = float(np.median(sample))
        noise = 1.4826 * float(np.median(np.abs(sample - med)))
    else:
        med, noise = 0.0, 0.0
    thr = max(float(min_amplitude), relative_threshold * top, med + noise_factor * noise)
    ok = np.isfinite(val) & (val > thr)
    tol = float(tolerance_px) if tolerance_px is not None else max(6.0, 4.0 * smooth_px)
    idx, val, ok = consistent_peaks(smoothed, idx, val, ok, tolerance=tol, threshold=thr, mask=mask)
    h = int(half) if half is not None else max(3, int(np.ceil(3 * smooth_px)))
    if method == "com":
        pos = subpixel_com(S, idx, half=h, recentre=1)
    elif method == "gauss":
        pos = subpixel_gauss(S, idx, saturation=saturation, half=h)
    else:
        pos = subpixel_steger(smoothed, idx)
        if saturation is not None:
            # a saturated plateau wider than the smoothing: its centre of mass is the better estimate
            i1 = np.clip(idx, 1, H - 2)
            j = np.arange(W)
            sat = (S[i1, j] >= saturation) & ((S[i1 - 1, j] >= saturation) | (S[i1 + 1, j] >= saturation))
            if sat.any():
                pos = np.where(sat & ~np.isfinite(pos), subpixel_com(S, idx, half=h), pos)
    pos = np.where(ok, pos, np.nan)
    j = np.arange(W)
    i0 = np.clip(idx, 0, H - 1)
    amp = np.maximum.reduce([S[np.clip(i0 - 1, 0, H - 1), j], S[i0, j], S[np.clip(i0 + 1, 0, H - 1), j]]).astype(np.float64)
    amp = np.where(np.isfinite(pos), amp, np.nan).astype(np.float64)
    return LineFit(pos.astype(np.float64), amp, np.where(ok, idx, -1))


def _runs(ok: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` of each run of True in a 1-D boolean array."""
    d = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def trim_line_ends(pos: np.ndarray, amplitude: np.ndarray, sigma_px: float, *, step: float = 0.25) -> np.ndarray:
    """Set to NaN the columns past the true end of a line that fades out (a dropout, a shadow, the line's end).

    A stripe of sigma ``sigma_px`` that ends at column ``e`` is blurred past
    it: column ``e + d`` still shows it, ``exp(-d**2 / (2 sigma**2))`` as
    bright, at the *end's* position, so it would be triangulated as a point
    at the wrong x with the end's height (a bias of the line's slope times
    the blur) and it fills a dropout.  At every end of a run of detected
    columns, the end is found by least squares: the amplitudes of the outer
    ``6 sigma`` columns, divided by the run's amplitude just inside (median
    from 6 to 12 sigma), against a plateau that ends at ``e`` with a Gaussian
    cap of ``sigma_px`` beyond it (``e`` in steps of ``step`` px, over the
    outer ``4 sigma``; speckle makes single columns too noisy to threshold).
    The columns past ``e`` are dropped.  An end that does not fade (the
    band's or the image's edge, an occluding ridge, the blade's corner) fits
    best with ``e`` at its outermost column and is kept as it is.

    Parameters
    ----------
    pos : ndarray of shape (W,)
        Sub-pixel positions per column, NaN where no line.
    amplitude : ndarray of shape (W,)
        Stripe peaks per column (grey levels).
    sigma_px : float
        Stripe sigma across the line, px (the blur along it is the same).
    step : float
        Resolution of the end's position, px.

    Returns
    -------
    ndarray of shape (W,)
        A copy of ``pos`` with the columns past faded ends set to NaN.
    """
    pos = np.array(pos, dtype=np.float64, copy=True)
    amp = np.asarray(amplitude, dtype=np.float64)
    if not np.isfinite(sigma_px):
        return pos
    s = float(max(sigma_px, 0.5))
    m = int(np.ceil(6.0 * s))  # columns of the end's fit
    ok = np.isfinite(pos) & np.isfinite(amp)
    t = np.arange(m, dtype=np.float64)
    ends = np.arange(0.0, 4.0 * s + 1e-9, step)
    d = np.maximum(ends[:, None] - t[None, :], 0.0)  # how far each column lies past each candidate end
    model = np.exp(-0.5 * (d / s) ** 2)
    for a, b in _runs(ok):
        n = b - a
        if n < 2 * m:
            continue
        for forward in (True, False):
            outer = amp[a:b] if forward else amp[a:b][::-1]  # from this end inward
            A = float(np.median(outer[m:2 * m]))
            if not A > 0:
                continue
            r = np.sum((outer[None, :m] / A - model) ** 2, axis=1)
            k = int(np.ceil(float(ends[int(np.argmin(r))]) - 1e-9))  # columns wholly past the end
            if k > 0:
                pos[a:a + k] = np.nan if forward else pos[a:a + k]
                if not forward:
                    pos[b - k:b] = np.nan
    return pos
