"""Fast unit tests of the calibration pieces on arrays."""

import cv2
import numpy as np
import pytest

from calibration.corners import canonical_order, find_corners
from calibration.sheet import fit_sheet, line_centres
from calibration.world import world_pose_from_table
from profilometry.core.errors import InputError
from profilometry.core.geometry import Plane
from profilometry.synthetic import boards as B
from tests.calibration.conftest import BOARD, webcam_rig


@pytest.fixture(scope="module")
def table_images():
    cam, _ = webcam_rig()
    out = {}
    for yaw, origin in ((0, (40.0, 150.0)), (90, (220.0, 120.0)), (180, (250.0, 260.0)), (270, (60.0, 300.0))):
        rv, tv = B.table_board_pose(BOARD, origin, yaw)
        out[yaw] = (B.render_board_image(cam, BOARD, rv, tv, supersample=4), B.project_board_corners(cam, BOARD, rv, tv))
    return cam, out


@pytest.mark.parametrize("yaw", [0, 90, 180, 270])
def test_canonical_order_all_rotations(table_images, yaw):
    cam, imgs = table_images
    img, truth = imgs[yaw]
    assert np.all(np.isfinite(truth))
    c = find_corners(img, BOARD)
    assert c is not None
    assert np.sqrt(np.mean(np.sum((c - truth) ** 2, axis=1))) < 0.1


@pytest.mark.parametrize("flip", ["rows", "cols", "both", "none"])
def test_canonical_order_any_detector_order(table_images, flip):
    cam, imgs = table_images
    img, truth = imgs[0]

    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    g = truth.reshape(BOARD.rows, BOARD.cols, 2)
    g = {"rows": g[::-1], "cols": g[:, ::-1], "both": g[::-1, ::-1], "none": g}[flip]
    out = canonical_order(g.reshape(-1, 2), grey, BOARD)
    assert np.allclose(out, truth)


def test_world_pose_from_table_round_trip():
    cam, _ = webcam_rig()
    rv, tv = B.table_board_pose(BOARD, (12.0, 34.0), 20.0)

    R_b = cv2.Rodrigues(rv)[0]
    # board-to-camera = world-to-camera o board-to-world
    R_bc = cam.R @ R_b
    t_bc = cam.R @ tv + cam.tvec
    r, t = world_pose_from_table(cv2.Rodrigues(R_bc)[0].ravel(), t_bc, origin_xy=(12.0, 34.0), yaw_deg=20.0)
    assert np.allclose(cv2.Rodrigues(r)[0], cam.R, atol=1e-12) and np.allclose(t, cam.tvec, atol=1e-9)


def _sheet_points(rng, normals, sheet):
    pts = []
    for n in normals:
        n = np.asarray(n, float) / np.linalg.norm(n)
        d = np.cross(n, sheet.normal)
        d /= np.linalg.norm(d)
        p0 = np.array([100.0, 0, 20 * rng.uniform()])
        p0 -= sheet.signed_distance(p0[None])[0] * sheet.normal
        t = rng.uniform(-100, 100, 200)
        pts.append(p0 + t[:, None] * d + 0.02 * rng.standard_normal((200, 3)))
    return pts


def test_fit_sheet_recovers_plane_with_outliers():
    rng = np.random.default_rng(3)
    sheet = Plane([0.05, 0.98, 0.15], 170.0).oriented(1)
    normals = [[0, 0.3, 1], [0.4, -0.2, 1], [-0.3, 0.1, 1]]
    pts = _sheet_points(rng, normals, sheet)
    pts[0][:20] += rng.uniform(-30, 30, (20, 3))
    fit = fit_sheet(pts, normals, rng=np.random.default_rng(0))
    assert np.degrees(np.arccos(fit.plane.normal @ sheet.normal)) < 0.01
    assert abs(fit.plane.d - sheet.d) < 0.02 and fit.rms_mm < 0.06 and fit.plane.normal[1] > 0


def test_fit_sheet_degenerate_inputs():
    rng = np.random.default_rng(4)
    sheet = Plane([0, 1, 0.1], 170.0)
    with pytest.raises(InputError, match="parallel"):
        fit_sheet(_sheet_points(rng, [[0, 0.2, 1], [0, 0.2, 1.0001]], sheet), [[0, 0.2, 1], [0, 0.2, 1.0001]])
    with pytest.raises(InputError, match="only 10 laser points"):
        fit_sheet([np.zeros((5, 3)), np.ones((5, 3))], [[0, 0, 1], [0, 1, 1]])


def test_fit_sheet_rejects_a_plane_found_on_one_board():
    """Points of one board's own texture (a white line lost on white squares) are not a sheet: a clear error."""
    rng = np.random.default_rng(5)
    normals = [[0, 0.3, 1], [0.4, -0.2, 1], [-0.3, 0.1, 1]]
    n0 = np.asarray(normals[0], float) / np.linalg.norm(normals[0])
    e1 = np.cross(n0, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n0, e1)
    board = [100.0, 150.0, 40.0] + rng.uniform(-60, 60, (300, 1)) * e1 + rng.uniform(-40, 40, (300, 1)) * e2
    board += 0.02 * rng.normal(size=board.shape)
    scattered = [rng.uniform([0, 100, 0], [300, 250, 100], (15, 3)) for _ in range(2)]
    with pytest.raises(InputError, match="only 1 of 3 board poses"):
        fit_sheet([board, *scattered], normals)
    # a plane through points of two boards, lying along the first: board texture
    with pytest.raises(InputError, match="lies along board pose 1"):
        fit_sheet([board, board[:40] + 0.02 * rng.normal(size=(40, 3)), scattered[0]], normals)


def test_line_centres_subpixel_and_mask_edges():
    H, W = 120, 200
    v = np.arange(H)[:, None]
    u = np.arange(W)[None, :]
    centre = 50.3 + 0.1 * u
    s = 100 * np.exp(-0.5 * ((v - centre) / 1.6) ** 2)
    mask = np.zeros((H, W), bool)
    mask[10:110, 20:150] = True
    uv = line_centres(s, mask)
    assert uv[:, 0].min() >= 20 and uv[:, 0].max() < 150
    assert np.sqrt(np.mean((uv[:, 1] - (50.3 + 0.1 * uv[:, 0])) ** 2)) < 0.05
