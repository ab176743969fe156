"""Issue 18, points 2, 4, 5 and 6 on arrays: the outlier floor, cross-validation, the table line, the verdict, the plan."""

import numpy as np
import pytest

from calibration.intrinsics import INTRINSIC_NAMES, calibrate_intrinsics, coverage_map, crossvalidate_intrinsics, projection_difference
from calibration.plan import PoseLine, plan_sheet_poses, pose_line
from calibration.quality import verdict
from calibration.sheet import check_table_line, crossvalidate_sheet, fit_sheet, plane_distance_on, sheet_region
from profilometry.core.errors import InputError
from profilometry.core.geometry import Plane, project_points
from profilometry.synthetic import boards as B
from tests.calibration.conftest import BOARD, webcam_rig


@pytest.fixture(scope="module")
def views():
    """True corner projections of 12 well-spread views (webcam rig), for array-level calibrations."""
    cam, _ = webcam_rig()
    poses = B.random_board_poses(cam, BOARD, 12, np.random.default_rng(8), max_tilt_deg=55.0, min_tilt_deg=20.0)
    return cam, [B.project_board_corners(cam, BOARD, rv, tv) for rv, tv in poses]


def test_outlier_floor_keeps_clean_views(views):
    """Clean views fitting at 0.005-0.03 px: the relative rule alone throws good ones away; the floor keeps them all."""
    cam, img = views
    rng = np.random.default_rng(1)
    sig = np.array([0.005] * 9 + [0.02, 0.025, 0.03])
    noisy = [c + s * rng.standard_normal(c.shape) for c, s in zip(img, sig)]
    obj = [BOARD.object_points()] * len(img)
    old = calibrate_intrinsics(obj, noisy, cam.image_size, outlier_floor_px=0.0)
    new = calibrate_intrinsics(obj, noisy, cam.image_size)
    assert len(old.dropped) >= 2  # measured: 3 of 12 dropped although the fit is at 0.01 px
    assert new.dropped == [] and len(new.used) == 12 and new.rms < 0.03


def test_outlier_floor_still_drops_a_bad_view_and_says_why(views):
    cam, img = views
    rng = np.random.default_rng(2)
    noisy = [c + 0.02 * rng.standard_normal(c.shape) for c in img]
    noisy[4] = noisy[4] + 1.5 * rng.standard_normal(noisy[4].shape)
    res = calibrate_intrinsics([BOARD.object_points()] * len(img), noisy, cam.image_size)
    assert res.dropped == [4] and res.rms < 0.05
    assert "above max(3 x median" in res.drop_reasons[4] and "0.3 px" in res.drop_reasons[4]
    with pytest.raises(InputError, match="outlier_floor_px"):
        calibrate_intrinsics([BOARD.object_points()] * len(img), noisy, cam.image_size, outlier_floor_px=-1)


def test_coverage_map_and_projection_difference(views):
    cam, img = views
    cov = coverage_map(img[:1], cam.image_size, grid=(32, 24))
    assert cov.shape == (24, 32) and set(np.unique(cov)) <= {0, 1} and 0.02 < cov.mean() < 0.6
    K, D = cam.camera_matrix, cam.dist_coeffs
    same, _, _ = projection_difference((K, D), (K, D), cam.image_size)
    assert same.max() < 1e-6
    # a shifted principal point is (almost) a rotation: mrcal-style comparison takes it out
    K2 = K.copy()
    K2[0, 2] += 3.0
    shifted, _, _ = projection_difference((K, D), (K2, D), cam.image_size)
    assert np.median(shifted) < 0.3
    K3 = K.copy()
    K3[0, 0] *= 1.01
    scaled, _, _ = projection_difference((K, D), (K3, D), cam.image_size)
    assert scaled.max() > 1.0


def test_crossvalidate_intrinsics_on_exact_views(views):
    cam, img = views
    rng = np.random.default_rng(3)
    noisy = [c + 0.05 * rng.standard_normal(c.shape) for c in img]
    cv = crossvalidate_intrinsics([BOARD.object_points()] * len(img), noisy, cam.image_size)
    assert cv.halves == (list(range(0, 12, 2)), list(range(1, 12, 2)))
    assert 0.3 < cv.covered_fraction <= 1.0 and cv.median_px < 0.2 and cv.max_px >= cv.p90_px >= cv.median_px
    with pytest.raises(InputError, match="two halves"):
        crossvalidate_intrinsics([BOARD.object_points()] * 7, noisy[:7], cam.image_size)


