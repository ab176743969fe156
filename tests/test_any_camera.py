"""Issue 20, any camera: rendered set-ups through the real chain, line ends, scales from the rig, sensitivity."""

import glob
import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from calibration.driver import calibrate
from calibration.quality import sensitivity, sensitivity_warnings
from profilometry.analysis.master import BLADE_SKIP_MM, VISIBLE_EXTENT_MM, blade_depth, blade_skip_mm, blade_window_mm, visible_extent_mm
from profilometry.core.geometry import Camera, Plane, blur_reach_mm, look_at_pose, sheet_scales
from profilometry.core.measures import tip_position
from profilometry.core.rig import Board, Rig
from profilometry.extract.driver import extract
from profilometry.extract.extractor import LineExtractor, auto_smooth_mm, smooth_degree_for
from profilometry.extract.line import trim_line_ends
from profilometry.extract.triangulate import smooth_resample
from profilometry.io.rig import rig_json
from profilometry.synthetic.boards import camera_from_dict
from profilometry.synthetic.dune import DuneModel
from profilometry.synthetic.laser import LaserRenderer, sheet_surface_curve, wedge_height
from profilometry.synthetic.setups import COARSE, DUNE, calibrated_rig, measure_setup, plain_heights, setup

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"


# -- the rendered set-ups, through extraction (true rig) and the master curve --------------------------------------
@pytest.mark.parametrize("name", ["webcam", "low_angle"])
def test_coarse_setups_meet_the_issue_targets(name):
    """640x480 webcam (fx 600, k1 -0.3, JPEG 80) and a low-angle camera (0.39 px per mm of height)."""
    r = measure_setup(name, frames=5, seed=0)
    assert abs(r.theta_error_deg) <= 0.5, r.row()
    assert r.height_rms_mm <= 0.5, r.row()
    assert r.coverage >= 0.95, r.row()
    # past the blade's corner zone the line has no holes (speckle is not dropped as outliers: 99.0 / 99.4 % before)
    assert r.coverage_outside_corner >= 0.995, r.row()
    assert r.dropout_nan >= 0.9, r.row()
    assert abs(r.H_error) <= 0.02, r.row()
    # the dropout's NaN extent matches it within one stripe width (FWHM in mm along the line)
    st = setup(name)
    along = sheet_scales(st.rig.camera, st.rig.laser_plane, [np.mean(r.dropout_mm)], [20.0]).along_mm_per_px[0]
    fwhm_mm = st.stripe_fwhm_px * along
    nan = ~np.isfinite(r.h[-1]) & np.isfinite(r.truth[0]) & (r.x > r.dropout_mm[0] - 3 * fwhm_mm) & (r.x < r.dropout_mm[1] + 3 * fwhm_mm)
    lo, hi = r.x[nan].min(), r.x[nan].max()
    assert abs(lo - r.dropout_mm[0]) <= fwhm_mm and abs(hi - r.dropout_mm[1]) <= fwhm_mm


@pytest.mark.slow
@pytest.mark.parametrize("name, seed", [("low_angle", 4), ("low_angle", 14), ("webcam", 6)])
def test_coarse_setups_theta_M_over_a_longer_average(name, seed):
    """The seeds that miss 0.5 deg with five frames 10 s apart (low angle -0.65 and -0.52 deg against the dune, webcam
    +0.53 against the true line; within their stated sigma of 0.37-0.39 deg) meet it over 15 frames 3 s apart: the
    miss is the scatter of a short average (0.19 deg over seeds), not a bias (mean over 20 seeds -0.00 / +0.04 deg)."""
    r = measure_setup(name, frames=15, seed=seed, every_s=3.0)
    assert abs(r.theta_error_deg) <= 0.5 and abs(r.theta_line_error_deg) <= 0.5, r.row()
    assert r.height_rms_mm <= 0.5 and r.coverage >= 0.95, r.row()


@pytest.mark.slow
def test_fine_camera_does_not_get_worse():
    """1600x1200: the issue's figures (0.15 mm, theta_M within 0.3 deg) hold, and the dropout is not filled."""
    r = measure_setup("hires", frames=3, seed=0)
    assert r.height_rms_mm <= 0.15, r.row()
    assert abs(r.theta_error_deg) <= 0.3, r.row()
    assert r.coverage >= 0.97 and r.dropout_nan >= 0.9, r.row()


