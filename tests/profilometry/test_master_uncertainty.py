"""Uncertainty of the master curve's results (issue 17): how often the 95 % interval of theta_M covers the truth.

The stated 1-sigma is the bootstrap standard deviation over the 20 profiles times the small-sample factor
sqrt(n/(n-1)) t_0.975,n-1 / 1.96 = 1.096 (analysis.master.bootstrap_std_factor), so that +-1.96 sigma is Student's
interval.  Measured with master_curve on seeds 0-119 of these sets:
speckle-like errors (correlated over a few mm along x, independent between profiles): 99 % of 120 seeds (95 % with the
bare bootstrap standard deviation), median sigma 0.42 degrees (0.38) against an actual spread of 0.35; long-wavelength
wobbles of random amplitude (a sinusoid per profile): 92.5 % of 120 seeds (90.8 % bare), median sigma 0.29 degrees
(0.26) against an actual spread of 0.31.  The 82 % of seeds 0-39 reported before was those seeds' bad luck (their spread
0.37 against 0.31 over 120 seeds; 97.5 % and 97.5 % of seeds 40-79 and 80-119): the bootstrap understates the spread of
theta_M by about a tenth, not a quarter.  Seeds 0-19, which the tests run: 100 % and 90 %.
"""

import numpy as np
import pytest
import xarray as xr
from scipy.ndimage import gaussian_filter1d

from profilometry.analysis.lateral import cross_section_depths, lateral_profiles
from profilometry.analysis.master import MASTER_RESULTS, bootstrap_std_factor, master_curve
from profilometry.core.measures import profile_edges, profile_maximum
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
    assert cover >= 0.90, cover  # measured 92.5 % of 120 seeds, 90 % of these 20
    assert 0.05 < width < 0.6  # median 0.29 degrees


def test_bootstrap_std_factor_is_students_for_the_number_of_profiles():
    # t_0.975 with 19 and 4 degrees of freedom: 2.093024 and 2.776445
    assert bootstrap_std_factor(20) == pytest.approx(np.sqrt(20 / 19) * 2.093024 / 1.959964, rel=1e-6)
    assert bootstrap_std_factor(5) == pytest.approx(np.sqrt(5 / 4) * 2.776445 / 1.959964, rel=1e-6)
    assert np.isnan(bootstrap_std_factor(1))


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


def _track_scatter(sigma, draws, seed=7):
    """The population scatter of the tracks of _sweep's profile: its true depths plus N(0, sigma) per frame, through
    core.measures' rules (profile_maximum, then profile_edges from y_max), over ``draws`` draws."""
    y = np.arange(0.0, 400.0, 4.0)
    H = np.clip(20.0 * (1 - ((y - 200.0) / 150.0) ** 2), 0.0, None)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(draws):
        Hd = H + rng.normal(0, sigma, len(y))
        ym, hm = profile_maximum(y, Hd)
        out.append((*profile_edges(y, Hd, threshold=2.0, y_max=ym), ym, hm))
    return dict(zip(("y_minus", "y_plus", "y_max", "H_max"), np.std(out, axis=0, ddof=1)))


def test_lateral_tracks_stated_sigma_matches_their_scatter():
    """The stated 1-sigma of the tracks against their scatter (issue 17).

    A frame's offset moves its fitted depth one to one (slope 1.018 over 120 seeds), so the depths' stated 1-sigma
    (0.4 mm) is right, and the tracks scatter as the true depths plus the offsets through the same rules: over 2000
    draws y- 2.17, y+ 2.29, y_max 5.40, H_max 0.159 mm.  The 1.47x/1.39x of y-/y+ reported before compared with the
    scatter of seeds 0-29 alone (1.74/1.91 mm: those seeds' offsets through the rules give the same, bad luck);
    against the population it was 1.22x/1.18x (y_max 1.12x, H_max 1.29x, rms over 120 seeds), the draws scattering
    about a running median of the depths that keeps about half their noise.  With a running mean after the median:
    1.13x/1.09x (y_max 1.05x, H_max 1.10x) over 120 seeds, 1.16x/1.07x/1.02x/1.10x over the 20 seeds run here.
    Since the edge rule fits the whole flank with a cubic term where the data make it significant (issue 15), the
    edges scatter less (y- 1.50, y+ 1.73 mm over 2000 draws) and the bootstrap about the smoothed shape overstates
    y- by 1.32x (y+ 1.08x, y_max 1.05x, H_max 1.10x over 120 seeds; 1.43x for y- over the 20 here): on the safe
    side, held at 1.5.
    """
    ref = _track_scatter(0.4, 2000)
    depth_err, offsets, stated = [], [], {k: [] for k in ref}
    for seed in range(20):
        ps = _sweep(np.random.default_rng(seed), 0.4)
        r = lateral_profiles(ps, edge_mm=2.0)
        for name in ref:
            stated[name].append(r.std[f"{name}_std_stat"][0])
            assert r.std[f"{name}_std_sys"][0] == 0
        if seed < 5:  # the fitted depths follow the frames' offsets (frames with a dune of at least 5 mm)
            H = np.clip(20.0 * (1 - ((ps.y - 200.0) / 150.0) ** 2), 0.0, None)
            deep = H >= 5.0
            depth_err.append(cross_section_depths(ps.x, ps.h)[deep] - H[deep])
            offsets.append(ps.h[deep, -1])  # the layer at the far end is the frame's offset
    slope = np.polyfit(np.concatenate(offsets), np.concatenate(depth_err), 1)[0]
    assert 0.95 < slope < 1.08, slope
    for name, actual in ref.items():
        ratio = np.sqrt(np.mean(np.square(stated[name]))) / actual
        assert 0.8 < ratio < (1.5 if name == "y_minus" else 1.25), (name, ratio)


def test_systematic_part_takes_the_depths_as_h_was_taken():
    """The moved profiles' depths at the blade use the same skip and window as H (the rig's, or the caller's): with
    h_std_sys = 0 nothing moves, so every systematic part is 0 whatever the skip."""
    for skip in (3.0, 6.0):
        a = master_curve(_profiles(np.random.default_rng(3), sys_mm=0.0), start=0.0, skip_mm=skip).attrs
        assert a["theta_M_deg_std_sys"] < 1e-9 and a["H_mean_mm_std_sys"] < 1e-9, (skip, a["theta_M_deg_std_sys"])
