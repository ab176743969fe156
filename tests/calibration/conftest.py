"""Rendered calibration sets shared by the calibration tests (made once per session)."""

import cv2
import numpy as np
import pytest

from calibration.boards import CharucoBoard
from calibration.driver import calibrate, expand_paths
from profilometry.core.geometry import Camera, Plane, look_at_pose
from profilometry.core.rig import Board
from profilometry.io.rig import save_rig
from profilometry.synthetic import boards as B

BOARD = Board(9, 6, 25.0)
CHARUCO = CharucoBoard(9, 6, 25.0, "DICT_5X5_100")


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


def big_rig():
    """1600x1200, the lab geometry with a longer lens (the issue's independent set's size)."""
    K = np.array([[1850.0, 0, 801.2], [0, 1852.0, 598.4], [0, 0, 1]])
    dist = np.array([-0.12, 0.10, 3e-4, -2e-4, -0.02])
    rvec, tvec = look_at_pose([60.0, -130.0, 640.0], [150.0, 185.0, 0.0])
    cam = Camera(K, dist, rvec, tvec, (1600, 1200))
    a = np.deg2rad(8.0)
    sheet = Plane.from_point_normal([150.0, 180.0, 0.0], [0.03, np.cos(a), np.sin(a)]).oriented(1)
    return cam, sheet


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
    """Lazily rendered sets: ``calsets(name) -> (folder, truth, camera, sheet)``.

    Each has a ``reference.png`` (the bare table, laser on) rendered last, so
    the other images are those the set always had.
    """
    cache = {}

    def get(name):
        if name not in cache:
            spec = RIGS[name]
            cam, sheet = spec["rig"]()
            folder = tmp_path_factory.mktemp(f"cal_{name}")
            rng = np.random.default_rng(20261213 + len(name))
            truth = B.render_calibration_set(
                folder, cam, sheet, BOARD, origin_xy=spec["origin"], yaw_deg=spec["yaw"], laser_colour=spec["colour"],
                n_intrinsics=16, n_laser=6, rng=rng, intrinsics_kw=dict(max_tilt_deg=55.0, min_tilt_deg=20.0), laser_kw=dict(height_range_mm=(5.0, 110.0)),
                supersample=4, reference=True, **spec["kw"],
            )
            cache[name] = (folder, truth, cam, sheet)
        return cache[name]

    return get


def hard_views(cam, board, n, rng, *, partial=0, fill=(0.25, 0.7), max_blur=2.5, supersample=3):
    """Board views as real photographs make them: blur, glare on every other view, uneven light, noise, JPEG.

    ``n`` whole views (tilted up to 60 deg, a quarter to 0.7 of the width), then
    ``partial`` views partly out of view near the corners and edges.  Blur is
    in 640-px units (scaled with the image width).

    Returns
    -------
    list of (image, true corners (cols*rows, 2) px, partial: bool)
    """
    poses = B.random_board_poses(cam, board, n, rng, max_tilt_deg=60, min_tilt_deg=15, fill=fill)
    if partial:
        poses += B.partial_board_poses(cam, board, partial, rng)
    out = []
    for k, (rv, tv) in enumerate(poses):
        blur = rng.uniform(0.5, max_blur) * cam.width / 640
        glare = rng.uniform(120, 260) if k % 2 == 0 else 0.0
        scene = B.Scene(table=False, uneven=rng.uniform(0, 0.5), glare=glare, glare_centre=(rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8)),
                        glare_radius=rng.uniform(0.08, 0.2))
        img = B.render_board_image(cam, board, rv, tv, scene=scene, supersample=supersample, rng=rng, read_noise=2.0, shot_noise=0.4,
                                   blur_px=blur, jpeg_quality=int(rng.uniform(60, 95)))
        out.append((img, B.project_board_corners(cam, board, rv, tv), k >= n))
    return out


def plain_opencv(img, board):
    """Plain OpenCV: ``findChessboardCorners`` (default flags) and ``cornerSubPix``; corners in its own order or None."""
    g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    ok, c = cv2.findChessboardCorners(g, (board.cols, board.rows))
    if not ok:
        return None
    return cv2.cornerSubPix(g, c, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-3)).reshape(-1, 2)


