"""The bundled DEM files state their size, passes, steady window and throughput; DEM and experiment share measures."""

import json
import math

import numpy as np
import pytest

import models.dem.analysis as dem_analysis
import profilometry.analysis.master as exp_master
import profilometry.app.dem_bundle as dem_bundle
import profilometry.core.measures as measures
from models.dem.analysis import STEADY_TOL, STEADY_WINDOW_PASSES, steady_window
from models.dem.params import DELTA, SlotParams
from profilometry.io.dem import bundled_paths, bundled_spread_paths, read_slot

# recomputes what another machine stored: steady windows, passes, fits
pytestmark = pytest.mark.numerics


@pytest.mark.parametrize("path", bundled_paths(), ids=lambda p: p.stem)
def test_bundled_slot_file_states_size_passes_and_steady_window(path):
    ds = read_slot(path)
    a = ds.attrs
    p = SlotParams.from_dict(a["params"])
    # size: grains and slot, as run
    assert int(a["particles"]) == p.particles and int(a["slot_nx"]) == p.nx and int(a["slot_ny"]) == p.ny
    assert float(a["slot_length"]) == pytest.approx(p.nx * DELTA)
    assert a["slot"].startswith(f"{p.nx} x {p.ny} DELTA") and f"{p.particles} grains" in a["slot"]
    # passes: what the clock of the stored series says
    t = np.asarray(ds["time"])
    assert float(a["passes_run"]) == pytest.approx(t[-1] * p.speed / p.length, rel=1e-6)
    # the steady window is steady_window's on the stored M_w(t), and it lies inside the run
    t0, t1 = steady_window(t, ds["m_w"], window=STEADY_WINDOW_PASSES * p.length / p.speed, tol=STEADY_TOL)
    w = np.asarray(a["steady_window_time"], float)
    assert w[1] == pytest.approx(t1) and (math.isnan(w[0]) if math.isnan(t0) else w[0] == pytest.approx(t0))
    assert bool(a["steady_from_data"]) == np.isfinite(t0)
    if a["steady_from_data"]:
        assert 0 <= w[0] < w[1] <= t[-1] + 1e-9
        assert float(a["steady_window_passes"]) >= 2 * STEADY_WINDOW_PASSES - 1e-9
        assert float(a["steady_window_passes"]) == pytest.approx((w[1] - w[0]) * p.speed / p.length)
    else:
        assert float(a["steady_window_passes"]) == 0.0
    assert "steady_window" in a["steady_rule"]
    # throughput: stated (NaN with a note for the runs whose logs were not kept)
    assert int(a["ranks"]) >= 1 and "atom_steps_per_s" in a
    assert np.isfinite(float(a["atom_steps_per_s"])) or "not recorded" in a["throughput_note"]


def test_the_short_runs_are_not_called_steady():
    # |U_b| = 0.5 ran under half a pass: no steady window can be found in it
    (u05,) = [p for p in bundled_paths() if p.stem == "slot_layer_U0.5"]
    a = read_slot(u05).attrs
    assert float(a["passes_run"]) < 0.5 and not a["steady_from_data"]


def test_bundled_spread_file_states_the_joint_fit_against_the_paper():
    (path,) = [p for p in bundled_spread_paths() if p.stem == "spread_nolayer_U1"]
    a = read_slot(path).attrs
    assert float(a["joint_t_min"]) == 50.0 and int(a["joint_n"]) > 10
    assert 0.2 < float(a["joint_p1"]) < 0.45 and -0.3 < float(a["joint_p2"]) < -0.1  # measured 0.28, -0.17
    assert 0.3 < float(a["joint_mu"]) < 0.5  # measured 0.41 (the paper: 0.41)
    assert float(a["paper_p_Y_nolayer"]) == 0.34 and float(a["similarity_p_Y"]) == 0.4


def test_dem_and_experiment_use_the_same_measuring_functions():
    for name in ("master_measures", "resample_scaled"):
        f = getattr(measures, name)
        assert getattr(dem_analysis, name) is f and getattr(exp_master, name) is f
    assert dem_analysis.profile_edges is measures.profile_edges


def test_the_paper_size_run_is_bundled_finished_and_steady():
    (path,) = [p for p in bundled_paths() if p.stem == "slot_paper_layer_U1"]
    a = read_slot(path).attrs
    assert int(a["slot_nx"]) == 150 and int(a["slot_ny"]) == 5 and int(a["particles"]) == 20_000
    assert float(a["params"]["gap"]) == 20.0 and a["layer"]
    assert a["run_finished"] and int(a["settle_steps"]) == 20_000 and float(a["passes_run"]) > 3.9
    assert a["steady_from_data"] and float(a["steady_window_passes"]) >= 3.0  # measured 3.37 of 3.99
    assert int(a["ranks"]) == 1 and float(a["atom_steps_per_s"]) > 1e6  # measured 3.97 M on a shared machine
    assert 20 < float(a["H"]) / 2 < 35  # wedge depth in grains: 25.6 (the paper: about 30)


_PAPER_SLOTS = [p for p in bundled_paths() if p.stem.startswith("slot_paper_")]


def test_all_six_paper_size_slot_runs_are_bundled():
    names = {p.stem for p in _PAPER_SLOTS}
    assert names == {f"slot_paper_layer_U{u}" for u in ("0.5", "1", "2", "3.5")} | {"slot_paper_nolayer_U1", "slot_paper_nolayer_U2"}


