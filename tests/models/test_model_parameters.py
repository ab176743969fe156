"""b, the mu(I) law and the table radius as experiment parameters: defaults with their origins, the file's keys, the CLI."""

import json
import math
import tomllib

import numpy as np
import pytest

from models.rheology import LAYER_MM, PAPER_MU_I, TABLE_RADIUS_MM, THETA_M_OFFSETS_DEG, model_parameters
from profilometry.app.cli import main
from profilometry.app.pipeline import model_parameters_of
from profilometry.core.errors import ConfigError
from profilometry.core.materials import get_material, material_keys
from profilometry.io.experiment import experiment_from_dict, format_experiment_toml, load_experiment

BASE = {"video": {"source": "a.avi"}, "calibration": {"rig": "r.json"}}


def test_paper_values_for_1mm_ballotini_and_the_stated_rule_elsewhere():
    p = model_parameters(material="glass_1mm")
    assert (p.mu1_deg, p.mu2_deg, p.I0) == (21.0, 30.0, 0.3) == PAPER_MU_I["ballotini_1mm"]
    assert p.b_mm == LAYER_MM == 15.0 and p.table_radius_mm == TABLE_RADIUS_MM == 1100.0 and p.d_mm == 1.0
    assert "paper" in p.origin["mu1_deg"] and "section 2.1" in p.origin["layer_mm"]
    # the rule gives the paper's values back for the ballotini it was read from
    m = get_material("ballotini_1mm")
    assert m.theta_M_deg + THETA_M_OFFSETS_DEG[0] == pytest.approx(21.0) and m.theta_M_deg + THETA_M_OFFSETS_DEG[1] == pytest.approx(30.0)
    for key in material_keys():
        if key in PAPER_MU_I:
            continue
        q, mat = model_parameters(material=key), get_material(key)
        assert q.mu1_deg == pytest.approx(mat.theta_M_deg - 2.4) and q.mu2_deg == pytest.approx(mat.theta_M_deg + 6.6)
        assert q.I0 == 0.3 and q.d_mm == mat.d_mm and "gives none" in q.origin["mu1_deg"]


def test_the_file_overrides_and_is_named_as_the_origin(tmp_path):
    sec = {**BASE, "experiment": {"material": "aquarium_sand", "layer_mm": 22.0, "table_radius_mm": 900.0, "r0_mm": 250.0},
           "analysis": {"mu1_deg": 31.0, "mu2_deg": 40.0}}
    exp = experiment_from_dict(sec, tmp_path / "e.toml")
    p = model_parameters_of(exp)
    assert (p.b_mm, p.mu1_deg, p.mu2_deg, p.I0, p.table_radius_mm) == (22.0, 31.0, 40.0, 0.3, 900.0)
    assert p.origin["layer_mm"] == f"{tmp_path / 'e.toml'}: [experiment] layer_mm = 22.0"
    assert p.origin["mu2_deg"].endswith("[analysis] mu2_deg = 40.0") and "aquarium_sand" in p.origin["I0"]


@pytest.mark.parametrize("section,key,value,problem", [
    ("experiment", "layer_mm", -1.0, "must be >= 0"),
    ("experiment", "layer_mm", float("nan"), "must be a finite number"),
    ("experiment", "table_radius_mm", 0.0, "must be positive"),
    ("experiment", "table_radius_mm", 200.0, "must be beyond the pile's centre (r0_mm = 250)"),
    ("analysis", "I0", 0.0, "must be positive"),
])
def test_bad_values_name_the_key(tmp_path, section, key, value, problem):
    sec = {**BASE, "experiment": {"r0_mm": 250.0}}
    sec.setdefault(section, {})[key] = value
    p = tmp_path / "e.toml"
    p.write_text(format_experiment_toml(sec))
    with pytest.raises(ConfigError) as exc:
        load_experiment(p)
    assert str(exc.value).startswith(f"{p}: [{section}] {key} = ") and problem in str(exc.value)


def test_a_given_angle_that_contradicts_the_default_is_refused_by_its_key(tmp_path):
    exp = experiment_from_dict({**BASE, "experiment": {"material": "ballotini_1mm"}, "analysis": {"mu1_deg": 33.0}}, tmp_path / "e.toml")
    with pytest.raises(ConfigError, match=r"\[analysis\] mu1_deg = 33.0: needs mu2_deg >= mu1_deg, and mu2_deg = 30"):
        model_parameters_of(exp)


