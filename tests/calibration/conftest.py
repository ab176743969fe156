"""Rendered calibration sets shared by the calibration tests (made once per session)."""

import numpy as np
import pytest

from profilometry.core.geometry import Camera, Plane, look_at_pose
from profilometry.core.rig import Board
from profilometry.synthetic import boards as B

BOARD = Board(9, 6, 25.0)


def lab_rig():
    """640x480, barrel distortion, camera high and to the left, red sheet tilted 8 deg."""
    K = np.array([[900.0, 0, 322.4], [0, 901.5, 238.7], [0, 0, 1]])
    dist = np.array([-0.11, 0.09, 4e-4, -3e-4, -0.02])
    rvec, tvec = look_at_pose([60.0, -130.0, 640.0], [150.0, 185.0, 0.0])
    cam = Camera(K, dist, rvec, tvec, (640, 480))
    a = np.deg2rad(8.0)
    sheet = Plane.from_point_normal([150.0, 180.0, 0.0], [0.03, np.cos(a), np.sin(a)]).oriented(1)
    return cam, sheet


def webcam_rig():
    return B.example_camera("webcam")


RIGS = {
    "lab": dict(rig=lab_rig, colour="red", origin=(40.0, 150.0), yaw=0.0, kw=dict(read_noise=1.5, shot_noise=0.3)),
    "webcam": dict(
        rig=webcam_rig,
        colour="green",
        origin=(30.0, 140.0),
        yaw=5.0,
        kw=dict(read_noise=2.5, shot_noise=0.4, jpeg_quality=80, scene=B.Scene(uneven=0.45)),
    ),
}


@pytest.fixture(scope="session")
def calsets(tmp_path_factory):
    """Lazily rendered sets: ``calsets(name) -> (folder, truth, camera, sheet)``."""
    cache = {}

    def get(name):
        if name not in cache:
            spec = RIGS[name]
            cam, sheet = spec["rig"]()
            folder = tmp_path_factory.mktemp(f"cal_{name}")
            rng = np.random.default_rng(20261213 + len(name))
            truth = B.render_calibration_set(
                folder, cam, sheet, BOARD, origin_xy=spec["origin"], yaw_deg=spec["yaw"], laser_colour=spec["colour"],
                n_intrinsics=16, n_laser=6, rng=rng, intrinsics_kw=dict(max_tilt_deg=55.0, min_tilt_deg=20.0), laser_kw=dict(height_range_mm=(5.0, 110.0)), supersample=4, **spec["kw"],
            )
            cache[name] = (folder, truth, cam, sheet)
        return cache[name]

    return get