def _lines(sheet, rng, specs, noise=0.02, pose_err=0.0):
    """Points (list) and board normals of poses whose line on the sheet is given by (normal tilt, height)."""
    pts, normals = [], []
    e_h = np.cross(sheet.normal, [0, 0, 1.0])
    e_h /= np.linalg.norm(e_h)
    for (nx, ny), z in specs:
        n = np.array([nx, ny, 1.0])
        n /= np.linalg.norm(n)
        d = np.cross(n, sheet.normal)
        d /= np.linalg.norm(d)
        p0 = np.array([150.0, 0, z])
        p0 -= sheet.signed_distance(p0[None])[0] * sheet.normal
        t = rng.uniform(-100, 100, 300)
        P = p0 + t[:, None] * d + noise * rng.standard_normal((300, 3))
        P += pose_err * rng.standard_normal() * sheet.normal  # the pose's own error moves its whole line
        pts.append(P)
        normals.append(n)
    return pts, normals


def test_sheet_crossvalidation_matches_the_spread_of_pose_errors():
    """Poses each off by a random 0.05 mm: the jackknife error agrees with the true error (geometric mean over trials)."""
    sheet = Plane([0.03, 0.99, 0.14], 178.0).oriented(1)
    specs = [((0, 0.3), 10), ((0.4, -0.2), 40), ((-0.3, 0.1), 80), ((0.2, 0.4), 60), ((-0.4, -0.3), 25), ((0.1, -0.4), 100)]
    ratios = []
    for seed in range(12):
        rng = np.random.default_rng(seed)
        pts, normals = _lines(sheet, rng, specs, pose_err=0.05)
        fit = fit_sheet(pts, normals)
        cv = crossvalidate_sheet(pts, normals, fit=fit)
        true = plane_distance_on(cv.region, fit.plane, sheet)
        ratios.append(cv.error_mm / np.sqrt(np.mean(true**2)))
        assert cv.n_folds == 6 and cv.failed_folds == []
        assert 0.01 < cv.loo_rms_mm < 0.15  # the poses' own error, mostly
    g = float(np.exp(np.mean(np.log(ratios))))
    assert 0.6 < g < 1.7, ratios
    assert np.mean([0.5 <= r <= 2 for r in ratios]) >= 0.6


def test_sheet_crossvalidation_flags_a_pose_the_sheet_rests_on():
    sheet = Plane([0.0, 1.0, 0.1], 170.0).oriented(1)
    rng = np.random.default_rng(4)
    pts, normals = _lines(sheet, rng, [((0, 0.3), 10), ((0.4, -0.2), 40), ((-0.3, 0.1), 80)])
    pts[2] = pts[2] + 5.0 * sheet.normal  # a line 5 mm off the sheet
    fit = fit_sheet(pts, normals)
    cv = crossvalidate_sheet(pts, normals, fit=fit)
    # without pose 0 the other two fit no plane (a line 5 mm off is no support): the sheet's error is unknown, not small
    assert cv.per_pose_rms_mm[2] > 4.0 and np.isnan(cv.error_mm) and 0 in cv.failed_folds


def test_sheet_region_spans_table_to_top():
    sheet = Plane([0.03, 0.99, 0.14], 178.0).oriented(1)
    P = np.array([[50.0, 150, 20], [250.0, 140, 90]])
    P -= sheet.signed_distance(P)[:, None] * sheet.normal
    R = sheet_region(sheet, P)
    assert np.allclose(sheet.signed_distance(R), 0, atol=1e-9)
    assert R[:, 2].min() == pytest.approx(0, abs=1e-9) and R[:, 2].max() == pytest.approx(P[:, 2].max(), abs=1e-6)


def test_table_line_check():
    sheet = Plane([0.03, 0.99, 0.14], 178.0).oriented(1)
    x = np.linspace(0, 300, 50)
    y = (sheet.d - sheet.normal[0] * x) / sheet.normal[1]
    P = np.column_stack([x, y, np.zeros_like(x)])
    assert abs(check_table_line(sheet, P).offset_mm) < 1e-9
    moved = Plane(sheet.normal, sheet.d + 0.8)
    chk = check_table_line(moved, P)
    nh = np.hypot(*sheet.normal[:2])
    assert chk.offset_mm == pytest.approx(-0.8 / nh) and chk.n_points == 50


def _quality(**kw):
    q = {
        "intrinsics_rms_px": 0.02, "intrinsics_views": 16, "intrinsics_cv_p90_px": 0.05, "intrinsics_coverage": 0.6, "table_rms_px": 0.02,
        "laser_plane_method": "laser-line fit", "laser_poses": 6, "laser_plane_error_mm": 0.01, "laser_plane_cv_mm": 0.08,
        "table_line_offset_mm": 0.02, "laser_plane_critical_poses": [],
    }
    q.update(kw)
    return q


