"""Self-describing outputs and ``profilometry info`` on every output kind of a demo run (issue 17)."""

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import xarray as xr

from profilometry.app.cli import main
from profilometry.app.info_cli import file_info
from profilometry.io.dem import bundled_paths, bundled_spread_paths
from profilometry.io.h5 import file_sha256
from profilometry.io.master import read_master, write_master
from profilometry.io.piv import PivSet, write_piv

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"
KINDS = {"profiles.h5": "profilometry-profiles/1", "sweep_profiles.h5": "profilometry-profiles/1", "master.h5": "profilometry-master/1",
         "lateral.h5": "profilometry-lateral/1", "lateral_model.h5": "profilometry-lateral/1"}


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(out), "--quiet"]) == 0
    return out


def test_every_variable_of_every_output_has_units_and_long_name_in_xarray(demo):
    files = sorted(demo.glob("*.h5"))
    assert {p.name for p in files} >= set(KINDS)
    for p in files:
        with xr.open_dataset(p, engine="h5netcdf") as ds:
            for name in ds.variables:
                a = ds[name].attrs
                assert str(a.get("units", "")).strip() and str(a.get("long_name", "")).strip(), f"{p.name}: {name}"
            assert ds["time"].attrs["standard_name"] == "time"
            if ds.attrs["format"] == "profilometry-profiles/1":
                assert ds["h"].attrs["units"] == "mm" and ds["x"].attrs["units"] == "mm" and ds["time"].attrs["units"] == "s"


def test_every_output_records_software_command_rig_and_source_with_hashes(demo):
    rig_sha = file_sha256(demo / "rig.json")
    exp = SAMPLE / "experiment.toml"
    for name, fmt in KINDS.items():
        with h5py.File(demo / name, "r") as f:
            a = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
        assert a["format"] == fmt and a["software"].startswith("profilometry ") and a["created"]
        assert a["command"] == f"profilometry demo --out {demo} --quiet", name
        assert Path(a["experiment"]) == exp and a["experiment_sha256"] == file_sha256(exp)
        if name != "lateral_model.h5":
            assert a["rig_sha256"] == rig_sha, name
            assert a["source_sha256"] == file_sha256(a["source"]), name
    # the derived files name the file they were made from, not the video
    assert Path(h5py.File(demo / "master.h5", "r").attrs["source"]) == demo / "profiles.h5"


@pytest.mark.parametrize("name", sorted(KINDS))
def test_info_says_what_each_output_is_and_that_its_inputs_match(demo, name, capsys):
    assert main(["info", str(demo / name)]) == 0
    out = capsys.readouterr().out
    assert KINDS[name] in out and "seal intact" in out and "profilometry demo --out" in out
    info = file_info(demo / name)
    assert info["package"] and info["inputs"]["experiment"]["state"] == "matches"
    if name != "lateral_model.h5":
        assert info["inputs"]["source"]["state"] == "matches" and info["inputs"]["rig"]["state"] == "matches"
    if name == "master.h5":
        th = [n for n in info["numbers"] if n["name"] == "theta_M_deg"][0]
        assert abs(th["value"] - json.loads((demo / "numbers.json").read_text())["theta_M_deg"]) < 1e-6
        assert 0 < th["sys"] < th["std"] and 0 < th["stat"] < 1.0
        assert "theta_M_deg = " in out and " ± " in out
    if name == "lateral.h5":
        hm = [n for n in info["numbers"] if n["name"].startswith("H_max_mm")][0]
        assert hm["std"] > 0 and "stat" in hm and "sys" in hm
    if name.endswith("profiles.h5"):
        assert "median 1-sigma of h: h_std" in out


def test_summary_gives_numbers_with_their_uncertainty(demo):
    summary = (demo / "summary.md").read_text()
    numbers = json.loads((demo / "numbers.json").read_text())
    row = [line for line in summary.splitlines() if line.startswith("| θ_M (deg) |")][0]
    assert f"{numbers['theta_M_deg']:.2f} ± {numbers['theta_M_deg_std']:.2g} (stat " in row and ", sys " in row
    assert any(line.startswith("|   H_max (mm) |") and " ± " in line for line in summary.splitlines())
    with xr.open_dataset(demo / "profiles.h5", engine="h5netcdf") as ds:
        assert ds["h"].attrs["ancillary_variables"] == "h_std h_std_stat h_std_sys"
        ok = np.isfinite(ds["h"].values)
        assert np.isfinite(ds["h_std"].values[ok]).mean() > 0.95 and float(ds["h_std_sys"].median()) > 0


