"""Issue 25: calibration on the photographs labs take -- any chessboard, partial views, the line on the margin, one bad pose.

One rendered 640x480 set (:func:`profilometry.synthetic.boards.render_photo_set`): an 8x6 chessboard (9x7 squares, no
unique corner 0), 8 whole and 3 partly visible intrinsics views, 4 laser poses whose line runs off the paper onto the
table, 2 whose line runs on the printed margin only, the first pose displaced by 3 cm.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from calibration.corners import BoardView, _cells_alternate, find_board, orient_corner0
from calibration.driver import LaserPose, _drop_bad_views, calibrate, expand_paths
from calibration.intrinsics import IntrinsicsResult
from calibration.sheet import board_region_mask, laser_points_on_board, laser_signal, line_centres, reject_outlier_poses, sheet_margins
from calibration.world import board_pose
from profilometry.app.cli import main
from profilometry.core.errors import ParameterError
from profilometry.core.geometry import project_points
from profilometry.core.rig import Board
from profilometry.extract.triangulate import _sheet_points, search_band
from profilometry.synthetic import boards as B
from tests.calibration.conftest import webcam_rig

ODD = Board(8, 6, 20.0)


@pytest.fixture(scope="module")
def photo_set(tmp_path_factory):
    folder = tmp_path_factory.mktemp("photos")
    cam, sheet = webcam_rig()
    truth = B.render_photo_set(folder, cam, sheet, ODD, rng=np.random.default_rng(2025), origin_xy=(30.0, 140.0), laser_colour="green",
                               n_intrinsics=8, n_partial=3, n_laser=4, n_margin=2, displaced_mm=30.0, supersample=2,
                               intrinsics_kw=dict(max_tilt_deg=55.0, min_tilt_deg=20.0), laser_kw=dict(height_range_mm=(5.0, 100.0)),
                               read_noise=2.0, shot_noise=0.3)
    return folder, truth, cam, sheet


def _calibrate(folder, truth, **kw):
    args = dict(board=ODD, intrinsics=expand_paths([str(folder / "intrinsics" / "*.png")], "intrinsics"), table=folder / "table.png",
                origin_xy=truth["origin_xy"], laser_on=expand_paths([str(folder / "laser" / "*_on.png")], "laser_on"),
                laser_off=expand_paths([str(folder / "laser" / "*_off.png")], "laser_off"), laser_colour=truth["laser_colour"])
    return calibrate(**{**args, **kw})


@pytest.fixture(scope="module")
def result(photo_set):
    folder, truth, cam, sheet = photo_set
    return _calibrate(folder, truth, corner0=truth["corner0"]), photo_set


def test_odd_by_odd_board_partial_views_and_world_frame(result):
    """9x7 squares: 80 % of the intrinsics views used, partial ones among them; corner0 puts the world frame where the truth has it."""
    rep, (folder, truth, cam, sheet) = result
    q = rep.rig.quality
    n = len(truth["files"]["intrinsics"]) + len(truth["files"]["partial"])
    assert q["intrinsics_views"] >= 0.8 * n and q["intrinsics_partial_views"] >= 1 and q["intrinsics_dropped"] == []
    K, Kt = rep.rig.camera.camera_matrix, cam.camera_matrix
    assert abs(K[0, 0] / Kt[0, 0] - 1) < 5e-3 and np.hypot(K[0, 2] - Kt[0, 2], K[1, 2] - Kt[1, 2]) < 3.0
    assert np.linalg.norm(rep.rig.camera.centre - cam.centre) < 3.0  # the table's corner 0 is the truth's, not its half turn
    assert rep.rig.extra["world_frame"]["corner0"] == truth["corner0"]


def test_partial_views_have_their_corner_ids_right(photo_set):
    """A partial view's object points (from its ids) and corners agree under the true camera to a fraction of a pixel."""
    folder, truth, cam, sheet = photo_set
    n = 0
    for f in truth["files"]["partial"]:
        v = find_board(cv2.imread(str(folder / f)), ODD, partial=True)
        if v is None:
            continue
        assert not v.complete(ODD) and len(v.ids) >= 8 and len(set(v.ids.tolist())) == len(v.ids)
        ok, r, t = cv2.solvePnP(v.object_points(ODD), v.corners, cam.camera_matrix, cam.dist_coeffs)
        uv, _ = cv2.projectPoints(v.object_points(ODD), r, t, cam.camera_matrix, cam.dist_coeffs)
        assert np.sqrt(np.mean(np.sum((uv.reshape(-1, 2) - v.corners) ** 2, axis=1))) < 0.3
        # and every corner is a true corner of the board
        true = B.project_board_corners(cam, ODD, np.asarray(truth["partial_poses"][truth["files"]["partial"].index(f)]["rvec"]),
                                       np.asarray(truth["partial_poses"][truth["files"]["partial"].index(f)]["tvec"]))
        assert np.min(np.linalg.norm(v.corners[:, None] - true[None], axis=2), axis=1).max() < 0.5
        n += 1
    assert n >= 1