def test_verdict_levels_and_reasons():
    level, reason, _ = verdict(_quality())
    assert level == "good" and reason.startswith("all checks pass")
    level, reason, _ = verdict(_quality(intrinsics_coverage=0.25))
    assert level == "usable" and "covered only 25%" in reason
    level, reason, found = verdict(_quality(table_line_offset_mm=1.4, laser_plane_error_mm=0.2))
    assert level == "redo" and "misses the line seen on the table by 1.400 mm" in reason
    assert [f[0] for f in found] == ["redo", "usable"]
    level, reason, _ = verdict(_quality(table_line_offset_mm=None))
    assert level == "good" and "not checked" in reason
    level, reason, _ = verdict(_quality(laser_plane_error_mm=None, laser_poses=2))
    assert level == "usable" and "too few to cross-validate" in reason
    level, reason, _ = verdict(_quality(laser_plane_error_mm=None, laser_plane_critical_poses=["p3.png"]))
    assert level == "usable" and "rests on it alone" in reason
    assert verdict(_quality(), limits={"laser_plane_error_mm": (0.001, 0.005)})[0] == "redo"


def test_plan_lists_missing_lifts_and_tilts():
    sheet = Plane([0.03, 0.99, 0.14], 178.0).oriented(1)
    flat = [PoseLine((0.0, 200.0), (10.0, 12.0), 0.5, 2.0, "a"), PoseLine((20.0, 220.0), (15.0, 14.0), -0.3, -1.0, "b")]
    plan = plan_sheet_poses(sheet, flat, height_range=(0, 90))
    text = plan.report()
    assert any("30-60 mm" in m for m in plan.missing) and any("60-90 mm" in m for m in plan.missing)
    assert sum(m.startswith("tilt:") for m in plan.missing) == 4 and any(m.startswith("count:") for m in plan.missing)
    assert "still missing" in text and "towards +x" in text
    good = flat + [
        PoseLine((0.0, 200.0), (30.0, 70.0), 15.0, 20.0, "c"), PoseLine((0.0, 200.0), (85.0, 50.0), -12.0, -20.0, "d"),
        PoseLine((10.0, 210.0), (60.0, 62.0), 0.0, 25.0, "e"), PoseLine((0.0, 200.0), (88.0, 90.0), 1.0, -15.0, "f"),
    ]
    p2 = plan_sheet_poses(sheet, good, height_range=(0, 90), target_mm=0.05, sigma_mm=0.02)
    assert p2.missing == [] and p2.predicted_error_mm < plan.predicted_error_mm and "nothing missing" in p2.report()
    # a worse per-pose error asks for more poses to reach the target
    p3 = plan_sheet_poses(sheet, good, height_range=(0, 90), target_mm=0.01, sigma_mm=0.05)
    assert p3.missing and all(m.startswith("accuracy:") for m in p3.missing)


def test_pose_line_summary():
    cam, sheet = webcam_rig()
    rng = np.random.default_rng(5)
    pts, normals = _lines(sheet, rng, [((0.5, 0.0), 40)])
    ln = pose_line(pts[0], normals[0], sheet, cam.centre)
    assert abs(ln.slope_deg) > 10 and min(ln.z) < 40 < max(ln.z) and ln.h[0] < ln.h[1]
    assert np.all(np.isfinite(project_points(cam, pts[0][:3])))


def test_intrinsics_covariance_matches_opencv_and_the_scatter_of_repeated_calibrations(views):
    """Issue 17's leftover: the full covariance of the intrinsics (their correlations), not only OpenCV's sigmas."""
    cam, img = views
    obj = [BOARD.object_points()] * len(img)
    rng = np.random.default_rng(11)
    fits = [calibrate_intrinsics(obj, [c + 0.1 * rng.standard_normal(c.shape) for c in img], cam.image_size) for _ in range(40)]
    res = fits[0]
    sd = np.sqrt(np.diag(res.cov))
    np.testing.assert_allclose(sd, [res.std[k] for k in INTRINSIC_NAMES], rtol=1e-3)  # its diagonal is OpenCV's
    corr = res.cov / np.outer(sd, sd)
    assert abs(corr[4, 5]) > 0.8  # k1 and k2 strongly correlated: marginal sigmas alone overstate a ray's error
    # the scatter of 40 calibrations of the same views with new noise: the stated covariance is its size and shape
    est = np.array([[f.camera_matrix[0, 0], f.camera_matrix[1, 1], f.camera_matrix[0, 2], f.camera_matrix[1, 2], *f.dist_coeffs[:5]]
                    for f in fits])
    emp = np.cov(est.T)
    np.testing.assert_allclose(np.sqrt(np.diag(emp)), sd, rtol=0.35)
    emp_corr = emp / np.outer(np.sqrt(np.diag(emp)), np.sqrt(np.diag(emp)))
    assert np.sign(emp_corr[4, 5]) == np.sign(corr[4, 5]) and abs(emp_corr[4, 5] - corr[4, 5]) < 0.2
    # the covariance along its principal axes: each axis's variance of the estimates, in units of its eigenvalue
    w, V = np.linalg.eigh(res.cov)
    ratio = np.var((est - est.mean(axis=0)) @ V, axis=0, ddof=1) / w
    assert 0.6 < np.median(ratio) < 1.5  # measured 0.88 (0.68-1.13 over the 9 axes)
