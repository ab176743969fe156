"""End-to-end calibration on rendered sets with known truth (two rigs)."""

import json
import logging

import cv2
import numpy as np
import pytest

from calibration import calibrate, check_rig
from calibration.driver import expand_paths
from profilometry.app.cli import main
from profilometry.core.errors import InputError
from profilometry.core.geometry import Camera
from profilometry.core.rig import Rig
from profilometry.io.rig import load_rig
from profilometry.synthetic import boards as B
from profilometry.synthetic.boards import render_board_image
from tests.calibration.conftest import BOARD, RIGS, calibrate_rendered_set

# (focal rel, principal point px, reprojection RMS px, camera centre mm, sheet normal deg, sheet offset mm, sheet RMS mm)
TOL = {
    "lab": (1e-3, 1.0, 0.1, 0.5, 0.01, 0.05, 0.1),
    # webcam quality (JPEG 80, uneven light, strong distortion): looser, stated tolerances
    "webcam": (3e-3, 2.0, 0.2, 1.5, 0.05, 0.2, 0.25),
}


def _run(folder, truth, *, output=None, **kw):
    return calibrate_rendered_set(folder, truth, output=output, **kw)


@pytest.fixture(scope="module")
def results(calsets):
    cache = {}

    def get(name):
        if name not in cache:
            folder, truth, cam, sheet = calsets(name)
            cache[name] = (_run(folder, truth, output=folder / "rig.json", figures=folder / "fig"), cam, sheet, folder)
        return cache[name]

    return get


@pytest.mark.slow
@pytest.mark.parametrize("name", ["lab", "webcam"])
def test_targets(results, name):
    """Issue 3 targets (lab) and the looser, stated webcam tolerances."""
    rep, cam, sheet, folder = results(name)
    f_tol, pp_tol, rms_tol, c_tol, n_tol, d_tol, r_tol = TOL[name]
    K, Kt = rep.rig.camera.camera_matrix, cam.camera_matrix
    assert abs(K[0, 0] / Kt[0, 0] - 1) < f_tol and abs(K[1, 1] / Kt[1, 1] - 1) < f_tol
    assert np.hypot(K[0, 2] - Kt[0, 2], K[1, 2] - Kt[1, 2]) < pp_tol
    assert rep.intrinsics.rms <= rms_tol
    assert np.linalg.norm(rep.rig.camera.centre - cam.centre) < c_tol
    n = rep.rig.laser_plane.normal
    assert np.degrees(np.arccos(min(1.0, n @ sheet.normal))) < n_tol
    assert abs(rep.rig.laser_plane.d - sheet.d) < d_tol
    assert rep.sheet.rms_mm <= r_tol
    assert rep.sheet.n_points > 200
    assert rep.rig.laser_plane.normal[1] > 0
    assert set(rep.intrinsics.std) >= {"fx", "fy", "cx", "cy"} and rep.intrinsics.std["fx"] > 0


def test_rig_file_and_figures(results):
    rep, cam, sheet, folder = results("lab")
    rig = load_rig(folder / "rig.json")
    d = json.loads((folder / "rig.json").read_text())
    assert d["format"] == "profilometry-rig/1" and d["image_size"] == [640, 480]
    assert d["laser_colour"] == "red" and d["board"] == {"cols": 9, "rows": 6, "square_mm": 25.0}
    for key in ("intrinsics_rms_px", "intrinsics_views", "table_rms_px", "laser_plane_rms_mm", "laser_points"):
        assert key in d["quality"]
    assert np.allclose(rig.camera.camera_matrix, rep.rig.camera.camera_matrix)
    for f in ("corners_worst.png", "laser_points.png"):
        assert (folder / "fig" / f).stat().st_size > 10_000


def test_check_detects_bumped_camera(results):
    rep, cam, sheet, folder = results("lab")
    rows = check_rig(rep.rig, [folder / "intrinsics" / "view_00.png"], table=folder / "table.png")
    assert rows[0]["found"] and rows[0]["pose_rms_px"] < 0.2
    assert rows[1]["world_rms_px"] < 0.3
    c = rep.rig.camera
    bumped = Camera(c.camera_matrix, c.dist_coeffs, c.rvec + np.array([0.0, 0.01, 0.0]), c.tvec, c.image_size)
    rig2 = Rig(bumped, rep.rig.laser_plane, rep.rig.laser_colour, rep.rig.board, rep.rig.quality, rep.rig.extra)
    rows = check_rig(rig2, [], table=folder / "table.png")
    assert rows[0]["world_rms_px"] > 2.0


def test_cli_end_to_end(calsets, tmp_path, capsys):
    folder, truth, cam, sheet = calsets("lab")
    out = tmp_path / "rig.json"
    argv = [
        "calibrate", "--board", "9x6", "--square", "25",
        "--intrinsics", str(folder / "intrinsics" / "*.png"),
        "--table", str(folder / "table.png"), "--origin", "40,150",
        "--laser-on", str(folder / "laser" / "*_on.png"), "--laser-off", str(folder / "laser" / "*_off.png"),
        "--laser-colour", "red", "-o", str(out), "--quiet",
    ]
    assert main(argv) == 0
    rig = load_rig(out)
    assert np.linalg.norm(rig.camera.centre - cam.centre) < 0.5
    assert main(["calibrate", "--check", str(out), "--table", str(folder / "table.png"), "--quiet"]) == 0
    assert "against the rig's world frame" in capsys.readouterr().out


