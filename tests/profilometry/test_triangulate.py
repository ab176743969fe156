import numpy as np
import pytest
from scipy.ndimage import uniform_filter1d

from profilometry.core.geometry import Camera, Plane, look_at_pose, project_points
from profilometry.extract.triangulate import (
    line_axis,
    line_pixels,
    pixels_to_sheet,
    search_band,
    sheet_y_at_origin,
    shifted_sheet,
    smooth_resample,
)
from profilometry.synthetic.laser import sheet_surface_curve, wedge_height


def _camera(centre=(150.0, -400.0, 450.0), target=(150.0, 200.0, 0.0), up=(0, 0, 1)):
    rvec, tvec = look_at_pose(centre, target, up)
    return Camera([[600.0, 0, 320.0], [0, 600.0, 240.0], [0, 0, 1]], (-0.15, 0.05, 0.001, -0.001, 0.0), rvec, tvec, (640, 480))


SHEET = Plane([0.05, 1.0, -0.1], 200.0)


def test_search_band_contains_every_height_in_range():
    cam = _camera()
    band = search_band(cam, SHEET, x_range=(0, 300), z_range=(-5, 150), margin_px=3)
    assert band.axis == 0 and 0 < band.fraction(cam.image_size) < 0.8
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 300, 500)
    z = rng.uniform(-5, 150, 500)
    y = (SHEET.d - SHEET.normal[0] * x - SHEET.normal[2] * z) / SHEET.normal[1]
    uv = project_points(cam, np.column_stack([x, y, z]))
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= 639) & (uv[:, 1] >= 0) & (uv[:, 1] <= 479)
    u = np.rint(uv[inside, 0]).astype(int)
    v = uv[inside, 1]
    assert np.all((v >= band.lo[u] - 1) & (v <= band.hi[u] + 1))
    # and heights far outside the range (above and below it, still in the image) are outside the band
    z_far = np.array([250.0, -60.0])
    y_far = (SHEET.d - SHEET.normal[0] * 150.0 - SHEET.normal[2] * z_far) / SHEET.normal[1]
    far = project_points(cam, np.column_stack([np.full(2, 150.0), y_far, z_far]))
    assert np.all((far[:, 0] >= 0) & (far[:, 0] <= 639) & (far[:, 1] >= 0) & (far[:, 1] <= 479))  # the check below always runs
    u_far = np.rint(far[:, 0]).astype(int)
    assert np.all((far[:, 1] < band.lo[u_far] - 1) | (far[:, 1] > band.hi[u_far] + 1))


def test_line_axis_follows_the_camera():
    assert line_axis(_camera(), SHEET) == 0
    cam_rot = _camera(up=(1.0, 0.0, 0.0))  # camera rolled by 90 degrees: the line runs down the image
    assert line_axis(cam_rot, SHEET) == 1
    band = search_band(cam_rot, SHEET)
    assert band.axis == 1 and len(band.lo) == 480


def test_pixels_to_sheet_inverts_projection():
    cam = _camera()
    P = sheet_surface_curve(SHEET, wedge_height(40, 0.6), np.linspace(0, 250, 200))
    uv = project_points(cam, P)
    back = pixels_to_sheet(cam, np.vstack([uv, [np.nan, np.nan]]), SHEET)
    np.testing.assert_allclose(back[:-1], P, atol=1e-6)
    assert np.isnan(back[-1]).all()
    np.testing.assert_array_equal(line_pixels(np.array([5.0, 6.0]), 0), [[0, 5.0], [1, 6.0]])
    np.testing.assert_array_equal(line_pixels(np.array([5.0, 6.0]), 1), [[5.0, 0], [6.0, 1]])


def test_traverse_shift_and_y_at_origin():
    s = shifted_sheet(SHEET, 25.0)
    y0 = sheet_y_at_origin(SHEET)
    assert sheet_y_at_origin(s) == pytest.approx(y0 + 25.0)
    p = np.array([[10.0, 0.0, 5.0]])
    p[0, 1] = (SHEET.d - SHEET.normal[0] * 10 - SHEET.normal[2] * 5) / SHEET.normal[1]
    assert s.signed_distance(p + [0, 25.0, 0]) == pytest.approx(0.0, abs=1e-9)


