"""The per-frame extractor: one frame of a laser line -> one height profile h(x).

:class:`LineExtractor` holds everything one frame needs (the rig, the x grid,
the detector and smoothing options, the search band and undistortion tables
it caches) and turns a frame into a profile in named steps::

    band   = self.band(y_offset)              # where the line can be (from the rig)
    signal = self.signal(frame, band)         # laser signal in the band, backgrounds removed
    fit    = self.detect(signal, band)        # peak and sub-pixel centre per column (or row), faded ends trimmed
    points = self.triangulate(fit, band, y)   # undistorted rays on the (shifted) laser sheet
    points = self.drop_blade_points(points)   # not the line on the blade face, nor the corner's blur
    h, a   = self.smooth(points, fit)         # edge-preserving speckle smoothing onto the x grid
    s, S   = self.height_std(points, h)       # its 1-sigma: the line's scatter, the calibration's (extract.uncertainty)

Windows and margins follow the rig's local scale (issue 20): the stripe's
blur along the line past a faded end (:func:`~profilometry.extract.line.trim_line_ends`)
and at the blade's corner is three stripe sigmas of pixels
(:func:`~profilometry.core.geometry.blur_reach_mm`), the automatic smoothing
window's bounds and the parabola threshold are pixels along the line
(``AUTO_SMOOTH_MIN_PX``, ``MAX_SMOOTH_PX``, ``PARABOLA_MIN_PX``) times the
rig's mm per pixel (:meth:`LineExtractor.scales`), and the millimetre
constants are the least values.

Input units are pixels and grey levels; output units are mm.  The batch
driver (:mod:`profilometry.extract.batch`) runs one extractor over any
iterable of frames.
"""

from __future__ import annotations

import threading

import cv2
import numpy as np

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.geometry import blur_reach_mm, intersect_rays_plane, pixels_to_normalized, project_points, sheet_scales
from profilometry.core.rig import Rig
from profilometry.extract._filters import running_median
from profilometry.extract._undistort import UndistortTable
from profilometry.extract.defaults import DEFAULT_METHOD, DEFAULT_SMOOTH_DEGREE, DEFAULT_SMOOTH_MM  # (defined there)
from profilometry.extract.line import METHODS, LineFit, band_mask, detect_line, estimate_sigma, trim_line_ends
from profilometry.extract.signal import laser_signal, reference_background, remove_local_background
from profilometry.extract.speckle import along_line_centre, along_line_sigma_px
from profilometry.extract.triangulate import SearchBand, search_band, sheet_y_at_origin, shifted_sheet, smooth_resample
from profilometry.extract.uncertainty import (
    Perturbation,
    calibration_perturbations,
    height_std_stat,
    height_std_sys_mapped,
    stack_rigs,
    systematic_map,
)
from profilometry.io.sources import Frame, decode_jpeg, decode_jpeg_rows

__all__ = ["LineExtractor", "auto_smooth_mm", "smooth_degree_for", "drop_blade_points", "DEFAULT_METHOD", "DEFAULT_SMOOTH_MM",
           "DEFAULT_SMOOTH_DEGREE", "MAX_SMOOTH_MM", "AUTO_SMOOTH_FRACTION", "AUTO_SMOOTH_MIN_MM", "PARABOLA_MIN_MM",
           "DEFAULT_Z_RANGE", "BLADE_NEAR_MM", "BLADE_TOLERANCE_MM",
           "MAX_SMOOTH_PX", "AUTO_SMOOTH_MIN_PX", "PARABOLA_MIN_PX",
           "CENTRE_ERROR_PX", "PRECISION_FRACTION", "OUTLIER_FLOOR_MM", "OUTLIER_FLOOR_PX"]

