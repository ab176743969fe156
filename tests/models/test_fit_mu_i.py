"""mu(I) fitted to master curves: known parameters recovered within the stated uncertainty, the figure, the CLI.

Two sources of curves: the model's own (exact H, white noise on h/H) and a virtual-rig experiment (frames of the
model's dune rendered with speckle and sensor noise, extracted, made into master curves by the pipeline's rule).
"""

import json

import numpy as np
import pytest

from models.figures import figure_mu_i_fit
from models.fit import fit_mu_i, master_model
from profilometry.analysis.master import master_curve
from profilometry.app.cli import main
from profilometry.core.errors import InputError
from profilometry.core.types import MasterCurve, ProfileSet
from profilometry.extract.extractor import LineExtractor
from profilometry.io.master import write_master
from profilometry.synthetic.laser import GrainTexture, LaserRenderer
from tests.profilometry.conftest import rig_a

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
    """With a layer I stays below 0.05: mu1 and the law's slope at I = 0 are pinned, I0 is not (and the errors say so).

    The model's own curves have their exact H: the depths are held (``fit_depth=False``), as for any curve whose H is known.
    """
    true_slope = (np.tan(np.radians(30.0)) - np.tan(np.radians(21.0))) / 0.3
    for seed in range(4):
        curves = synthetic_curves(np.random.default_rng(seed), b_mm=15.0)
        fixed = fit_mu_i(curves, d_mm=1.0, b_mm=15.0, fit_depth=False)
        free = fit_mu_i(curves, d_mm=1.0, b_mm=15.0, fit_I0=True, fit_depth=False)
        assert fixed.mu1_err_deg < 0.05 and abs(fixed.mu1_deg - 21.0) < 4 * fixed.mu1_err_deg and fixed.mu2_err_deg < 1.0
        assert free.I_max < 0.05 and free.I0_err > 0.5 * free.I0  # I never reaches I0: no I0 to speak of
        assert abs(free.dmu_dI - true_slope) < 3.5 * free.dmu_dI_err and free.dmu_dI_err < 0.2 * true_slope


CAMPAIGN = (0.05, 0.2, 0.5, 1.0, 1.5)  # rad/s at y = 250 mm, H = 50 mm: Fr 0.018, 0.071, 0.18, 0.36, 0.54


@pytest.mark.parametrize("seed", [0, 3])
def test_pooled_over_froude_the_fit_says_from_which_fr_mu2_is_determined(seed):
    """Issue 27: master curves of the perpendicular model (mu1 21, mu2 30 deg, I0 0.3, b = 15 mm) at five Froude numbers.

    Pooled from the lowest Fr up, mu1 is determined from the first curve on, mu2 only once curves of Fr ~ 0.07-0.18 join
    (seeds 0-5: from 0.071 or 0.18); every value reported as determined lies within 2 standard errors of the truth
    for the whole campaign and within 3 on every partial pool (seeds 0-5: |z| <= 2.36 over 51 values, 94 % within 2).
    """
    curves = synthetic_curves(np.random.default_rng(seed), b_mm=15.0, omegas=CAMPAIGN)
    f = fit_mu_i(curves, d_mm=1.0, b_mm=15.0, mu1_start_deg=25.0, mu2_start_deg=35.0, scan_froude=True)
    truth = {"mu1_deg": 21.0, "mu2_deg": 30.0}
    for name, value in truth.items():
        p = f.parameters[name]
        assert p.determined and abs(p.value - value) < 2 * p.err, (name, p)
    fr = sorted(f.froude)
    assert f.determined_from_froude["mu1_deg"] == pytest.approx(fr[0])
    assert fr[0] < f.determined_from_froude["mu2_deg"] <= fr[2]
    assert [r["n_curves"] for r in f.froude_scan] == [1, 2, 3, 4, 5] and f.froude_scan[0]["mu2_deg"] is None
    assert f.froude_scan[0]["mu2_deg_undetermined"]
    for row in f.froude_scan:
        for name, value in truth.items():
            if row[name] is not None:
                assert abs(row[name] - value) < 3 * row[name.replace("_deg", "_err_deg")], (name, row)


