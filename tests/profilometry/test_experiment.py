import pytest

from profilometry.core.errors import ConfigError
from profilometry.io.experiment import format_experiment_toml, load_experiment

GOOD = {
    "experiment": {"name": "e1", "material": "aquarium_sand", "mass_g": 1000.0, "r0_mm": 250.0, "omega_rad_s": 0.05},
    "calibration": {"rig": "rig.json"},
    "video": {"source": "frames/*.png", "x_range_mm": [0.0, 300.0]},
}


def _write(tmp_path, sections):
    p = tmp_path / "exp" / "experiment.toml"
    p.parent.mkdir(exist_ok=True)
    p.write_text(format_experiment_toml(sections))
    return p


def test_round_trip_and_relative_paths(tmp_path):
    e = load_experiment(_write(tmp_path, GOOD))
    assert e.name == "e1"
    assert e.get("video", "source") == str((tmp_path / "exp" / "frames/*.png").resolve())
    assert e.get("video", "x_range_mm") == [0.0, 300.0]


def test_unknown_key_named_with_hint(tmp_path):
    bad = {**GOOD, "experiment": {**GOOD["experiment"], "omega_rads": 0.05}}
    with pytest.raises(ConfigError, match=r"experiment\.omega_rads.*omega_rad_s"):
        load_experiment(_write(tmp_path, bad))


def test_wrong_type_named(tmp_path):
    bad = {**GOOD, "experiment": {**GOOD["experiment"], "mass_g": "heavy"}}
    with pytest.raises(ConfigError, match=r"experiment\.mass_g: must be a number"):
        load_experiment(_write(tmp_path, bad))


def test_needs_a_source(tmp_path):
    bad = {k: v for k, v in GOOD.items() if k != "video"}
    with pytest.raises(ConfigError, match=r"\[video\]"):
        load_experiment(_write(tmp_path, bad))


def test_unknown_section(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text('[experimnet]\nname = "x"\n')
    with pytest.raises(ConfigError, match="unknown section"):
        load_experiment(p)
