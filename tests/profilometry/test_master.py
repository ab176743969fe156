import subprocess
import sys

import numpy as np
import pytest

from profilometry.analysis import master as M
from profilometry.app.cli import main
from profilometry.core.errors import InputError
from profilometry.core.measures import resample_scaled, scaled_statistics, theta_from_tip, tip_position
from profilometry.io.master import read_master, write_master
from profilometry.io.profiles import write_profiles
from profilometry.synthetic.dune import DuneModel, fixed_frames, synthetic_profiles

CASES = {
    "ballotini_1mm": dict(),
    "sand_500g_r15": dict(material="sand", mass_g=500.0, r0_mm=150.0),
    "grit_fast_sbend": dict(material="grit", omega_rad_s=0.2, s_bend=0.1),
}


def experiment(name, seed=0, noise=0.3):
    m = DuneModel(**CASES[name])
    fps = 2.0 if m.omega_rad_s < 0.1 else 8.0
    t, y = fixed_frames(0.5, m.T_i + 80.0, fps=fps, y=m.y0_mm)
    ps = synthetic_profiles(m, t, y, noise_mm=noise, dropout_fraction=0.3, rng=np.random.default_rng(seed))
    return m, ps


@pytest.fixture(scope="module")
def ballotini():
    return experiment("ballotini_1mm", seed=11)


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("seed", [0, 1])
def test_master_curve_recovers_truth_within_targets(name, seed):
    m, ps = experiment(name, seed)
    mc = M.master_curve(ps)
    a = mc.attrs
    assert abs(a["theta_M_deg"] - m.theta_M_deg) < 0.3
    assert abs(a["s_tip"] / m.s_tip - 1) < 0.02
    assert a["slope_blade"] == pytest.approx(m.slope_blade, rel=0.1)
    assert a["slope_front"] == pytest.approx(m.slope_front, rel=0.1)
    assert a["slope_blade"] < a["slope_front"]
    # the automatic window lies inside the true quasi-steady phase
    lo, hi = m.quasi_steady_window()
    assert a["selection"] == "auto"
    assert lo <= a["window_start_s"] and a["window_end_s"] <= hi
    assert 10 <= len(mc.H) <= 15
    # the mean curve follows the truth and the depths at the blade are right
    fin = np.isfinite(mc.mean)
    assert np.max(np.abs(mc.mean[fin] - m.truth_master_curve(mc.s[fin]))) < 0.03
    Ht = m.depth_at_blade(mc.y, mc.time)
    assert mc.H == pytest.approx(Ht, rel=0.02)
    assert abs(np.mean(mc.H / Ht - 1)) < 0.005


def test_blade_depth_extrapolates_over_the_blind_zone():
    x = np.arange(0, 200, 0.5)
    h = np.clip(60.0 - 0.4 * x - 0.001 * x**2, 0, None)
    h[x < 4.0] = np.nan
    assert M.blade_depth(x, h) == pytest.approx(60.0, abs=1e-6)
    # a straight line is biased on a curved profile, the default quadratic is not
    assert abs(M.blade_depth(x, h, degree=1) - 60.0) > 0.01
    assert np.isnan(M.blade_depth(x, np.full_like(x, np.nan)))
    noise = np.random.default_rng(0).normal(0, 0.3, x.size)
    assert abs(M.blade_depth(x, noise)) < 0.3  # no dune: about 0, never a wild extrapolation


def test_scaled_statistics_gaps_contribute_where_they_have_data():
    hs = np.array([[1.0, 0.5, np.nan], [1.0, 0.7, 0.2], [np.nan, 0.6, 0.4]])
    mean, std, count = scaled_statistics(hs)
    assert count.tolist() == [2, 3, 2]
    assert mean == pytest.approx([1.0, 0.6, 0.3])
    assert std[1] == pytest.approx(0.1) and std[0] == 0.0
    x = np.arange(0.0, 10.0, 1.0)
    h = np.array([10.0 - x])
    h[0, 4] = np.nan
    r = resample_scaled(x, h, [10.0], np.array([0.0, 0.35, 0.5, 0.95]))
    assert r[0, 0] == pytest.approx(1.0) and np.isnan(r[0, 1]) and r[0, 2] == pytest.approx(0.5) and np.isnan(r[0, 3])


def test_tip_theta_and_froude():
    s = np.linspace(0, 3, 601)
    mean = np.clip(1 - s / 2.0, 0, None)
    assert tip_position(s, mean) == pytest.approx(2.0, abs=1e-9)
    assert theta_from_tip(2.0) == pytest.approx(np.degrees(np.arctan(0.5)))
    # Fr = y Omega / sqrt(g (H + b)): y = 250 mm, Omega = 0.05, H = 35 mm, b = 15 mm
    assert M.froude_number(250.0, 35.0, 0.05, layer_mm=15.0) == pytest.approx(0.25 * 0.05 / np.sqrt(9.81 * 0.05))


def test_switch_time_of_a_broken_series():
    t = np.arange(0, 100, 1.0)
    H = np.where(t < 12, 20 + 3 * t, 56 - 0.2 * (t - 12) + 0.0005 * (t - 12) ** 2)
    assert M.switch_time(t, H) == pytest.approx(12.0, abs=1.0)