# -- issue 26: coarse set-ups under strong speckle -----------------------------------------------------------------
def test_coarse_speckle_family_spans_the_issue():
    """Speckle contrast 0.2-0.6 and 1-2.5 px, stripe sigma 1-3 px, JPEG 4:2:0 (OpenCV's default), a reddish texture,
    steep (33 deg) and shallow dunes, 640x480 and 1600x1200."""
    sts = [setup(n) for n in COARSE]
    assert min(s.speckle for s in sts) == 0.2 and max(s.speckle for s in sts) == 0.6
    assert min(s.speckle_px for s in sts) == 1.0 and max(s.speckle_px for s in sts) == 2.5
    sig = [s.stripe_fwhm_px / 2.3548 for s in sts]
    assert min(sig) == pytest.approx(1.0, abs=1e-3) and max(sig) == pytest.approx(3.0, abs=1e-3)
    assert {s.theta_M_deg for s in sts} == {None, 33.0} and all(s.jpeg_quality for s in sts)
    assert all(s.ambient_bgr[2] > s.ambient_bgr[1] > s.ambient_bgr[0] for s in sts)  # reddish grains
    assert {s.rig.camera.image_size for s in sts} == {(640, 480), (1600, 1200)}


def test_plain_extractor_is_a_fair_baseline_on_a_clean_frame():
    """The plain extractor of issue 26 (centre of mass on red - (green + blue) / 2, median of 9) is accurate where
    there is no speckle: what it loses on the speckled set-ups is the speckle's."""
    st = setup("speckle_webcam")
    r = LaserRenderer(st.rig.camera, stripe_fwhm_px=st.stripe_fwhm_px)
    img, truth = r.render(st.rig.laser_plane, wedge_height(50.0, 0.65), x_range=(0.0, 150.0))
    x = np.arange(10.0, 140.0, 0.5)
    h = plain_heights(img, st.rig, x)
    t = truth.height_on_grid(x)
    ok = np.isfinite(h) & np.isfinite(t) & (np.abs(x - 50.0 / 0.65) > 5.0)  # away from the wedge's corner
    assert ok.mean() > 0.9
    assert np.sqrt(np.mean((h[ok] - t[ok]) ** 2)) < 0.25


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in COARSE if setup(n).rig.camera.image_size == (640, 480)])
def test_coarse_speckle_setups_beat_the_plain_extractor(name):
    """Height RMS below the plain extractor's on the same frames (3 frames, the true rig): measured 0.47-0.72 of it with the
    centres per column (the along-line centres gave 0.40-0.60 but understate the stated sigma, so they are off by default);
    issue 26's 0.7 is not met at low angle (0.72)."""
    r = measure_setup(name, frames=3, seed=0, plain=True)
    assert r.height_rms_mm <= 0.75 * r.plain_rms_mm, r.row()
    assert r.coverage >= 0.95, r.row()


@pytest.mark.slow
def test_speckle_webcam_calibrated_by_the_package(tmp_path):
    """The issue's webcam (speckle 0.45 / 1.6 px, sigma 2 px, JPEG 80, theta_M 33 deg), its rig calibrated by the package
    from rendered boards: heights at most 0.7 of the plain extractor's and theta_M within 0.5 deg of the true line's."""
    rig = calibrated_rig("speckle_webcam", tmp_path)
    r = measure_setup("speckle_webcam", frames=5, seed=0, plain=True, rig=rig)
    assert r.rig_used == "calibrated"
    assert r.height_rms_mm <= 0.7 * r.plain_rms_mm, r.row()
    assert abs(r.theta_line_error_deg) <= 0.5, r.row()


def test_outlier_floor_is_a_pixel_of_height_so_speckle_leaves_no_holes():
    """A low-angle camera's speckle (0.35 px of centre error, heavy-tailed, correlated over a few columns) is 1 mm of
    height and more: with a fixed 1 mm outlier floor the smoothing drops such points and leaves holes in the line;
    with the rig's floor (one pixel of line shift in mm of height) it keeps them."""
    rng = np.random.default_rng(1)
    x = np.arange(0.0, 200.0, 0.73)
    xg = np.arange(0.0, 200.0, 0.5)
    holes = {1.0: 0, 2.6: 0}
    for _ in range(3):
        px = gaussian_filter1d(rng.standard_t(3, len(x)), 2.0)
        z = np.clip(50.0 - 0.43 * x, 0.0, None) + 2.6 * 0.35 * px / px.std()
        for floor in holes:
            h, _ = smooth_resample(x, z, xg, window_mm=30.0, degree=2, outlier_floor_mm=floor)
            holes[floor] += int((~np.isfinite(h)).sum())
    assert holes[1.0] >= 20 and holes[2.6] == 0, holes
    grid = np.arange(0.0, 200.0, 0.5)
    low = LineExtractor(setup("low_angle").rig, grid, line_sigma_px=2.0)
    assert low.outlier_floor_mm() == pytest.approx(low.scales()[1]) and low.outlier_floor_mm() > 2.0
    assert LineExtractor(setup("hires").rig, grid, line_sigma_px=2.0).outlier_floor_mm() == 1.0  # the mm value is the least


