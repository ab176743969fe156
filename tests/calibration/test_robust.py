"""Issue 18 end to end: a ChArUco calibration with partial views; a 1600x1200 set with blur, glare, boards partly
out of view, views without a board and the laser running off the boards; the quality figures, the verdict and --plan."""

import json
import time

import cv2
import numpy as np
import pytest

from calibration import check_rig, plan_calibration
from calibration.boards import CharucoBoard, parse_board
from calibration.corners import find_board
from calibration.driver import board_of_rig, expand_paths
from calibration.sheet import plane_distance_on
from profilometry.app.cli import main
from profilometry.core.errors import InputError
from profilometry.core.geometry import Plane
from profilometry.core.rig import Rig
from profilometry.io.rig import load_rig, save_rig
from tests.calibration.conftest import BOARD, calibrate_rendered_set, plain_opencv, plain_sb


def _run(folder, truth, board, **kw):
    return calibrate_rendered_set(folder, truth, board=board, reference=folder / truth["files"]["reference"], **kw)


def _true_sheet_error(rep, sheet):
    d = plane_distance_on(rep.sheet_cv.region, rep.rig.laser_plane, sheet)
    return float(np.sqrt(np.mean(d**2)))


@pytest.fixture(scope="module")
def results(calsets, special_sets):
    cache = {}

    def get(name):
        if name not in cache:
            if name in ("lab", "webcam"):
                folder, truth, cam, sheet = calsets(name)
                board = BOARD
            else:
                folder, truth, cam, sheet, board = special_sets(name)
            rep = _run(folder, truth, board, figures=folder / "fig18")
            save_rig(rep.rig, folder / "rig18.json")
            cache[name] = (rep, cam, sheet, folder, truth, board)
        return cache[name]

    return get


