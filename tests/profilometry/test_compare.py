import json

import numpy as np
import pytest

from profilometry.analysis.compare import curve_gap, dem_curves, interpolate_by_froude, lateral_gaps, master_gaps
from profilometry.app.cli import main
from profilometry.core.types import LateralSet, MasterCurve
from profilometry.io.dem import load_bundled
from profilometry.io.master import write_master


def test_identical_curves_have_no_gap():
    s = np.linspace(0, 2, 201)
    f = np.clip(1 - 0.5 * s, 0, None)
    assert curve_gap(s, f, s, f) == pytest.approx(0.0, abs=1e-12)


def test_gap_of_offset_curves_is_the_offset():
    s = np.linspace(0, 1, 101)
    assert curve_gap(s, 1 - s + 0.05, s[::3], (1 - s)[::3]) == pytest.approx(0.05, rel=1e-6)


def test_shorter_curve_counts_as_zero_beyond_its_tip():
    s = np.linspace(0, 2, 201)
    long = np.clip(1 - 0.5 * s, 0, None)
    short_s = np.linspace(0, 1, 101)
    short = 1 - short_s
    g = curve_gap(s, long, short_s, short)
    expected = np.sqrt(np.mean((long - np.interp(s, short_s, short, right=0.0)) ** 2))
    assert g == pytest.approx(expected, rel=1e-9) and g > 0.1


def test_no_overlap_is_nan():
    assert np.isnan(curve_gap(np.array([0.0, 1.0]), np.array([np.nan, np.nan]), np.array([0.0, 1.0]), np.array([1.0, 0.0])))


def test_master_gaps_names_each_curve():
    s = np.linspace(0, 1, 11)
    g = master_gaps(s, 1 - s, {"a": (s, 1 - s), "b": (s, 1 - s + 0.1)})
    assert g["a"] == pytest.approx(0) and g["b"] == pytest.approx(0.1)


def test_lateral_gaps_interpolates_model_in_time():
    t = np.linspace(0, 10, 11)
    y = np.linspace(0, 100, 5)
    exp = LateralSet(y, t, np.ones((11, 5)), 10 - t, 20 + t, 15 + 0 * t, 5 + 0 * t)
    tm = np.linspace(0, 10, 101)
    mod = LateralSet(y, tm, np.ones((101, 5)), 10 - tm, 22 + tm, 15 + 0 * tm, 5 + 0 * tm)
    g = lateral_gaps(exp, mod)
    assert g["y_minus_rms_mm"] == pytest.approx(0, abs=1e-12)
    assert g["y_plus_rms_mm"] == pytest.approx(2.0)


def test_compare_cli_writes_gaps_and_figures(tmp_path):

    s = np.linspace(0, 2.5, 251)
    mean = np.clip(1 - s / 2.3, 0, None)
    mc = MasterCurve(s, mean, 0.02 + 0 * s, np.full(251, 10), np.array([40.0]), np.array([20.0]), np.array([250.0]),
                     np.array([0.03]), {"theta_M_deg": 23.5, "s_tip": 2.3, "froude": 0.03})
    write_master(tmp_path / "master.h5", mc)
    x = np.linspace(0, 92, 93)
    np.savetxt(tmp_path / "perp.csv", np.column_stack([x, 40 * np.clip(1 - x / 92, 0, None)]), delimiter=",",
               header="x_mm,h_mm", comments="")
    out = tmp_path / "o" / "compare.json"
    assert main(["compare", str(tmp_path / "master.h5"), "--perpendicular", str(tmp_path / "perp.csv"), "-o", str(out), "--quiet"]) == 0

    gaps = json.loads(out.read_text())["master"]["rms_gap_h_over_H"]
    assert gaps["μ(I) model"] < 0.01  # the same straight wedge, scaled by its own H
    assert any(k.startswith("DEM") for k in gaps)
    assert (tmp_path / "o" / "compare_master.png").read_bytes()[:4] == b"\x89PNG"


def test_compare_cli_missing_file_is_exit_2(tmp_path, capsys):

    assert main(["compare", str(tmp_path / "nope.h5"), "-o", str(tmp_path / "c.json")]) == 2
    assert "nope.h5" in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists()


@pytest.mark.parametrize("content,words", [
    (b"\x00\x01binary", "not a text CSV (binary data)"),
    (b"", "empty perpendicular model CSV"),
    (b"x,h\n0,1\n1,0\n", "line 1: expected the header x_mm,h_mm"),
    (b"x_mm,h_mm\n0,1\n1\n", "line 3: expected 2 values"),
    (b"x_mm,h_mm\n0,1\n1,inf\n", "line 3: values must be finite"),
    (b"x_mm,h_mm\n0,1\n", "1 rows; a perpendicular model CSV needs at least 2"),
])
def test_the_model_csv_is_checked_line_by_line(tmp_path, content, words):
    from profilometry.core.errors import InputError
    from profilometry.io.tables import read_table

    p = tmp_path / "perp.csv"
    p.write_bytes(content)
    with pytest.raises(InputError) as exc:
        read_table(p, ("x_mm", "h_mm"), what="perpendicular model")
    assert str(exc.value).startswith(f"{p}: ") and words in str(exc.value)
    p.write_text("x_mm,h_mm\n0,10\n5,0\n")
    assert read_table(p, ("x_mm", "h_mm")).tolist() == [[0.0, 10.0], [5.0, 0.0]]


def test_the_dem_curves_say_their_grains_material_beside_the_experiments():
    """Issue 27: the demo's DEM gap compared 1 mm ballotini (theta_M 23.3 deg) with mu_p = 0.3 spheres (theta 15.7 deg)
    without saying so.  The interpolation carries the runs' theta_M and contact friction; the curves' labels show them."""
    runs = [r for r in load_bundled() if r["layer"] and r["slot_nx"] == max(q["slot_nx"] for q in load_bundled())]
    lo, hi = sorted(runs, key=lambda r: r["froude"])[:2]
    it = interpolate_by_froude(0.5 * (lo["froude"] + hi["froude"]), runs)
    assert it["theta_deg"] == pytest.approx(0.5 * (lo["theta_deg"] + hi["theta_deg"]), rel=1e-9)
    assert it["friction"] == pytest.approx(0.3)
    labels = [c.label for c in dem_curves(load_bundled(), froude=0.028)]
    assert labels and all("spheres μ_p = 0.3, θ_M " in lab for lab in labels)