def test_select_profiles():
    t = np.arange(0, 50, 0.5)
    assert M.select_profiles(t, start=10, count=3, every=4).tolist() == [20, 28, 36]
    assert len(M.select_profiles(t, start=40)) == 20
    with pytest.raises(InputError, match="^start: "):
        M.select_profiles(t, start=60)
    with pytest.raises(InputError, match="^count: "):
        M.select_profiles(t, count=0)


def test_manual_selection_and_froude(ballotini):
    m, ps = ballotini
    mc = M.master_curve(ps, start=20.0, count=10, every=4.0)
    assert mc.attrs["selection"] == "manual" and len(mc.H) == 10
    assert mc.time[0] == pytest.approx(20.0, abs=0.5) and np.diff(mc.time) == pytest.approx(4.0, abs=0.5)
    assert abs(mc.attrs["theta_M_deg"] - m.theta_M_deg) < 0.3
    fr = M.froude_number(m.y0_mm, mc.H, m.omega_rad_s, layer_mm=mc.attrs["froude_layer_mm"])
    assert mc.attrs["froude_layer_mm"] == 15.0  # the paper's b when the profiles do not say
    assert mc.attrs["froude"] == pytest.approx(float(np.mean(fr)), rel=0.02)
    assert mc.attrs["froude"] < 0.1  # the paper's low-Froude regime


def test_depth_series_switch_near_T_i(ballotini):
    m, ps = ballotini
    ser = M.depth_series(ps)
    assert ser.y0 == pytest.approx(m.y0_mm)
    assert ser.t_switch == pytest.approx(m.T_i, abs=1.0)


def test_master_file_round_trip(ballotini, tmp_path):
    _, ps = ballotini
    mc = M.master_curve(ps)
    path = write_master(tmp_path / "master.h5", mc)
    back = read_master(path)
    assert np.array_equal(back.mean, mc.mean, equal_nan=True) and back.count.tolist() == mc.count.tolist()
    assert back.attrs["theta_M_deg"] == mc.attrs["theta_M_deg"] and back.attrs["format"] == "profilometry-master/1"


def test_master_curve_cli_end_to_end(ballotini, tmp_path, capsys):
    xr = pytest.importorskip("xarray")
    _, ps = ballotini
    prof = write_profiles(tmp_path / "profiles.h5", ps)
    out = tmp_path / "master.h5"
    png = tmp_path / "master.png"
    series = tmp_path / "series.png"
    assert main(["master-curve", str(prof), "-o", str(out), "--plot", str(png), "--series-plot", str(series), "--quiet"]) == 0
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        assert set(ds.sizes) >= {"s", "profile"}
        assert {"mean", "std", "count", "H", "time"} <= set(ds.variables)
        assert abs(ds.attrs["theta_M_deg"] - 23.4) < 0.3 and "s_tip" in ds.attrs and "froude" in ds.attrs
    assert png.stat().st_size > 1000 and series.stat().st_size > 1000
    capsys.readouterr()
    # missing file -> exit 2, one line
    assert main(["master-curve", str(tmp_path / "nope.h5"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "nope.h5" in err and len(err.strip().splitlines()) == 1
    # --start beyond the data -> exit 2, old output untouched
    before = out.read_bytes()
    assert main(["master-curve", str(prof), "--start", "1e4", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--start" in err and len(err.strip().splitlines()) == 1
    assert out.read_bytes() == before


def test_console_script_master_curve_help():
    r = subprocess.run([sys.executable, "-m", "profilometry.app.cli", "master-curve", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "--every" in r.stdout


@pytest.mark.parametrize("dt", [1.0, 2.0])
def test_switch_time_is_within_one_frame_after_the_generators_T_i(dt):
    """Issue 27: the sample's depth series (T_i = 5.54 s) put the switch at 4.0 s.  Depth series of the sample's
    DuneModel at the blade with 0.2 mm of noise, from 1 s before contact: the switch is the first frame after T_i
    (6 s at 1 s frames, 7 s at 2 s; seeds 0-9 all).  Not met: 0.5 s frames give 5.5 s (0.04 s early), and
    Omega = 0.02 rad/s (T_i = 13.9 s) gives 15 s at 1 s frames (0.14 s beyond one frame), and the generator's default
    parabolic lateral profile 7 s (its H(t) bends less sharply at T_i)."""
    dune = DuneModel(material="ballotini_1mm", mass_g=250.0, r0_mm=250.0, omega_rad_s=0.05, delta_mm=5.0, lateral="model",
                     lateral_t_end_s=80.0)  # the sample's (sample_data/make_sample_data.py)
    t = np.arange(-1.0, 70.0, dt)
    for seed in range(10):
        H = dune.depth_at_blade(dune.y0_mm, t) + np.random.default_rng(seed).normal(0.0, 0.2, t.size)
        H[t < 0] = 0.5  # before contact: the bare layer
        ts = M.switch_time(t, H)
        assert dune.T_i <= ts <= dune.T_i + dt, (seed, ts, dune.T_i)
