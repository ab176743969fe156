"""Rendered set-ups with known heights, run through the real chain (issue 20: any camera).

Three cameras look at the same quasi-steady dune (:class:`~profilometry.synthetic.dune.DuneModel`):

``webcam``
    640x480, fx = 600 px, strong barrel distortion (k1 = -0.3), JPEG quality
    80, a stripe about 2 px in sigma: about 1.1 mm per pixel along the line.
``low_angle``
    640x480 seen from 16 degrees off the sheet: about 0.4 px per mm of height.
``hires``
    1600x1200, fx = 1400 px (the extraction benchmark's camera), the reference.

Issue 26 adds a family of coarse set-ups under strong speckle (:data:`COARSE`):
speckle contrast 0.2-0.6 with grains of 1-2.5 px redrawn every frame, a
reddish grain texture that moves with the table (:data:`REDDISH` ambient
light), JPEG 4:2:0, stripe sigma 1-3 px, steep (33 degree) and shallow
dunes, 640x480 and a 1600x1200 low-angle camera.  :func:`calibrated_rig`
calibrates a set-up's rig with the package from rendered boards, and
:func:`plain_heights` is the plain extractor they are compared with.

:func:`measure_setup` renders a few frames of the dune (plus one with a 15 mm
dropout of the line), extracts them with :class:`~profilometry.extract.extractor.LineExtractor`
on the *true* rig (calibration is not what is measured here: on rendered
boards it recovers the focal length within 0.01 px and the sheet within
0.013 degree), builds the master curve with :func:`profilometry.analysis.master.master_curve`
and compares with the truth: height RMS, coverage, theta_M and the NaN
fraction of the dropout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.ndimage import median_filter

from calibration.driver import calibrate
from profilometry.analysis.master import master_curve
from profilometry.core.geometry import Camera, Plane, blur_reach_mm, look_at_pose
from profilometry.core.measures import master_measures, resample_scaled, scaled_statistics
from profilometry.core.rig import Board, Rig
from profilometry.core.types import ProfileSet
from profilometry.extract.extractor import LineExtractor
from profilometry.extract.line import subpixel_com
from profilometry.extract.triangulate import line_pixels, pixels_to_sheet
from profilometry.io.rig import rig_json
from profilometry.synthetic.boards import render_calibration_set
from profilometry.synthetic.dune import DuneModel
from profilometry.synthetic.laser import GrainTexture, LaserRenderer

__all__ = ["Setup", "SETUPS", "COARSE", "setup", "SetupResult", "measure_setup", "calibrated_rig", "plain_heights"]

#: the dune of every set-up (mm, g, rad/s): H about 50 mm at the blade, theta_M = 23.4 deg
DUNE = dict(material="ballotini_1mm", mass_g=500.0, r0_mm=250.0, omega_rad_s=0.05, delta_mm=10.0)


@dataclass(frozen=True)
class Setup:
    """One rendered set-up: the rig (truth) and how its frames look.

    Attributes
    ----------
    name : str
    rig : Rig
        True camera and sheet (world mm).
    stripe_fwhm_px : float
        Stripe width across the line, px.
    jpeg_quality : int or None
        JPEG compression of the frames.
    power : float
        Stripe radiance, grey levels.
    """

    name: str
    rig: Rig
    stripe_fwhm_px: float = 4.0
    jpeg_quality: int | None = None
    power: float = 190.0
    #: speckle contrast and correlation length (px), redrawn every frame
    speckle: float = 0.5
    speckle_px: float = 1.3
    #: ambient light (grey levels) and its colour (B, G, R); the grain texture's contrast (it moves with the table)
    ambient: float = 30.0
    ambient_bgr: tuple = (1.0, 1.0, 1.0)
    texture_contrast: float = 0.2
    #: theta_M of the dune, degrees (None: the material's, 23.4)
    theta_M_deg: float | None = None


def _sheet(y0: float) -> Plane:
    a = np.deg2rad(6.0)
    return Plane.from_point_normal([0.0, y0, 0.0], [0.02, np.cos(a), np.sin(a)]).oriented(1)


def setup(name: str) -> Setup:
    """The set-up ``name`` (``webcam``, ``low_angle``, ``hires``)."""
    y0 = DUNE["r0_mm"]
    if name == "webcam":
        K = [[600.0, 0.0, 323.0], [0.0, 601.0, 238.5], [0.0, 0.0, 1.0]]
        rvec, tvec = look_at_pose([80.0, y0 - 520.0, 480.0], [70.0, y0, 0.0])
        cam = Camera(K, (-0.3, 0.1, 2e-4, -3e-4, -0.01), rvec, tvec, (640, 480))
        return Setup(name, Rig(cam, _sheet(y0), "red"), stripe_fwhm_px=4.7, jpeg_quality=80)
    if name == "low_angle":
        K = [[900.0, 0.0, 320.0], [0.0, 900.0, 240.0], [0.0, 0.0, 1.0]]
        rvec, tvec = look_at_pose([80.0, y0 - 250.0, 610.0], [70.0, y0, 0.0])
        cam = Camera(K, (-0.08, 0.05, 0.0, 0.0, 0.0), rvec, tvec, (640, 480))
        return Setup(name, Rig(cam, _sheet(y0), "red"), stripe_fwhm_px=4.0, jpeg_quality=90)
    if name == "hires":
        rvec, tvec = look_at_pose([150.0, y0 - 600.0, 450.0], [150.0, y0, 0.0])
        cam = Camera([[1400.0, 0, 800.0], [0, 1400.0, 600.0], [0, 0, 1]], (-0.1, 0.05, 0.0, 0.0, 0.0), rvec, tvec, (1600, 1200))
        return Setup(name, Rig(cam, _sheet(y0), "red"), stripe_fwhm_px=4.0, jpeg_quality=90)
    if name in COARSE:
        return _coarse(name)
    raise ValueError(f"name: must be one of {', '.join(SETUPS + COARSE)}, got {name!r}")


SETUPS = ("webcam", "low_angle", "hires")

#: issue 26: coarse set-ups under strong speckle (contrast 0.2-0.6, 1-2.5 px), a reddish grain texture that moves with
#: the table, JPEG 4:2:0 (OpenCV's default subsampling), stripe sigma 1-3 px, steep (33 deg) and shallow (23.4 deg) dunes
COARSE = ("speckle_webcam", "speckle_steep_wide", "speckle_shallow_thin", "speckle_low_angle", "speckle_low_angle_hd")

#: a reddish ambient light on the grains (B, G, R): their texture shows in red - (green + blue) / 2
REDDISH = (0.55, 0.7, 1.0)


def _sigma(px: float) -> float:
    """Stripe FWHM (px) of a stripe sigma (px)."""
    return 2.0 * math.sqrt(2.0 * math.log(2.0)) * px


def _coarse(name: str) -> Setup:
    y0 = DUNE["r0_mm"]
    look = dict(ambient=45.0, ambient_bgr=REDDISH, texture_contrast=0.35)
    if name == "speckle_webcam":  # the webcam: contrast 0.45, 1.6 px, sigma 2 px, JPEG 80, theta_M 33 deg
        base = setup("webcam")
        return replace(base, name=name, stripe_fwhm_px=_sigma(2.0), speckle=0.45, speckle_px=1.6, theta_M_deg=33.0, **look)
    if name == "speckle_steep_wide":  # the strongest speckle and the widest stripe, steep dune, JPEG 70
        K = [[560.0, 0.0, 318.0], [0.0, 560.0, 242.0], [0.0, 0.0, 1.0]]
        rvec, tvec = look_at_pose([60.0, y0 - 480.0, 430.0], [70.0, y0, 0.0])
        cam = Camera(K, (-0.25, 0.08, 0.0, 0.0, 0.0), rvec, tvec, (640, 480))
        return Setup(name, Rig(cam, _sheet(y0), "red"), stripe_fwhm_px=_sigma(3.0), jpeg_quality=70, speckle=0.6, speckle_px=2.5,
                     theta_M_deg=33.0, **look)
    if name == "speckle_shallow_thin":  # weak, fine speckle, the thinnest stripe (sigma 1 px), the shallow dune, JPEG 85
        K = [[650.0, 0.0, 322.0], [0.0, 650.0, 236.0], [0.0, 0.0, 1.0]]
        rvec, tvec = look_at_pose([90.0, y0 - 540.0, 500.0], [75.0, y0, 0.0])
        cam = Camera(K, (-0.2, 0.05, 0.0, 0.0, 0.0), rvec, tvec, (640, 480))
        return Setup(name, Rig(cam, _sheet(y0), "red"), stripe_fwhm_px=_sigma(1.0), jpeg_quality=85, speckle=0.2, speckle_px=1.0, **look)
    if name == "speckle_low_angle":  # the low-angle camera with the speckle and a steep dune
        base = setup("low_angle")
        return replace(base, name=name, stripe_fwhm_px=_sigma(2.0), speckle=0.45, speckle_px=1.6, theta_M_deg=33.0, jpeg_quality=80, **look)
    if name == "speckle_low_angle_hd":  # 1600x1200 from a low angle (the second camera), speckle 0.45 / 2 px
        K = [[1500.0, 0.0, 800.0], [0.0, 1500.0, 600.0], [0.0, 0.0, 1.0]]
        rvec, tvec = look_at_pose([90.0, y0 - 240.0, 640.0], [75.0, y0, 0.0])
        cam = Camera(K, (-0.08, 0.04, 0.0, 0.0, 0.0), rvec, tvec, (1600, 1200))
        return Setup(name, Rig(cam, _sheet(y0), "red"), stripe_fwhm_px=_sigma(2.0), jpeg_quality=85, speckle=0.45, speckle_px=2.0,
                     theta_M_deg=33.0, **look)
    raise ValueError(f"name: must be one of {', '.join(COARSE)}, got {name!r}")  # pragma: no cover


def calibrated_rig(name: str, folder, *, seed: int = 0) -> Rig:
    """The rig of set-up ``name`` as the package calibrates it from rendered boards (not the true rig).

    Renders a calibration set with the set-up's camera, sheet and JPEG
    quality (:func:`~profilometry.synthetic.boards.render_calibration_set`:
    10 board views, the table board, 8 boards crossed by the laser) into
    ``folder`` and runs :func:`calibration.driver.calibrate` on it.

    Returns
    -------
    Rig
    """
    st = setup(name)
    folder = Path(folder)
    board = Board(9, 6, 25.0)
    rng = np.random.default_rng(1000 + seed)
    render_calibration_set(folder, st.rig.camera, st.rig.laser_plane, board, origin_xy=(20.0, 190.0), n_intrinsics=10, n_laser=8, rng=rng,
                           supersample=3, jpeg_quality=st.jpeg_quality,
                           intrinsics_kw=dict(max_tilt_deg=50.0, min_tilt_deg=20.0), laser_kw=dict(height_range_mm=(5.0, 80.0)))
    names = lambda pattern: sorted(str(p) for p in folder.glob(pattern))  # noqa: E731
    rep = calibrate(board=board, intrinsics=names("intrinsics/*.png"), table=folder / "table.png", origin_xy=(20.0, 190.0),
                    laser_on=names("laser/*_on.png"), laser_off=names("laser/*_off.png"), laser_colour="red")
    return rep.rig


def plain_heights(frame: np.ndarray, rig: Rig, x, *, half: int = 6, median: int = 9, z_range=(-20.0, 150.0)) -> np.ndarray:
    """The plain extractor of issue 26: per-column centre of mass in +-``half`` px on red - (green + blue) / 2 around the
    column's brightest pixel, triangulated with ``rig`` (points with z in ``z_range``, mm), median-filtered over
    ``median`` points, linearly onto ``x`` (mm; NaN across gaps)."""
    f = frame.astype(np.float32)
    S = np.clip(f[..., 2] - 0.5 * (f[..., 1] + f[..., 0]), 0.0, None)
    idx = np.argmax(S, axis=0)
    amp = S[idx, np.arange(S.shape[1])]
    # columns whose peak is a line at all: above a quarter of the bright columns' peak (the texture's red stays below)
    pos = np.where(amp > max(10.0, 0.25 * float(np.percentile(amp, 90))), subpixel_com(S, idx, half=half), np.nan)
    P = pixels_to_sheet(rig.camera, line_pixels(pos, 0), rig.laser_plane)
    ok = np.isfinite(P[:, 0]) & np.isfinite(P[:, 2]) & (P[:, 2] > z_range[0]) & (P[:, 2] < z_range[1])
    xs, zs = P[ok, 0], P[ok, 2]
    order = np.argsort(xs)
    xs, zs = xs[order], zs[order]
    if len(xs) < median:
        return np.full(len(x), np.nan)
    zs = median_filter(zs, size=median, mode="nearest")
    h = np.interp(x, xs, zs, left=np.nan, right=np.nan)
    # no data across gaps wider than 3 columns' spacing
    gap = np.interp(x, xs[1:], np.diff(xs), left=np.inf, right=np.inf) > 3.0 * max(float(np.median(np.diff(xs))), 1e-9)
    return np.where(gap, np.nan, h)


@dataclass
class SetupResult:
    """What :func:`measure_setup` measured (mm, degrees, fractions)."""

    name: str
    height_rms_mm: float
    coverage: float
    coverage_outside_corner: float
    corner_mm: float
    theta_M_deg: float
    theta_M_truth_deg: float
    s_tip: float
    s_tip_truth: float
    H_error: float
    dropout_nan: float
    dropout_width_mm: float
    #: the x grid (nx,), mm, the extracted heights (frames + 1, nx) and the truth (frames + 1, nx), mm; the last frame has the dropout
    x: np.ndarray | None = None
    h: np.ndarray | None = None
    truth: np.ndarray | None = None
    dropout_mm: tuple[float, float] | None = None
    #: the stripe sigma the extractor estimated, px, and the depths at the blade: the master curve's and the truth (frames,), mm
    line_sigma_px: float = math.nan
    H: np.ndarray | None = None
    H_truth: np.ndarray | None = None
    #: the tip and theta_M of the true line (the renderer's heights along the sheet, each scaled by its true H, by the
    #: same rules): the sheet is tilted (6 deg about x, 0.02 towards x) and the dune's depth varies along y, so its
    #: line does not lie at one y and its tip is 1.0 % longer than the dune's master shape's (s_tip, theta_M_truth_deg)
    s_tip_line: float = math.nan
    theta_M_line_deg: float = math.nan
    #: the plain extractor's height RMS (same frames, the true rig) and its coverage of the visible line
    plain_rms_mm: float = math.nan
    plain_coverage: float = math.nan
    #: the rig extracted with: "true" or "calibrated"
    rig_used: str = "true"

    @property
    def theta_error_deg(self) -> float:
        """theta_M against the dune's master shape, degrees (the sheet's tilt included)."""
        return self.theta_M_deg - self.theta_M_truth_deg

    @property
    def theta_line_error_deg(self) -> float:
        """theta_M against the true line's, degrees (the error of the measuring chain alone)."""
        return self.theta_M_deg - self.theta_M_line_deg

    def row(self) -> str:
        plain = f"plain {self.plain_rms_mm:.3f} mm ({self.height_rms_mm / self.plain_rms_mm:.2f}x)  " if math.isfinite(self.plain_rms_mm) else ""
        return (f"{self.name:10s} rms {self.height_rms_mm:.3f} mm  {plain}coverage {100 * self.coverage:.1f} % "
                f"({100 * self.coverage_outside_corner:.1f} % past {self.corner_mm:.1f} mm)  "
                f"theta_M {self.theta_M_deg:.2f} ({self.theta_error_deg:+.2f}; line {self.theta_line_error_deg:+.2f}) deg  "
                f"s_tip {self.s_tip:.3f} (truth {self.s_tip_truth:.3f}, line {self.s_tip_line:.3f})  H {100 * self.H_error:+.2f} %  dropout NaN {100 * self.dropout_nan:.0f} %")


