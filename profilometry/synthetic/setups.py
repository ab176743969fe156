"""Rendered set-ups with known heights, run through the real chain (issue 20: any camera).

Three cameras look at the same quasi-steady dune (:class:`~profilometry.synthetic.dune.DuneModel`):

``webcam``
    640x480, fx = 600 px, strong barrel distortion (k1 = -0.3), JPEG quality
    80, a stripe about 2 px in sigma: about 1.1 mm per pixel along the line.
``low_angle``
    640x480 seen from 16 degrees off the sheet: about 0.4 px per mm of height.
``hires``
    1600x1200, fx = 1400 px (the extraction benchmark's camera), the reference.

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
from dataclasses import dataclass

import numpy as np

from profilometry.analysis.master import master_curve
from profilometry.core.geometry import Camera, Plane, blur_reach_mm, look_at_pose
from profilometry.core.measures import master_measures, resample_scaled, scaled_statistics
from profilometry.core.rig import Rig
from profilometry.core.types import ProfileSet
from profilometry.extract.extractor import LineExtractor
from profilometry.io.rig import rig_json
from profilometry.synthetic.dune import DuneModel
from profilometry.synthetic.laser import GrainTexture, LaserRenderer

__all__ = ["Setup", "SETUPS", "setup", "SetupResult", "measure_setup"]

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
    raise ValueError(f"name: must be one of {', '.join(SETUPS)}, got {name!r}")


SETUPS = ("webcam", "low_angle", "hires")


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

    @property
    def theta_error_deg(self) -> float:
        """theta_M against the dune's master shape, degrees (the sheet's tilt included)."""
        return self.theta_M_deg - self.theta_M_truth_deg

    @property
    def theta_line_error_deg(self) -> float:
        """theta_M against the true line's, degrees (the error of the measuring chain alone)."""
        return self.theta_M_deg - self.theta_M_line_deg

    def row(self) -> str:
        return (f"{self.name:10s} rms {self.height_rms_mm:.3f} mm  coverage {100 * self.coverage:.1f} % "
                f"({100 * self.coverage_outside_corner:.1f} % past {self.corner_mm:.1f} mm)  "
                f"theta_M {self.theta_M_deg:.2f} ({self.theta_error_deg:+.2f}; line {self.theta_line_error_deg:+.2f}) deg  "
                f"s_tip {self.s_tip:.3f} (truth {self.s_tip_truth:.3f}, line {self.s_tip_line:.3f})  H {100 * self.H_error:+.2f} %  dropout NaN {100 * self.dropout_nan:.0f} %")


def measure_setup(name: str, *, frames: int = 5, seed: int = 0, every_s: float = 10.0, dx: float = 0.5, x_max: float = 200.0,
                  dropout_mm: float = 15.0, speckle: float = 0.5, extractor_options: dict | None = None) -> SetupResult:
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

    Returns
    -------
    SetupResult
    """
    st = setup(name)
    rng = np.random.default_rng(seed)
    dune = DuneModel(**DUNE)
    renderer = LaserRenderer(st.rig.camera, colour="red", stripe_fwhm_px=st.stripe_fwhm_px, power=st.power, supersample=3)
    texture = GrainTexture(rng, grain_mm=1.0, contrast=0.2, mean=0.6, extent_mm=600.0, centre=(-dune.delta_mm, 0.0))
    x = np.arange(0.0, x_max + 1e-9, dx)
    times = dune.T_i + 10.0 + float(every_s) * np.arange(frames)
    H_0 = dune.depth_at_blade(dune.y0_mm, times)
    drop_a = 0.5 * float(np.min(H_0)) * dune.s_tip - 0.5 * dropout_mm
    render_times = np.concatenate([times, times[:1]])
    ex = LineExtractor(st.rig, x, **(extractor_options or {}))
    attrs = {"source": f"synthetic set-up {name}", "omega_rad_s": dune.omega_rad_s, "rig": rig_json(st.rig)}
    hs, truths, H_line = [], [], []
    for k, t in enumerate(render_times):
        drops = [(drop_a, drop_a + dropout_mm)] if k == frames else []
        frame, truth = renderer.render(
            st.rig.laser_plane, dune.surface(t), rng=rng, x_range=(0.0, x_max), table_angle=dune.omega_rad_s * t,
            texture=texture, speckle_contrast=speckle, speckle_px=1.3, ambient=30.0, ambient_gradient=(0.25, -0.2),
            read_noise=1.0, shot_noise=0.2, blade_height=70.0, dropouts=drops, jpeg_quality=st.jpeg_quality)
        if k == 0:
            ex.prepare(frame)
            attrs["extract_line_sigma_px"] = float(ex.line_sigma_px)
        h, _, _ = ex.process(frame)
        hs.append(h.astype(np.float64))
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
    return SetupResult(name, rms, coverage, coverage_out, zone, theta, dune.theta_M_deg, s_tip, dune.s_tip, H_err, dropout_nan, dropout_mm,
                        x, hs, truths, (drop_a, drop_a + dropout_mm), float(ex.line_sigma_px), np.asarray(mc.H), H_true,
                        float(line["s_tip"]), float(line["theta_M_deg"]))
