"""Line centres under laser speckle: the whole stripe's energy across the blobs (issue 26).

Under strong, fully developed-looking speckle (contrast 0.2-0.6, grains of
1-2.5 px, redrawn every frame) the stripe breaks into blobs, and a column's
centre of mass sees only the one or two blobs that cross it: its error is
the blobs' (about 0.3-0.5 px on a 640x480 webcam), not the sensor's.  The
blobs of neighbouring columns are independent draws of the same stripe, so
each column's centre is taken from a straight line through its neighbours'
centres of mass, weighted by a Gaussian along the line (about the speckle's
length: 1.3 stripe sigmas) and by each column's stripe energy
(:func:`along_line_centre`): the centre of mass of the signal summed along
the line, with the line's slope in the image taken out (a bias only from its
curvature).  A bright column counts for more than a dark gap between blobs,
which the later smoothing of the heights along the line
(:func:`~profilometry.extract.triangulate.smooth_resample`, unweighted) does
not do.  Columns far from their neighbours' line (the blade face's line, a
reflection) and the blade's corner take no part.

Measured on the rendered coarse set-ups of :mod:`profilometry.synthetic.setups`
(5 frames, seeds 1-3, the true rig, height RMS over the visible line; per-column
centre of mass -> this): webcam with speckle 0.45 / 1.6 px 0.467 -> 0.391 mm,
low-angle camera 0.658 -> 0.611 mm, speckle 0.6 / 2.5 px with a 3 px stripe
0.928 -> 0.855 mm; theta_M and H unchanged within their scatter.  Tried and
dropped (3 frames, webcam / low angle / wide stripe, RMS past 12 mm): a matched
filter across the line (Gaussian of the stripe's sigma, parabola at its peak;
0.48 / 0.61 / 1.06 mm against 0.40 / 0.54 / 0.98 for the column centre) and
centres weighted by the expected stripe profile (0.46 / 0.59 / 1.00 mm).  The
colour of the background counts for little under this speckle: red - max(green,
blue), red - (green + blue) / 2, red - a green - b blue fitted to the
background, and red alone gave 0.357-0.361 mm on the speckled webcam.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ALONG_SIGMA_FACTOR", "along_line_sigma_px", "along_line_centre"]

#: the along-line Gaussian's sigma, in stripe sigmas (the speckle's grain is about the stripe's width on these cameras)
ALONG_SIGMA_FACTOR = 1.3
#: its range, px
ALONG_SIGMA_RANGE_PX = (1.0, 5.0)


def along_line_sigma_px(line_sigma_px: float) -> float:
    """Sigma (px) of the sum along the line for a stripe of sigma ``line_sigma_px`` (px)."""
    return float(np.clip(ALONG_SIGMA_FACTOR * float(line_sigma_px), *ALONG_SIGMA_RANGE_PX))


def _column_mass(signal: np.ndarray, pos: np.ndarray, half: int) -> np.ndarray:
    """The stripe's energy in each column: the signal above the window's minimum in +-``half`` px around ``pos`` (0 where NaN)."""
    H, W = signal.shape
    ok = np.isfinite(pos)
    c = np.clip(np.rint(np.nan_to_num(pos)), 0, H - 1).astype(np.int64)
    rows = np.clip(c[None, :] + np.arange(-half, half + 1)[:, None], 0, H - 1)
    v = np.take_along_axis(signal, rows, axis=0).astype(np.float64)
    return np.where(ok, (v - v.min(axis=0)).sum(axis=0), 0.0)


def _local_line(pos: np.ndarray, weight: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Weighted local straight line through ``pos`` (W,) with ``weight`` (W,) times ``kernel`` (2 r + 1,), its value at each column."""
    r = len(kernel) // 2
    k = np.arange(-r, r + 1, dtype=np.float64)
    p = np.where(weight > 0, pos, 0.0)

    def conv(a, ker):  # sum over j' of a[j'] ker[j' - j]
        return np.convolve(a, ker[::-1], mode="same")

    s0, s1, s2 = conv(weight, kernel), conv(weight, kernel * k), conv(weight, kernel * k * k)
    t0, t1 = conv(weight * p, kernel), conv(weight * p, kernel * k)
    det = s0 * s2 - s1 * s1
    with np.errstate(invalid="ignore", divide="ignore"):
        line = np.where(det > 1e-9 * np.maximum(s0 * s2, 1e-300), (s2 * t0 - s1 * t1) / det, t0 / s0)
    return np.where(s0 > 0, line, np.nan)


def along_line_centre(signal: np.ndarray, peak: np.ndarray, pos: np.ndarray, *, sigma_px: float, half: int,
                      reject_px: float = 1.5, exclude: np.ndarray | None = None) -> np.ndarray:
    """Centres across the line from the stripe's energy in the neighbouring columns too.

    Each column's centre is the value at that column of a straight line
    through the neighbouring columns' centres of mass, weighted by a Gaussian
    of ``sigma_px`` columns and by each column's stripe energy (the signal in
    its centre-of-mass window): the centre of mass of the signal summed along
    the line, with the line's slope in the image taken out.  Columns more than
    ``reject_px`` from a first such line (the blade face's line, a reflection)
    do not take part in the second.

    Parameters
    ----------
    signal : ndarray of shape (H, W)
        Background-free laser signal, axis 0 across the line (the search axis).
    peak : ndarray of int, shape (W,)
        Integer peak row per column (-1 where no line); not used (the windows follow ``pos``).
    pos : ndarray of shape (W,)
        The per-column centres of mass (px), NaN where no line: the result is NaN there too.
    sigma_px : float
        Sigma of the Gaussian along the line, columns; 0 returns ``pos``.
    half : int
        Half window of the stripe's energy, px.
    reject_px : float
        Largest distance (px) from the first line of a column that takes part in the second.
    exclude : ndarray of bool, shape (W,), optional
        Columns that neither take part nor change (the blade's corner, where the blade face's line is blurred into
        the dune's: summed along the line it would bias the columns beyond).

    Returns
    -------
    ndarray of shape (W,)
        Centres (px of axis 0), NaN where ``pos`` is.
    """
    pos = np.asarray(pos, dtype=np.float64)
    ok = np.isfinite(pos)
    if not sigma_px > 0 or not ok.any():
        return pos
    r = int(np.ceil(3.0 * sigma_px))
    kernel = np.exp(-0.5 * (np.arange(-r, r + 1) / float(sigma_px)) ** 2)
    mass = _column_mass(np.asarray(signal), pos, int(half))
    free = ok if exclude is None else ok & ~np.asarray(exclude, dtype=bool)
    mass = np.where(free, mass, 0.0)
    first = _local_line(pos, mass, kernel)
    keep = free & (np.abs(pos - first) <= reject_px)
    second = _local_line(pos, np.where(keep, mass, 0.0), kernel)
    out = np.where(keep, second, pos)
    return np.where(ok & np.isfinite(out), out, pos)
