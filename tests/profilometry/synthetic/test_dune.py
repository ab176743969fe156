import json
import math

import numpy as np
import pytest

from models.lateral import rotating_model
from profilometry.synthetic.dune import DuneModel, fixed_frames, master_shape, synthetic_profiles, traverse_frames


@pytest.fixture(scope="module")
def model():
    return DuneModel()


def test_master_shape_known_theta_and_tip(model):
    assert model.s_tip == pytest.approx(1 / model.mu)
    assert model.theta_M_deg == pytest.approx(23.4)  # tan(theta_M) of the 1 mm ballotini
    g = model.truth_master_curve(np.array([0.0, model.s_tip, 1.2 * model.s_tip]))
    assert g == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)
    # flatter at the blade, steeper at the front than the straight line (figure 8)
    assert model.slope_blade < model.mu < model.slope_front
    ds = 1e-6
    num_blade = -(model.truth_master_curve(ds) - 1.0) / ds
    num_front = model.truth_master_curve(model.s_tip - ds) / ds
    assert num_blade == pytest.approx(model.slope_blade, rel=1e-4)
    assert num_front == pytest.approx(model.slope_front, rel=1e-4)
    s = np.linspace(0, model.s_tip, 201)
    assert np.all(np.diff(model.truth_master_curve(s)) < 0)


def test_master_shape_s_bend_keeps_ends():
    g = master_shape(np.array([0.0, 0.5, 2.0]), mu=0.5, bend=0.1, s_bend=0.2)
    assert g[0] == 1.0 and g[2] == 0.0


def test_height_is_H_times_shape_with_front_at_H_over_mu(model):
    t = 40.0
    y = np.array([200.0, 250.0, 300.0])
    H = model.depth_at_blade(y, t)
    assert np.all(H > 0)
    assert model.height(np.zeros(3), y, t) == pytest.approx(H)
    X = H / model.mu
    assert model.height(X * 1.0001, y, t) == pytest.approx(np.zeros(3))
    x = 0.3 * X
    assert model.height(x, y, t) == pytest.approx(H * model.truth_master_curve(x / H))
    assert model.height(-5.0, 250.0, t) == 0.0


def test_volume_conserved_after_rapid_adjustment(model):
    x = np.linspace(0, 300, 1201)
    y = np.linspace(0, 900, 1801)
    for t in (model.T_i, 60.0, 200.0):
        h = model.height(x[None, :], y[:, None], t)
        V = np.trapezoid(np.trapezoid(h, x, axis=1), y)
        assert V == pytest.approx(model.volume_mm3, rel=2e-3)


def test_edges_and_spreading(model):
    ts = np.array([model.T_i, 40.0, 80.0, 160.0])
    ym, yp = model.edges(ts)
    assert np.all(np.diff(yp) > 0)  # spreads and drifts outward
    assert np.all(np.diff(yp) > -np.diff(ym))  # outer edge faster than inner (asymmetric)
    assert np.all(np.diff(model.max_depth(ts)) < 0)
    for t in ts:
        m1, p1 = model.edges(t, threshold=1.0)
        assert model.depth_at_blade(m1, t) == pytest.approx(1.0, abs=1e-9)
        assert model.depth_at_blade(p1, t) == pytest.approx(1.0, abs=1e-9)
    assert model.depth_at_blade(250.0, -1.0) == 0.0


def test_rapid_adjustment_time_and_window(model):
    # T_i ~ R0 / (r0 Omega): about 9 s for 1 kg at r0 = 25 cm, Omega = 0.05 rad/s (paper: ~12 s)
    assert 5.0 < model.T_i < 15.0
    assert model.T_i == pytest.approx(model.R0_mm / (model.r0_mm * model.omega_rad_s))
    a, b = model.quasi_steady_window()
    assert a == model.T_i and b > a
    # the scaled shape changes during the rapid adjustment, not after
    mu_early, b_early, _ = model.shape_params(0.5 * model.T_i)
    mu_late, b_late, _ = model.shape_params(2 * model.T_i)
    assert mu_early > model.mu and mu_late == model.mu and b_late == model.bend