def test_line_on_the_margin_used_and_never_beyond_the_paper(result):
    """Margin-only poses give points; no point of any pose lies beyond the paper (the line runs off it onto the table)."""
    rep, (folder, truth, cam, sheet) = result
    used = {f.split("/")[-1] for f in rep.laser_files}
    assert {f.split("/")[-1] for f in truth["files"]["margin"]} <= used
    s, m = ODD.square_mm, truth["board"]["margin_mm"]
    beyond_squares = 0
    for f, P in zip(rep.laser_files, rep.laser_points_world):
        pose = truth["laser_poses"][truth["files"]["laser_on"].index(f.split(str(folder) + "/")[-1])]
        b = (P - np.asarray(pose["tvec"])) @ cv2.Rodrigues(np.asarray(pose["rvec"]))[0]
        assert b[:, 0].min() > -s - m and b[:, 0].max() < ODD.cols * s + m
        assert b[:, 1].min() > -s - m and b[:, 1].max() < ODD.rows * s + m
        beyond_squares += int(np.sum((b[:, 0] < -s) | (b[:, 0] > ODD.cols * s) | (b[:, 1] < -s) | (b[:, 1] > ODD.rows * s)))
    assert beyond_squares > 50


def test_displaced_pose_dropped_and_the_verdict_after(result):
    """The pose 3 cm off is dropped with its reason; the sheet and the verdict come from the others."""
    rep, (folder, truth, cam, sheet) = result
    q = rep.rig.quality
    dropped = {k.split("/")[-1]: v for k, v in q["laser_poses_dropped"].items()}
    assert list(dropped) == [truth["files"]["displaced"].split("/")[-1]] and "held out" in next(iter(dropped.values()))
    n = rep.rig.laser_plane.normal
    assert np.degrees(np.arccos(min(1.0, n @ sheet.normal))) < 0.3 and abs(rep.rig.laser_plane.d - sheet.d) < 0.5
    assert q["laser_plane_cv_mm"] < 0.4 and q["verdict"] != "redo"


