import pytest

from profilometry.core.errors import ConfigError, ParameterError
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
    with pytest.raises(ConfigError, match=r"\[experiment\] omega_rads: unknown key \(did you mean 'omega_rad_s'\?\)"):
        load_experiment(_write(tmp_path, bad))


def test_wrong_type_named(tmp_path):
    bad = {**GOOD, "experiment": {**GOOD["experiment"], "mass_g": "heavy"}}
    with pytest.raises(ConfigError, match=r"\[experiment\] mass_g = \"heavy\": must be a number$"):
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


def test_values_that_must_be_positive_name_the_file_key_and_value(tmp_path):
    bad = {**GOOD, "video": {**GOOD["video"], "dx_mm": 0}}
    p = _write(tmp_path, bad)
    with pytest.raises(ConfigError) as info:
        load_experiment(p)
    assert str(info.value) == f"{p}: [video] dx_mm = 0: must be positive"


def test_step_values_and_where_follow_the_schema(tmp_path):
    sections = {**GOOD, "experiment": {**GOOD["experiment"], "fps": 25.0}, "video": {**GOOD["video"], "dx_mm": 0.25}}
    e = load_experiment(_write(tmp_path, sections))
    kw = e.step_values("extract", source="video")
    assert kw == {"source": e.get("video", "source"), "fps": 25.0, "x_range": [0.0, 300.0], "dx": 0.25}
    # [video] fps would win over [experiment] fps; here only the latter is given
    assert e.where("extract", "fps", source="video") == f"{e.path}: [experiment] fps = 25.0"
    # paths as written, not as resolved
    assert e.where("extract", "source", source="video") == f'{e.path}: [video] source = "frames/*.png"'
    assert e.where("extract", "reference", source="video") is None and e.where("no-such-step", "dx") is None


def test_reworded_names_the_key_and_leaves_other_errors(tmp_path):
    e = load_experiment(_write(tmp_path, GOOD))
    with pytest.raises(ParameterError) as info, e.reworded("extract", source="video"):
        raise ParameterError("x_range", "need X0 < X1")
    assert str(info.value) == f"{e.path}: [video] x_range_mm = [0.0, 300.0]: need X0 < X1"
    # not from the file: the parameter's own name, kept as it is by the command line
    with pytest.raises(ParameterError) as info, e.reworded("extract", source="video"):
        raise ParameterError("z_range", "need Z0 < Z1")
    assert str(info.value) == "z_range: need Z0 < Z1" and info.value.where == "z_range"
    with pytest.raises(ConfigError, match="other"), e.reworded("extract", source="video"):
        raise ConfigError("other")


@pytest.mark.parametrize("section,key,value,problem", [
    ("experiment", "mass_g", -250.0, "must be positive"),
    ("experiment", "mass_g", 1e300, "must be <= 100000"),
    ("experiment", "r0_mm", float("nan"), "must be a finite number"),
    ("experiment", "omega_rad_s", float("inf"), "must be a finite number"),
    ("experiment", "delta_mm", -1.0, "must be >= 0"),
    ("experiment", "t0_s", 1e300, "must be <= 1e+06"),
    ("video", "x_range_mm", [150.0, 0.0], "must be increasing"),
    ("video", "x_range_mm", [float("nan"), 1.0], "must be finite numbers"),
    ("video", "dx_mm", 1e-9, "points over x_range_mm"),
    ("video", "dx_mm", 400.0, "must be below the x range"),
    ("analysis", "master_count", 0, "must be >= 1"),
    ("analysis", "mu1_deg", 95.0, "must be < 90"),
    ("experiment", "material", "unobtainium", "unknown material"),
])
def test_values_out_of_range_name_the_file_and_key(tmp_path, section, key, value, problem):
    sections = {k: dict(v) for k, v in GOOD.items()}
    sections.setdefault(section, {})[key] = value
    p = tmp_path / "e.toml"
    p.write_text(format_experiment_toml(sections))
    with pytest.raises(ConfigError) as exc:
        load_experiment(p)
    assert str(exc.value).startswith(f"{p}: [{section}] {key} = ") and problem in str(exc.value)