def test_paper_scales(model):
    assert model.H0_mm == pytest.approx(math.sqrt(2 * model.mu * model.volume_mm3 / model.y0_mm))
    assert model.t0_s == pytest.approx(model.mu * model.y0_mm / (model.omega_rad_s * model.H0_mm))
    assert model.C == pytest.approx(model.mu * model.delta_mm / model.H0_mm)


def test_to_dict_is_json(model):
    d = json.loads(json.dumps(model.to_dict()))
    assert d["theta_M_deg"] == pytest.approx(23.4) and d["material"] == "ballotini_1mm"


def test_surface_is_a_plain_function_for_renderers(model):
    f = model.surface(30.0)
    xx, yy = np.meshgrid(np.linspace(0, 100, 5), np.linspace(200, 300, 4))
    assert f(xx, yy).shape == (4, 5)
    assert f(xx, yy) == pytest.approx(model.height(xx, yy, 30.0))


def test_traverse_sweeps_back_and_forth():
    t, y = traverse_frames(10.0, y_start=100, y_end=500, speed_mm_s=200, fps=50, n_sweeps=3, pause_s=1.0)
    assert t[0] == 10.0 and np.allclose(np.diff(t), 0.02)
    assert y[0] == 100 and y.max() == 500 and y[-1] == 500
    assert np.all(np.abs(np.diff(y)) <= 4.0 + 1e-9)
    t2, y2 = fixed_frames(0, 10, fps=2, y=250.0)
    assert len(t2) == 21 and np.all(y2 == 250.0)


def test_synthetic_profiles_noise_gaps_and_seed(model):
    t, y = fixed_frames(1.0, 20.0, fps=1, y=250.0)
    a = synthetic_profiles(model, t, y, noise_mm=0.2, dropout_fraction=0.5, rng=np.random.default_rng(3))
    b = synthetic_profiles(model, t, y, noise_mm=0.2, dropout_fraction=0.5, rng=np.random.default_rng(3))
    assert np.array_equal(a.h, b.h, equal_nan=True)
    assert np.all(np.isnan(a.h[:, a.x < 3.0]))
    truth = model.height(a.x[None, :], y[:, None], t[:, None])
    resid = a.h - truth
    assert np.nanstd(resid) == pytest.approx(0.2, rel=0.1)
    assert a.attrs["omega_rad_s"] == model.omega_rad_s and "truth" in a.attrs


def test_invalid_parameters():
    with pytest.raises(ValueError, match="bend"):
        DuneModel(bend=0.9)
    with pytest.raises(ValueError, match="omega_rad_s"):
        DuneModel(omega_rad_s=0.0)


def test_lateral_model_mode_follows_the_rotating_bulldozer():

    d = DuneModel(material="ballotini_1mm", mass_g=250.0, r0_mm=250.0, omega_rad_s=0.05, delta_mm=5.0,
                  lateral="model", lateral_t_end_s=60.0)
    t = np.array([10.0, 30.0, 50.0])
    ref = rotating_model(mu=d.mu, omega_rad_s=0.05, delta_mm=5.0, volume_mm3=d.volume_mm3, y0_mm=250.0,
                         times_s=t, initial="limited-sandpile", edge_mm=2.0)
    np.testing.assert_allclose(d.max_depth(t), ref.H_max, rtol=0.02)
    lo, hi = d.edges(t, threshold=2.0)
    np.testing.assert_allclose(lo, ref.y_minus, atol=3.0)
    np.testing.assert_allclose(hi, ref.y_plus, atol=3.0)
    # the model conserves V = integral H^2 dy / 2 mu; the dune spreads outward and thins
    y = np.linspace(0.0, 1500.0, 6001)
    for tt in t:
        V = np.trapezoid(d.depth_at_blade(y, tt) ** 2, y) / (2 * d.mu)
        assert V == pytest.approx(d.volume_mm3, rel=0.02)
    assert np.all(np.diff(hi) > 0) and np.all(np.diff(d.max_depth(t)) < 0)
    assert float(d.depth_at_blade(250.0, -1.0)) == 0.0