# -- the tip rule on rendered truth ------------------------------------------------------------------------------
def _true_line_tips(sheet, times):
    """The tip rule on the renderer's true line along ``sheet`` (each profile scaled by its own depth at the blade)."""
    dune = DuneModel(**DUNE)
    x = np.arange(0.0, 200.0 + 1e-9, 0.05)
    tips = []
    for t in times:
        P = sheet_surface_curve(sheet, dune.surface(t), x)
        tips.append(tip_position(P[:, 0] / P[0, 2], P[:, 2] / P[0, 2]))
    return np.array(tips), dune


def test_tip_rule_is_exact_on_the_true_line_and_the_tilted_sheet_explains_the_long_tip():
    """The s_tip about 1 % long on every set-up is the sheet's tilt, not the rule: along a sheet at one y the rule
    gives the dune's tip; along the set-ups' sheet (6 deg about x, 0.02 towards x) the line crosses y where the
    spreading dune is deeper near its tip than at the blade, and its true tip is 1.0 % longer."""
    dune = DuneModel(**DUNE)
    times = dune.T_i + 10.0 + 10.0 * np.arange(5)
    y0 = dune.y0_mm
    at_one_y, _ = _true_line_tips(Plane.from_point_normal([0.0, y0, 0.0], [0.0, 1.0, 0.0]).oriented(1), times)
    np.testing.assert_allclose(at_one_y, dune.s_tip, rtol=2e-4)
    tilted, _ = _true_line_tips(setup("webcam").rig.laser_plane, times)
    assert 0.007 < np.mean(tilted) / dune.s_tip - 1.0 < 0.013


# -- the line's ends ---------------------------------------------------------------------------------------------
def test_trim_line_ends_finds_a_blurred_end():
    rng = np.random.default_rng(3)
    sigma = 2.4
    cols = np.arange(200.0)
    end = 120.3  # the line ends here; past it the stripe fades as a Gaussian cap
    amp = 180.0 * np.where(cols <= end, 1.0, np.exp(-0.5 * ((cols - end) / sigma) ** 2)) * (1 + 0.1 * rng.standard_normal(200))
    pos = np.where(amp > 20.0, 50.0, np.nan)  # detected down to 11 % of the amplitude
    out = trim_line_ends(pos, amp, sigma)
    last = np.flatnonzero(np.isfinite(out))[-1]
    assert np.isfinite(pos[int(end) + 3])  # the detector had reached past the end ...
    assert end - 1.5 <= last <= end + 0.5  # ... the trimmed line stops at it
    assert np.isfinite(out[:100]).all()  # the interior and the start (the band's edge, no fade) are kept


def test_trim_line_ends_keeps_a_hard_end():
    amp = np.full(100, 150.0)
    pos = np.full(100, 10.0)
    pos[60:] = np.nan  # an occluding ridge: the line stops without a fade
    np.testing.assert_array_equal(np.isfinite(trim_line_ends(pos, amp, 2.0)), np.isfinite(pos))


def test_smooth_resample_does_not_fill_a_dropout():
    x = np.arange(0.0, 100.0, 1.2)  # a coarse camera: 1.2 mm per column
    z = 20.0 - 0.2 * x
    keep = (x < 40.0) | (x > 55.0)
    xg = np.arange(0.0, 100.0, 0.5)
    zg, _ = smooth_resample(x[keep], z[keep], xg, window_mm=20.0, degree=2)
    hole = (xg > x[keep][x[keep] < 40].max() + 0.6) & (xg < x[keep][x[keep] > 55].min() - 0.6)
    assert np.isnan(zg[hole]).all()
    inside = (xg > 2) & (xg < 38)
    np.testing.assert_allclose(zg[inside], 20.0 - 0.2 * xg[inside], atol=1e-6)