def test_a_single_low_froude_curve_reports_mu2_undetermined():
    """One curve at Fr 0.018 (the demo's 0.028): I stays near 1e-3, the curve says nothing about mu2.

    Before, mu2 came out on its bound (mu2 = mu1, no errors) or as 74 +- 9.5 deg (truth 30) on seed 0; now mu2 is
    undetermined with the reason on seeds 0-7, and mu1 lies within 2 of its (profile) standard errors of the truth.
    """
    for seed in range(8):
        f = fit_mu_i(synthetic_curves(np.random.default_rng(seed), b_mm=15.0, omegas=(0.05,)), d_mm=1.0, b_mm=15.0,
                     mu1_start_deg=25.0, mu2_start_deg=35.0)
        got = f.reported()
        assert got["mu2_deg"] is None and got["mu2_err_deg"] is None and got["mu2_deg_undetermined"], (seed, f.text())
        assert abs(got["mu1_deg"] - 21.0) < 2 * got["mu1_err_deg"], (seed, f.text())
        assert "mu2 = undetermined (" in f.text()


def test_cli_figure_of_a_measured_curve_with_a_blind_zone_at_the_blade(tmp_path, capsys):
    """Issue 27: ``fit-mu-i --figure`` crashed on any measured master curve (the model on its finite points drawn
    against the full s grid: 'x and y must have same first dimension'); the JSON says mu2 is undetermined at Fr 0.018."""
    mc = synthetic_curves(np.random.default_rng(5), b_mm=15.0, omegas=(0.05,))[0]
    mc.mean[:15] = np.nan  # the laser's blind zone beside the blade
    mc.std[:15] = np.nan
    mc.attrs.update(theta_M_deg=23.0, s_tip=2.5, slope_blade=0.4, slope_front=0.5)
    write_master(tmp_path / "master.h5", mc)
    out, fig = tmp_path / "fit.json", tmp_path / "fit.png"
    assert main(["model", "fit-mu-i", str(tmp_path / "master.h5"), "--b", "15", "-o", str(out), "--figure", str(fig)]) == 0
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    got = json.loads(out.read_text())
    assert got["mu2_deg"] is None and got["mu2_err_deg"] is None and got["mu2_deg_undetermined"]
    assert got["mu1_deg"] is not None and got["n_points"] == mc.s.size - 15
    assert "mu2 = undetermined (" in capsys.readouterr().err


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
    assert "mu1 = 20.99 ± 0.024 deg, mu2 = 30.09 ± 0.45 deg, I0 = 0.3 held (b = 15 mm, 4 curves, depths fitted" in capsys.readouterr().err
    # the model's own curves have their exact H: held, the errors are those of mu1 and mu2 alone
    assert main(["model", "fit-mu-i", *map(str, files), "--material", "ballotini_1mm", "--b", "15", "--hold-depth", "-o", str(out)]) == 0
    assert "mu1 = 20.99 ± 0.012 deg, mu2 = 30.01 ± 0.24 deg, I0 = 0.3 held (b = 15 mm, 4 curves, depths held" in capsys.readouterr().err
    assert json.loads(out.read_text())["depth_scale"] is None


def _model_dune(H_mm, speed_mm_s, b_mm):
    """The perpendicular model's cross-section h(x) = H g(x / H) at its own H and |U_b| (the blade at x = 0), as a surface."""
    s = np.linspace(0.0, 4.0, 801)
    g = master_model(s, H_mm=H_mm, speed_mm_s=speed_mm_s, d_mm=1.0, b_mm=b_mm, **TRUE)

    def height(x, y):
        x = np.asarray(x, dtype=float)
        return np.where(x >= 0, H_mm * np.interp(x / H_mm, s, g, right=0.0), 0.0) * np.ones_like(np.asarray(y, dtype=float))

    return height


