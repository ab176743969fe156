"""mu(I) fitted to master curves: known parameters recovered within the stated uncertainty, the figure, the CLI."""

import json

import numpy as np
import pytest

from models.figures import figure_mu_i_fit
from models.fit import fit_mu_i, master_model
from profilometry.app.cli import main
from profilometry.core.errors import InputError
from profilometry.core.types import MasterCurve
from profilometry.io.master import write_master

TRUE = dict(mu1_deg=21.0, mu2_deg=30.0, I0=0.3)
OMEGAS = (0.05, 0.4, 1.0, 1.5)  # rad/s at y = 250 mm: Fr from 0.02 to 0.54
NOISE = 0.005


def synthetic_curves(rng, *, b_mm, omegas=OMEGAS, H_mm=50.0, d_mm=1.0, noise=NOISE):
    """Master curves made by the model itself at each rotation rate, with seeded Gaussian noise on h/H."""
    s = np.arange(0.0, 4.0, 0.02)
    out = []
    for om in omegas:
        mean = master_model(s, H_mm=H_mm, speed_mm_s=om * 250.0, d_mm=d_mm, b_mm=b_mm, **TRUE) + rng.normal(0.0, noise, s.size)
        out.append(MasterCurve(s=s, mean=mean, std=np.full(s.size, noise), count=np.ones(s.size, int), H=np.full(4, H_mm),
                               time=np.arange(4.0), y=np.full(4, 250.0), froude=np.full(4, np.nan), attrs={"omega_rad_s": om}))
    return out


@pytest.mark.parametrize("b_mm,fit_I0", [(15.0, False), (0.0, True)])
def test_recovers_known_parameters_within_the_stated_uncertainty(b_mm, fit_I0):
    """30 seeded noise draws: every estimate within 3.5 sigma of the truth, and about 68 % of them within 1 sigma."""
    z = []
    for seed in range(30):
        curves = synthetic_curves(np.random.default_rng(seed), b_mm=b_mm)
        f = fit_mu_i(curves, d_mm=1.0, b_mm=b_mm, mu1_start_deg=25.0, mu2_start_deg=35.0, fit_I0=fit_I0)
        row = [(f.mu1_deg - 21.0) / f.mu1_err_deg, (f.mu2_deg - 30.0) / f.mu2_err_deg]
        if fit_I0:
            row.append((f.I0 - 0.3) / f.I0_err)
        z.append(row)
        assert f.chi2_reduced == pytest.approx(1.0, abs=0.25) and f.n_points == 4 * 200
    z = np.abs(np.array(z))
    assert np.all(z < 3.5), z.max(axis=0)
    assert np.all((z < 1).mean(axis=0) > 0.5) and np.all((z < 2).mean(axis=0) > 0.85)


def test_what_the_curves_cannot_tell_is_a_large_error_not_a_precise_value():
    """With a layer I stays below 0.05: mu1 and the law's slope at I = 0 are pinned, I0 is not (and the errors say so)."""
    true_slope = (np.tan(np.radians(30.0)) - np.tan(np.radians(21.0))) / 0.3
    for seed in range(4):
        curves = synthetic_curves(np.random.default_rng(seed), b_mm=15.0)
        fixed = fit_mu_i(curves, d_mm=1.0, b_mm=15.0)
        free = fit_mu_i(curves, d_mm=1.0, b_mm=15.0, fit_I0=True)
        assert fixed.mu1_err_deg < 0.05 and abs(fixed.mu1_deg - 21.0) < 4 * fixed.mu1_err_deg and fixed.mu2_err_deg < 1.0
        assert free.I_max < 0.05 and free.I0_err > 0.5 * free.I0  # I never reaches I0: no I0 to speak of
        assert abs(free.dmu_dI - true_slope) < 3.5 * free.dmu_dI_err and free.dmu_dI_err < 0.2 * true_slope


def test_fit_figure_and_bad_input(tmp_path):
    curves = synthetic_curves(np.random.default_rng(3), b_mm=15.0)
    f = fit_mu_i(curves, d_mm=1.0, b_mm=15.0)
    png = figure_mu_i_fit(tmp_path / "fit.png", curves, f, compare={"mu1_deg": 25.0, "mu2_deg": 35.0, "I0": 0.3})
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(f.model) == 4 and np.max(np.abs(f.model[0] - curves[0].mean)) < 6 * NOISE
    with pytest.raises(InputError, match="no speed"):
        bare = synthetic_curves(np.random.default_rng(3), b_mm=15.0)[0]
        bare.attrs = {}
        fit_mu_i([bare], d_mm=1.0, b_mm=15.0)


def test_cli_fits_master_files_and_draws_the_figure(tmp_path, capsys):
    files = []
    for k, mc in enumerate(synthetic_curves(np.random.default_rng(11), b_mm=15.0)):
        mc.attrs.update(theta_M_deg=23.0, s_tip=2.5, slope_blade=0.4, slope_front=0.5)
        files.append(tmp_path / f"master{k}.h5")
        write_master(files[-1], mc)
    out, fig = tmp_path / "fit.json", tmp_path / "fit.png"
    assert main(["model", "fit-mu-i", *map(str, files), "--material", "ballotini_1mm", "--b", "15", "-o", str(out),
                 "--figure", str(fig)]) == 0, capsys.readouterr().err
    got = json.loads(out.read_text())
    assert abs(got["mu1_deg"] - 21.0) < 3 * got["mu1_err_deg"] and abs(got["mu2_deg"] - 30.0) < 3 * got["mu2_err_deg"]
    assert got["b_mm"] == 15.0 and got["d_mm"] == 1.0 and np.isnan(got["I0_err"] if got["I0_err"] is not None else np.nan)
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "mu1 = 20.99 ± 0.012 deg, mu2 = 30.01 ± 0.24 deg, I0 = 0.3 held (b = 15 mm, 4 curves" in capsys.readouterr().err
