import numpy as np
from numpy.testing import assert_allclose

from profilometry.core.geometry import Camera, Plane, look_at_pose, pixels_to_world_on_plane, project_points


def _camera(dist=(-0.25, 0.1, 0.001, -0.0005, -0.02)):
    rvec, tvec = look_at_pose([150.0, -400.0, 450.0], [150.0, 200.0, 0.0])
    K = [[1400.0, 0, 800.0], [0, 1400.0, 600.0], [0, 0, 1]]
    return Camera(K, dist, rvec, tvec, (1600, 1200))


def test_look_at_puts_target_at_principal_point():
    cam = _camera(dist=(0, 0, 0, 0, 0))
    uv = project_points(cam, [[150.0, 200.0, 0.0]])
    assert_allclose(uv, [[800.0, 600.0]], atol=1e-9)
    assert_allclose(cam.centre, [150.0, -400.0, 450.0], atol=1e-9)


def test_image_axes_follow_opencv_convention():
    cam = _camera(dist=(0, 0, 0, 0, 0))
    uv = project_points(cam, [[150.0, 200.0, 0.0], [160.0, 200.0, 0.0], [150.0, 200.0, 10.0]])
    assert uv[1, 0] > uv[0, 0]  # +x world to the right
    assert uv[2, 1] < uv[0, 1]  # up in the world is up in the image


def test_back_projection_inverts_projection_with_distortion():
    rng = np.random.default_rng(1)
    cam = _camera()
    plane = Plane([0.05, 1.0, -0.2], 180.0)
    pts = rng.uniform([0, 150, 0], [300, 250, 60], size=(200, 3))
    # move points onto the plane along y
    n = plane.normal
    pts[:, 1] = (plane.d - n[0] * pts[:, 0] - n[2] * pts[:, 2]) / n[1]
    uv = project_points(cam, pts)
    back = pixels_to_world_on_plane(cam, uv, plane)
    assert_allclose(back, pts, atol=1e-6)


def test_points_behind_camera_are_nan():
    cam = _camera()
    uv = project_points(cam, [[150.0, -1000.0, 450.0]])
    assert np.isnan(uv).all()


def test_plane_orientation_and_normalisation():
    p = Plane([0, -2.0, 0], -10.0).oriented(1)
    assert_allclose(p.normal, [0, 1, 0])
    assert_allclose(p.d, 5.0)