def plain_sb(img, board):
    """``findChessboardCornersSB`` with default flags; corners in its own order or None."""
    ok, c = cv2.findChessboardCornersSB(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), (board.cols, board.rows))
    return c.reshape(-1, 2) if ok else None


def rms_any_order(c, truth, board):
    """RMS distance, px, of a detector's grid from the truth in the best of its four flips (plain OpenCV's order is not canonical)."""
    G = np.asarray(c, float).reshape(board.rows, board.cols, 2)
    return min(float(np.sqrt(np.mean(np.sum((g.reshape(-1, 2) - truth) ** 2, axis=1)))) for g in (G, G[::-1], G[:, ::-1], G[::-1, ::-1]))


def render_special(name, folder):
    """Render one of the issue-18 sets into ``folder``: ``(truth, camera, sheet, board)`` (see :func:`special_sets`)."""
    if name == "charuco":
        cam, sheet = lab_rig()
        board = CHARUCO
        truth = B.render_calibration_set(
            folder, cam, sheet, board, origin_xy=(40.0, 150.0), laser_colour="red", n_intrinsics=10, n_partial=6, n_laser=6,
            rng=np.random.default_rng(18), intrinsics_kw=dict(max_tilt_deg=55.0, min_tilt_deg=20.0, fill=(0.45, 0.8)),
            laser_kw=dict(height_range_mm=(5.0, 110.0)), supersample=3, reference=True, read_noise=1.5, shot_noise=0.3,
        )
    elif name == "hard1600":
        cam, sheet = big_rig()
        board = BOARD
        scene = B.Scene(uneven=0.3, glare=140.0, glare_centre=(0.6, 0.35), glare_radius=0.15)
        truth = B.render_calibration_set(
            folder, cam, sheet, board, origin_xy=(40.0, 150.0), laser_colour="red", n_intrinsics=14, n_partial=4, n_empty=2, n_laser=6,
            rng=np.random.default_rng(1600), intrinsics_kw=dict(max_tilt_deg=55.0, min_tilt_deg=20.0), laser_kw=dict(height_range_mm=(5.0, 110.0)),
            supersample=2, reference=True, read_noise=2.0, shot_noise=0.4, jpeg_quality=85, blur_px=1.6, scene=scene,
        )
    else:
        raise KeyError(name)
    return truth, cam, sheet, board


@pytest.fixture(scope="session")
def special_sets(tmp_path_factory):
    """Lazily rendered sets for issue 18: ``special_sets(name) -> (folder, truth, camera, sheet, board)``.

    ``charuco``: the lab rig with a ChArUco board, 10 whole and 6 partial
    intrinsics views.  ``hard1600``: 1600x1200 with blur (1.6 px), glare,
    uneven light and JPEG; 14 whole views plus 4 chessboards partly out of
    view and 2 views without a board; the laser runs off the boards onto the
    table.
    """
    cache = {}

    def get(name):
        if name not in cache:
            folder = tmp_path_factory.mktemp(f"cal_{name}")
            cache[name] = (folder, *render_special(name, folder))
        return cache[name]

    return get


def calibrate_rendered_set(folder, truth, *, board=BOARD, output=None, **kw):
    """``calibrate`` on a rendered set's folder (intrinsics, table, laser on/off), saving the rig to ``output``."""
    rep = calibrate(
        board=board,
        intrinsics=expand_paths([str(folder / "intrinsics" / "*.png")], "intrinsics"),
        table=folder / "table.png",
        origin_xy=truth["origin_xy"],
        yaw_deg=truth["yaw_deg"],
        laser_on=expand_paths([str(folder / "laser" / "*_on.png")], "laser_on"),
        laser_off=expand_paths([str(folder / "laser" / "*_off.png")], "laser_off"),
        laser_colour=truth["laser_colour"],
        **kw,
    )
    if output is not None:
        save_rig(rep.rig, output)
    return rep
