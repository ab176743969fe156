"""Uncertainty of the master curve's results (issue 17): how often the 95 % interval of theta_M covers the truth.

Speckle-like errors (correlated over a few mm along x, independent between profiles): the interval covers the
truth in >= 90 % of seeds (measured 97 % of 30 seeds, 95 % of the 20 the test runs).  Long-wavelength wobbles of random amplitude (a sinusoid per
profile): 82 % of 40 seeds (90 % of the 20 the test runs); there the bootstrap over 20 profiles understates the spread of theta_M by about a
quarter (0.27 against 0.37 degrees; the tip rule is not a smooth function of the curve).  That test holds the
measured level so that it cannot get worse unnoticed.
"""

import numpy as np
import xarray as xr
from scipy.ndimage import gaussian_filter1d

from profilometry.analysis.lateral import lateral_profiles
from profilometry.analysis.master import MASTER_RESULTS, master_curve
from profilometry.core.types import ProfileSet
from profilometry.io.master import read_master, write_master
from profilometry.plots.figures import plot_master_curve
from profilometry.synthetic.laser import wedge_height

X = np.arange(0.0, 120.0, 0.5)
T = np.arange(20.0)


def _profiles(rng, *, noise: bool = True, sys_mm: float = 0.0, wobble: bool = True) -> ProfileSet:
    """20 wedges growing from H = 20 to 24 mm with a rounded front; per profile either a smooth wobble and white
    noise (``wobble``) or speckle-like noise of 0.3 mm correlated over ~3 mm."""
    rows = []
    for k in range(len(T)):
        h = wedge_height(20.0 + 0.2 * k, 0.5, front_radius=4.0, blade=False)(X, np.zeros_like(X))
        if noise and wobble:
            a, f, p = rng.normal(0, 0.25), rng.uniform(0.03, 0.08), rng.uniform(0, 2 * np.pi)
            h = h + a * np.sin(f * X + p) + rng.normal(0, 0.1, X.size)
        elif noise:
            e = gaussian_filter1d(rng.normal(0, 1, X.size), 6.0)
            h = h + 0.3 * e / e.std()
        rows.append(h)
    h = np.array(rows)
    return ProfileSet(X, T, h, np.full(len(T), 200.0), np.ones_like(h), {"material": "test"},
                      h_std_stat=np.full(h.shape, 0.1), h_std_sys=np.full(h.shape, sys_mm))


def _coverage(seeds: int, *, wobble: bool) -> tuple[float, float]:
    truth = master_curve(_profiles(None, noise=False), start=0.0).attrs["theta_M_deg"]
    hits, widths = [], []
    for seed in range(seeds):
        a = master_curve(_profiles(np.random.default_rng(seed), wobble=wobble), start=0.0).attrs
        hits.append(abs(a["theta_M_deg"] - truth) <= 1.96 * a["theta_M_deg_std"])
        widths.append(a["theta_M_deg_std"])
    return float(np.mean(hits)), float(np.median(widths))


def test_theta_m_95_percent_interval_covers_the_truth_in_90_percent_of_seeds():
    cover, width = _coverage(20, wobble=False)
    assert cover >= 0.90, cover
    assert 0.05 < width < 1.0  # an interval, not a wall


def test_theta_m_interval_with_long_wobbles_holds_its_measured_coverage():
    cover, width = _coverage(20, wobble=True)
    assert cover >= 0.75, cover  # measured 82 % of 40 seeds, 90 % of these 20: below the 90 % for this kind of error
    assert 0.05 < width < 1.0


def test_every_result_has_its_parts_and_the_systematic_part_follows_h_std_sys():
    rng = np.random.default_rng(1)
    a0 = master_curve(_profiles(rng), start=0.0).attrs
    a1 = master_curve(_profiles(np.random.default_rng(1), sys_mm=0.5), start=0.0).attrs
    for k in MASTER_RESULTS:
        assert {f"{k}_std", f"{k}_std_stat", f"{k}_std_sys"} <= set(a1), k
    assert a0["theta_M_deg_std_sys"] < 1e-6 < a1["theta_M_deg_std_sys"]
    assert a1["H_mean_mm_std_sys"] > 0.3  # the depth at the blade moves with the heights
    assert abs(a1["theta_M_deg_std"] ** 2 - a1["theta_M_deg_std_stat"] ** 2 - a1["theta_M_deg_std_sys"] ** 2) < 1e-9


def test_master_file_holds_the_measurement_band_beside_the_spread(tmp_path):
    mc = master_curve(_profiles(np.random.default_rng(2), sys_mm=0.2), start=0.0)
    write_master(tmp_path / "m.h5", mc)
    with xr.open_dataset(tmp_path / "m.h5", engine="h5netcdf") as ds:
        assert ds["mean"].attrs["ancillary_variables"] == "mean_std mean_std_stat mean_std_sys"
        band, spread = ds["mean_std"].values, ds["std"].values
        ok = np.isfinite(band) & (ds["s"].values < 1.5)
        # the mean of 20 profiles is known about sqrt(20) times better than one profile
        assert 0 < np.median(band[ok]) < 0.6 * np.median(spread[ok])
        assert {"theta_M_deg_std", "theta_M_deg_std_stat", "theta_M_deg_std_sys"} <= set(ds.attrs)
    assert plot_master_curve(read_master(tmp_path / "m.h5"), tmp_path / "m.png").stat().st_size > 0


def _sweep(rng, sigma):
    """One traverse sweep over a parabolic lateral profile; every frame's heights off by one N(0, sigma) offset."""
    y = np.arange(0.0, 400.0, 4.0)
    H = np.clip(20.0 * (1 - ((y - 200.0) / 150.0) ** 2), 0.0, None)
    h = np.clip(H[:, None] - 0.5 * X[None, :], 0.0, None) + rng.normal(0, sigma, (len(y), 1))
    return ProfileSet(X, np.arange(len(y), dtype=float), h, y, np.ones_like(h), {}, h_std_stat=np.full(h.shape, sigma),
                      h_std_sys=np.zeros(h.shape))


def test_lateral_tracks_stated_sigma_matches_their_scatter_over_seeds():
    runs = [lateral_profiles(_sweep(np.random.default_rng(seed), 0.4), edge_mm=2.0) for seed in range(30)]
    for name in ("y_minus", "y_plus", "H_max"):
        actual = np.std([getattr(r, name)[0] for r in runs], ddof=1)
        stated = np.sqrt(np.mean([r.std[f"{name}_std_stat"][0] ** 2 for r in runs]))
        # conservative since the depths come from a fit of the whole cross-section (issue 15): the bootstrap redraws each
        # frame's depth with the near-blade 1-sigma, which the fit beats near the edges (measured: y- 1.26, y+ 1.24, H_max 1.23)
        assert 0.7 < stated / actual < 1.6, (name, stated, actual)
        assert all(r.std[f"{name}_std_sys"][0] == 0 for r in runs)
