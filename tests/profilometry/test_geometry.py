import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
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


@settings(max_examples=60, deadline=None)
@given(
    tilt=st.floats(-0.4, 0.4),
    yaw=st.floats(-0.3, 0.3),
    offset=st.floats(120.0, 260.0),
    k1=st.floats(-0.3, 0.1),
    x=st.floats(0.0, 300.0),
    z=st.floats(0.0, 80.0),
)
def test_back_projection_round_trip_on_any_sheet(tilt, yaw, offset, k1, x, z):
    """Any sheet the rig can see and any point on it: pixels -> sheet -> pixels is the identity."""
    cam = _camera(dist=(k1, 0.0, 0.0, 0.0, 0.0))
    plane = Plane([yaw, 1.0, tilt], offset)
    n = plane.normal
    pt = np.array([[x, (plane.d - n[0] * x - n[2] * z) / n[1], z]])
    uv = project_points(cam, pt)
    inside = (0 <= uv[0, 0] < 1600) and (0 <= uv[0, 1] < 1200)
    assume(inside)
    back = pixels_to_world_on_plane(cam, uv, plane)
    assert_allclose(back, pt, atol=1e-5)
    assert_allclose(project_points(cam, back), uv, atol=1e-6)
