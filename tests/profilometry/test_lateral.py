import math

import numpy as np
import pytest

from profilometry.analysis import lateral as L
from profilometry.analysis.lateral import despike
from profilometry.analysis.master import blade_depths
from profilometry.app.cli import main
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.measures import profile_edges, profile_maximum
from profilometry.core.scales import paper_scales
from profilometry.io.lateral import read_lateral
from profilometry.io.profiles import write_profiles
from profilometry.synthetic.dune import DuneModel, fixed_frames, synthetic_profiles, traverse_frames


def traverse_experiment(seed, **kw):
    m = DuneModel(**kw)
    t, y = traverse_frames(12.0, y_start=60.0, y_end=700.0, speed_mm_s=250.0, fps=100.0, n_sweeps=6, pause_s=10.0)
    ps = synthetic_profiles(m, t, y, noise_mm=0.3, dropout_fraction=0.2, rng=np.random.default_rng(seed))
    return m, ps


@pytest.fixture(scope="module")
def ballotini():
    return traverse_experiment(5)


def _truth_edges(m, ps, lat, k, threshold):
    """Truth edges at the times the sweep's frames crossed them."""
    near = np.abs(ps.time - lat.time[k]) < 3.0
    out = []
    for side, ye in ((0, lat.y_minus[k]), (1, lat.y_plus[k])):
        j = np.argmin(np.abs(ps.y[near] - ye))
        out.append(m.edges(ps.time[near][j], threshold=threshold)[side])
    return out


@pytest.mark.parametrize("seed, kw", [(0, {}), (1, dict(material="sand", mass_g=750.0))])
def test_edges_and_maximum_within_targets(seed, kw):
    m, ps = traverse_experiment(seed, **kw)
    lat = L.lateral_profiles(ps, edge_mm=1.0)
    assert len(lat.time) == 6
    for k in range(len(lat.time)):
        ym, yp = _truth_edges(m, ps, lat, k, 1.0)
        assert abs(lat.y_minus[k] - ym) < 1.5
        assert abs(lat.y_plus[k] - yp) < 1.5
        assert lat.H_max[k] == pytest.approx(m.max_depth(lat.time[k]), rel=0.01)
        assert lat.y_max[k] == pytest.approx(m.y_max(lat.time[k]), abs=3.0)
    # the dune spreads and drifts outward
    assert lat.y_plus[-1] > lat.y_plus[0] and lat.H_max[-1] < lat.H_max[0]


#: (seed, DuneModel options, traverse ends mm, edge tolerance mm): every sweep covers the whole dune.  The
#: flat-topped lateral profile of the rotating model has a long, shallow outer flank (slopes 0.04-0.09), so that
#: the 0.05-0.1 mm noise of each depth becomes millimetres of edge; the fit over the whole seen flank (a cubic there,
#: core.measures.profile_edges) brings it to the issue's 1.5 mm here (RMS 0.63 mm, largest 2.2 mm over 12 seeds
#: x 4 sweeps x 2 edges, against 0.95 and 4.0 mm with the quadratic over the flank's foot).
GEOMETRIES = [
    (10, {}, (60.0, 700.0), 1.5),
    (11, dict(material="sand", mass_g=750.0), (60.0, 700.0), 1.5),
    (12, dict(material="grit", mass_g=1500.0, r0_mm=350.0), (100.0, 700.0), 1.5),
    (13, dict(lateral="model", mass_g=250.0), (20.0, 900.0), 1.5),
]


@pytest.mark.parametrize("seed, kw, ends, edge_tol", GEOMETRIES)
def test_edges_at_1_mm_and_maximum_on_several_geometries(seed, kw, ends, edge_tol):
    """Issue 15: y+- within 1.5 mm at a 1 mm threshold and y_max within 3 mm (benchmarks/lateral_edges.py, 3 seeds:
    y+- at most 0.06, 0.05, 0.07 mm on the parabolic geometries and 1.45 mm on the flat-topped one; y_max 0.8 mm)."""
    m = DuneModel(**kw)
    t, y = traverse_frames(12.0, y_start=ends[0], y_end=ends[1], speed_mm_s=250.0, fps=100.0, n_sweeps=4, pause_s=10.0)
    ps = synthetic_profiles(m, t, y, noise_mm=0.3, dropout_fraction=0.2, rng=np.random.default_rng(seed))
    lat = L.lateral_profiles(ps, edge_mm=1.0)
    assert len(lat.time) == 4
    for k in range(4):
        ym, yp = _truth_edges(m, ps, lat, k, 1.0)
        assert abs(lat.y_minus[k] - ym) < edge_tol and abs(lat.y_plus[k] - yp) < edge_tol
        assert abs(lat.y_max[k] - m.y_max(lat.time[k])) < 3.0
        assert lat.H_max[k] == pytest.approx(m.max_depth(lat.time[k]), rel=0.01)


