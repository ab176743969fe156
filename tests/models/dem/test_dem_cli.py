"""``profilometry dem``: a tiny slot end to end, bad input, and the bundled predictions."""


import numpy as np
import pytest

from models.dem.analysis import spread_edges, steady_measures
from profilometry.app.cli import main
from profilometry.io.dem import FORMAT, bundled_spread_paths, load_bundled, read_slot


def test_dem_slot_cli_tiny(tmp_path, capsys):
    out = tmp_path / "dem.h5"
    rc = main(["dem", "slot", "--speed", "2", "--no-layer", "--nx", "20", "--ny", "3", "--particles", "450",
               "--blade-height", "40", "--steps", "3000", "--sample-every", "500", "-q", "-o", str(out)])
    assert rc == 0 and out.exists()
    ds = read_slot(out)
    assert ds.attrs["format"] == FORMAT and ds.attrs["layer"] == 0
    assert ds.attrs["params"]["particles"] == 450
    assert "pair_style gran/hooke" in next(iter(ds.attrs["lammps_inputs"].values()))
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
        assert r["H"] > 5 and r["mu_x"] > 0
        # a run bundled unfinished (a paper-size run, as far as it ran) may have no master-curve angle yet
        assert 0 < r["theta_deg"] < 60 or not r["attrs"].get("run_finished", True)
        style = r["attrs"]["params"]["contact"].get("style", "granular")
        assert f"pair_style {style}" in "".join(r["attrs"]["lammps_inputs"].values())
    assert main(["dem", "bundled", "--plot", str(tmp_path), "-q"]) == 0
    assert (tmp_path / "summary.png").stat().st_size > 1000 and (tmp_path / "profiles.png").exists()
    assert (tmp_path / "flow.png").stat().st_size > 1000
    for path in bundled_spread_paths():  # each spreading file its own figure
        assert (tmp_path / f"{path.stem}.png").stat().st_size > 1000
    out = capsys.readouterr().out
    assert "layer_U1" in out and "spreading no layer" in out


def test_bundled_spreading_run_is_self_similar():
    """The bundled lateral-spreading run from the reduced slot: what the README claims of it."""

    (path,) = [p for p in bundled_spread_paths() if p.stem == "spread_nolayer_U1"]
    ds = read_slot(path)
    t, H, Y, V = (np.asarray(ds[k]) for k in ("time", "H", "Y", "V"))
    assert ds.attrs["kind"] == "spread" and not ds.attrs["layer"] and ds.attrs["particles"] > 10_000
    # grains conserved, and the mound's volume under its surface with them, to its packing: the freshly cut mound
    # compacts by 2 % over the first 8 time units, then dilates by 2 % as it spreads (measured: 4.5 % and 2.3 %)
    assert np.ptp(V) < 0.05 * V.mean() and np.ptp(V[t > 20]) < 0.03 * V[t > 20].mean()
    assert (np.diff(Y) > -3).all() and Y[-1] > 2 * Y[0]  # spreads...
    assert H[-1] < 0.75 * H[0]  # ...and flattens
    assert np.nanmax(ds["y_plus"]) < 0.8 * ds.attrs["y_centre"]  # never reaches the periodic boundary
    # the lateral profiles collapse onto a cap close to the similarity parabola 1 - (y/Y)^2
    late = t > 0.25 * t[-1]
    lat, y, yc = np.asarray(ds["H_lateral"])[late], np.asarray(ds["y"]), np.asarray(ds["y_c"])[late]
    eta = (y[None, :] - yc[:, None]) / Y[late][:, None]
    scaled = lat / H[late][:, None]
    inside = np.abs(eta) < 0.9
    assert np.sqrt(np.mean((scaled[inside] - (1 - eta[inside] ** 2)) ** 2)) < 0.1
    assert -0.3 < ds.attrs["p_H"] < -0.1 and 0.2 < ds.attrs["p_Y"] < 0.45


def test_bundled_files_are_measured_by_the_experiments_rules():
    """The bundled master curves, tips, angles, slopes and edges are what profilometry.core.measures gives
    on the files' own stored profiles (python -m profilometry.app.dem_bundle remeasure)."""
    for r in load_bundled():
        a = r["attrs"]
        s, hs, m = steady_measures(r["x"], r["h"], h_layer=float(a["h_layer"]), speed=r["speed"], s_grid=r["s"])
        # floats recomputed on another machine: a tolerance, not bit equality (NaN == NaN: not measured in both)
        np.testing.assert_allclose(r["h_over_H"], hs, rtol=1e-9, atol=1e-12, equal_nan=True)
        for key in ("H", "froude", "s_tip", "theta_deg", "slope_blade", "slope_front"):
            np.testing.assert_allclose(float(a[key]), m[key], rtol=1e-9, equal_nan=True, err_msg=f"{r['name']} {key}")
        assert "profilometry.core.measures" in a["measures"]
    for path in bundled_spread_paths():
        ds = read_slot(path)
        e = spread_edges(ds["y"], ds["H_lateral"], ds["x"], ds["h_centre"], edge_level=float(ds.attrs["edge_level"]),
                         h_layer=float(ds.attrs["h_layer"]))
        for key, v in e.items():
            np.testing.assert_allclose(ds[key], v, rtol=1e-9, atol=1e-12, equal_nan=True, err_msg=f"{path.stem} {key}")


@pytest.mark.parametrize("argv, flag", [
    (["--paper", "--settle-steps", "-1"], "--settle-steps"),
    (["--paper", "--restart-every", "0"], "--restart-every"),
    (["--analyse-only", "--workdir", "/nonexistent/run"], "--analyse-only"),
])
def test_dem_slot_paper_options_bad_input(argv, flag, capsys):
    assert main(["dem", "slot", *argv, "-o", "/tmp/never.h5"]) == 2
    err = capsys.readouterr().err
    assert flag in err and len(err.strip().splitlines()) == 1
