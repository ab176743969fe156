"""``profilometry run`` calibrates with the board the experiment file names (issue 18): ChArUco, its markers, the reference frame."""

from __future__ import annotations

import json

import numpy as np
import pytest

from profilometry.app import pipeline
from profilometry.app.cli import main
from profilometry.io.experiment import format_experiment_toml, load_experiment
from profilometry.synthetic import boards as B
from tests.calibration.conftest import CHARUCO, lab_rig


@pytest.fixture(scope="module")
def charuco_set(tmp_path_factory):
    """The lab rig with a ChArUco board: 8 whole and 2 partial views, 6 laser poses, the bare table's reference frame."""
    folder = tmp_path_factory.mktemp("run_charuco")
    cam, sheet = lab_rig()
    B.render_calibration_set(
        folder, cam, sheet, CHARUCO, origin_xy=(40.0, 150.0), laser_colour="red", n_intrinsics=8, n_partial=2, n_laser=6,
        rng=np.random.default_rng(18), intrinsics_kw=dict(max_tilt_deg=55.0, min_tilt_deg=20.0, fill=(0.45, 0.8)),
        laser_kw=dict(height_range_mm=(5.0, 110.0)), supersample=2, reference=True, read_noise=1.5, shot_noise=0.3,
    )
    return folder, cam, sheet


def _experiment(folder, **calibration):
    cal = {"board": "charuco:9x6:DICT_5X5_100", "square_mm": 25.0, "intrinsics": "intrinsics/*.png", "table": "table.png",
           "origin_mm": [40.0, 150.0], "laser_on": "laser/*_on.png", "laser_off": "laser/*_off.png", "reference": "reference.png",
           **calibration}
    p = folder / "experiment.toml"
    p.write_text(format_experiment_toml({"experiment": {"name": "charuco", "fps": 1.0}, "calibration": cal,
                                         "video": {"source": "reference.png", "x_range_mm": [0.0, 150.0], "dx_mm": 1.0}}))
    return p


def test_run_calibrates_with_the_charuco_board_and_checks_the_reference_line(charuco_set):
    folder, cam, sheet = charuco_set
    exp = load_experiment(_experiment(folder))
    out = folder / "out"
    out.mkdir()
    rig_path = pipeline._step_rig(pipeline._Run(exp, out, quiet=True, force=False))
    rig = json.loads(rig_path.read_text())
    assert rig["board_detail"] == {"kind": "charuco", "cols": 9, "rows": 6, "square_mm": 25.0, "dictionary": "DICT_5X5_100",
                                   "marker_mm": 18.75}
    q = rig["quality"]
    assert q["intrinsics_partial_views"] == 2  # only a ChArUco board is used where part of it is out of view
    assert q["intrinsics_rms_px"] < 0.2
    np.testing.assert_allclose(rig["camera_matrix"], cam.camera_matrix, rtol=5e-3, atol=2.0)
    assert q["table_line_points"] > 100 and abs(q["table_line_offset_mm"]) < 0.5  # the reference frame reached calibrate
    assert q["verdict"] in ("good", "usable", "redo") and q["verdict_reason"]
    assert (out / "calibration").is_dir() and any((out / "calibration").glob("*.png"))


@pytest.mark.parametrize(
    "calibration, needle",
    [
        ({"board": "9x6", "marker_mm": 15.0}, "[calibration] marker_mm = 15.0: only a ChArUco board has markers"),
        ({"marker_mm": 30.0}, "[calibration] marker_mm = 30.0"),  # larger than a square
        ({"board": "charuco:nine"}, '[calibration] board = "charuco:nine"'),
        ({"marker_mm": -1.0}, "[calibration] marker_mm = -1.0: must be positive"),
        ({"reference": ""}, "[calibration] reference"),
        # issue 25: a table board without a unique corner 0 needs corner0, one of four names
        ({"board": "8x6"}, "corner0: a 8x6 chessboard (9x7 squares) has no unique corner 0"),  # a key not given keeps its name
        ({"board": "8x6", "corner0": "middle"}, '[calibration] corner0 = "middle": must be one of top-left'),
    ],
)
def test_bad_board_keys_are_exit_2_naming_them(charuco_set, tmp_path, capsys, calibration, needle):
    folder, _, _ = charuco_set
    exp = _experiment(folder, **calibration)
    assert main(["run", str(exp), "--out", str(tmp_path / "out"), "--no-dem", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "out" / "rig.json").exists()