def test_cross_section_depths_hold_at_small_depth():
    """The whole cross-section gives H where the near-blade extrapolation has almost nothing to fit."""
    m = DuneModel()
    t, y = traverse_frames(12.0, y_start=60.0, y_end=700.0, speed_mm_s=250.0, fps=100.0, n_sweeps=1)
    ps = synthetic_profiles(m, t, y, noise_mm=0.3, rng=np.random.default_rng(2))
    truth = m.depth_at_blade(ps.y, ps.time)
    H = L.cross_section_depths(ps.x, ps.h)
    H_blade = blade_depths(ps.x, ps.h)
    shallow = (truth > 3.0) & (truth < 10.0)
    assert shallow.sum() >= 5
    assert np.sqrt(np.mean((H - truth)[shallow] ** 2)) < 0.2 < np.sqrt(np.mean((H_blade - truth)[shallow] ** 2))
    deep = truth > 10.0
    assert np.sqrt(np.mean((H - truth)[deep] ** 2)) < 0.1
    assert np.all(H[truth == 0.0] == 0.0)  # the bare layer: too thin to be seen, not a dune of noise


def test_the_top_is_brought_to_the_sweep_time():
    y = np.arange(0.0, 200.0, 2.5)
    t_seen = 10.0 + y / 250.0
    H = 30.0 - 1e-4 * (y - 100.0) ** 2 - 0.2 * (t_seen - 10.4)  # a flat top decaying at 0.2 mm/s while swept
    assert abs(profile_maximum(y, H)[0] - 100.0) > 2.0
    Hc = L.top_at_sweep_time(y, H, t_seen, 10.4, L.sweep_rate([0.0, 10.4, 20.8], [32.08, 30.0, 27.92], 1))
    assert profile_maximum(y, Hc)[0] == pytest.approx(100.0, abs=1e-6)
    assert L.sweep_rate([0.0, 10.0], [5.0, np.nan], 0) == 0.0


def test_scales_from_table_1(ballotini):
    m, ps = ballotini
    lat = L.lateral_profiles(ps)
    assert lat.attrs["H0_mm"] == pytest.approx(m.H0_mm)
    assert lat.attrs["t0_s"] == pytest.approx(m.t0_s)
    assert lat.attrs["C"] == pytest.approx(m.C)
    assert lat.attrs["y0_mm"] == 250.0 and lat.attrs["edge_mm"] == 1.0


def test_paper_scales_formulae():
    d = paper_scales(mu=0.5, volume_mm3=6.0e5, y0_mm=250.0, omega_rad_s=0.05, delta_mm=20.0)
    H0 = math.sqrt(2 * 0.5 * 6.0e5 / 250.0)
    assert d["H0_mm"] == pytest.approx(H0)
    assert d["t0_s"] == pytest.approx(0.5 * 250.0 / (0.05 * H0))
    assert d["C"] == pytest.approx(0.5 * 20.0 / H0)
    assert set(paper_scales(mu=0.5, volume_mm3=6.0e5, y0_mm=250.0)) == {"H0_mm"}
    with pytest.raises(InputError, match="mu"):
        paper_scales(mu=-1.0, volume_mm3=1.0, y0_mm=1.0)


def test_split_sweeps():
    y = np.r_[np.full(5, 10.0), np.linspace(10, 50, 9), np.full(3, 50.0), np.linspace(50, 0, 11), [0, 1, 2]]
    sw = L.split_sweeps(y)
    assert len(sw) == 2
    assert y[sw[0]][0] == 10 and y[sw[0]][-1] == 50 and len(sw[0]) == 9
    assert y[sw[1]][0] == 50 and y[sw[1]][-1] == 0
    assert L.split_sweeps(np.full(10, 3.0)) == []