def test_info_on_rig_dem_and_piv_kinds(demo, capsys):
    assert main(["info", str(demo / "rig.json")]) == 0
    assert "laser_plane_rms_mm" in capsys.readouterr().out
    for p in bundled_paths()[:1] + bundled_spread_paths()[:1]:
        assert main(["info", str(p)]) == 0
        out = capsys.readouterr().out
        assert "profilometry-dem/1" in out and "DEM result" in out


def test_info_on_a_piv_file(tmp_path, capsys):
    nt, ny, nx = 2, 3, 4
    f = np.ones((nt, ny, nx))
    p = write_piv(tmp_path / "piv.h5", PivSet(np.arange(nx), np.arange(ny), np.arange(nt), np.ones(nt), np.arange(nt), f, f, f, 2 * f,
                                              f, f, f, f, np.ones((nt, ny, nx), bool), attrs={"window_px": 32, "overlap_px": 16}))
    assert main(["info", str(p)]) == 0
    out = capsys.readouterr().out
    assert "profilometry-piv/1" in out and "100.0 % valid vectors; median speed 2 mm/s" in out and "window_px = 32" in out


def test_info_notices_a_changed_or_missing_source(demo, tmp_path):
    src = tmp_path / "profiles.h5"
    shutil.copy(demo / "profiles.h5", src)
    mc = read_master(demo / "master.h5")
    mc.attrs = {k: v for k, v in mc.attrs.items() if k not in ("source_sha256", "created")}
    mc.attrs["source"] = str(src)
    write_master(tmp_path / "master.h5", mc)
    assert file_info(tmp_path / "master.h5")["inputs"]["source"]["state"] == "matches"
    with open(src, "ab") as fh:
        fh.write(b"\0")
    assert file_info(tmp_path / "master.h5")["inputs"]["source"]["state"].startswith("CHANGED")
    src.unlink()
    assert file_info(tmp_path / "master.h5")["inputs"]["source"]["state"] == "missing"


def test_info_on_foreign_and_non_hdf5_files(tmp_path, capsys):
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["a"] = np.arange(3.0)
    assert main(["info", str(foreign)]) == 0
    assert "not written by profilometry" in capsys.readouterr().out
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    assert main(["info", str(text)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not an HDF5 file" in err[0] and str(text) in err[0]
    assert main(["info", str(tmp_path / "missing.h5")]) == 2


def test_info_on_the_swept_surface_gives_each_sweeps_volume(demo, capsys):
    assert main(["info", str(demo / "surface.h5")]) == 0
    out = capsys.readouterr().out
    assert "swept surface h(sweep, y, x)" in out and "not written by profilometry" not in out
    assert "sweep 0: t = " in out and " cm3, mass at table 1's densities " in out
    info = file_info(demo / "surface.h5")
    assert info["package"] and info["inputs"]["source"]["state"] == "matches"


SPEC = Path(__file__).resolve().parents[2] / "docs" / "spec.md"


def test_the_specification_lists_every_variable_the_demo_writes(demo):
    """docs/spec.md is the file-format contract: every variable of every HDF5 output of a demo run is in it
    (by name, or as the NAME_std family of a listed variable), and every format string the files carry."""
    spec = SPEC.read_text(encoding="utf-8")
    missing = []
    for p in sorted(demo.glob("*.h5")):
        with h5py.File(p, "r") as f:
            if f"`\"{f.attrs['format']}\"`" not in spec and f"\"{f.attrs['format']}\"" not in spec:
                missing.append(f"{p.name}: format {f.attrs['format']}")
            for name in f:
                base = name.split("_std")[0]
                if f"`{name}`" not in spec and not (name != base and f"`{base}`" in spec and "_std_stat" in spec):
                    missing.append(f"{p.name}: {name}")
    assert not missing, "docs/spec.md does not describe: " + ", ".join(missing)