#: the largest automatic window, mm: on the benchmark's large dune, parabolas over 32 mm gave the lowest error
MAX_SMOOTH_MM = 32.0
AUTO_SMOOTH_FRACTION = 0.3
AUTO_SMOOTH_MIN_MM = 4.0
PARABOLA_MIN_MM = 12.0
#: the same three in pixels along the line (their values at the benchmark's 0.53 mm per pixel): on a coarser image a
#: window needs as many pixels, so the millimetre values are the least, and the pixels times the rig's mm per pixel rule
MAX_SMOOTH_PX = 60.0
AUTO_SMOOTH_MIN_PX = 8.0
PARABOLA_MIN_PX = 22.0
#: the expected centre error of one column (px): speckle and grain albedo move the stripe's centre by 0.3 to 0.5 px rms
#: per column on rendered frames (see profilometry.extract.line), before the smoothing along the line
CENTRE_ERROR_PX = 0.3
#: extract warns when that error, in mm of height, exceeds this fraction of the dune's height (a 2 % error of H moves
#: theta_M by about 0.4 deg)
PRECISION_FRACTION = 0.02
#: the smoothing's outlier floor: a point is an outlier only if farther than this from the running median (mm), and
#: than this many pixels of line shift in mm of height (the rig's height per pixel): speckle moves the stripe's centre
#: by 0.3 to 0.5 px, which on a low-angle camera (2.6 mm of height per pixel) is 1 mm and more; a fixed 1 mm floor
#: dropped those points as outliers and left holes in the line (3 % of it) and a noisier profile
OUTLIER_FLOOR_MM = 1.0
OUTLIER_FLOOR_PX = 1.0
#: the blade-point filter's least zone (mm) and tolerance (mm) (see drop_blade_points; scaled to the rig by LineExtractor)
BLADE_NEAR_MM = 2.5
BLADE_TOLERANCE_MM = 1.0
#: expected heights (mm) that set the search band
DEFAULT_Z_RANGE = (-5.0, 150.0)
#: the widest stripe accepted, sigma in px
MAX_LINE_SIGMA_PX = 100.0
#: stripe sigma (px) assumed until one is estimated
_DEFAULT_SIGMA_PX = 1.7