def test_smoothing_keeps_the_kink_and_reduces_speckle():
    rng = np.random.default_rng(5)
    x = np.arange(0, 200, 0.5) + rng.uniform(-0.1, 0.1, 400)
    truth = wedge_height(40.0, 0.6)  # sharp kink at the toe, x = 66.7
    z0 = truth(x, 0 * x)
    xg = np.arange(0, 200, 0.5)
    zt = truth(xg, 0 * xg)
    zg, _ = smooth_resample(x, z0, xg, window_mm=10.0)
    off_kink = np.abs(xg - 40 / 0.6) > 0.6  # the data cannot place the kink between its two neighbours
    assert np.nanmax(np.abs(zg - zt)[off_kink]) < 1e-6  # noise-free: exact, right up to the kink and the blade
    assert np.nanmax(np.abs(zg - zt)) < 0.3
    noise = 0.3 * rng.standard_normal(len(x))
    zn, _ = smooth_resample(x, z0 + noise, xg, window_mm=10.0)
    raw, _ = smooth_resample(x, z0 + noise, xg, window_mm=0.0)
    rms = np.sqrt(np.mean((zn - zt) ** 2))
    assert rms < 0.45 * np.sqrt(np.mean((raw - zt) ** 2))
    # no rounding off: averaged over noise realisations, the estimate at the kink is unbiased,
    # whereas a plain running mean of the same window rounds it off by ~ slope * window / 8
    near_kink = np.abs(xg - 40 / 0.6) < 1.0
    bias = np.mean([smooth_resample(x, z0 + 0.3 * rng.standard_normal(len(x)), xg, window_mm=10.0)[0] - zt
                    for _ in range(40)], axis=0)
    assert np.max(np.abs(bias[near_kink])) < 0.12, bias[near_kink]

    rm = uniform_filter1d(zt, 21)
    assert np.max(np.abs(rm - zt)[near_kink]) > 0.5


def test_gaps_outliers_and_ends():
    x = np.arange(0, 100, 0.5)
    z = 0.1 * x
    keep = (x < 40) | (x > 50)
    z_sp = z.copy()
    z_sp[30] += 15.0  # a stray peak
    xg = np.arange(-10, 110, 0.5)
    zg, vg = smooth_resample(x[keep], z_sp[keep], xg, window_mm=5.0, values=np.ones(keep.sum()))
    assert np.isnan(zg[(xg > 41.5) & (xg < 48.5)]).all()
    assert np.isnan(zg[(xg < -2) | (xg > 102)]).all()
    ok = np.isfinite(zg)
    np.testing.assert_allclose(zg[ok], 0.1 * xg[ok], atol=1e-6)  # the outlier was dropped
    assert np.isnan(vg[(xg > 41.5) & (xg < 48.5)]).all() and np.all(vg[ok] == 1)
    empty, _ = smooth_resample([1.0], [1.0], xg)
    assert np.isnan(empty).all()


def test_parabolas_follow_curvature_that_lines_round_off():
    """degree=2: unbiased on a cubic profile away from the ends; straight lines over a window w are off by ~ curvature w^2 / 24."""
    x = np.arange(0, 150, 0.5) + 0.05
    xg = np.arange(0, 150, 0.5)
    f = lambda t: 40.0 - 0.5 * t + 2e-3 * t**2 + 4e-6 * t**3  # noqa: E731
    interior = (xg > 20) & (xg < 130)
    zq, _ = smooth_resample(x, f(x), xg, window_mm=32.0, degree=2)
    np.testing.assert_allclose(zq[interior], f(xg)[interior], atol=1e-3)  # (points not quite symmetric about the grid)
    zl, _ = smooth_resample(x, f(x), xg, window_mm=32.0, degree=1)
    curvature = 4e-3 + 24e-6 * xg
    np.testing.assert_allclose((zl - f(xg))[interior], (curvature * 32.0**2 / 24)[interior], rtol=0.05)
    with pytest.raises(ValueError, match="degree"):
        smooth_resample(x, f(x), xg, degree=3)


def test_parabolas_keep_the_kink_and_beat_lines_on_noise():
    rng = np.random.default_rng(7)
    x = np.arange(0, 200, 0.5) + rng.uniform(-0.1, 0.1, 400)
    truth = wedge_height(40.0, 0.6)  # sharp kink at the toe, x = 66.7
    z0 = truth(x, 0 * x)
    xg = np.arange(0, 200, 0.5)
    zt = truth(xg, 0 * xg)
    zg, _ = smooth_resample(x, z0, xg, window_mm=32.0, degree=2)
    off_kink = np.abs(xg - 40 / 0.6) > 0.6
    assert np.nanmax(np.abs(zg - zt)[off_kink]) < 1e-6  # noise-free: the kink is found and not crossed
    runs = [(smooth_resample(x, z0 + n, xg, window_mm=32.0, degree=2)[0], smooth_resample(x, z0 + n, xg, window_mm=10.0)[0])
            for n in (0.3 * rng.standard_normal(len(x)) for _ in range(30))]
    err_q = np.array([q - zt for q, _ in runs])
    err_l = np.array([lin - zt for _, lin in runs])
    assert np.sqrt(np.mean(err_q**2)) < 0.85 * np.sqrt(np.mean(err_l**2))
    near_kink = np.abs(xg - 40 / 0.6) < 1.0
    assert np.max(np.abs(err_q.mean(axis=0)[near_kink])) < 0.25  # not rounded off (a running mean: > 0.5)
