"""The campaign table of ``profilometry run campaign/ --out DIR`` (:func:`write_campaign`)."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from profilometry.analysis.master import master_curve
from profilometry.app.pipeline import ExperimentResult, write_campaign
from profilometry.app.results import ExperimentNumbers, MasterNumbers
from profilometry.io.experiment import experiment_from_dict
from profilometry.io.master import write_master
from profilometry.synthetic.dune import DuneModel, fixed_frames, synthetic_profiles

KINDS = [("a", dict()), ("b", dict(mass_g=500.0)), ("c", dict(material="aquarium_sand"))]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """Three synthetic experiments that ran, one that failed; their campaign folder."""
    root = tmp_path_factory.mktemp("campaign")
    results, exps, models = [], [], []
    for k, (name, kw) in enumerate(KINDS):
        m = DuneModel(**kw)
        t, y = fixed_frames(0.5, m.T_i + 70.0, fps=1.0, y=m.y0_mm)
        mc = master_curve(synthetic_profiles(m, t, y, noise_mm=0.2, rng=np.random.default_rng(k)))
        path = write_master(root / name / "master.h5", mc)
        exps.append(experiment_from_dict({"experiment": {"name": name, "material": m.material, "mass_g": m.mass_g, "r0_mm": m.r0_mm},
                                          "calibration": {"rig": "rig.json"}, "video": {"source": "dune.avi"}}, root / f"{name}.toml"))
        results.append(ExperimentResult(name, root / name, numbers=ExperimentNumbers(master=MasterNumbers.from_master(mc)),
                                        files={"master": path}))
        models.append(m)
    exps.append(experiment_from_dict({"experiment": {"name": "broken", "material": "ballotini_1mm", "mass_g": 250.0},
                                      "calibration": {"rig": "rig.json"}, "video": {"source": "missing.avi"}}, root / "broken.toml"))
    results.append(ExperimentResult("broken", root / "broken", error="missing.avi: video not found\ntraceback line"))
    csv = write_campaign(results, exps, root)
    return root, csv, models


def test_one_row_per_experiment_with_its_numbers(campaign):
    root, csv, models = campaign
    assert csv == root / "campaign.csv"
    df = pd.read_csv(csv)
    assert df["name"].tolist() == ["a", "b", "c", "broken"]
    assert df["status"].tolist() == ["ok", "ok", "ok", "failed"]
    assert df.loc[3, "error"] == "missing.avi: video not found"  # the first line only
    assert df["material"].tolist() == ["ballotini_1mm", "ballotini_1mm", "aquarium_sand", "ballotini_1mm"]
    assert df["mass_g"].tolist() == [1000.0, 500.0, 1000.0, 250.0]
    ok = df.iloc[:3]
    for m, theta in zip(models, ok["theta_M_deg"]):
        assert abs(theta - m.theta_M_deg) < 0.3  # the synthetic dunes were built with table 1's theta_M
    assert (ok["froude"] > 0).all() and (ok["slope_front"] > ok["slope_blade"]).all()
    assert (ok["n_profiles"] > 0).all() and np.isnan(df.loc[3, "theta_M_deg"])


def test_master_curves_figure_per_material_of_the_runs_that_worked(campaign):
    root, _, _ = campaign
    figs = sorted(p.name for p in Path(root).glob("master_curves_*.png"))
    assert figs == ["master_curves_aquarium_sand.png", "master_curves_ballotini_1mm.png"]
    assert all((root / f).read_bytes()[:4] == b"\x89PNG" for f in figs)