def test_cli_takes_the_material_defaults_and_says_where_they_came_from(tmp_path, capsys):
    out = tmp_path / "p.csv"
    assert main(["model", "perpendicular", "--H", "50", "--speed", "300", "--material", "sand", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "--mu1 = 33.7: default for aquarium_sand" in err and "--b = 15: default 15 mm" in err
    x, h = np.loadtxt(out, delimiter=",", skiprows=1).T
    # at h -> 0 with b = 15 mm the slope is -mu_b(0) / (1 - U^2/(g b)): steeper than mu2 = tan 42.7
    slope = (h[-2] - h[-1]) / (x[-1] - x[-2])
    expect = math.tan(math.radians(33.7)) / (1 - 300.0**2 / (9810.0 * 15.0))
    assert slope == pytest.approx(expect, rel=0.05) and slope > math.tan(math.radians(42.7))
    assert main(["model", "perpendicular", "--H", "50", "--speed", "3", "--material", "nope", "-o", str(out)]) == 2
    line = capsys.readouterr().err.strip().splitlines()
    assert len(line) == 1 and "--material: unknown material 'nope'" in line[0]


def _virtual_recording(tmp_path, omega):
    rec = tmp_path / "rec"
    cam = f"virtual:fps=5,omega_rad_s={omega},t_start_s=-0.2,x_max_mm=240"
    assert main(["acquire", "--camera", cam, "--duration", "3", "--quiet", "--meta", "name=layer", "material=ballotini_1mm",
                 "-o", str(rec)]) == 0
    return rec


def _run_with_layer(rec, res, layer_mm):
    toml = rec / "experiment.toml"
    d = tomllib.loads(toml.read_text())
    d["experiment"]["layer_mm"] = layer_mm
    d["analysis"] = {"master_start_s": 0.6, "master_count": 8, "master_every_s": 0.25}
    toml.write_text(format_experiment_toml(d))
    assert main(["run", str(toml), "--out", str(res), "--no-dem", "--quiet"]) == 0
    return json.loads((res / "perpendicular_model.json").read_text()), np.loadtxt(res / "perpendicular_model.csv", delimiter=",", skiprows=1)


def test_run_with_a_layer_at_high_speed_gives_the_steepening_front(tmp_path, capsys):
    """Virtual rig at Omega = 1.5 rad/s (|U_b| = 375 mm/s at y0 = 250 mm): b = 15 mm steepens, b = 0 grows a skirt, b = 10 overturns.

    With b = 0 the bracket of (B.10) is >= 1, so no slope exceeds mu2 (30 deg):
    a front angle above 30 deg is the layer's steepening, one below mu1 (21 deg) the skirt.
    """
    rec, res = _virtual_recording(tmp_path, 1.5), tmp_path / "res"
    m15, xh15 = _run_with_layer(rec, res, 15.0)
    assert m15["speed_mm_s"] == pytest.approx(375.0) and m15["b_mm"] == 15.0 and not m15["overturned"]
    assert m15["front_angle_deg"] > 35.0 and xh15[-1, 1] == 0.0
    summary = (res / "summary.md").read_text()
    assert "| b (layer depth) | 15 mm |" in summary and "[experiment] layer_mm = 15.0 |" in summary
    assert "| μ1 | 21° | default for ballotini_1mm: the paper's values (section 4.1) |" in summary
    assert "| μ2 | 30° |" in summary and "| I0 | 0.3 |" in summary
    m0, xh0 = _run_with_layer(rec, res, 0.0)
    assert m0["front_angle_deg"] < 21.0 and xh0[-1, 0] > xh15[-1, 0]  # the skirt runs further out
    assert np.all(np.diff(xh0[:, 1]) / np.diff(xh0[:, 0]) >= -math.tan(math.radians(30.0)) - 1e-9)
    m10, xh10 = _run_with_layer(rec, res, 10.0)  # sqrt(g b) = 313 mm/s < 375: vertical front, overturns
    assert m10["overturned"] and xh10[-1, 1] > 0 and "overturns" in (res / "summary.md").read_text()
    capsys.readouterr()