def measure_setup(name: str, *, frames: int = 5, seed: int = 0, every_s: float = 10.0, dx: float = 0.5, x_max: float = 200.0,
                  dropout_mm: float = 15.0, speckle: float | None = None, extractor_options: dict | None = None,
                  rig: Rig | None = None, plain: bool = False) -> SetupResult:
    """Render set-up ``name``, extract with the true rig, build the master curve and compare with the truth.

    Parameters
    ----------
    name : str
        See :func:`setup`.
    frames : int
        Frames in the quasi-steady phase (``every_s`` apart); one more frame
        with a dropout of ``dropout_mm`` in the middle of the dune's slope.
    seed : int
        Seed of the renderer's noise, speckle and texture.
    every_s : float
        Time between the frames, s (the dune shrinks by about 3.5 % per 10 s).
    dx, x_max : float
        x grid of the profiles, mm.
    speckle : float, optional
        Speckle contrast (default: the set-up's).
    extractor_options : dict, optional
        Options of the extractor.
    rig : Rig, optional
        The rig to extract with (e.g. :func:`calibrated_rig`); default the true rig.
    plain : bool
        Also measure the plain extractor (:func:`plain_heights`, the true rig) on the same frames.

    Returns
    -------
    SetupResult
    """
    st = setup(name)
    rng = np.random.default_rng(seed)
    dune = DuneModel(**DUNE) if st.theta_M_deg is None else DuneModel(**DUNE, mu=math.tan(math.radians(st.theta_M_deg)))
    renderer = LaserRenderer(st.rig.camera, colour="red", stripe_fwhm_px=st.stripe_fwhm_px, power=st.power, supersample=3)
    texture = GrainTexture(rng, grain_mm=1.0, contrast=st.texture_contrast, mean=0.6, extent_mm=600.0, centre=(-dune.delta_mm, 0.0))
    speckle = st.speckle if speckle is None else float(speckle)
    use = st.rig if rig is None else rig
    x = np.arange(0.0, x_max + 1e-9, dx)
    times = dune.T_i + 10.0 + float(every_s) * np.arange(frames)
    H_0 = dune.depth_at_blade(dune.y0_mm, times)
    drop_a = 0.5 * float(np.min(H_0)) * dune.s_tip - 0.5 * dropout_mm
    render_times = np.concatenate([times, times[:1]])
    ex = LineExtractor(use, x, **(extractor_options or {}))
    attrs = {"source": f"synthetic set-up {name}", "omega_rad_s": dune.omega_rad_s, "rig": rig_json(use)}
    hs, truths, H_line, plains = [], [], [], []
    for k, t in enumerate(render_times):
        drops = [(drop_a, drop_a + dropout_mm)] if k == frames else []
        frame, truth = renderer.render(
            st.rig.laser_plane, dune.surface(t), rng=rng, x_range=(0.0, x_max), table_angle=dune.omega_rad_s * t,
            texture=texture, speckle_contrast=speckle, speckle_px=st.speckle_px, ambient=st.ambient, ambient_gradient=(0.25, -0.2),
            ambient_bgr=st.ambient_bgr,
            read_noise=1.0, shot_noise=0.2, blade_height=70.0, dropouts=drops, jpeg_quality=st.jpeg_quality)
        if k == 0:
            ex.prepare(frame)
            attrs["extract_line_sigma_px"] = float(ex.line_sigma_px)
        h, _, _ = ex.process(frame)
        hs.append(h.astype(np.float64))
        if plain and k < frames:
            plains.append(plain_heights(frame, st.rig, x))
        truths.append(truth.height_on_grid(x))
        H_line.append(float(truth.height_on_grid([0.0], visible_only=False)[0]))  # H where the sheet meets the blade
    hs, truths, H_true = np.array(hs), np.array(truths), np.array(H_line[:frames])
    # heights and coverage over the frames without a dropout; coverage also outside the blade's corner, where the
    # blade's own line is blurred into the dune's (3 stripe sigmas along the line, at least 3 mm)
    vis = np.isfinite(truths[:frames])
    zone = max(3.0, blur_reach_mm(st.rig.camera, st.rig.laser_plane, float(ex.line_sigma_px), z=float(np.mean(H_true))))
    vis_out = vis & (x[None, :] >= zone)
    both = vis & np.isfinite(hs[:frames])
    rms = float(np.sqrt(np.mean((hs[:frames][both] - truths[:frames][both]) ** 2)))
    coverage = float(both.sum() / max(vis.sum(), 1))
    coverage_out = float((both & vis_out).sum() / max(vis_out.sum(), 1))
    inside = (x >= drop_a) & (x <= drop_a + dropout_mm)
    dropout_nan = float(np.mean(~np.isfinite(hs[frames][inside])))
    ps = ProfileSet(x=x, time=times, h=hs[:frames].astype(np.float32), y=np.full(frames, dune.y0_mm),
                    amplitude=np.where(np.isfinite(hs[:frames]), 100.0, np.nan).astype(np.float32), attrs=attrs)
    mc = master_curve(ps, start=float(times[0]), count=frames, every=float(every_s))
    line = master_measures(mc.s, scaled_statistics(resample_scaled(x, truths[:frames], H_true, mc.s))[0])
    theta = float(mc.attrs["theta_M_deg"])
    s_tip = float(mc.attrs["s_tip"])
    H_err = float(np.mean(mc.H / H_true[: len(mc.H)] - 1.0)) if len(mc.H) == frames else math.nan
    plain_rms = plain_cov = math.nan
    if plains:
        pl = np.array(plains)
        pboth = vis & np.isfinite(pl)
        plain_rms = float(np.sqrt(np.mean((pl[pboth] - truths[:frames][pboth]) ** 2)))
        plain_cov = float(pboth.sum() / max(vis.sum(), 1))
    return SetupResult(name, rms, coverage, coverage_out, zone, theta, dune.theta_M_deg, s_tip, dune.s_tip, H_err, dropout_nan, dropout_mm,
                        x, hs, truths, (drop_a, drop_a + dropout_mm), float(ex.line_sigma_px), np.asarray(mc.H), H_true,
                        float(line["s_tip"]), float(line["theta_M_deg"]), plain_rms, plain_cov, "true" if rig is None else "calibrated")