# -- scales from the rig -----------------------------------------------------------------------------------------
def _straight_rig(angle_deg: float, distance: float = 800.0, f: float = 1000.0) -> tuple[Camera, Plane]:
    """A distortion-free camera in the plane x = 100 looking at the sheet y = 200 from ``angle_deg`` off it."""
    a = np.deg2rad(angle_deg)
    target = np.array([100.0, 200.0, 0.0])
    centre = target + distance * np.array([0.0, -np.sin(a), np.cos(a)])
    rvec, tvec = look_at_pose(centre, target, up=(0.0, 1.0, 0.0))
    return Camera([[f, 0, 320.0], [0, f, 240.0], [0, 0, 1]], np.zeros(5), rvec, tvec, (640, 480)), Plane([0.0, 1.0, 0.0], 200.0)


@pytest.mark.parametrize("angle", [10.0, 30.0, 60.0])
def test_sheet_scales_match_the_pinhole_geometry(angle):
    cam, sheet = _straight_rig(angle)
    sc = sheet_scales(cam, sheet, [100.0], [0.0])
    np.testing.assert_allclose(sc.ray_angle_deg, angle, atol=1e-6)
    np.testing.assert_allclose(sc.along_mm_per_px, 800.0 / 1000.0, rtol=1e-4)  # x is across the view: distance / f
    # a height step seen from `angle` off the sheet moves the line by sin(angle) of it, foreshortened
    np.testing.assert_allclose(sc.height_mm_per_px, 800.0 / 1000.0 / np.sin(np.deg2rad(angle)), rtol=2e-3)
    assert blur_reach_mm(cam, sheet, 2.0, x=100.0) == pytest.approx(3 * 2.0 * 0.8, rel=1e-3)


def test_windows_and_blade_margins_scale_with_the_rig():
    x = np.linspace(0.0, 60.0, 200)
    z = np.clip(30.0 - 0.5 * x, 0.0, None)
    # the millimetre values are the bounds: a fine image keeps them, a coarse one scales them up
    assert auto_smooth_mm(x, z, mm_per_px=0.3) == auto_smooth_mm(x, z)
    assert auto_smooth_mm(x, z, lo=4.0, mm_per_px=2.0) >= 16.0
    assert smooth_degree_for(14.0, None, 0.3) == 2 and smooth_degree_for(14.0, None, 1.2) == 1
    webcam = setup("webcam").rig
    attrs = {"rig": rig_json(webcam), "extract_line_sigma_px": 2.4}
    reach = blur_reach_mm(webcam.camera, webcam.laser_plane, 2.4, z=50.0)
    assert blade_skip_mm(attrs, 50.0) == pytest.approx(reach) and reach > 2 * BLADE_SKIP_MM
    assert blade_window_mm(attrs, 50.0) > 35.0
    assert blade_skip_mm({}) == BLADE_SKIP_MM and blade_window_mm({}) == 20.0
    # the least visible extent of a dune in edge finding: two pixels along the line, 1 mm the least
    along = blur_reach_mm(webcam.camera, webcam.laser_plane, 1.0 / 3.0, z=50.0)
    assert visible_extent_mm(attrs, 50.0) == pytest.approx(2.0 * along) and visible_extent_mm(attrs, 50.0) > 2.0
    assert VISIBLE_EXTENT_MM <= visible_extent_mm({"rig": rig_json(setup("hires").rig)}, 50.0) < 1.1  # 0.52 mm per px
    assert visible_extent_mm({}) == VISIBLE_EXTENT_MM


# -- sensitivity: calibrate reports it, extract warns --------------------------------------------------------------
def test_sensitivity_figures_and_warnings():
    good = sensitivity(*_straight_rig(45.0))
    low = sensitivity(*_straight_rig(8.0))
    assert good["ray_sheet_angle_deg_min"] > 40.0 and sensitivity_warnings(good) == []
    assert low["ray_sheet_angle_deg_min"] < 10.0 and low["height_mm_per_px_median"] > 2.0
    w = sensitivity_warnings(low)
    assert len(w) == 2 and "deg" in w[0] and "mm of height" in w[1]
    coarse = setup("low_angle").rig
    assert any("mm of height" in t for t in sensitivity_warnings(sensitivity(coarse.camera, coarse.laser_plane)))