def virtual_rig_curves(seed, *, b_mm=15.0, omegas=(0.3, 1.0, 1.5), frames=4):
    """Master curves of rendered frames: at y = 200 mm, Omega 0.3, 1.0, 1.5 rad/s give |U_b| = 60, 200, 300 mm/s
    (Fr 0.10, 0.34, 0.51 at H ~ 35 mm, below sqrt(g b) = 384 mm/s: no overturning); H grows 35 -> 35.6 mm over the frames.
    The true depths are returned beside the curves."""
    rig = rig_a()  # red laser, vertical sheet at y = 200 mm, ~0.6 mm of height per pixel
    rng = np.random.default_rng(seed)
    renderer = LaserRenderer(rig.camera, colour=rig.laser_colour, stripe_fwhm_px=4.0, power=180.0)
    texture = GrainTexture(rng, centre=(60.0, -300.0), contrast=0.3, extent_mm=650.0)
    x = np.arange(0.0, 120.01, 0.5)
    ex = LineExtractor(rig, x)
    y0 = ex.sheet_y()  # 200 mm
    curves, truth = [], []
    for om in omegas:
        Hs = 35.0 + 0.2 * np.arange(frames)
        rows = []
        for k, H in enumerate(Hs):
            frame, _ = renderer.render(rig.laser_plane, _model_dune(H, om * y0, b_mm), rng=rng, texture=texture, table_angle=0.01 * k,
                                       speckle_contrast=0.7, speckle_px=1.2, read_noise=1.5, x_range=(0.0, 130.0), blade_height=60.0)
            if k == 0:
                ex.prepare(frame)
            rows.append(ex.process(frame)[0])
        h = np.array(rows)
        ps = ProfileSet(x, np.arange(frames, dtype=float), h, np.full(frames, y0), np.ones_like(h),
                        {"omega_rad_s": om, "material": "ballotini_1mm"})
        curves.append(master_curve(ps, start=0.0))
        truth.append(float(np.median(Hs)))
    return curves, np.array(truth)


def test_virtual_rig_experiment_recovers_mu1_and_mu2_within_the_stated_uncertainty():
    """Issue 15: the fit on a virtual-rig experiment (b = 15 mm, three Froude numbers, extraction -> master curve -> fit).

    With I0 held at its true value mu1 and mu2 are determined; with I0 free, I stays below 0.05 with the layer, so I0
    is not (its error says so) while mu1 and the law's slope at I = 0 still are.  The measured curves' points are
    correlated along s and their extrapolated H is a few tenths of a percent off: without the fit's correlation length
    and depth factors mu1 came out 14-20 standard errors from its truth (20.88 +- 0.006 deg on another seed).
    Seeds 0-4: |z| of mu1 at most 1.47, of mu2 at most 1.31 (I0 held); of mu1 at most 1.16 and of the slope at
    I = 0 at most 0.66 (I0 free).
    """
    curves, H_true = virtual_rig_curves(3)
    f = fit_mu_i(curves, d_mm=1.0, b_mm=15.0, mu1_start_deg=25.0, mu2_start_deg=35.0)
    assert abs(f.mu1_deg - 21.0) < 3 * f.mu1_err_deg and f.mu1_err_deg < 0.2
    assert abs(f.mu2_deg - 30.0) < 3 * f.mu2_err_deg and f.mu2_err_deg < 2.0
    assert f.correlation_points > 5  # the residuals are correlated: the covariance is inflated by that many points
    # the fitted depth factors follow the truth's ratio to the measured depth at the blade to within 1 % (a nuisance
    # parameter: it also takes up the extraction's other errors near the blade, 1-5 of its sigmas over seeds 0-4)
    ratio = H_true / np.array([np.nanmedian(c.H) for c in curves])
    assert np.all(np.abs(f.depth_scale - ratio) < 0.01) and np.all(np.abs(ratio - 1.0) < 0.01)
    assert f.froude == pytest.approx([0.085, 0.285, 0.426], abs=0.01) and f.I_max < 0.05  # on H + b, b = 15 mm
    free = fit_mu_i(curves, d_mm=1.0, b_mm=15.0, mu1_start_deg=25.0, mu2_start_deg=35.0, fit_I0=True)
    true_slope = (np.tan(np.radians(30.0)) - np.tan(np.radians(21.0))) / 0.3
    assert not free.parameters["I0"].determined and free.reported()["I0"] is None  # not determined, and said so
    assert abs(free.mu1_deg - 21.0) < 3 * free.mu1_err_deg and abs(free.dmu_dI - true_slope) < 3 * free.dmu_dI_err