def test_cli_no_boards_is_exit_2(calsets, tmp_path, capsys):


    _, _, cam, _ = calsets("lab")
    empty = tmp_path / "empty"
    empty.mkdir()
    img = render_board_image(cam, None)
    for k in range(3):
        cv2.imwrite(str(empty / f"v{k}.png"), img)
    out = tmp_path / "rig.json"
    logging.getLogger("calibration").handlers.clear()
    code = main(["calibrate", "--intrinsics", str(empty / "*.png"), "--table", str(empty / "v0.png"), "--laser-on", str(empty / "v1.png"), "-o", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "only 0 of 3" in err[0]
    assert not out.exists() and not list(tmp_path.glob(".rig.json*"))


def test_skips_missing_view_and_size_mismatch(calsets, tmp_path, caplog):


    folder, truth, cam, _ = calsets("lab")
    files = expand_paths([str(folder / "intrinsics" / "*.png")], "intrinsics")
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), render_board_image(cam, None))
    with caplog.at_level(logging.WARNING, logger="calibration"):
        rep = calibrate(board=BOARD, intrinsics=files[:6] + [blank], table=folder / "table.png", origin_xy=truth["origin_xy"],
                        laser_on=expand_paths([str(folder / "laser" / "*_on.png")], "x"), laser_off=expand_paths([str(folder / "laser" / "*_off.png")], "x"),
                        laser_colour="red")
    assert str(blank) in rep.skipped and any("blank.png" in r.getMessage() for r in caplog.records)
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 120, 3), np.uint8))
    with pytest.raises(InputError, match="small.png"):
        calibrate(board=BOARD, intrinsics=files[:6] + [small], table=folder / "table.png", laser_on=[folder / "table.png"])
    with pytest.raises(InputError, match="only 5 of 5"):
        calibrate(board=BOARD, intrinsics=files[:5], table=folder / "table.png", laser_on=[folder / "table.png"])


def test_rigs_differ():
    """The two test rigs are really different geometries."""
    a, _ = RIGS["lab"]["rig"]()
    b, _ = RIGS["webcam"]["rig"]()
    assert np.linalg.norm(a.centre - b.centre) > 100 and not np.allclose(a.dist_coeffs, b.dist_coeffs)


def test_board_in_the_sheet(results, tmp_path):
    """The simpler method: a board placed in the sheet gives the sheet directly."""


    rep0, cam, sheet, folder = results("lab")
    n = -sheet.normal  # the printed face looks at the camera (camera at negative y)
    p = np.array([150.0, 0.0, 60.0])
    p -= sheet.signed_distance(p[None])[0] * sheet.normal
    ex = np.cross([0.0, 0.0, 1.0], n)
    rv, tv = B._pose_from_axes(ex, n, p, BOARD)
    img = B.render_board_image(cam, BOARD, rv, tv, scene=B.Scene(table=False), rng=np.random.default_rng(9), read_noise=1.5)
    path = tmp_path / "sheet_board.png"
    cv2.imwrite(str(path), img)
    truth = json.loads((folder / "truth.json").read_text())
    rep = calibrate(board=BOARD, intrinsics=expand_paths([str(folder / "intrinsics" / "*.png")], "x"), table=folder / "table.png",
                    origin_xy=truth["origin_xy"], sheet_board=path)
    m = rep.rig.laser_plane.normal
    assert np.degrees(np.arccos(min(1.0, m @ sheet.normal))) < 0.1
    assert abs(rep.rig.laser_plane.d - sheet.d) < 0.3
    assert rep.rig.quality["laser_plane_method"] == "board in the sheet"


def test_laser_on_images_alone(calsets):
    """Without laser-off pairs the board is found in the laser-on images themselves (docs/spec.md §7)."""
    folder, truth, cam, sheet = calsets("lab")
    rep = calibrate(
        board=BOARD, intrinsics=expand_paths([str(folder / "intrinsics" / "*.png")], "intrinsics"),
        table=folder / "table.png", origin_xy=truth["origin_xy"], yaw_deg=truth["yaw_deg"],
        laser_on=expand_paths([str(folder / "laser" / "*_on.png")], "laser_on"), laser_colour="red",
    )
    n = rep.rig.laser_plane.normal
    # measured: 0.027 deg, 0.12 mm RMS (with pairs: 0.012 deg, 0.08 mm)
    assert np.degrees(np.arccos(min(1.0, n @ sheet.normal))) < 0.05
    assert abs(rep.rig.laser_plane.d - sheet.d) < 0.1 and rep.sheet.rms_mm < 0.2


@pytest.mark.slow
def test_white_laser(calsets, tmp_path):
    """A white laser: accurate with laser-off pairs; without them a clear error, not a wrong sheet."""

    folder, truth, cam, sheet = calsets("lab")
    B.render_calibration_set(tmp_path, cam, sheet, BOARD, origin_xy=truth["origin_xy"], yaw_deg=truth["yaw_deg"],
                             laser_colour="white", n_intrinsics=0, n_laser=6, rng=np.random.default_rng(5),
                             laser_kw=dict(height_range_mm=(5.0, 110.0)), supersample=4, read_noise=1.5, shot_noise=0.3)
    common = dict(board=BOARD, intrinsics=expand_paths([str(folder / "intrinsics" / "*.png")], "intrinsics"),
                  table=tmp_path / "table.png", origin_xy=truth["origin_xy"], yaw_deg=truth["yaw_deg"],
                  laser_on=expand_paths([str(tmp_path / "laser" / "*_on.png")], "laser_on"), laser_colour="white")
    rep = calibrate(**common, laser_off=expand_paths([str(tmp_path / "laser" / "*_off.png")], "laser_off"))
    n = rep.rig.laser_plane.normal
    # measured: 0.007 deg, 0.005 mm, 0.05 mm RMS
    assert np.degrees(np.arccos(min(1.0, n @ sheet.normal))) < 0.015
    assert abs(rep.rig.laser_plane.d - sheet.d) < 0.05 and rep.sheet.rms_mm < 0.1
    with pytest.raises(InputError, match="laser-off"):
        calibrate(**common)
