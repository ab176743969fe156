"""The board renderer: corners where the camera model says, canonical order, determinism, files."""

import json

import cv2
import numpy as np
import pytest

from calibration.corners import find_corners
from profilometry.core.geometry import Plane, project_points, rotation_matrix
from profilometry.core.rig import Board
from profilometry.synthetic import boards as B

BOARD = Board(9, 6, 25.0)


def _rms(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


@pytest.mark.parametrize("kind", ["webcam", "lab"])
def test_rendered_corners_match_projection(kind):
    cam, _ = B.example_camera(kind)
    poses = B.random_board_poses(cam, BOARD, 2, np.random.default_rng(11))
    for rv, tv in poses:
        img = B.render_board_image(cam, BOARD, rv, tv, scene=B.Scene(table=False))
        truth = B.project_board_corners(cam, BOARD, rv, tv)
        c = find_corners(img, BOARD)
        assert c is not None
        assert _rms(c, truth) < 0.02  # issue 2


def test_table_board_pose_and_canonical_corner():
    rv, tv = B.table_board_pose(BOARD, (30.0, 175.0), 90.0)
    w = B.board_corners_world(BOARD, rv, tv)
    assert np.allclose(w[0], [30, 175, 0]) and np.allclose(w[:, 2], 0)
    assert np.allclose(w[1] - w[0], [0, 25, 0], atol=1e-12)  # x axis rotated by the yaw


def test_outer_square_diagonal_to_corner_0_is_black():
    cam, _ = B.example_camera("webcam")
    rv, tv = B.table_board_pose(BOARD, (60.0, 150.0), 0.0)
    rad = B.render_scene(cam, BOARD, rv, tv, supersample=1)
    uv = B.project_board_corners(cam, BOARD, rv, tv)

    R = rotation_matrix(rv)
    probe = np.array([[-12.5, -12.5, 0], [-12.5, 12.5, 0], [12.5, 12.5, 0]]) @ R.T + tv
    p = np.rint(project_points(cam, probe)).astype(int)
    vals = [rad[v, u, 1] for u, v in p]
    assert vals[0] < 0.3 * vals[1] and vals[2] < 0.3 * vals[1]
    assert np.all(np.isfinite(uv))


def test_determinism_and_noise():
    cam, sheet = B.example_camera("webcam")
    rv, tv = B.table_board_pose(BOARD, (60.0, 150.0), 0.0)
    a = B.render_board_image(cam, BOARD, rv, tv, sheet=sheet, rng=np.random.default_rng(1), read_noise=2.0, supersample=3)
    b = B.render_board_image(cam, BOARD, rv, tv, sheet=sheet, rng=np.random.default_rng(1), read_noise=2.0, supersample=3)
    c = B.render_board_image(cam, BOARD, rv, tv, sheet=sheet, rng=np.random.default_rng(2), read_noise=2.0, supersample=3)
    assert a.dtype == np.uint8 and a.shape == (480, 640, 3)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_laser_line_lies_on_sheet_and_continues_off_board():
    cam, sheet = B.example_camera("webcam")
    rv, tv = B.table_board_pose(BOARD, (60.0, 150.0), 0.0)
    on = B.render_scene(cam, BOARD, rv, tv, sheet=sheet, laser_colour="green", laser_power=400.0, supersample=2)
    off = B.render_scene(cam, BOARD, rv, tv, supersample=2)
    d = on[:, :, 1] - off[:, :, 1]
    # sample the sheet/z=0 line: on the board (white or black) and beyond it on the table
    xs = np.array([-40.0, 100.0, 150.0, 400.0])
    ys = (sheet.d - sheet.normal[0] * xs) / sheet.normal[1]
    uv = project_points(cam, np.column_stack([xs, ys, np.zeros(4)]))
    assert np.isfinite(uv).all()
    for u, v in np.rint(uv).astype(int):
        if 0 <= u < 640 and 0 <= v < 480:
            assert d[v, u] > 5.0


def test_render_calibration_set(tmp_path):
    cam, sheet = B.example_camera("webcam")
    truth = B.render_calibration_set(tmp_path, cam, sheet, BOARD, origin_xy=(30.0, 140.0), yaw_deg=0.0, laser_colour="green",
                                     n_intrinsics=2, n_laser=2, rng=np.random.default_rng(5), supersample=2)
    t = json.loads((tmp_path / "truth.json").read_text())
    assert t["origin_xy"] == [30.0, 140.0] and len(t["files"]["intrinsics"]) == 2
    for f in t["files"]["intrinsics"] + t["files"]["laser_on"] + t["files"]["laser_off"] + [t["files"]["table"]]:
        assert cv2.imread(str(tmp_path / f)).shape == (480, 640, 3)
    assert np.allclose(B.camera_from_dict(truth["camera"]).centre, cam.centre)
    assert Plane(t["sheet"]["normal"], t["sheet"]["d"]).normal[1] > 0
