import numpy as np
import pytest

from profilometry.analysis.master import master_curve
from profilometry.app.campaign import COLUMNS, campaign_table, compare_with_table, material_summary
from profilometry.io.master import write_master
from profilometry.synthetic.dune import DuneModel, fixed_frames, synthetic_profiles


@pytest.fixture(scope="module")
def curves():
    out = []
    for k, kw in enumerate([dict(), dict(mass_g=500.0), dict(material="sand")]):
        m = DuneModel(**kw)
        t, y = fixed_frames(0.5, m.T_i + 70.0, fps=1.0, y=m.y0_mm)
        ps = synthetic_profiles(m, t, y, noise_mm=0.2, rng=np.random.default_rng(k))
        out.append((m, master_curve(ps)))
    return out


def test_campaign_table_and_comparison_with_table_1(curves, tmp_path):
    paths = [write_master(tmp_path / f"m{k}.h5", mc) for k, (_, mc) in enumerate(curves)]
    df = campaign_table(paths)
    assert list(df.columns) == COLUMNS and len(df) == 3
    assert df["material"].tolist() == ["ballotini_1mm", "ballotini_1mm", "aquarium_sand"]
    assert df["mass_g"].tolist() == [1000.0, 500.0, 1000.0]
    for (m, _), theta in zip(curves, df["theta_M_deg"]):
        assert abs(theta - m.theta_M_deg) < 0.3
    assert (df["froude"] > 0).all() and (df["slope_front"] > df["slope_blade"]).all()
    cmp = compare_with_table(df)
    # the synthetic dunes were built with table 1's theta_M: they agree within its uncertainty
    assert cmp["table_theta_M_deg"].tolist() == [23.4, 23.4, 36.1]
    assert cmp["within_uncertainty"].all()
    assert (cmp["delta_theta_M_deg"].abs() < 0.3).all()
    summ = material_summary(df)
    assert summ.loc["ballotini_1mm", "experiments"] == 2
    assert summ.loc["aquarium_sand", "table_theta_M_deg"] == 36.1


def test_campaign_from_curves_with_names_and_unknown_material(curves):
    mc = curves[0][1]
    df = campaign_table([mc], names=["exp-A"])
    assert df.loc[0, "experiment"] == "exp-A" and df.loc[0, "n_profiles"] == len(mc.H)
    df.loc[0, "material"] = "talc"
    cmp = compare_with_table(df)
    assert np.isnan(cmp.loc[0, "table_theta_M_deg"]) and not cmp.loc[0, "within_uncertainty"]
