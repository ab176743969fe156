"""End to end: the demo on the bundled sample data, re-runs, batches (issue 8)."""

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import xarray as xr

from profilometry.app.cli import main
from profilometry.app.pipeline import run_many
from profilometry.io.experiment import format_experiment_toml, load_experiment

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(out), "--quiet"]) == 0
    return out


def test_demo_recovers_the_sample_truth(demo):
    truth = json.loads((SAMPLE / "truth.json").read_text())["dune"]
    numbers = json.loads((demo / "numbers.json").read_text())
    # within the stated 95 % interval (the window starts after the rapid adjustment: 23.12 +- 0.31 deg measured), and 0.5 deg
    assert abs(numbers["theta_M_deg"] - truth["theta_M_deg"]) < min(1.96 * numbers["theta_M_deg_std"], 0.5)
    assert abs(numbers["s_tip"] / truth["s_tip"] - 1) < 0.03
    # the lateral fit of the rotating-bulldozer model finds the dune's slope within its error bars (3 sigma)
    assert abs(numbers["fit_mu"] - truth["mu"]) < 3 * numbers["fit_mu_err"] + 0.02
    # delta (truth 5 mm) is not told by these tracks: reported as undetermined with the reason, never as its bound 0
    if numbers.get("fit_delta_mm") is None:
        assert numbers["fit_delta_mm_undetermined"] and numbers.get("fit_delta_err_mm") is None
        assert "| fitted δ (mm) | undetermined (" in (demo / "summary.md").read_text()
    else:
        assert abs(numbers["fit_delta_mm"] - truth["delta_mm"]) < 2 * numbers["fit_delta_err_mm"]
    # the rescaling's scales carry table 1's errors (theta_M +- 0.5 deg, the density range): about 1 % for the sample
    for key in ("H0_mm", "t0_scale_s", "C"):
        assert 0.003 < numbers[f"{key}_std"] / numbers[key] < 0.05, key