@pytest.mark.parametrize("path", _PAPER_SLOTS, ids=lambda p: p.stem)
def test_every_paper_size_slot_run_has_three_steady_passes_after_settling(path):
    """Issue 16: at least 3 passes after settling, the window found from M_w(t) (the file's steady window)."""
    a = read_slot(path).attrs
    p = SlotParams.from_dict(a["params"])
    assert int(a["slot_nx"]) == 150 and int(a["particles"]) == (20_000 if p.layer else 10_000)
    assert a["run_finished"] and 0 <= p.steps - int(a["steps_run"]) < p.sample_every  # to its last sample
    assert a["steady_from_data"] and float(a["steady_window_passes"]) >= 3.0  # measured 3.1-3.4 (U = 0.5: after 6 passes)
    w = np.asarray(a["steady_window_time"], float)
    assert w[1] == pytest.approx(float(a["time_run"]))  # steady to the end of the run
    assert float(a["passes_run"]) - float(a["steady_window_passes"]) > 0.3  # settling is left out, not counted


def test_the_paper_size_spreading_run_states_its_size_and_how_far_it_ran():
    """Issue 16: spreading from the paper-size no-layer slot, bundled as far as it ran (hours on two ranks)."""
    (path,) = [p for p in bundled_spread_paths() if p.stem == "spread_paper_nolayer_U1"]
    ds = read_slot(path)
    a = ds.attrs
    p = SlotParams.from_dict(a["params"])
    assert a["source_run"] == "paper_nolayer_U1" and int(a["copies"]) == 72 and p.ny == 72 * 5
    assert 150_000 < int(a["particles"]) < 200_000  # the paper: 180 000 without a layer
    assert int(a["decorrelate_copies"]) == 31 and float(a["copies_rms_offset_after"]) > 1.0 > float(a["copies_rms_offset_before"])
    t = np.asarray(ds["time"])
    assert float(a["time_run"]) == pytest.approx(t[-1]) and int(a["steps_run"]) == round(t[-1] / p.contact.dt)
    assert int(a["steps_run"]) <= int(a["steps_planned"]) == p.steps
    assert bool(a["run_finished"]) == (int(a["steps_run"]) == p.steps)
    Y, H = np.asarray(ds["Y"]), np.asarray(ds["H"])
    assert Y[-1] > Y[0] and H[-1] < H[0]  # it spreads and flattens from the start
    assert 140 < Y[0] < 190  # the half-cone's radius, 163 radii
    # run until Y has at least doubled (the criterion; the median of the last 5 samples against noise of
    # a few radii): measured 2.02x at t = 306-322, step 205 000
    assert np.median(Y[-5:]) >= 2.0 * Y[0]
    # the paper's joint fit Y0 (1 + t/t0)^p over t > 50: measured p_Y 0.284, p_X -0.149, mu 0.38 (paper 0.34, -0.19, 0.41)
    assert float(a["joint_t_min"]) == 50.0 and int(a["joint_n"]) > 50
    assert 0.2 < float(a["joint_p1"]) < 0.4 and -0.25 < float(a["joint_p2"]) < -0.1 and 0.3 < float(a["joint_mu"]) < 0.5


def _fake_run_folder(wd, name, steps, finished=True):
    out = wd / name
    out.mkdir(parents=True)
    p = dem_bundle.PAPER_RUNS[name][0]
    (out / "params.json").write_text(json.dumps(p.replace(steps=steps).as_dict()))
    (out / ("restart.slot.final" if finished else "restart.slot.a")).write_text("")
    return p


def test_run_all_continues_a_finished_paper_run_that_is_planned_longer(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(dem_bundle, "run_slot", lambda p, out, **kw: calls.append((out.name, p.steps, kw["resume"])))
    p = _fake_run_folder(tmp_path, "paper_layer_U0.5", steps=1_710_646)  # run to 4 passes, planned 6 since
    _fake_run_folder(tmp_path, "paper_layer_U1", steps=dem_bundle.PAPER_RUNS["paper_layer_U1"][0].steps)  # as planned
    dem_bundle.run_all(tmp_path, names=["paper_layer_U0.5", "paper_layer_U1"], quiet=True)
    assert calls == [("paper_layer_U0.5", p.steps, True)]  # continued from its end; U1 left alone
    assert p.steps == round(6 * p.length / (p.speed * p.contact.dt))


def test_the_bundled_spreading_runs_stay_clear_of_their_lateral_boundaries_to_the_last_frame():
    """Issue 28: the domain check, recomputed from the stored edges, holds in every frame of each bundled spreading
    run; both edge rules are bundled, and at the end the paper's (zeros of the fitted quadratic) lies outside the threshold's."""
    for path in bundled_spread_paths():
        ds = read_slot(path)
        a = ds.attrs
        e = {k: np.asarray(ds[k]) for k in ("y_minus", "y_plus", "y_minus_quad", "y_plus_quad")}
        d = dem_analysis.domain_check(ds["time"], e, half_width=float(a["y_centre"]))
        assert d["domain_ok"] and bool(a["domain_ok"]), path.stem
        assert d["domain_ratio_last"] == pytest.approx(float(a["domain_ratio_last"]), rel=1e-9)
        assert d["domain_ratio_last"] <= dem_analysis.DOMAIN_FRACTION
        assert float(ds["Y_quad"][-1]) > float(ds["Y"][-1])  # the initial half-cone is no parabola; the late cap is
        assert math.isfinite(float(a["p_Y_quad"])) and math.isfinite(float(a["joint_quad_p1"]))
