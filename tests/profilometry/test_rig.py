import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.geometry import Camera, Plane, look_at_pose
from profilometry.core.rig import Board, Rig
from profilometry.io.rig import load_rig, save_rig


def _rig():
    rvec, tvec = look_at_pose([100.0, -300.0, 400.0], [100.0, 200.0, 0.0])
    cam = Camera([[1000.0, 0, 320.0], [0, 1000.0, 240.0], [0, 0, 1]], [0.1, 0, 0, 0, 0], rvec, tvec, (640, 480))
    return Rig(cam, Plane([0.1, -1.0, 0.0], -200.0), "green", Board(9, 6, 20.0), {"intrinsics_rms_px": 0.05})


def test_round_trip(tmp_path):
    rig = _rig()
    assert rig.laser_plane.normal[1] > 0  # docs/spec.md §3: n_y > 0
    p = save_rig(rig, tmp_path / "rig.json")
    back = load_rig(p)
    assert_allclose(back.camera.camera_matrix, rig.camera.camera_matrix)
    assert_allclose(back.laser_plane.normal, rig.laser_plane.normal)
    assert back.laser_colour == "green" and back.board == rig.board
    d = json.loads(p.read_text())
    assert d["format"] == "profilometry-rig/1" and abs(np.linalg.norm(d["laser_plane"]["normal"]) - 1) < 1e-12


def test_missing_key_names_file_and_key(tmp_path):
    p = tmp_path / "rig.json"
    d = json.loads((save_rig(_rig(), p)).read_text())
    del d["camera_matrix"]
    p.write_text(json.dumps(d))
    with pytest.raises(InputError, match="camera_matrix"):
        load_rig(p)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_rig(tmp_path / "nope.json")


def test_board_parse():
    assert Board.parse("9x6", 25) == Board(9, 6, 25.0)
    with pytest.raises(ParameterError, match="^board: expected COLSxROWS") as info:
        Board.parse("9by6")
    assert info.value.param == "board"
    with pytest.raises(ParameterError, match="^square_mm: must be positive"):
        Board.parse("9x6", 0)
    # an odd number of squares both ways serves for intrinsics and laser poses (issue 25): it has no unique corner 0
    assert Board.parse("9x7").symmetric and not Board.parse("9x6").symmetric


def _poisoned(tmp_path, change):
    p = tmp_path / "rig.json"
    d = json.loads(save_rig(_rig(), p).read_text())
    change(d)
    p.write_text(json.dumps(d))
    return p


@pytest.mark.parametrize("change,words", [
    (lambda d: d["camera_matrix"][0].__setitem__(0, 0.0), "focal lengths must be positive"),
    (lambda d: d["camera_matrix"][0].__setitem__(2, -3.0), "principal point"),
    (lambda d: d["camera_matrix"][2].__setitem__(2, 2.0), "must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"),
    (lambda d: d["dist_coeffs"].__setitem__(0, float("inf")), "dist_coeffs must be finite"),
    (lambda d: d["world_to_camera"]["tvec"].__setitem__(0, None), "world_to_camera.tvec must hold numbers"),
    (lambda d: d["laser_plane"].__setitem__("normal", [0, 0, 0]), "laser_plane.normal must be non-zero"),
    (lambda d: d.__setitem__("image_size", [640.5, 480]), "image_size must be [W, H] in whole pixels"),
    (lambda d: d["board"].__setitem__("square_mm", "x"), "board.square_mm must hold numbers"),
    (lambda d: d.__setitem__("laser_colour", 3), "laser_colour must be one of"),
])
def test_values_are_checked_for_range_naming_file_and_key(tmp_path, change, words):
    p = _poisoned(tmp_path, change)
    with pytest.raises(InputError) as exc:
        load_rig(p)
    assert str(exc.value).startswith(f"{p}: ") and words in str(exc.value)


def test_a_sheet_through_the_camera_centre_is_refused(tmp_path):
    rig = _rig()
    c = rig.camera.centre

    def through(d):
        n = np.asarray(d["laser_plane"]["normal"])
        d["laser_plane"]["d"] = float(n @ c)

    with pytest.raises(InputError, match="passes through the camera centre"):
        load_rig(_poisoned(tmp_path, through))


def test_a_rig_with_an_unmeasured_quality_figure_writes_valid_json(tmp_path):
    rig = _rig()
    rig.quality["laser_plane_rms_mm"] = float("nan")
    p = save_rig(rig, tmp_path / "rig.json")
    assert json.loads(p.read_text(), parse_constant=lambda c: pytest.fail(c))["quality"]["laser_plane_rms_mm"] is None
