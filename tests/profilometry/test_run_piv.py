"""``profilometry run`` with a ``[piv]`` section (issue 19): piv.h5, its figure and its numbers in summary.md.

The experiment is a short film of the virtual rig (:func:`profilometry.synthetic.flow.rotating_table_scene`):
four 640 x 480 frames of black-and-white sand carried by the turning table, the
red laser line across the dune, and the true rig.  The run extracts the laser
profiles (the PIV's surface heights), then measures the velocity on the same frames.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from profilometry.app.cli import main
from profilometry.io.experiment import format_experiment_toml, load_experiment
from profilometry.io.piv import PIV_VARIABLES, read_piv
from profilometry.io.rig import save_rig
from profilometry.synthetic import flow

SEED = 20261215


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    """Four frames of the table scene with its laser line, and its rig."""
    d = tmp_path_factory.mktemp("run_piv")
    sc = flow.rotating_table_scene(lateral=False, supersample=1, seed=SEED, laser=True)
    sc.write_frames(d / "frames", 4)
    save_rig(sc.rig, d / "rig.json")
    return d, sc


def _experiment(d, piv: dict, name: str = "piv_run"):
    sections = {"experiment": {"name": name, "fps": 25.0, "omega_rad_s": 0.2, "r0_mm": 250.0},
                "calibration": {"rig": "rig.json"},
                "video": {"source": "frames", "x_range_mm": [0.0, 300.0], "dx_mm": 1.0},
                "piv": piv}
    p = d / f"{name}.toml"
    p.write_text(format_experiment_toml(sections))
    return p


@pytest.fixture(scope="module")
def piv_run(scene_dir):
    d, _ = scene_dir
    exp = _experiment(d, {"window_px": 32, "overlap_px": 16, "dt_frames": 1, "every": 1})
    out = d / "out"
    assert main(["run", str(exp), "--out", str(out), "--no-dem", "--quiet"]) == 0
    return exp, out


def test_run_writes_piv_h5_its_figure_and_numbers(piv_run, scene_dir):
    _, sc = scene_dir
    exp, out = piv_run
    with xr.open_dataset(out / "piv.h5", engine="h5netcdf") as ds:
        assert ds.sizes["time"] == 3  # pairs 0-1, 1-2, 2-3
        for name in ("U_x", "U_y", "speed"):
            assert ds[name].attrs["units"] == PIV_VARIABLES[name][0] and ds[name].attrs["long_name"]
        assert ds.attrs["command"].startswith("profilometry run ") and "[piv]" in ds.attrs["command"]
        assert str(out / "profiles.h5") in ds.attrs["surface_from"]  # the run's own laser profiles
        np.testing.assert_allclose(ds["time"], [0.02, 0.06, 0.10])  # [experiment] fps = 25
    ps = read_piv(out / "piv.h5")
    X, Y = np.meshgrid(ps.x, ps.y)
    Ut, Vt = sc.velocity(X, Y)
    ok = ps.valid[0]
    err = np.hypot(ps.U_x[0] - Ut, ps.U_y[0] - Vt)[ok] / sc.table_speed_mm_s
    # on the heights the run measured (0.3 mm RMS off the truth across the grains): 2.2 % (1.5 % on the true
    # heights, 4.7 % without averaging the measured surface over the windows' footprint)
    assert ok.sum() > 300 and np.sqrt(np.mean(err**2)) < 0.03
    assert np.nanmax(ps.h) > 40.0  # the dune from the extracted profiles, not z = 0
    assert (out / "piv.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    numbers = json.loads((out / "numbers.json").read_text())
    # the speed along the surface (the grains climb the dune's slope as they turn with the table), over the same nodes
    hx = (sc.height(X + 0.5, Y) - sc.height(X - 0.5, Y)) / 1.0
    hy = (sc.height(X, Y + 0.5) - sc.height(X, Y - 0.5)) / 1.0
    true = np.sqrt(Ut**2 + Vt**2 + (Ut * hx + Vt * hy) ** 2)
    true_speed = float(np.mean(np.broadcast_to(true, ps.valid.shape)[ps.valid]))
    assert numbers["piv_mean_speed_mm_s"] == pytest.approx(true_speed, rel=0.03)
    assert 0.3 < numbers["piv_valid_fraction"] <= 1.0
    summary = (out / "summary.md").read_text()
    assert "![piv.png](piv.png)" in summary
    line = next(ln for ln in summary.splitlines() if ln.startswith("Surface velocity (PIV"))
    assert f"mean speed {numbers['piv_mean_speed_mm_s']:.3g} mm/s" in line
    assert f"{100 * numbers['piv_valid_fraction']:.0f} % of the nodes valid" in line


def test_rerun_skips_the_piv_step(piv_run, capsys):
    exp, out = piv_run
    before = (out / "piv.h5").stat().st_mtime_ns
    assert main(["run", str(exp), "--out", str(out), "--no-dem"]) == 0
    assert "piv: up to date" in capsys.readouterr().err
    assert (out / "piv.h5").stat().st_mtime_ns == before


def test_piv_source_defaults_to_the_video_and_options_map_to_piv_from_files(scene_dir):
    d, _ = scene_dir
    exp = load_experiment(_experiment(d, {"window_px": 24, "every": 2, "x_range_mm": [0.0, 100.0]}, name="keys"))
    assert exp.step_values("piv", source="video") == {"source": str(d / "frames"), "window_px": 24, "every": 2,
                                                      "x_range": [0.0, 100.0], "fps": 25.0}
    own = load_experiment(_experiment(d, {"source": "frames/*.png", "fps": 50.0, "t0_s": 0.5}, name="own"))
    assert own.step_values("piv", source="piv") == {"source": str(d / "frames/*.png"), "fps": 50.0, "t0": 0.5}


@pytest.mark.parametrize(
    "piv, needle",
    [
        ({"window_px": 4}, "[piv] window_px = 4: must be >= 8"),
        ({"window_px": 32.5}, "[piv] window_px = 32.5: must be an integer"),
        ({"window_px": 32, "overlap_px": 32}, "[piv] overlap_px = 32: must be below window_px (32)"),
        ({"overlap_px": 40}, "[piv] overlap_px = 40: must be below window_px (32)"),
        ({"dt_frames": 0}, "[piv] dt_frames = 0: must be >= 1"),
        ({"every": -1}, "[piv] every = -1"),
        ({"count": 0}, "[piv] count = 0"),
        ({"x_range_mm": [50.0, 10.0]}, "[piv] x_range_mm = [50.0, 10.0]: must be increasing"),
        ({"step_mm": 0.0}, "[piv] step_mm = 0.0: must be positive"),
        ({"windw_px": 32}, "[piv] windw_px: unknown key (did you mean 'window_px'?)"),
        ({"source": "nothing/*.png"}, "nothing/*.png"),
        ({"window_px": 4000}, "[piv] window_px = 4000"),  # refused by the PIV itself: larger than the image
    ],
)
def test_bad_piv_key_is_exit_2_naming_it(scene_dir, capsys, piv, needle):
    d, _ = scene_dir
    exp = _experiment(d, piv, name="bad")
    out = d / "bad_out"
    assert main(["run", str(exp), "--out", str(out), "--no-dem", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not (out / "piv.h5").exists() and not list(out.glob(".piv.h5*"))