def test_symmetric_table_board_needs_corner0(photo_set, tmp_path, capsys):
    folder, truth, cam, sheet = photo_set
    with pytest.raises(ParameterError, match="corner0"):
        _calibrate(folder, truth)
    argv = ["calibrate", "--board", "8x6", "--square", "20", "--intrinsics", str(folder / "intrinsics" / "*.png"), "--table",
            str(folder / "table.png"), "--laser-on", str(folder / "laser" / "*_on.png"), "-o", str(tmp_path / "rig.json"), "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--corner0" in err[0] and "top-left" in err[0] and not (tmp_path / "rig.json").exists()
    # the half turn's corner: the other order; a corner neither order can have: an error naming the two it can
    v = find_board(cv2.imread(str(folder / "table.png")), ODD)
    opposite = {"top-left": "bottom-right", "bottom-right": "top-left", "top-right": "bottom-left", "bottom-left": "top-right"}
    a, b = orient_corner0(v, ODD, truth["corner0"]), orient_corner0(v, ODD, opposite[truth["corner0"]])
    np.testing.assert_allclose(a.corners, b.corners[::-1])
    # a corner neither order can have (the board square to the image, corner 0 at its bottom-left): an error naming the two it can
    s = ODD.square_mm
    xy = ODD.object_points()[:, :2]
    square_view = BoardView(np.column_stack([200 + 2 * xy[:, 0], 400 - 2 * xy[:, 1]]), np.arange(len(xy)))
    assert orient_corner0(square_view, ODD, "bottom-left") is square_view
    assert orient_corner0(square_view, ODD, "top-right").ids[0] == 0
    np.testing.assert_allclose(orient_corner0(square_view, ODD, "top-right").corners[0], [200 + 2 * 7 * s, 400 - 2 * 5 * s])
    with pytest.raises(ParameterError, match="can only lie at the bottom-left or the top-right"):
        orient_corner0(square_view, ODD, "top-left")


def test_unique_board_keeps_its_corner0_and_checks_the_option():
    cam, _ = webcam_rig()
    board = Board(7, 6, 20.0)
    rv, tv = B.table_board_pose(board, (30.0, 140.0), 0.0)
    img = B.render_board_image(cam, board, rv, tv, supersample=2)
    v = find_board(img, board)
    name = B.image_corner_of_corner0(cam, board, rv, tv)
    assert orient_corner0(v, board, name) is v and orient_corner0(v, board, None) is v
    opposite = {"top-left": "bottom-right", "bottom-right": "top-left", "top-right": "bottom-left", "bottom-left": "top-right"}
    with pytest.raises(ParameterError, match="leave corner0 out"):
        orient_corner0(v, board, opposite[name])


def test_every_pose_skipped_says_why(photo_set):
    """The laser-off images given as the laser-on ones: every pose skipped, the error says why, not that the boards are parallel."""
    folder, truth, cam, sheet = photo_set
    with pytest.raises(ParameterError) as e:
        _calibrate(folder, truth, corner0=truth["corner0"], laser_on=expand_paths([str(folder / "laser" / "*_off.png")], "x"), laser_off=None)
    assert e.value.param == "laser_on" and "laser points on only 0 of 6 laser pose(s)" in e.value.problem
    assert "no green laser line found in the image (check the laser colour, --laser-colour" in e.value.problem
    assert "parallel" not in e.value.problem


def test_wide_z_range_band_stays_on_the_sheet_in_view():
    """z from -1500 to 1500 mm: the band is where the sheet is in front of the camera (the line at 0-100 mm inside);
    heights no pixel sees: an error naming z_range."""
    cam, sheet = webcam_rig()
    wide = search_band(cam, sheet, x_range=(0, 300), z_range=(-1500, 1500), margin_px=3)
    xs, zs = np.meshgrid(np.linspace(0, 300, 31), np.linspace(0, 100, 11))
    uv = project_points(cam, _sheet_points(sheet, xs.ravel(), zs.ravel()))
    uv = uv[(uv[:, 0] >= 0) & (uv[:, 0] <= cam.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= cam.height - 1)]
    assert len(uv) > 100
    col = np.rint(uv[:, wide.axis]).astype(int)
    pos = uv[:, 1 - wide.axis]
    assert np.all(wide.lo[col] <= pos) and np.all(pos <= wide.hi[col])
    with pytest.raises(ParameterError) as e:
        search_band(cam, sheet, x_range=(0, 300), z_range=(5000, 6000))
    assert e.value.param == "z_range"


def test_bright_table_beyond_the_paper_never_used():
    """A table nearly as bright as the paper (no edge to see): the straight-line rule keeps the line on the table out."""
    cam, sheet = webcam_rig()
    rng = np.random.default_rng(11)
    scene = B.Scene(table_albedo=0.8, table_texture=0.03)
    s, m = ODD.square_mm, 20.0
    n_points = 0
    for rv, tv in B.random_laser_poses(cam, ODD, sheet, 2, rng, margin_mm=m, height_range_mm=(30.0, 90.0)):
        kw = dict(margin_mm=m, scene=scene, supersample=2, rng=rng, read_noise=2.0)
        on = B.render_board_image(cam, ODD, rv, tv, sheet=sheet, laser_colour="red", **kw)
        off = B.render_board_image(cam, ODD, rv, tv, **kw)
        # the board's true pose (finding it on a bright table is not what is tested here)
        rb = cv2.Rodrigues(cam.R @ cv2.Rodrigues(np.asarray(rv))[0])[0].ravel()
        tb = cam.R @ np.asarray(tv) + cam.tvec
        grey = cv2.cvtColor(off, cv2.COLOR_BGR2GRAY)
        margins = sheet_margins(grey, cam, ODD, rb, tb)
        uv = line_centres(laser_signal(on, off, colour="red", normalize=False), board_region_mask(cam, ODD, rb, tb, margin_mm=margins),
                          albedo=grey)
        X, _ = laser_points_on_board(uv, cam, ODD, rb, tb, margin_mm=margins)
        b = ((X - cam.tvec) @ cam.R - tv) @ cv2.Rodrigues(np.asarray(rv))[0]
        assert b[:, 0].min() > -s - m and b[:, 0].max() < ODD.cols * s + m
        assert b[:, 1].min() > -s - m and b[:, 1].max() < ODD.rows * s + m
        n_points += len(X)
    assert n_points > 60


def test_margins_found_on_a_dark_table():
    """The paper's margin (20 mm) found on every side, a few pixels short of its edge, never beyond it."""
    cam, sheet = webcam_rig()
    rng = np.random.default_rng(12)
    rv, tv = B.random_laser_poses(cam, ODD, sheet, 1, rng, margin_mm=20.0, height_range_mm=(30.0, 90.0))[0]
    off = B.render_board_image(cam, ODD, rv, tv, margin_mm=20.0, supersample=2, rng=rng, read_noise=2.0)
    v = find_board(off, ODD)
    rb, tb, _ = board_pose(v.corners, ODD, cam.camera_matrix, cam.dist_coeffs, ids=v.ids)
    m = sheet_margins(cv2.cvtColor(off, cv2.COLOR_BGR2GRAY), cam, ODD, rb, tb)
    assert np.all(m > 14.0) and np.all(m < 20.0), m


def test_a_pose_whose_view_failed_the_intrinsics_is_dropped():
    """The laser-off image of a pose was an intrinsics view dropped as an outlier: the pose goes too, with the reason;
    so does a pose whose board's corners are as far off as such a view's."""
    intr = IntrinsicsResult(np.eye(3), np.zeros(5), 0.1, np.array([0.1, 0.12, 0.09]), used=[0, 1, 3], dropped=[2],
                            drop_reasons={2: "reprojection RMS 2.000 px above max(3 x median 0.100 px, 0.3 px) = 0.300 px"})
    used_files = [Path("intr/a.png"), Path("intr/b.png"), Path("laser/p0_off.png"), Path("intr/c.png")]

    def pose(k, rms):
        return LaserPose(f"laser/p{k}_on.png", np.zeros((20, 3)), np.array([0, 0, 1.0]), np.zeros((20, 2)), np.zeros((0, 2)), rms, None,
                         f"laser/p{k}_off.png")

    kept, dropped = _drop_bad_views([pose(0, 0.1), pose(1, 0.1), pose(2, 0.9)], intr, used_files, 0.3)
    assert [p.file for p in kept] == ["laser/p1_on.png"]
    assert "its view laser/p0_off.png was dropped from the intrinsics (reprojection RMS 2.000 px" in dropped["laser/p0_on.png"]
    assert "reproject to 0.900 px RMS, above the intrinsics views' outlier limit" in dropped["laser/p2_on.png"]


def test_a_grid_that_skips_a_row_is_not_a_chessboard():
    """OpenCV's detector for boards larger than the view may skip a row; on a tilted board the spacing hides it, the cells do not."""
    cam, _ = webcam_rig()
    rv, tv = B.random_board_poses(cam, ODD, 1, np.random.default_rng(3), max_tilt_deg=50, min_tilt_deg=40)[0]
    img = cv2.cvtColor(B.render_board_image(cam, ODD, rv, tv, supersample=2), cv2.COLOR_BGR2GRAY)
    G = B.project_board_corners(cam, ODD, rv, tv).reshape(ODD.rows, ODD.cols, 2)
    assert _cells_alternate(img, G[1:4, 1:5])
    assert not _cells_alternate(img, G[[1, 3, 4], 1:5]) and not _cells_alternate(img, G[1:4][:, [1, 2, 4, 5]])


def _poses_on(sheet, rng, n=6, noise=0.02):
    """Line points (40, 3) on ``sheet`` of ``n`` boards tilted differently, with their normals."""
    e_h = np.cross(sheet.normal, [0.0, 0.0, 1.0])
    e_h /= np.linalg.norm(e_h)
    e_v = np.cross(e_h, sheet.normal)
    pts, normals = [], []
    for k in range(n):
        z = 10.0 + 15.0 * k
        a = np.deg2rad(rng.uniform(-20, 20))
        t = np.linspace(-80, 80, 40)
        p0 = sheet.normal * sheet.d + z * e_v
        P = p0 + t[:, None] * (np.cos(a) * e_h + np.sin(a) * e_v)[None] + rng.normal(0, noise, (40, 1)) * sheet.normal
        pts.append(P)
        tilt = np.deg2rad(20 + 5 * k)
        normals.append(np.cos(tilt) * np.array([0, 0, 1.0]) + np.sin(tilt) * (sheet.normal if k % 2 else -sheet.normal))
    return pts, normals


@pytest.mark.parametrize("shift_mm, dropped", [(0.0, []), (0.3, []), (20.0, [2])])
def test_reject_outlier_poses_floor_and_spread(shift_mm, dropped):
    """A pose centimetres off is dropped; clean poses, and one a few tenths of a mm off (under the 0.5 mm floor), are kept."""
    _, sheet = webcam_rig()
    pts, normals = _poses_on(sheet, np.random.default_rng(4))
    pts[2] = pts[2] + shift_mm * sheet.normal
    rej = reject_outlier_poses(pts, normals)
    assert list(rej.dropped) == dropped
    assert rej.kept == [k for k in range(6) if k not in dropped] and rej.cv is not None
    if dropped:
        assert "held out, it lies 20.0" in rej.dropped[2] and rej.cv.loo_rms_mm < 0.1