def auto_smooth_mm(x, z, *, fraction: float = AUTO_SMOOTH_FRACTION, lo: float = AUTO_SMOOTH_MIN_MM,
                   hi: float = MAX_SMOOTH_MM, flat_mm: float = 2.0, mm_per_px: float | None = None) -> float:
    """The automatic smoothing window for one profile, mm.

    A fixed window in mm is too wide for a small dune (it rounds the front
    off and biases theta_M) and needlessly narrow for a large one, so the
    window is ``fraction`` of the dune's visible extent (from the first point
    to the last one above a tenth of the profile's height), clipped to
    ``[lo, hi]``; a profile with nothing above ``flat_mm`` (the flat layer)
    gets ``hi``.  With ``mm_per_px`` (the rig's mm per pixel along the line)
    the bounds are at least ``AUTO_SMOOTH_MIN_PX`` and ``MAX_SMOOTH_PX``
    pixels: a coarse image has fewer points per mm.

    Parameters
    ----------
    x, z : ndarray of shape (n,)
        Raw line points in world mm (NaN where none).
    mm_per_px : float, optional
        mm per pixel along the line.

    Returns
    -------
    float
        Window, mm.
    """
    if mm_per_px is not None and np.isfinite(mm_per_px) and mm_per_px > 0:
        lo = max(lo, AUTO_SMOOTH_MIN_PX * mm_per_px)
        hi = max(hi, MAX_SMOOTH_PX * mm_per_px)
    x = np.asarray(x, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(z)
    if ok.sum() < 10:
        return float(hi)
    order = np.argsort(x[ok])
    xx, zz = x[ok][order], z[ok][order]

    top = float(np.max(running_median(zz, 5)))  # a robust maximum: lone outliers do not count
    if top < flat_mm:
        return float(hi)
    extent = float(xx[zz > 0.1 * top].max() - max(xx.min(), 0.0))
    return float(np.clip(fraction * extent, lo, hi))


def smooth_degree_for(smooth_mm: float, smooth_degree: int | None = None, mm_per_px: float | None = None) -> int:
    """The smoothing's polynomial degree: ``smooth_degree`` if given, else 2 for windows of at least
    ``PARABOLA_MIN_MM`` (and ``PARABOLA_MIN_PX`` times ``mm_per_px``, when given), else 1."""
    if smooth_degree is None:
        least = PARABOLA_MIN_MM
        if mm_per_px is not None and np.isfinite(mm_per_px) and mm_per_px > 0:
            least = max(least, PARABOLA_MIN_PX * mm_per_px)
        return 2 if float(smooth_mm) >= least else 1
    return int(smooth_degree)


def drop_blade_points(P: np.ndarray, *, near_mm: float = BLADE_NEAR_MM, fit_mm: float | None = None,
                      tolerance_mm: float = BLADE_TOLERANCE_MM) -> np.ndarray:
    """Set to NaN the points of the short line on the blade face (x ~ 0, above the dune's surface).

    Columns (or rows) near the blade can catch the sheet's line on the blade
    face instead of the dune, or both blurred together.  Such points sit at
    x < ``near_mm`` and above the straight line fitted to the dune points in
    ``[near_mm, fit_mm]`` (default ``near_mm + 7.5`` mm), extrapolated, by more
    than ``tolerance_mm``; where there are any, all the points at x < ``near_mm``
    are dropped (the blade's line, blurred, pulls them all up, and keeping
    only the low ones would bias the dune low).  :class:`LineExtractor` scales ``near_mm`` and
    ``tolerance_mm`` to the rig (the blur's reach at the blade and half the
    height per pixel, these defaults as the least).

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
    fit_mm = near_mm + 7.5 if fit_mm is None else fit_mm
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
    above = z[near] > expect + tolerance_mm
    if above.any():
        # the blade's line is there: every column within the zone sees it blurred into the dune's (a selection of
        # the low ones would bias the dune low), so the whole zone goes
        P[np.flatnonzero(near)] = np.nan
    return P


def _span(b: SearchBand) -> tuple[int, int]:
    """The range of columns (axis 0) or rows (axis 1) that the band crosses: only those are processed."""
    cov = np.flatnonzero(b.covered)
    return (int(cov[0]), int(cov[-1]) + 1) if len(cov) else (0, 0)


def _crop(img: np.ndarray, b: SearchBand) -> np.ndarray:
    """The band's rectangle of an image (rows x columns of the span, or the transpose's)."""
    c0, c1 = _span(b)
    return img[b.start:b.stop, c0:c1] if b.axis == 0 else img[c0:c1, b.start:b.stop]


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
        Stripe sigma across the line (px); estimated by :meth:`prepare` when None.
    background : {"local", "none"}
        Remove each profile's lower envelope (tinted ambient light, moving texture).
    reference : ndarray of shape (H, W, 3), optional
        Reference frame (the flat layer before the dune arrives).
    margin_px : int
        Extra pixels around the predicted band.

    Raises
    ------
    ParameterError
        Naming the bad option.

    Examples
    --------
    >>> import numpy as np
    >>> from profilometry.core.geometry import Camera, Plane, look_at_pose
    >>> rvec, tvec = look_at_pose([60.0, -400.0, 450.0], [60.0, 200.0, 0.0])
    >>> cam = Camera([[1400.0, 0, 320.0], [0, 1400.0, 240.0], [0, 0, 1]], np.zeros(5), rvec, tvec, (640, 480))
    >>> ex = LineExtractor(Rig(cam, Plane([0.0, 1.0, 0.0], 200.0), "red"), np.arange(0.0, 120.1, 0.5), line_sigma_px=1.7)
    >>> h, amplitude, y = ex.process(np.zeros((480, 640, 3), np.uint8))  # a dark frame: no line
    >>> bool(np.isnan(h).all()), float(y)
    (True, 200.0)
    """

    def __init__(self, rig: Rig, x_grid, *, z_range=DEFAULT_Z_RANGE, method: str = DEFAULT_METHOD,
                 smooth_mm: float | str = DEFAULT_SMOOTH_MM, line_sigma_px: float | None = None, background: str = "local",
                 reference: np.ndarray | None = None, margin_px: int = 10, smooth_degree: int | None = DEFAULT_SMOOTH_DEGREE,
                 along_line: bool = False):
        if method not in METHODS:
            raise ParameterError("method", f"must be one of {', '.join(METHODS)}, got {method!r}")
        if background not in ("local", "none"):
            raise ParameterError("background", f"must be 'local' or 'none', got {background!r}")
        if isinstance(smooth_mm, str) and smooth_mm != "auto":
            raise ParameterError("smooth_mm", f"must be 'auto' or a number of mm >= 0, got {smooth_mm!r}")
        if not isinstance(smooth_mm, str) and not (smooth_mm >= 0 and np.isfinite(smooth_mm)):
            raise ParameterError("smooth_mm", f"must be a finite number of mm >= 0, got {smooth_mm}")
        span = float(np.ptp(np.asarray(x_grid, dtype=np.float64))) if len(x_grid) else 0.0
        if not isinstance(smooth_mm, str) and smooth_mm > span:
            raise ParameterError("smooth_mm", f"must not exceed the x range ({span:g} mm), got {smooth_mm:g}")
        if line_sigma_px is not None and not 0 < line_sigma_px <= MAX_LINE_SIGMA_PX:
            # (the blur's reach and the end fits are pixels: an infinite stripe has none)
            raise ParameterError("line_sigma_px", f"must be a stripe sigma in (0, {MAX_LINE_SIGMA_PX:g}] px, got {line_sigma_px}")
        if smooth_degree not in (None, 1, 2):
            raise ParameterError("smooth_degree", f"must be 1 or 2, got {smooth_degree!r}")
        if not (np.isfinite(float(z_range[0])) and np.isfinite(float(z_range[1]))):
            raise ParameterError("z_range", f"need two finite heights in mm, got {tuple(z_range)}")
        if not float(z_range[1]) > float(z_range[0]):
            raise ParameterError("z_range", f"need Z0 < Z1, got {tuple(z_range)}")
        self.rig = rig
        self.camera = rig.camera
        self.x_grid = np.asarray(x_grid, dtype=np.float64)
        self.x_range = (float(self.x_grid[0]), float(self.x_grid[-1]))
        self.z_range = (float(z_range[0]), float(z_range[1]))
        self.method = method
        #: centres taken along the line under speckle (:mod:`~profilometry.extract.speckle`): off by default, because the
        #: statistical sigma, estimated from the residuals along the line, then understates the errors (the 1-sigma
        #: coverage of tests/profilometry/test_uncertainty.py falls from 60-76 % to 40 %)
        self.along_line = bool(along_line)
        #: the window as given: "auto" or mm
        self.smooth_option = smooth_mm if isinstance(smooth_mm, str) else float(smooth_mm)
        self.smooth_auto = isinstance(smooth_mm, str)
        self.smooth_mm = MAX_SMOOTH_MM if self.smooth_auto else float(smooth_mm)
        self.smooth_degree_option = smooth_degree
        self.smooth_degree = smooth_degree_for(self.smooth_mm, smooth_degree)
        self.background = background
        self.margin_px = int(margin_px)
        self.line_sigma_px = line_sigma_px
        #: greyscale frames (:meth:`use_grey_if`): the line is found by brightness, not by the rig's laser colour
        self.grey = False
        self.reference = None
        if reference is not None:
            W, H = self.camera.image_size
            if reference.shape[:2] != (H, W):
                raise ParameterError("reference", f"image is {reference.shape[1]}x{reference.shape[0]}, the rig's image_size is {W}x{H}")
            self.reference = reference
        self._undistort_table = UndistortTable(self.camera)
        self._bands: dict[float, SearchBand] = {}
        self._masks: dict = {}
        self._scales: dict = {}
        self._ref_bg: dict = {}
        self._decode_buffers = threading.local()
        self._perturbations = None  # the calibration's 1-sigma moves, made on first use (height_std)
        self._sys_map = None  # their undistortion over the image (extract.uncertainty.systematic_map), with them
        self._moved: tuple = (None, [], None)  # (traverse offset, the perturbations with their sheets shifted to it, stacked)

    def __getstate__(self):
        """Pickled for a worker process: options, reference and search bands; the per-thread and per-pixel caches are rebuilt there."""
        state = self.__dict__.copy()
        state["_masks"] = {}
        state["_ref_bg"] = {}
        del state["_decode_buffers"]
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._decode_buffers = threading.local()

    def options(self) -> dict:
        """The per-frame options, as given (for the output's attributes and a resume's fingerprint)."""
        return {"method": self.method, "smooth_mm": self.smooth_option,
                "smooth_degree": "auto" if self.smooth_auto and self.smooth_degree_option is None else self.smooth_degree,
                "line_sigma_px": self.line_sigma_px, "background": self.background, "z_range": list(self.z_range),
                "margin_px": self.margin_px}

    # -- the steps of one frame ----------------------------------------------------------
    def band(self, y_offset: float = 0.0) -> SearchBand:
        """The search band for a traverse offset (mm, cached)."""
        key = round(float(y_offset), 3)
        b = self._bands.get(key)
        if b is None:
            sheet = shifted_sheet(self.rig.laser_plane, key)
            b = search_band(self.camera, sheet, x_range=self.x_range, z_range=self.z_range, margin_px=self.margin_px)
            self._bands[key] = b
        return b

    @property
    def smooth_px(self) -> float:
        """Sigma (px) of the smoothing across the line: the stripe's, clipped to 1..4 px."""
        s = self.line_sigma_px if self.line_sigma_px is not None else _DEFAULT_SIGMA_PX
        return float(np.clip(s, 1.0, 4.0))

    def signal(self, frame: np.ndarray, b: SearchBand, *, smooth_px: float | None = None) -> np.ndarray:
        """The laser signal in the band's rectangle, reference and local background removed, search axis first."""
        roi = _crop(frame, b)
        u8 = roi.dtype == np.uint8
        S = laser_signal(roi, self.colour, dtype=np.uint8 if u8 else np.float32)
        length = int(2 * np.ceil(6 * (self.smooth_px if smooth_px is None else smooth_px)) + 1)
        if self.reference is not None:
            bg = _crop(self._reference_signal(b.axis, length), b)
            if u8:
                S = cv2.subtract(S, np.ascontiguousarray(np.clip(np.rint(bg), 0, 255).astype(np.uint8)))
            else:
                S = np.maximum(S - bg, 0.0, dtype=np.float32)
        if self.background == "local":
            S = remove_local_background(S, axis=b.axis, length=length)
        return np.ascontiguousarray(S.T) if b.axis == 1 else S

    def detect(self, S: np.ndarray, b: SearchBand) -> LineFit:
        """The line's peak and sub-pixel centre in every column of the band (band coordinates)."""
        c0, c1 = _span(b)
        fit = detect_line(S, lo=(b.lo - b.start)[c0:c1], hi=(b.hi - b.start)[c0:c1], method=self.method,
                          smooth_px=self.smooth_px, mask=self._mask(b, S.shape))
        if self.along_line and self.method == "com":  # under speckle: the stripe's energy across the neighbouring columns
            fit.pos = self._along_line(S, fit, b)
        # the blurred ends of a line that fades out (a dropout, a shadow) are neither its position nor data
        fit.pos = trim_line_ends(fit.pos, fit.amplitude, self.line_sigma_px if self.line_sigma_px is not None else _DEFAULT_SIGMA_PX)
        fit.amplitude = np.where(np.isfinite(fit.pos), fit.amplitude, np.nan)
        return fit

    def _along_line(self, S: np.ndarray, fit: LineFit, b: SearchBand) -> np.ndarray:
        """:func:`~profilometry.extract.speckle.along_line_centre` of the fit, the blade's corner (the stripe blur's reach
        along the line) left out: its columns neither change nor weigh in their neighbours' centres."""
        sigma = self.line_sigma_px if self.line_sigma_px is not None else _DEFAULT_SIGMA_PX
        along = along_line_sigma_px(sigma)
        P = self._to_sheet(fit.pos, b, self.rig.laser_plane)[0]
        x = P[:, 0]
        near = np.isfinite(x) & (x < 20.0)
        reach = blur_reach_mm(self.camera, self.rig.laser_plane, sigma, z=float(np.median(P[near, 2])) if near.any() else 0.0)
        zone = max(BLADE_NEAR_MM, reach) if np.isfinite(reach) else BLADE_NEAR_MM
        return along_line_centre(S, fit.peak, fit.pos, sigma_px=along, half=max(3, int(np.ceil(3 * self.smooth_px))),
                                 exclude=~(x >= zone))

    def triangulate(self, fit: LineFit, b: SearchBand, y_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """World points (n, 3) of the line and their amplitudes (n,), one per column (or row), NaN where none."""
        return self._triangulate(fit, b, y_offset)[:2]

    def _triangulate(self, fit: LineFit, b: SearchBand, y_offset: float = 0.0):
        """:meth:`triangulate` with the points' pixels and normalized undistorted coordinates (n, 2) (NaN where none)."""
        c0, c1 = _span(b)
        n = len(b.lo)
        P = np.full((n, 3), np.nan)
        amp = np.full(n, np.nan)
        uv = np.full((n, 2), np.nan)
        xy = np.full((n, 2), np.nan)
        P[c0:c1], uv[c0:c1], xy[c0:c1] = self._to_sheet(fit.pos, b, shifted_sheet(self.rig.laser_plane, y_offset))
        amp[c0:c1] = fit.amplitude
        return P, amp, uv, xy

    def smoothing(self, P: np.ndarray) -> tuple[float, int]:
        """The smoothing window (mm) and polynomial degree used for the points ``P`` (n, 3)."""
        window, degree = self.smooth_mm, self.smooth_degree
        if self.smooth_auto:
            along = self.scales()[0]
            window = auto_smooth_mm(P[:, 0], P[:, 2], mm_per_px=along)
            degree = smooth_degree_for(window, self.smooth_degree_option, along)
        return window, degree

    def smooth(self, P: np.ndarray, amp: np.ndarray, smoothing: tuple[float, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Heights and amplitudes (nx,) on the x grid: the edge-preserving speckle smoothing of the points
        (``smoothing``: :meth:`smoothing` of ``P`` when already known)."""
        window, degree = smoothing or self.smoothing(P)
        h, a = smooth_resample(P[:, 0], P[:, 2], self.x_grid, window_mm=window, degree=degree, values=amp,
                               outlier_floor_mm=self.outlier_floor_mm())
        return h.astype(np.float32), a.astype(np.float32)

    def outlier_floor_mm(self, y_offset: float = 0.0) -> float:
        """The smoothing's outlier floor, mm: ``OUTLIER_FLOOR_PX`` pixels of line shift in mm of height
        (:meth:`scales`), at least ``OUTLIER_FLOOR_MM``."""
        return max(OUTLIER_FLOOR_MM, OUTLIER_FLOOR_PX * self.scales(y_offset)[1])

    def calibration(self) -> tuple[list[Perturbation], object]:
        """The calibration's 1-sigma moves (:func:`~profilometry.extract.uncertainty.calibration_perturbations`) and their
        :func:`~profilometry.extract.uncertainty.systematic_map`: made once per rig (by :meth:`prepare`, so that worker
        processes receive them), whatever the traverse offset."""
        if self._perturbations is None or self._sys_map is None:
            centre = (float(np.mean(self.x_range)), sheet_y_at_origin(self.rig.laser_plane))
            perturbations = calibration_perturbations(self.camera, self.rig.laser_plane, self.rig.quality,
                                                      board={"cols": self.rig.board.cols, "rows": self.rig.board.rows,
                                                             "square_mm": self.rig.board.square_mm}, centre_xy=centre)
            self._sys_map = systematic_map(self.camera, perturbations)
            self._perturbations = perturbations
        return self._perturbations, self._sys_map

    def height_std(self, P: np.ndarray, h: np.ndarray, y_offset: float = 0.0,
                   smoothing: tuple[float, int] | None = None, uv: np.ndarray | None = None,
                   xy: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Statistical and systematic 1-sigma (nx,) of the heights ``h`` smoothed from ``P`` (:mod:`profilometry.extract.uncertainty`;
        ``smoothing``: :meth:`smoothing` of ``P`` when already known; ``uv``, ``xy``: the points' pixels (n, 2) and
        normalized undistorted coordinates, when known).  The systematic part comes from the rig's map
        (:meth:`calibration`): no pixel is undistorted again per frame."""
        window, degree = smoothing or self.smoothing(P)
        stat = height_std_stat(P[:, 0], P[:, 2], self.x_grid, h, window_mm=window, degree=degree,
                               outlier_floor_mm=self.outlier_floor_mm(y_offset))
        perturbations, sys_map = self.calibration()
        if self._moved[0] != y_offset:  # the perturbed sheets at this traverse offset (the last offset's kept)
            moved = [Perturbation(p.name, p.camera, shifted_sheet(p.sheet, y_offset)) for p in perturbations]
            self._moved = (y_offset, moved, stack_rigs(moved) if moved else None)
        if uv is None or xy is None:
            uv = project_points(self.camera, np.where(np.isfinite(P).all(axis=1)[:, None], P, 0.0))
            uv[~np.isfinite(P).all(axis=1)] = np.nan
            xy = pixels_to_normalized(self.camera, uv)
        sys = height_std_sys_mapped(sys_map, P, uv, xy, self.x_grid, self._moved[1], stacked=self._moved[2])
        nan = ~np.isfinite(h)
        return np.where(nan, np.nan, stat).astype(np.float32), np.where(nan, np.nan, sys).astype(np.float32)

    def sheet_y(self, y_offset: float = 0.0) -> float:
        """World y (mm) where the sheet, shifted by the traverse, meets z = 0 at x = 0."""
        return sheet_y_at_origin(shifted_sheet(self.rig.laser_plane, y_offset))

    # -- one frame ----------------------------------------------------------------------
    def line_points(self, frame: np.ndarray, y_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """World points (n, 3) of the line (one per column or row; NaN where none) and their amplitudes (n,)."""
        return self._line(frame, y_offset)[:2]

    def _line(self, frame: np.ndarray, y_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`line_points` with the points' pixels (n, 2) and normalized undistorted coordinates (n, 2)."""
        b = self.band(y_offset)
        c0, c1 = _span(b)
        if c1 <= c0:
            n = len(b.lo)
            return np.full((n, 3), np.nan), np.full(n, np.nan), np.full((n, 2), np.nan), np.full((n, 2), np.nan)
        fit = self.detect(self.signal(frame, b), b)
        return self._triangulate(fit, b, y_offset)

    def process(self, frame: np.ndarray, y_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray, float]:
        """One frame (H, W, 3) -> ``(h (nx,), amplitude (nx,), y)``: heights in mm on the x grid (NaN where no line)."""
        P, amp = self.line_points(frame, y_offset)
        h, a = self.smooth(self.drop_blade_points(P, y_offset), amp)
        return h, a, self.sheet_y(y_offset)

    def measure(self, frame: np.ndarray, y_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
        """:meth:`process` with the heights' uncertainty: ``(h, amplitude, y, h_std_stat, h_std_sys)`` (mm, per point)."""
        P, amp, uv, xy = self._line(frame, y_offset)
        P = self.drop_blade_points(P, y_offset)
        sm = self.smoothing(P)  # once: the heights and their uncertainty use the same window
        h, a = self.smooth(P, amp, sm)
        stat, sys = self.height_std(P, h, y_offset, sm, uv, xy)
        return h, a, self.sheet_y(y_offset), stat, sys

    def scales(self, y_offset: float = 0.0, z: float = 0.0) -> tuple[float, float]:
        """The rig's local scales over the x grid (its part in view) at height ``z``: median mm per pixel along the
        line and of height (:func:`~profilometry.core.geometry.sheet_scales`; cached per traverse offset and height)."""
        key = (round(float(y_offset), 3), float(z))
        sc = self._scales.get(key)
        if sc is None:
            sheet = shifted_sheet(self.rig.laser_plane, y_offset)
            xs = np.linspace(self.x_range[0], self.x_range[1], 25)
            n = sheet.normal
            uv = project_points(self.camera, np.column_stack([xs, (sheet.d - n[0] * xs - n[2] * z) / n[1], np.full_like(xs, z)]))
            W, H = self.camera.image_size
            seen = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
            xs = xs[seen] if seen.sum() >= 3 else xs  # the part of the x grid in view
            s = sheet_scales(self.camera, sheet, xs, np.full_like(xs, z))
            sc = (float(np.nanmedian(s.along_mm_per_px)), float(np.nanmedian(s.height_mm_per_px)))
            self._scales[key] = sc
        return sc

    def precision_warning(self, h, *, fraction: float = PRECISION_FRACTION) -> str | None:
        """A warning when the expected height precision is worse than ``fraction`` of the dune's height, else None.

        The expected precision of one column is ``CENTRE_ERROR_PX`` times the
        rig's mm of height per pixel over the x grid at the dune's height
        (:meth:`scales`); the dune's height is the 99th percentile of the
        measured heights.

        Parameters
        ----------
        h : array_like of shape (n, nx)
            Heights, mm (an h5py dataset is read 256 rows at a time).
        """
        tops = [float(np.nanpercentile(np.asarray(h[i:i + 256], dtype=np.float64), 99)) for i in range(0, len(h), 256)
                if np.isfinite(np.asarray(h[i:i + 256])).any()]
        if not tops:
            return None
        top = max(tops)
        if not top > 0:
            return None
        sigma = CENTRE_ERROR_PX * self.scales(z=0.5 * top)[1]
        if sigma <= fraction * top:
            return None
        return (f"expected height precision {sigma:.2f} mm per column ({CENTRE_ERROR_PX:g} px of line shift at "
                f"{sigma / CENTRE_ERROR_PX:.2f} mm of height per pixel) is {100 * sigma / top:.1f} % of the dune's height "
                f"({top:.1f} mm; > {100 * fraction:g} %): a weak set-up for this dune (theta_M and H are noisy)")

    def drop_blade_points(self, P: np.ndarray, y_offset: float = 0.0) -> np.ndarray:
        """:func:`drop_blade_points` with its zone and tolerance scaled to the rig and the stripe.

        The zone is the stripe blur's reach along the line at the blade
        (:func:`~profilometry.core.geometry.blur_reach_mm`, at the height of the
        nearest points), at least ``BLADE_NEAR_MM``; the tolerance is half the
        height of a pixel, at least ``BLADE_TOLERANCE_MM``.
        """
        ok = np.isfinite(P).all(axis=1) & (P[:, 0] < 20.0)
        z0 = float(np.median(P[ok, 2])) if ok.any() else 0.0
        sigma = self.line_sigma_px if self.line_sigma_px is not None else _DEFAULT_SIGMA_PX
        reach = blur_reach_mm(self.camera, shifted_sheet(self.rig.laser_plane, y_offset), sigma, z=z0)
        near = max(BLADE_NEAR_MM, reach) if np.isfinite(reach) else BLADE_NEAR_MM
        tol = max(BLADE_TOLERANCE_MM, 0.5 * self.scales(y_offset)[1])
        return drop_blade_points(P, near_mm=near, tolerance_mm=tol)

    def process_frame(self, fr: Frame, y_offset: float = 0.0, *, source: str = ""
                      ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray] | None:
        """One :class:`~profilometry.io.sources.Frame`: decoded if compressed (only down to the band), checked, measured (:meth:`measure`); None if undecodable."""
        img = fr.image if fr.image is not None or fr.encoded is None else self.decode(fr.encoded, y_offset)
        if img is None:
            return None
        self.check_frame(img, f"{source} ({fr.name})" if source else fr.name)
        return self.measure(img, y_offset)

    def prepare(self, frame: np.ndarray, y_offset: float = 0.0) -> None:
        """Estimate the stripe's sigma from one frame (when not given); make the calibration's map (:meth:`calibration`)."""
        self.calibration()
        if self.line_sigma_px is not None:
            return
        b = self.band(y_offset)
        S = self.signal(frame, b, smooth_px=1.5).astype(np.float32)
        sm = cv2.GaussianBlur(S, (0, 0), sigmaX=1.5, borderType=cv2.BORDER_REPLICATE)
        c0, c1 = _span(b)
        fit = detect_line(S, lo=(b.lo - b.start)[c0:c1], hi=(b.hi - b.start)[c0:c1], method="com", smooth_px=1.5, smoothed=sm)
        s = estimate_sigma(sm, fit.peak, fit.peak >= 0, 1.5)
        self.line_sigma_px = float(s) if s is not None else _DEFAULT_SIGMA_PX

    @property
    def colour(self) -> str:
        """The colour whose excess is the laser signal: the rig's laser colour, or ``"white"`` (the grey level) for grey frames."""
        return "white" if self.grey else self.rig.laser_colour

    def use_grey_if(self, frame: np.ndarray, *, tolerance: int = 2) -> bool:
        """Switch to the grey level as the signal if ``frame`` is greyscale (2-D, or channels within ``tolerance``); whether it is.

        A grey camera's frames have no colour excess at all (every channel the
        same): the laser line is then the brightest stripe, found on the grey
        level like a white laser's.  Decided once, on the first frame, for the
        whole source (a colour frame's noise alone exceeds the tolerance).

        Parameters
        ----------
        frame : ndarray of uint8, shape (H, W, 3) BGR or (H, W)
            The source's first decodable frame.
        tolerance : int
            Largest difference between channels (grey levels) of a grey frame
            (a JPEG's chroma rounding).

        Returns
        -------
        bool
            Whether the frame is grey (:attr:`grey` is then set).
        """
        f = np.asarray(frame)
        if f.ndim == 3 and f.shape[2] >= 3:
            c = [np.ascontiguousarray(f[..., k]).astype(np.int16) for k in range(3)]
            grey = max(int(np.abs(c[0] - c[1]).max()), int(np.abs(c[1] - c[2]).max())) <= tolerance
        else:
            grey = f.ndim == 2
        self.grey = self.grey or grey
        return grey

    def rows_needed(self, y_offset: float = 0.0) -> int:
        """How many rows from the top of a frame the extraction reads (the search band's last row + 1)."""
        b = self.band(y_offset)
        return int(b.stop) if b.axis == 0 else _span(b)[1]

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
        """:class:`InputError` naming ``where`` if the frame's size is not the rig's."""
        W, H = self.camera.image_size
        if frame.shape[0] != H or frame.shape[1] != W:
            raise InputError(f"{where}: frame is {frame.shape[1]}x{frame.shape[0]}, the rig's image_size is {W}x{H}")

    # -- caches ---------------------------------------------------------------------------
    def _reference_signal(self, axis: int, length: int) -> np.ndarray:
        """The reference's signal with its own laser line (on the flat layer, z = 0) removed.

        Near the predicted layer line the reference is replaced by its lower
        envelope (:func:`~profilometry.extract.signal.reference_background`); elsewhere it
        is kept as it is, so that small fixed features (a reflection, hot pixels)
        are subtracted from every frame.
        """
        bg = self._ref_bg.get((axis, length))
        if bg is None:
            raw = laser_signal(self.reference, self.colour)
            env = reference_background(self.reference, self.colour, axis=axis, length=length)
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
            self._ref_bg[(axis, length)] = bg
        return bg

    def _mask(self, b: SearchBand, shape) -> np.ndarray:
        key = (id(b), shape)  # bands live as long as the extractor (self._bands), so their ids are unique
        m = self._masks.get(key)
        if m is None:
            c0, c1 = _span(b)
            m = band_mask(shape, (b.lo - b.start)[c0:c1], (b.hi - b.start)[c0:c1]).astype(np.uint8) * 255
            self._masks[key] = m
        return m

    def _undistort(self, axis: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Normalized undistorted coordinates (n, 2) of pixels at ``i`` (search axis, sub-pixel) and integer ``j`` (across it)."""
        return self._undistort_table(axis, i, j)

    def _to_sheet(self, pos: np.ndarray, b: SearchBand, sheet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World points (n, 3) of per-column positions ``pos`` (band coordinates, NaN where none) of the span, their
        pixels (n, 2) and normalized undistorted coordinates (n, 2)."""
        c0, _ = _span(b)
        out = np.full((len(pos), 3), np.nan)
        uv = np.full((len(pos), 2), np.nan)
        xy_all = np.full((len(pos), 2), np.nan)
        ok = np.isfinite(pos)
        if not ok.any():
            return out, uv, xy_all
        W, H = self.camera.image_size
        n_search = H if b.axis == 0 else W
        j = np.flatnonzero(ok) + c0
        i = np.clip(pos[ok] + b.start, 0.0, n_search - 1.0)
        xy = self._undistort(b.axis, i, j)
        D = np.column_stack([xy, np.ones(len(xy))]) @ self.camera.R
        out[ok] = intersect_rays_plane(self.camera.centre, D, sheet)
        uv[ok] = np.column_stack([j, i]) if b.axis == 0 else np.column_stack([i, j])
        xy_all[ok] = xy
        return out, uv, xy_all
