"""``profilometry dem``: a tiny slot end to end, bad input, and the bundled predictions."""


import numpy as np
import pytest

from models.dem.io import FORMAT, load_bundled, read_slot
from profilometry.cli import main


def test_dem_slot_cli_tiny(tmp_path, capsys):
    out = tmp_path / "dem.h5"
    rc = main(["dem", "slot", "--speed", "2", "--no-layer", "--nx", "20", "--ny", "3", "--particles", "450",
               "--blade-height", "40", "--steps", "3000", "--sample-every", "500", "-q", "-o", str(out)])
    assert rc == 0 and out.exists()
    ds = read_slot(out)
    assert ds.attrs["format"] == FORMAT and ds.attrs["layer"] == 0
    assert ds.attrs["params"]["particles"] == 450
    assert "pair_style granular" in next(iter(ds.attrs["lammps_inputs"].values()))
    assert ds.attrs["lammps_version"].startswith("LAMMPS (")
    assert ds["phi"].shape == (len(ds["x"]), len(ds["z"]))
    assert np.nanmax(ds["phi"]) < 0.8 and ds.attrs["M_w"] > 100
    xr = pytest.importorskip("xarray")
    with xr.open_dataset(out, engine="h5netcdf") as x:
        assert x["h"].dims == ("x",)


def test_dem_slot_cli_bad_input(capsys):
    assert main(["dem", "slot", "--speed", "-1", "-o", "/tmp/never.h5"]) == 2
    err = capsys.readouterr().err
    assert "--speed" in err and len(err.strip().splitlines()) == 1


def test_bundled_predictions(tmp_path, capsys):
    runs = load_bundled()
    assert len(runs) >= 2
    assert any(r["layer"] for r in runs) and any(not r["layer"] for r in runs)
    layered = [r for r in runs if r["layer"]]
    assert min(r["froude"] for r in layered) < 0.3 < max(r["froude"] for r in layered)
    for r in runs:
        assert r["s"].shape == r["h_over_H"].shape
        assert r["h_over_H"][0] == pytest.approx(1.0)
        assert r["H"] > 5 and 0 < r["theta_deg"] < 60 and r["mu_x"] > 0
        assert "pair_style granular" in "".join(r["attrs"]["lammps_inputs"].values())
    assert main(["dem", "bundled", "--plot", str(tmp_path), "-q"]) == 0
    assert (tmp_path / "summary.png").stat().st_size > 1000 and (tmp_path / "profiles.png").exists()
    assert "layer_U1" in capsys.readouterr().out