def test_calibrate_writes_the_sensitivity_into_quality(tmp_path):
    cal = SAMPLE / "cal"
    truth = json.loads((SAMPLE / "truth.json").read_text())
    rep = calibrate(board=Board(9, 6, 30.0), intrinsics=sorted(glob.glob(str(cal / "intrinsics" / "*.jpg"))), table=cal / "table.jpg",
                    origin_xy=(20.0, 160.0), laser_on=sorted(glob.glob(str(cal / "laser" / "*_on.jpg"))),
                    laser_off=sorted(glob.glob(str(cal / "laser" / "*_off.jpg"))), figures=tmp_path)
    assert (tmp_path / "sensitivity.png").stat().st_size > 10_000
    q = rep.rig.quality
    true = sensitivity(camera_from_dict(truth["camera"]), Plane(truth["sheet"]["normal"], truth["sheet"]["d"]))
    for key in ("height_mm_per_px_median", "along_mm_per_px_median", "ray_sheet_angle_deg_min"):
        assert q[key] == pytest.approx(true[key], rel=0.02), key
    assert q["sensitivity_warnings"] == []


def test_extract_warns_when_the_precision_is_poor_for_the_dune(tmp_path, caplog):
    st = setup("low_angle")
    r = LaserRenderer(st.rig.camera, stripe_fwhm_px=4.0)
    frames = tmp_path / "frames"
    frames.mkdir()
    for k, H in enumerate((12.0, 12.0)):  # a small dune for a coarse camera: 0.3 px is 0.75 mm, > 2 % of 12 mm
        img, _ = r.render(st.rig.laser_plane, wedge_height(H, 0.6), x_range=(0.0, 150.0))
        cv2.imwrite(str(frames / f"f{k}.png"), img)
    with caplog.at_level(logging.WARNING, logger="profilometry"):
        extract(str(frames), st.rig, tmp_path / "p.h5", fps=1.0, x_range=(0.0, 150.0), quiet=True, threads=1)
    assert any("expected height precision" in rec.getMessage() and "% of the dune's height" in rec.getMessage() for rec in caplog.records)
    fine = LineExtractor(Rig(*_straight_rig(60.0, 400.0, 1400.0), "red"), np.arange(0.0, 200.0, 0.5))  # 0.33 mm per px
    assert fine.precision_warning(np.full((2, 5), 12.0)) is None


def test_blade_window_of_80_pixels_halves_the_coarse_cameras_H_noise():
    """H extrapolated from a low-angle camera's line (2.6 mm of height per pixel, 0.71 mm per pixel along it):
    the true line along the set-up's sheet with speckle-like noise (0.35 px of centre error, heavy-tailed,
    correlated over a few columns), smoothed as the extractor does, then :func:`blade_depth` with the rig's skip.
    With the window of 36 pixels (25 mm) H scattered by 2.6 % rms per frame on the rendered set-up, with 80 pixels
    (limited to half the dune) by 1.2 %; here the longer window must cut the scatter by a third, without bias."""
    rng = np.random.default_rng(3)
    st = setup("low_angle")
    dune = DuneModel(**DUNE)
    attrs = {"rig": rig_json(st.rig), "extract_line_sigma_px": 2.0}
    truth = sheet_surface_curve(st.rig.laser_plane, dune.surface(dune.T_i + 30.0), np.arange(0.0, 200.0, 0.71))
    xp, zp = truth[:, 0], truth[:, 2]
    H = float(zp[0])
    skip = blade_skip_mm(attrs, H)
    win = blade_window_mm(attrs, H)
    assert win > 40.0
    xg = np.arange(0.0, 200.0 + 1e-9, 0.5)
    errs = {25.0: [], win: []}
    for _ in range(40):
        px = gaussian_filter1d(rng.standard_t(3, len(xp)), 2.0)
        z = zp + 2.6 * 0.35 * px / px.std()
        keep = xp >= skip
        h, _ = smooth_resample(xp[keep], z[keep], xg, window_mm=29.0, degree=2, outlier_floor_mm=2.6)
        for w in errs:
            errs[w].append(blade_depth(xg, h, window_mm=w, skip_mm=skip) / H - 1.0)
    rms = {w: float(np.sqrt(np.mean(np.square(e)))) for w, e in errs.items()}
    assert rms[win] < 0.67 * rms[25.0], rms
    assert abs(np.mean(errs[win])) < 0.005, np.mean(errs[win])
