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


def test_charuco_render_matches_opencv_print_and_detector():
    """A ChArUco board is rendered as OpenCV prints it; OpenCV's detector finds every corner where the camera model puts it."""
    from calibration.boards import CharucoBoard, charuco_spec_index, opencv_charuco_board
    from profilometry.core.geometry import Camera, look_at_pose

    board = CharucoBoard(9, 6, 25.0, "DICT_5X5_100")
    W, H, f = 1000, 700, 2000.0
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]])
    c = np.array([112.5, 62.5, 0.0])
    cam = Camera(K, np.zeros(5), *look_at_pose(c + [0, 0, 650.0], c, up=(0, 1, 0)), (W, H))
    rv, tv = B.table_board_pose(board, (0.0, 0.0), 0.0)
    img = B.render_board_image(cam, board, rv, tv, scene=B.Scene(table=False, ambient=1.0), supersample=3, grey=True)
    # the print, mapped onto the image through the board's homography: the same pattern
    ob = opencv_charuco_board(board)
    ppm = 8
    gen = ob.generateImage((250 * ppm, 175 * ppm), marginSize=0)
    src = np.array([[0, 0], [250, 0], [250, 175], [0, 175]], float)  # print mm, y down the print
    spec = np.column_stack([src[:, 0] - 25.0, 150.0 - src[:, 1], np.zeros(4)])  # board frame of calibration.boards
    dst = project_points(cam, spec @ rotation_matrix(rv).T + tv)
    Hm = cv2.getPerspectiveTransform((src * ppm).astype(np.float32), dst.astype(np.float32))
    warp = cv2.warpPerspective(gen, Hm, (W, H), flags=cv2.INTER_AREA, borderValue=128)
    inside = warp != 128
    assert inside.mean() > 0.5 and np.mean((warp[inside] > 127) == (img[inside] > 100)) > 0.97
    cc, ids, _, mids = cv2.aruco.CharucoDetector(ob).detectBoard(img)
    assert len(ids) == 54 and len(mids) == 35
    truth = B.project_board_corners(cam, board, rv, tv)
    assert np.abs(cc.reshape(-1, 2) - truth[charuco_spec_index(board, ids)]).max() < 0.15
    # docs/spec.md §2 order: corner 0 is OpenCV's first corner of its last row
    assert charuco_spec_index(board, [45])[0] == 0 and charuco_spec_index(board, [8])[0] == 53


def test_blur_glare_and_partial_poses():
    cam, _ = B.example_camera("webcam")
    poses = B.partial_board_poses(cam, BOARD, 8, np.random.default_rng(3))
    W, H = cam.image_size
    for rv, tv in poses:
        uv = B.project_board_corners(cam, BOARD, rv, tv)
        f = np.mean((uv[:, 0] >= 2) & (uv[:, 0] <= W - 3) & (uv[:, 1] >= 2) & (uv[:, 1] <= H - 3))
        assert 0.35 <= f <= 0.8
    rv, tv = B.random_board_poses(cam, BOARD, 1, np.random.default_rng(4))[0]
    sharp = B.render_board_image(cam, BOARD, rv, tv, scene=B.Scene(table=False), supersample=2, grey=True)
    soft = B.render_board_image(cam, BOARD, rv, tv, scene=B.Scene(table=False), supersample=2, grey=True, blur_px=2.0)
    gy = lambda a: np.abs(np.diff(a.astype(float), axis=0)).max()  # noqa: E731
    assert gy(soft) < 0.6 * gy(sharp)
    c = find_corners(soft, BOARD)
    assert c is not None and _rms(c, B.project_board_corners(cam, BOARD, rv, tv)) < 0.05  # a symmetric blur keeps the corners
    sc = B.Scene(table=False, glare=250.0, glare_centre=(0.5, 0.5), glare_radius=0.3)
    glare = B.render_board_image(cam, BOARD, rv, tv, scene=sc, supersample=1, grey=True)
    plain = B.render_board_image(cam, BOARD, rv, tv, scene=B.Scene(table=False), supersample=1, grey=True)
    assert (glare == 255).sum() > 100 and (plain == 255).sum() == 0 and glare.min() >= plain.min()
    with pytest.raises(ValueError, match="blur_px"):
        B.render_board_image(cam, BOARD, rv, tv, supersample=1, blur_px=-1)


def test_render_calibration_set_extras(tmp_path):
    cam, sheet = B.example_camera("webcam")
    truth = B.render_calibration_set(tmp_path, cam, sheet, BOARD, n_intrinsics=1, n_laser=2, n_partial=2, n_empty=1, reference=True, laser_colour="green",
                                     rng=np.random.default_rng(5), supersample=1, blur_px=0.8)
    f = truth["files"]
    assert len(f["partial"]) == 2 and len(f["empty"]) == 1 and f["reference"] == "reference.png"
    assert truth["board"]["kind"] == "chessboard" and truth["blur_px"] == 0.8 and len(truth["partial_poses"]) == 2
    ref = cv2.imread(str(tmp_path / "reference.png"))
    assert ref.shape == (480, 640, 3) and int(ref[:, :, 1].max()) - int(ref[:, :, 2].max()) > 40  # a green line on the bare table