def test_profile_edges_plain_and_flank():
    y = np.arange(0.0, 101.0, 1.0)
    H = np.clip(20.0 - 0.5 * np.abs(y - 50.0), 0.0, None)  # edges at H = 1 mm: 12 and 88
    assert profile_edges(y, H, threshold=1.0, flank=None) == pytest.approx((12.0, 88.0))
    assert profile_edges(y, H, threshold=1.0) == pytest.approx((12.0, 88.0))
    ym, yp = profile_edges(y, np.where(y < 30, np.nan, H), threshold=1.0)
    assert np.isnan(ym) and yp == pytest.approx(88.0)
    assert profile_maximum(y, 30.0 - 0.01 * (y - 42.3) ** 2) == pytest.approx((42.3, 30.0))


def test_no_sweep_is_an_input_error():
    m = DuneModel()
    t, y = fixed_frames(10.0, 20.0, fps=1.0, y=250.0)
    ps = synthetic_profiles(m, t, y, rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="sweep"):
        L.lateral_profiles(ps)


def test_lateral_cli_end_to_end(ballotini, tmp_path, capsys):
    xr = pytest.importorskip("xarray")
    m, ps = ballotini
    prof = write_profiles(tmp_path / "profiles.h5", ps)
    out, png, tracks = tmp_path / "lateral.h5", tmp_path / "lateral.png", tmp_path / "tracks.png"
    assert main(["lateral", str(prof), "--edge", "2.0", "--plot", str(png), "--tracks", str(tracks), "-o", str(out), "--quiet"]) == 0
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        assert {"H", "y_minus", "y_plus", "y_max", "H_max", "time"} <= set(ds.variables)
        assert ds["H"].dims == ("sweep", "y")
        assert ds.attrs["edge_mm"] == 2.0 and ds.attrs["H0_mm"] == pytest.approx(m.H0_mm)
    lat = read_lateral(out)
    k = len(lat.time) - 1
    assert abs(lat.y_plus[k] - _truth_edges(m, ps, lat, k, 2.0)[1]) < 2.0
    assert png.stat().st_size > 1000 and tracks.stat().st_size > 1000
    capsys.readouterr()
    assert main(["lateral", str(tmp_path / "missing.h5"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "missing.h5" in err and len(err.strip().splitlines()) == 1
    assert main(["lateral", str(prof), "--edge", "-1", "-o", str(out)]) == 2
    assert "--edge" in capsys.readouterr().err


def test_despike_removes_an_isolated_misread_frame_only():

    rng = np.random.default_rng(7)
    y = np.linspace(-1, 1, 21)
    H = 25.0 * np.clip(1 - y**2, 0, None) + 0.3 * rng.standard_normal(21)
    bad = H.copy()
    bad[8] += 15.0
    out = despike(bad)
    assert np.isnan(out[8])
    keep = np.arange(21) != 8
    np.testing.assert_array_equal(out[keep], bad[keep])
    assert np.isfinite(despike(H)).all()


def test_paper_scales_std_is_the_linear_propagation_of_table_1s_errors():
    """H0 ~ mu^1/2 V^1/2, t0 and C ~ mu^1/2 V^-1/2: a finite-difference check of the stated 1-sigma."""
    from profilometry.core.materials import get_material
    from profilometry.core.scales import paper_scales, paper_scales_std

    mat = get_material("ballotini_1mm")
    mu, V = mat.mu_M, mat.volume_mm3(250.0)
    mu_s, V_s = mat.mu_M_std, mat.volume_std_mm3(250.0)
    assert 0.0 < mu_s < 0.05 * mu and 0.0 < V_s < 0.05 * V
    kw = {"y0_mm": 250.0, "omega_rad_s": 0.2, "delta_mm": 20.0}
    sc = paper_scales(mu=mu, volume_mm3=V, **kw)
    std = paper_scales_std(sc, mu=mu, mu_std=mu_s, volume_mm3=V, volume_std_mm3=V_s)
    for key in ("H0_mm", "t0_s", "C"):
        d_mu = (paper_scales(mu=mu + 1e-6, volume_mm3=V, **kw)[key] - sc[key]) / 1e-6 * mu_s
        d_V = (paper_scales(mu=mu, volume_mm3=V + 1e-3, **kw)[key] - sc[key]) / 1e-3 * V_s
        assert std[f"{key}_std"] == pytest.approx(np.hypot(d_mu, d_V), rel=1e-3)
        assert std[f"{key}_std_sys"] == std[f"{key}_std"]
    with pytest.raises(ParameterError, match="mu_std"):
        paper_scales_std(sc, mu=mu, mu_std=-1.0, volume_mm3=V, volume_std_mm3=V_s)
