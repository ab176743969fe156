"""Errors name what the user wrote (issue 13, point 5): the flag on the command line, the key of experiment.toml.

Library functions raise :class:`ParameterError` under their Python parameter's name;
``profilometry CMD`` re-words it to the option, ``profilometry run`` to the file, section,
key and value.  Each case: exit status 2 and exactly one line on stderr.
"""

from pathlib import Path

import pytest

from profilometry.app import pipeline
from profilometry.app.cli import main
from profilometry.core.errors import ParameterError
from profilometry.core.rig import Rig
from profilometry.io.experiment import format_experiment_toml, load_experiment
from profilometry.io.rig import save_rig
from profilometry.synthetic.boards import example_camera

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def _toml(tmp_path: Path, section: str, **changes) -> Path:
    """The sample experiment with some keys of one section changed, in ``tmp_path``."""
    exp = load_experiment(SAMPLE / "experiment.toml")
    sections = {k: dict(v) for k, v in exp.sections.items()}
    sections[section].update(changes)
    p = tmp_path / "experiment.toml"
    p.write_text(format_experiment_toml(sections))
    return p


@pytest.fixture
def rig(tmp_path):
    cam, sheet = example_camera("lab")
    return save_rig(Rig(cam, sheet), tmp_path / "rig.json")


# -- the flag direction -------------------------------------------------------------------------------


def test_extract_dx_is_named_by_its_flag(tmp_path, rig, capsys):
    code = main(["extract", str(SAMPLE / "dune.avi"), "--rig", str(rig), "--dx", "0", "-o", str(tmp_path / "p.h5"), "-q"])
    assert code == 2
    assert _error(capsys) == "profilometry extract: error: --dx: must be positive and below the x range, got 0.0"


def test_extract_z_range_no_pixel_sees_is_named_by_its_flag(tmp_path, capsys):
    """Issue 25: heights the camera never sees (above it): one line naming --z-range, no output."""
    out = tmp_path / "p.h5"
    rig = save_rig(Rig(*example_camera("webcam")), tmp_path / "rig.json")  # the sample video's 640x480
    code = main(["extract", str(SAMPLE / "dune.avi"), "--rig", str(rig), "--z-range", "5000,6000", "-o", str(out), "-q"])
    assert code == 2
    assert _error(capsys).startswith("profilometry extract: error: --z-range: no pixel sees the sheet in front of the camera")
    assert not out.exists()


CAL = ["--intrinsics", str(SAMPLE / "cal" / "intrinsics" / "*.jpg"), "--table", str(SAMPLE / "cal" / "table.jpg"),
       "--laser-on", str(SAMPLE / "cal" / "laser" / "*_on.jpg")]


@pytest.mark.parametrize("argv,line", [
    (["--board", "1x6"], "--board: need at least 2x2 inner corners, got '1x6'"),
    (["--square", "0"], "--square: must be positive, got 0.0"),
    (["--laser-off", str(SAMPLE / "cal" / "table.jpg")], "--laser-off: 1 files but 6 laser-on files; they pair in sorted order"),
])
def test_calibration_options_are_named_by_their_flags(tmp_path, capsys, argv, line):
    out = tmp_path / "rig.json"
    assert main(["calibrate", *CAL, *argv, "-o", str(out), "-q"]) == 2
    assert _error(capsys) == f"profilometry calibrate: error: {line}"
    assert not out.exists()


def test_a_glob_that_matches_nothing_is_named_by_its_flag(tmp_path, capsys):
    pattern = str(tmp_path / "nothing" / "*.png")
    assert main(["calibrate", *CAL[2:], "--intrinsics", pattern, "-o", str(tmp_path / "rig.json")]) == 2
    assert _error(capsys) == f"profilometry calibrate: error: --intrinsics: no file matches {pattern!r}"


# -- the experiment.toml direction --------------------------------------------------------------------


def test_extract_dx_from_the_file_is_named_by_its_key(tmp_path, capsys):
    p = _toml(tmp_path, "video", dx_mm=0)
    assert main(["run", str(p), "--out", str(tmp_path / "out"), "-q"]) == 2
    assert _error(capsys) == f"profilometry run: error: {p}: [video] dx_mm = 0: must be positive"


def test_a_parameter_error_of_extract_is_named_by_the_key_that_gave_the_value(tmp_path, rig, capsys, monkeypatch):
    """The pipeline re-words what the library raises: extract's ``dx`` is ``[sweep] dx_mm`` here."""

    def extract(source, rig, output, *, dx=0.5, **kw):
        if dx > 100:
            raise ParameterError("dx", f"must be positive and below the x range, got {dx}")
        raise AssertionError("not reached")

    monkeypatch.setattr(pipeline, "extract", extract)
    p = _toml(tmp_path, "sweep", dx_mm=120.0)  # below the x range: the file's own checks let it through
    sections = {k: dict(v) for k, v in load_experiment(p).sections.items() if k != "video"}
    sections["calibration"] = {"rig": str(rig)}
    p.write_text(format_experiment_toml(sections))
    assert main(["run", str(p), "--out", str(tmp_path / "out"), "-q"]) == 2
    assert _error(capsys) == f"profilometry run: error: {p}: [sweep] dx_mm = 120.0: must be positive and below the x range, got 120.0"


@pytest.mark.parametrize("key,value,problem", [
    ("board", "1x6", "need at least 2x2 inner corners, got '1x6'"),
    ("laser_colour", "purple", "must be one of red, green, blue, white, got 'purple'"),
])
def test_calibration_keys_are_named_with_the_file(tmp_path, capsys, key, value, problem):
    p = _toml(tmp_path, "calibration", **{key: value})
    assert main(["run", str(p), "--out", str(tmp_path / "out"), "-q"]) == 2
    assert _error(capsys) == f'profilometry run: error: {p}: [calibration] {key} = "{value}": {problem}'


def test_a_glob_of_the_file_that_matches_nothing_shows_the_value_as_written(tmp_path, capsys):
    p = _toml(tmp_path, "calibration", intrinsics="nothing/*.png")
    assert main(["run", str(p), "--out", str(tmp_path / "out"), "-q"]) == 2
    resolved = str(tmp_path / "nothing" / "*.png")
    assert _error(capsys) == f'profilometry run: error: {p}: [calibration] intrinsics = "nothing/*.png": no file matches {resolved!r}'
