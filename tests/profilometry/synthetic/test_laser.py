import cv2
import numpy as np
import pytest

from profilometry.core.geometry import Camera, Plane, look_at_pose
from profilometry.synthetic.laser import GrainTexture, LaserRenderer, sheet_surface_curve, wedge_height, write_frames, write_video


def _camera_a():
    rvec, tvec = look_at_pose([150.0, -400.0, 450.0], [150.0, 200.0, 0.0])
    return Camera([[600.0, 0, 320.0], [0, 600.0, 240.0], [0, 0, 1]], (-0.15, 0.05, 0.001, -0.001, 0.0), rvec, tvec, (640, 480))


def _camera_b():
    rvec, tvec = look_at_pose([20.0, -300.0, 320.0], [120.0, 180.0, 10.0])
    return Camera([[700.0, 0, 330.0], [0, 690.0, 235.0], [0, 0, 1]], (0.08, -0.03, -0.0008, 0.0005, 0.01), rvec, tvec, (640, 480))


SHEET_A = Plane([0.0, 1.0, 0.0], 200.0)
SHEET_B = Plane([0.08, 1.0, -0.12], 180.0)


def _bumpy(x, y):
    x = np.asarray(x, dtype=np.float64)
    return 20.0 + 0.08 * x + 6.0 * np.sin(x / 40.0) + 0.01 * (np.asarray(y) - 200.0)


@pytest.mark.parametrize("camera, sheet, colour", [(_camera_a(), SHEET_A, "red"), (_camera_b(), SHEET_B, "green")])
def test_stripe_centre_lies_on_projected_curve(camera, sheet, colour):
    r = LaserRenderer(camera, colour=colour, stripe_fwhm_px=4.0, power=200.0)
    frame, truth = r.render(sheet, _bumpy, x_range=(10.0, 290.0))
    ch = {"red": 2, "green": 1}[colour]
    img = frame[..., ch].astype(np.float64)
    uv = truth.uv[truth.visible]
    order = np.argsort(uv[:, 0])
    u_t, v_t = uv[order, 0], uv[order, 1]
    cols = np.arange(int(np.ceil(u_t.min())) + 8, int(np.floor(u_t.max())) - 8)
    assert len(cols) > 150
    v_true = np.interp(cols, u_t, v_t)
    half = int(np.ceil(4 * r.sigma)) + 1
    errs = []
    for j, vt in zip(cols, v_true):
        rows = np.arange(int(round(vt)) - half, int(round(vt)) + half + 1)
        w = img[rows, j]
        errs.append((w * rows).sum() / w.sum() - vt)
    errs = np.abs(np.asarray(errs))
    assert errs.max() < 0.02, errs.max()


def test_curve_points_are_on_sheet_and_surface():
    x = np.linspace(0, 300, 301)
    P = sheet_surface_curve(SHEET_B, _bumpy, x)
    np.testing.assert_allclose(SHEET_B.signed_distance(P), 0.0, atol=1e-9)
    np.testing.assert_allclose(P[:, 2], _bumpy(P[:, 0], P[:, 1]), atol=1e-9)


def test_determinism_and_truth_reprojects_onto_stripe():
    cam = _camera_a()
    r = LaserRenderer(cam, stripe_fwhm_px=4.0, power=180.0)
    h = wedge_height(40.0, 0.6, front_radius=2.0)
    kw = dict(x_range=(0.0, 300.0), speckle_contrast=0.6, ambient=30.0, read_noise=1.0, shot_noise=0.3, jpeg_quality=90, blade_height=70.0)
    tex = GrainTexture(np.random.default_rng(3), centre=(150.0, -200.0))
    f1, t1 = r.render(SHEET_A, h, rng=np.random.default_rng(7), texture=tex, **kw)
    f2, _ = r.render(SHEET_A, h, rng=np.random.default_rng(7), texture=tex, **kw)
    f3, _ = r.render(SHEET_A, h, rng=np.random.default_rng(8), texture=tex, **kw)
    assert np.array_equal(f1, f2) and not np.array_equal(f1, f3)
    # truth height along the line is the surface
    np.testing.assert_allclose(t1.z, h(t1.x, t1.y), atol=1e-6)
    # re-projected truth lands on the stripe: red excess is bright there
    red = f1[..., 2].astype(int) - np.maximum(f1[..., 1], f1[..., 0]).astype(int)
    uv = np.rint(t1.uv[t1.visible][::40]).astype(int)
    vals = np.array([red[max(v - 1, 0):v + 2, u].max() for u, v in uv if 0 <= u < 640 and 0 <= v < 480])
    assert np.median(vals) > 60
    assert t1.y_at_layer() == pytest.approx(200.0)


def test_dropouts_and_occlusion_are_not_visible():
    cam = _camera_a()
    r = LaserRenderer(cam)
    frame, truth = r.render(SHEET_A, wedge_height(40.0, 0.6), x_range=(0.0, 300.0), dropouts=[(120.0, 140.0)])
    inside = (truth.x > 120) & (truth.x < 140)
    assert not truth.visible[inside].any() and truth.visible[((truth.x < 119.9) | (truth.x > 140.1))].all()
    uv = truth.uv[(truth.x > 127) & (truth.x < 133)]
    u0, u1 = int(uv[:, 0].min()), int(uv[:, 0].max())
    assert frame[:, u0:u1 + 1, 2].max() < 10  # no stripe there
    grid = np.arange(0, 300, 1.0)
    hg = truth.height_on_grid(grid)
    assert np.isnan(hg[(grid > 121) & (grid < 139)]).all() and np.isfinite(hg[(grid > 10) & (grid < 110)]).all()
    # a tall wall between the camera and the sheet hides the line
    def wall(x, y):
        x, y = np.asarray(x, float), np.asarray(y, float)
        return np.where((y > 0) & (y < 150) & (x > 100) & (x < 200), 400.0, 0.0) + 0 * x
    _, t2 = r.render(SHEET_A, wall, x_range=(0.0, 300.0))
    hidden = (t2.x > 120) & (t2.x < 180)
    assert not t2.visible[hidden].any() and t2.visible[(t2.x > 250)].all()


def test_texture_moves_with_table():
    tex = GrainTexture(np.random.default_rng(1), grain_mm=1.0, contrast=0.3, centre=(0.0, 0.0))
    x = np.linspace(100, 110, 50)
    y = np.full_like(x, 50.0)
    a0 = tex.albedo(x, y, 0.0)
    th = 0.1
    xr, yr = np.cos(th) * x - np.sin(th) * y, np.sin(th) * x + np.cos(th) * y  # the same grains after turning
    np.testing.assert_allclose(tex.albedo(xr, yr, th), a0, atol=1e-4)
    assert np.std(a0) > 0.05


def test_write_video_and_frames(tmp_path):
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(3)]
    p = write_video(tmp_path / "v.avi", frames, fps=25.0)
    cap = cv2.VideoCapture(str(p))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 3
    ok, f = cap.read()
    cap.release()
    assert ok and f.shape == (48, 64, 3)
    assert not list(tmp_path.glob(".*part*"))
    paths = write_frames(tmp_path / "frames", frames)
    assert [q.name for q in paths] == ["frame_00000.png", "frame_00001.png", "frame_00002.png"]
    assert np.array_equal(cv2.imread(str(paths[1])), frames[1])
    with pytest.raises(ValueError, match="fps"):
        write_video(tmp_path / "w.avi", frames, fps=0)