def test_demo_writes_every_file_and_figure(demo):
    for name in ("rig.json", "profiles.h5", "master.h5", "sweep_profiles.h5", "lateral.h5", "lateral_model.h5",
                 "perpendicular_model.csv", "compare.json", "summary.md", "surface.h5"):
        assert (demo / name).is_file(), name
    summary = (demo / "summary.md").read_text()
    for fig in ("master.png", "depth_series.png", "lateral.png", "edge_tracks.png", "surface.png", "compare_master.png",
                "compare_lateral.png", "figure17_three_shapes.png"):
        assert (demo / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", fig
        assert f"]({fig})" in summary
    assert "θ_M (deg)" in summary and "fitted μ" in summary
    # the DEM curves compared are named with how each was taken (the demo's Fr 0.028 lies below every bundled run)
    listed = summary.split("against (RMS of h/H on the common s range; each DEM curve with its grains' material):")[1].split("\n\n")[0]
    assert "μ(I) model" in listed and "DEM (spheres μ_p = 0.3, θ_M " in listed and "DEM no layer (spheres μ_p = 0.3" in listed
    assert all(("nearest run" in ln or "interpolated" in ln) for ln in listed.splitlines() if "DEM" in ln)
    # figure 17 of the paper for this experiment: its parameters and where each came from (the sample gives delta_mm = 5)
    caption = next(ln for ln in summary.splitlines() if ln.startswith("Figure 17 (`figure17_three_shapes.png`)"))
    assert "δ = 5 mm ([experiment] delta_mm)" in caption and "tan θ_stop of ballotini_1mm" in caption and "table radius" in caption
    with xr.open_dataset(demo / "profiles.h5", engine="h5netcdf") as ds:
        assert ds["h"].dims == ("time", "x") and ds.attrs["format"] == "profilometry-profiles/1"
        assert np.isfinite(ds["h"].values).mean() > 0.9
    with xr.open_dataset(demo / "lateral.h5", engine="h5netcdf") as ds:
        assert ds["H"].dims == ("sweep", "y")
    with xr.open_dataset(demo / "surface.h5", engine="h5netcdf") as ds:
        assert ds["h"].dims == ("sweep", "y", "x") and ds["volume_mm3"].attrs["units"] == "mm3"
        n_sweeps = ds.sizes["sweep"]
    # the volume and mass check: one row per sweep, partial sweeps flagged
    assert "## Volume and mass check" in summary
    rows = [ln for ln in summary.splitlines() if ln.endswith("| complete |") or ln.endswith("| **partial** |")]
    assert len(rows) == n_sweeps
    cmp = json.loads((demo / "compare.json").read_text())
    assert any(k.startswith("DEM") for k in cmp["master"]["rms_gap_h_over_H"])


def test_rerun_skips_steps_whose_inputs_did_not_change(demo, capsys):
    before = {p.name: p.stat().st_mtime_ns for p in demo.iterdir() if p.suffix == ".h5"}
    assert main(["run", str(SAMPLE / "experiment.toml"), "--out", str(demo)]) == 0
    err = capsys.readouterr().err
    assert err.count("up to date") >= 6, err
    after = {p.name: p.stat().st_mtime_ns for p in demo.iterdir() if p.suffix == ".h5"}
    assert before == after


def _video_only(tmp_path: Path, demo: Path, name: str, *, source: str | None = None) -> Path:
    """A quick experiment: the sample's fixed-laser video with the demo's rig."""
    exp = load_experiment(SAMPLE / "experiment.toml")
    sections = {
        "experiment": {**exp.sections["experiment"], "name": name},
        "calibration": {"rig": str(demo / "rig.json")},
        "video": {**exp.sections["video"], **({"source": source} if source else {})},
        "analysis": {},
    }
    p = tmp_path / f"{name}.toml"
    p.write_text(format_experiment_toml(sections))
    return p


def test_batch_reports_a_failing_experiment_and_finishes_the_rest(demo, tmp_path, capsys):
    good = _video_only(tmp_path, demo, "good")
    bad = _video_only(tmp_path, demo, "bad", source=str(tmp_path / "missing.avi"))
    code = main(["run", str(good), str(bad), "--jobs", "2", "--out", str(tmp_path / "campaign"), "--no-dem", "--quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert "bad" in err and "missing.avi" in err

    table = pd.read_csv(tmp_path / "campaign" / "campaign.csv")
    assert list(table["name"]) == ["good", "bad"]
    assert list(table["status"]) == ["ok", "failed"]
    truth = json.loads((SAMPLE / "truth.json").read_text())["dune"]["theta_M_deg"]
    assert abs(table.loc[0, "theta_M_deg"] - truth) < 0.5  # the demo's: within its stated 95 % interval
    assert (tmp_path / "campaign" / "master_curves_ballotini_1mm.png").is_file()


def test_batch_on_a_local_dask_cluster(demo, tmp_path):

    good = _video_only(tmp_path, demo, "dask_good")
    results, csv = run_many([good], out_root=tmp_path / "c", scheduler="local", jobs=1, quiet=True, with_dem=False)
    assert results[0].error is None, results[0].error
    assert csv.is_file() and "dask_good" in csv.read_text()


def test_bad_experiment_file_is_one_line_exit_2(tmp_path, capsys):
    p = tmp_path / "e.toml"
    shutil.copy(SAMPLE / "experiment.toml", p)
    p.write_text(p.read_text().replace("mass_g", "mass_kg"))
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"profilometry run: error: {p}: [experiment] mass_kg: unknown key (did you mean 'mass_g'?)"]
    assert not (tmp_path / "o").exists()


def test_the_readme_python_example_runs_on_the_demo_outputs(demo, monkeypatch):
    """The README's 'From Python' block, run as written in the demo's folder on a frame of the sample video."""
    readme = (SAMPLE.parent / "README.md").read_text()
    block = readme.split("### From Python", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    cap = cv2.VideoCapture(str(SAMPLE / "dune.avi"))
    for _ in range(40):
        ok, frame = cap.read()
    cap.release()
    assert ok
    monkeypatch.chdir(demo)
    scope = {"frame": frame}
    exec(compile(block, "README.md", "exec"), scope)
    assert np.isfinite(scope["h"]).sum() > 100
    assert abs(scope["mc"].theta_M_deg - 23.4) < 0.5
    assert scope["h_mm"][0] > scope["h_mm"][-1]