@pytest.mark.slow
@pytest.mark.parametrize("name", ["lab", "webcam"])
def test_quality_without_ground_truth_on_the_standard_sets(results, name):
    """Clean data: no view dropped; cross-validated sheet error within a factor 2 of the true one; verdict good.

    Measured: lab 0.0068 vs 0.0085 mm (0.80), webcam 0.0129 vs 0.0182 mm (0.70).  Over 16 more rendered
    sets (seeds 100-107 of both rigs) the ratio's geometric mean is 1.0 and 10 of 16 lie within 2x (the
    true error of one calibration is itself a random draw about the expected one).
    """
    rep, cam, sheet, folder, truth, board = results(name)
    q = rep.rig.quality
    assert q["intrinsics_dropped"] == [] and q["intrinsics_views"] == 16
    ratio = q["laser_plane_error_mm"] / _true_sheet_error(rep, sheet)
    assert 0.5 <= ratio <= 2.0, ratio
    assert q["laser_plane_cv_mm"] < (0.15 if name == "lab" else 0.25)
    assert abs(q["table_line_offset_mm"]) < 0.1 and q["table_line_points"] > 200
    assert 0.4 < q["intrinsics_coverage"] < 0.8 and q["intrinsics_cv_p90_px"] < 0.2
    assert q["verdict"] == "good" and q["verdict_reason"].startswith("all checks pass")
    d = json.loads((folder / "rig18.json").read_text())
    assert d["quality"]["verdict"] == "good" and d["board_detail"]["kind"] == "chessboard"
    assert len(d["laser_pose_lines"]) == q["laser_poses"]
    # the intrinsics' full covariance is in rig.json, its diagonal the stated sigmas
    cov = np.asarray(d["quality"]["intrinsics_cov"])
    sd = [d["quality"]["intrinsics_std"][k] for k in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")]
    assert cov.shape == (9, 9) and np.allclose(cov, cov.T) and np.allclose(np.sqrt(np.diag(cov)), sd, rtol=1e-3)
    for f in ("corners_worst.png", "laser_points.png", "intrinsics_crossval.png", "sheet_crossval.png"):
        assert (folder / "fig18" / f).stat().st_size > 10_000


@pytest.mark.slow
def test_charuco_calibration_with_partial_views(results):
    """ChArUco: partial views near the corners used; accuracy like the chessboard's on the same rig.

    Measured: f within 8e-4, principal point 0.74 px, camera centre 0.52 mm; sheet 0.044 deg, 0.06 mm (its
    laser poses give fewer points: the line crosses the markers' cells, where the albedo test rejects it).
    """
    rep, cam, sheet, folder, truth, board = results("charuco")
    q = rep.rig.quality
    assert isinstance(board, CharucoBoard) and q["intrinsics_partial_views"] >= 5
    K, Kt = rep.rig.camera.camera_matrix, cam.camera_matrix
    assert abs(K[0, 0] / Kt[0, 0] - 1) < 2e-3 and abs(K[1, 1] / Kt[1, 1] - 1) < 2e-3
    assert np.hypot(K[0, 2] - Kt[0, 2], K[1, 2] - Kt[1, 2]) < 1.5
    assert rep.intrinsics.rms < 0.1 and np.linalg.norm(rep.rig.camera.centre - cam.centre) < 1.0
    n = rep.rig.laser_plane.normal
    assert np.degrees(np.arccos(min(1.0, n @ sheet.normal))) < 0.1 and abs(rep.rig.laser_plane.d - sheet.d) < 0.15
    assert q["intrinsics_coverage"] > 0.5  # partial views reach the image corners
    assert q["verdict"] in ("good", "usable")
    rig = load_rig(folder / "rig18.json")
    assert board_of_rig(rig) == board
    rows = check_rig(rig, [folder / truth["files"]["partial"][0]], table=folder / "table.png")
    assert rows[0]["found"] and rows[0]["pose_rms_px"] < 0.3 and rows[1]["world_rms_px"] < 0.5


@pytest.mark.slow
def test_hard_1600(results):
    """1600x1200, blur 1.6 px, glare, JPEG: empty views skipped with reasons, partial chessboards used where found
    (issue 25), nothing good dropped, board-less views rejected fast, detection at least plain OpenCV's on the same images.

    Measured: intrinsics 0.10 px over 14 views, f within 3e-4, principal point 0.43 px; sheet 0.043 deg,
    0.055 mm; cross-validated sheet error 0.075 mm against 0.038 mm true (1.96); the two halves of the
    views agree to 0.37 px (90th percentile); verdict good.
    """
    rep, cam, sheet, folder, truth, board = results("hard1600")
    q = rep.rig.quality
    skipped = {k.split("/")[-1] for k in q["skipped"]}
    assert {f.split("/")[-1] for f in truth["files"]["empty"]} <= skipped
    assert all("no 9x6 chessboard found, whole or in part" in why for f, why in q["skipped"].items() if "intrinsics" in f)
    assert q["intrinsics_dropped"] == [] and q["intrinsics_views"] == 14 + q["intrinsics_partial_views"]
    K, Kt = rep.rig.camera.camera_matrix, cam.camera_matrix
    assert abs(K[0, 0] / Kt[0, 0] - 1) < 1e-3 and np.hypot(K[0, 2] - Kt[0, 2], K[1, 2] - Kt[1, 2]) < 1.0
    n = rep.rig.laser_plane.normal
    assert np.degrees(np.arccos(min(1.0, n @ sheet.normal))) < 0.1 and abs(rep.rig.laser_plane.d - sheet.d) < 0.15
    ratio = q["laser_plane_error_mm"] / _true_sheet_error(rep, sheet)
    assert 0.5 <= ratio <= 2.0, ratio
    assert abs(q["table_line_offset_mm"]) < 0.2 and q["verdict"] in ("good", "usable")
    # every used laser point lies on a board's squares (the line runs off the boards onto the table)
    assert all(P[:, 2].min() > 1.0 for P in rep.laser_points_world)
    # detection: at least plain OpenCV's on the same images; empty views rejected in well under a second
    found_ours = found_plain = 0
    for f in truth["files"]["intrinsics"]:
        img = cv2.imread(str(folder / f))
        found_ours += find_board(img, board) is not None
        p, s = plain_opencv(img, board), plain_sb(img, board)
        found_plain += p is not None or s is not None
    assert found_ours >= found_plain and found_ours == 14
    for f in truth["files"]["empty"]:
        img = cv2.imread(str(folder / f))
        t = time.perf_counter()
        assert find_board(img, board) is None
        assert time.perf_counter() - t < 1.0


def test_laser_points_only_from_the_paper(calsets, results):
    """Point 5 (and issue 25): by default laser points come from the squares and the printed margin, never beyond the paper."""
    rep, cam, sheet, folder, truth, board = results("lab")
    s = BOARD.square_mm
    m = truth["board"]["margin_mm"]
    assert rep.laser_files
    on_margin = 0
    for f, P in zip(rep.laser_files, rep.laser_points_world):
        # board coordinates of the pose's points, through its true pose
        pose = truth["laser_poses"][truth["files"]["laser_on"].index(f.split(str(folder) + "/")[-1])]
        R = cv2.Rodrigues(np.asarray(pose["rvec"]))[0]
        b = (P - np.asarray(pose["tvec"])) @ R
        assert b[:, 0].min() > -s - m and b[:, 0].max() < BOARD.cols * s + m
        assert b[:, 1].min() > -s - m and b[:, 1].max() < BOARD.rows * s + m
        assert np.abs(b[:, 2]).max() < 0.5
        on_margin += int(np.sum((b[:, 0] < -s) | (b[:, 0] > BOARD.cols * s) | (b[:, 1] < -s) | (b[:, 1] > BOARD.rows * s)))
    assert on_margin > 20


def test_moved_sheet_fails_the_table_line_check(results, tmp_path):
    """A sheet 1.5 mm off the line seen on the table: the check says so and the verdict is redo."""
    rep, cam, sheet, folder, truth, board = results("lab")
    from calibration.quality import verdict
    from calibration.sheet import check_table_line

    moved = Plane(rep.rig.laser_plane.normal, rep.rig.laser_plane.d + 1.5)
    chk = check_table_line(moved, rep.table_line.points)
    assert abs(chk.offset_mm) > 1.4
    q = {**rep.rig.quality, "table_line_offset_mm": chk.offset_mm}
    level, reason, _ = verdict(q)
    assert level == "redo" and "misses the line seen on the table" in reason


def test_plan_from_the_rig_and_from_views(results, tmp_path, capsys):
    rep, cam, sheet, folder, truth, board = results("lab")
    plan, notes = plan_calibration(rig=rep.rig, height_range=(0.0, 110.0))
    assert len(plan.lines) == rep.rig.quality["laser_poses"] and np.isfinite(plan.predicted_error_mm)
    assert "camera and sheet from the rig" in notes[0]
    # two poses only, from the views: the sheet fitted to them, missing poses listed
    on = expand_paths([str(folder / "laser" / "*_on.png")], "x")[:2]
    off = expand_paths([str(folder / "laser" / "*_off.png")], "x")[:2]
    plan2, notes2 = plan_calibration(board=BOARD, rig=rep.rig, laser_on=on, laser_off=off)
    assert len(plan2.lines) == len(plan.lines) + 2
    bare = Rig(rep.rig.camera, rep.rig.laser_plane, rep.rig.laser_colour, rep.rig.board, {}, {})
    plan3, _ = plan_calibration(rig=bare, laser_on=on, laser_off=off)
    assert any(m.startswith("count:") for m in plan3.missing) and len(plan3.lines) == 2
    assert main(["calibrate", "--plan", "--rig", str(folder / "rig18.json"), "--heights", "0,110", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "laser pose(s) so far" in out and "predicted sheet error" in out


def test_cli_charuco_board_option_and_errors(tmp_path, capsys):
    assert isinstance(parse_board("charuco:9x6:DICT_4X4_50", 20.0), CharucoBoard)
    b = parse_board("charuco:9x6", 25.0, 15.0)
    assert b.dictionary == "DICT_5X5_100" and b.marker_mm == 15.0
    for text, needle in (("charuco:9x6:DICT_9X9_1", "unknown ArUco dictionary"), ("charuco:nine", "charuco:COLSxROWS"), ("chess:9x6", "COLSxROWS")):
        with pytest.raises(InputError, match=needle):
            parse_board(text)
    with pytest.raises(InputError, match="marker_mm"):
        parse_board("9x6", 25.0, 10.0)
    with pytest.raises(InputError, match="marker_mm"):
        parse_board("charuco:9x6", 25.0, 30.0)
    with pytest.raises(InputError, match="needs 70 markers"):
        parse_board("charuco:13x9:DICT_4X4_50")
    code = main(["calibrate", "--board", "charuco:9x6:DICT_9X9_1", "--intrinsics", "x.png", "--table", "t.png", "--laser-on", "l.png", "-o",
                 str(tmp_path / "r.json"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--board" in err[0] and "DICT_9X9_1" in err[0]
    code = main(["calibrate", "--board", "9x6", "--marker", "10", "--intrinsics", "x.png", "--table", "t.png", "--laser-on", "l.png", "-o",
                 str(tmp_path / "r.json"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "--marker" in err[0]


@pytest.mark.slow
def test_cli_charuco_end_to_end(special_sets, tmp_path, capsys):
    folder, truth, cam, sheet, board = special_sets("charuco")
    out = tmp_path / "rig.json"
    argv = [
        "calibrate", "--board", "charuco:9x6:DICT_5X5_100", "--square", "25",
        "--intrinsics", str(folder / "intrinsics" / "*.png"), "--table", str(folder / "table.png"), "--origin", "40,150",
        "--laser-on", str(folder / "laser" / "*_on.png"), "--laser-off", str(folder / "laser" / "*_off.png"),
        "--reference", str(folder / "reference.png"), "-o", str(out), "--figures", str(tmp_path / "fig"),
    ]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "verdict: " in err and "halves agree to" in err
    d = json.loads(out.read_text())
    assert d["board_detail"] == {"kind": "charuco", "cols": 9, "rows": 6, "square_mm": 25.0, "dictionary": "DICT_5X5_100", "marker_mm": 18.75}
    assert d["quality"]["verdict"] in ("good", "usable") and d["quality"]["intrinsics_partial_views"] >= 5
    assert main(["calibrate", "--check", str(out), str(folder / "intrinsics" / "partial_00.png"), "--quiet"]) == 0
    assert "pose reprojection RMS" in capsys.readouterr().out


@pytest.mark.slow
def test_cli_plan_from_the_views_so_far(calsets, capsys):
    """No rig yet: camera from the intrinsics views, sheet from the two laser poses shot so far, the rest listed."""
    folder, truth, cam, sheet = calsets("lab")
    on = sorted(str(p) for p in (folder / "laser").glob("*_on.png"))[:2]
    off = sorted(str(p) for p in (folder / "laser").glob("*_off.png"))[:2]
    argv = ["calibrate", "--plan", "--intrinsics", str(folder / "intrinsics" / "*.png"), "--table", str(folder / "table.png"),
            "--origin", "40,150", "--laser-on", *on, "--laser-off", *off, "--heights", "0,120", "--quiet"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "# camera from 16 views" in out and "2 laser pose(s) so far" in out and "still missing:" in out
    assert "count: 2 more pose(s)" in out
