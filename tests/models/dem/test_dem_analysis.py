"""Measurements on synthetic data with known truth."""

import math

import numpy as np
import pytest

from models import similarity as S
from models.dem import analysis as A
from profilometry.core import measures
from profilometry.core.measures import master_measures
from profilometry.core.scales import froude_number


def test_ball_quadrature_volume_and_centroid():
    pts, w = A.ball_quadrature(6)
    assert w.sum() == pytest.approx(4 * math.pi / 3)
    np.testing.assert_allclose((pts * w[:, None]).sum(0), 0, atol=1e-12)
    assert (np.linalg.norm(pts, axis=1) <= 1).all()


def _lattice(top_of_column, *, a=2.0, width=10.0, x_max=60.0, rng=None, jitter=0.0):
    """Simple cubic packing of touching spheres whose solid ends at ``top_of_column(x)``."""
    xs = np.arange(1.0, x_max, a)
    ys = np.arange(1.0, width, a)
    pts = []
    for x in xs:
        top = top_of_column(x)
        for z in np.arange(1.0, top - 1.0 + 1e-9, a):
            for y in ys:
                pts.append((x, y, z))
    p = np.array(pts)
    if rng is not None:
        p += rng.uniform(-jitter, jitter, p.shape)
    return p


def test_free_surface_flat_known_packing():
    # solid up to z = 20 (top sphere centres at 19): the surface is found within 0.3 radius
    p = _lattice(lambda x: 20.0)
    xe, ze = np.arange(0, 61, 4.0), np.arange(0, 40.5, 0.5)
    phi = A.solid_fraction_xz(p[:, 0], p[:, 2], x_edges=xe, z_edges=ze, width=10.0)
    bulk = np.median(phi[:, 4:30])
    assert bulk == pytest.approx(math.pi / 6, rel=0.03)  # simple cubic packing fraction
    h = A.free_surface(phi, 0.5 * (ze[1:] + ze[:-1]))
    np.testing.assert_allclose(h[:-1], 20.0, atol=0.3)


def test_free_surface_sloping_jittered_packing():
    rng = np.random.default_rng(7)
    def truth(x):  # staircase of whole layers
        return 2.0 * np.floor((40.0 - 0.5 * x) / 2.0) + 0.0

    p = _lattice(truth, rng=rng, jitter=0.05)
    xe, ze = np.arange(0, 61, 2.0), np.arange(0, 50.5, 0.5)
    phi = A.solid_fraction_xz(p[:, 0], p[:, 2], x_edges=xe, z_edges=ze, width=10.0)
    h = A.free_surface(phi, 0.5 * (ze[1:] + ze[:-1]))
    xc = 0.5 * (xe[1:] + xe[:-1])
    np.testing.assert_allclose(h[:-1], truth(xc[:-1]), atol=0.4)
    # a column with no grains is NaN, never 0
    phi[3] = 0.0
    assert np.isnan(A.free_surface(phi, 0.5 * (ze[1:] + ze[:-1]))[3])


def test_field_accumulator_velocity_and_periodic_wrap():
    acc = A.FieldAccumulator(np.arange(0, 21, 2.0), np.arange(0, 11, 1.0), 4.0)
    x = np.array([21.0, 5.0])  # 21 wraps to 1
    acc.add(x, np.array([5.0, 5.0]), np.array([-1.0, 2.0]), np.array([0.5, 0.0]))
    phi, u, w = acc.result()
    assert phi.sum() * 2 * 1 * 4 == pytest.approx(2 * 4 * math.pi / 3, rel=0.02)
    assert np.nanmax(u[0]) == pytest.approx(-1.0) and np.nanmax(u[2]) == pytest.approx(2.0)
    assert np.nanmax(w[0]) == pytest.approx(0.5)
    assert np.isnan(u[7]).all()


def test_wedge_mass_and_friction():
    # 100 grains: 30 at rest against the blade, 70 moving with the base at -2
    vx = np.r_[np.zeros(30), np.full(70, -2.0)]
    assert A.wedge_mass(vx.sum(), 100, 2.0) == pytest.approx(30.0)
    assert A.blade_friction(-15.0, 3.0, 30.0) == pytest.approx((0.5, 0.1))
    assert all(math.isnan(v) for v in A.blade_friction(1.0, 1.0, 0.0))


def test_master_curve_tip_and_angle_on_a_straight_wedge():
    x = np.arange(0.5, 100, 1.0)
    h = 5.0 + np.clip(30.0 - 0.5 * x, 0, None)  # layer 5, wedge 30 high at the blade, slope 1/2
    hl = A.incoming_layer_height(x, h, x_end=100.0)
    assert hl == pytest.approx(5.0)
    H, s, hs = A.master_curve(x, h, h_layer=hl, s_grid=np.arange(0, 4, 0.01))
    assert H == pytest.approx(29.75)
    tip = master_measures(s, hs)  # the experiment's measures (issue 13: the DEM is measured by them)
    # the wedge's own tip, where h reaches the layer (x = 60); the DEM's former rule, the first crossing of
    # 0.02, put it at (60 - 0.02 * 2 * 29.75) / 29.75, 2 % short
    assert tip["s_tip"] == pytest.approx(60.0 / 29.75, rel=1e-6)
    assert tip["theta_M_deg"] == pytest.approx(math.degrees(math.atan(0.5)), abs=0.7)
    # docs/spec.md's sign, -d(h/H)/d(x/H) (the former rule gave d(h/H)/d(x/H) = -0.5); at the blade 3 % low because
    # H is the first column's height, 0.25 below the wedge's h(0), and the fit passes through (0, 1)
    assert tip["slope_blade"] == pytest.approx(0.5, rel=0.04) and tip["slope_front"] == pytest.approx(0.5, rel=0.05)
    assert A.incoming_layer_height(x, h, x_end=100.0, layer=False) == 0.0


def _rounded_dune(rng, *, layer=20.0, H=26.0):
    """A DEM-like steady profile on the slot's columns: wall bump, rounded toe, noisy layer."""
    x = np.arange(-21.39, 111.0, 2.005)
    u = np.clip(x / (2.7 * H), 0, None)
    shape = np.where(u < 1, (1 - u) * (1 + 0.25 * u) + 0.04 * np.sin(np.pi * np.clip(u * 3, 0, 1)), 0.0)
    h = layer + H * shape + rng.normal(0, 0.1, x.size)
    h[x < 0] = layer + rng.normal(0, 0.1, (x < 0).sum())
    return x, h


def test_dem_is_measured_by_the_experiments_functions():
    """The DEM's master curve, tip, theta_M and slopes are the experiment's functions on the same curve."""
    rng = np.random.default_rng(11)
    x, h = _rounded_dune(rng)
    hl = A.incoming_layer_height(x, h, x_end=x[-1] + 1.0)
    s, hs, got = A.steady_measures(x, h, h_layer=hl, speed=1.0)
    H = got["H"]
    # the curve: the experiment's resampling of the profile (the first column stands for the blade)
    keep = x >= 0
    xs, hv = np.r_[0.0, x[keep]], np.r_[h[keep][0], h[keep]] - hl
    np.testing.assert_array_equal(hs, measures.resample_scaled(xs, hv, H, s)[0])
    assert hs[0] == 1.0
    # exactly what the experiment's functions give on it
    s_tip = measures.tip_position(s, hs)
    assert got["s_tip"] == s_tip and got["theta_deg"] == measures.theta_from_tip(s_tip, 1.0)
    assert (got["slope_blade"], got["slope_front"]) == measures.local_slopes(s, hs, s_tip)
    assert got["froude"] == froude_number(1.0, H, layer=hl, g=1.0) == pytest.approx(1.0 / math.sqrt(H + hl), rel=1e-12)
    assert 2.0 < s_tip < 3.2 and got["slope_blade"] > 0 and got["slope_front"] > 0


def test_dem_edges_are_the_experiments():
    """lateral_edges: the experiment's profile_edges without the flank fit, an empty column being the bare plane."""
    y = np.arange(-100.0, 100.0, 4.0) + 2.0
    rng = np.random.default_rng(5)
    H = np.clip(10.0 * (1 - ((y - 6.0) / 50.0) ** 2), 0, None) + rng.normal(0, 0.2, y.size)
    assert A.lateral_edges(y, H, level=2.0) == measures.profile_edges(y, H, threshold=2.0, flank=None)
    empty = np.where(H > 0.5, H, np.nan)  # columns with no grains
    assert A.lateral_edges(y, empty, level=2.0) == measures.profile_edges(y, np.nan_to_num(empty), threshold=2.0, flank=None)
    assert A.lateral_edges(y, empty, level=2.0, bare=-3.0) == measures.profile_edges(y, np.where(H > 0.5, H, -3.0),
                                                                                threshold=2.0, flank=None)
    # spread_edges applies it frame by frame, and X is the outer edge of the centre row
    e = A.spread_edges(y, np.stack([H, empty]), y, np.stack([H, H]), edge_level=2.0)
    ym, yp = measures.profile_edges(y, H, threshold=2.0, flank=None)
    assert e["y_minus"][0] == ym and e["y_plus"][0] == yp and e["Y"][0] == 0.5 * (yp - ym) and e["X"][1] == yp


@pytest.mark.parametrize("b", [0.0, 20.0])
def test_bagnold_profile_carries_the_layer_flux(b):
    # paper eq. (B.5): the flux through a column is b U_b (blade frame)
    D, ub = 50.0, -1.5
    z = np.linspace(0, D, 20001)
    u = A.bagnold_profile(z, D, b=b, u_b=ub)
    assert u[0] == pytest.approx(ub)
    assert np.trapezoid(u, z) == pytest.approx(b * ub, abs=1e-3)
    assert np.isnan(A.bagnold_profile(np.array([D + 1]), D, b=b, u_b=ub)).all()


def test_power_law():
    t = np.linspace(1, 100, 50)
    rng = np.random.default_rng(1)
    v = 3.0 * t ** -0.2 * np.exp(rng.normal(0, 0.01, t.size))
    a, p = A.power_law_fit(t, v, t_min=2.0)
    assert p == pytest.approx(-0.2, abs=0.01) and a == pytest.approx(3.0, rel=0.05)


def test_height_map_xy_of_a_flat_packing():
    p = _lattice(lambda x: 12.0, width=20.0, x_max=20.0)
    h = A.height_map_xy(p[:, 0], p[:, 1], p[:, 2], x_edges=np.arange(0, 21, 4.0), y_edges=np.arange(0, 21, 4.0))
    np.testing.assert_allclose(h[:-1, :-1], 12.0, atol=0.4)


# ------------------------------------------------------------------ lateral spreading

def test_lateral_edges_of_a_parabola():
    y = np.arange(-100.0, 100.0, 4.0) + 2.0
    H = 10.0 * (1 - ((y - 6.0) / 50.0) ** 2)
    ym, yp = A.lateral_edges(y, np.clip(H, 0, None), level=2.0)
    half = 50.0 * math.sqrt(0.8)  # where H = 2
    assert ym == pytest.approx(6.0 - half, abs=0.5) and yp == pytest.approx(6.0 + half, abs=0.5)
    assert np.isnan(A.lateral_edges(y, np.full_like(y, 1.0), level=2.0)).all()  # nothing above the level
    assert np.isnan(A.lateral_edges(y, np.full_like(y, 5.0), level=2.0)).all()  # no edge inside the domain


def test_parabola_fit_recovers_the_cap():
    rng = np.random.default_rng(3)
    y = np.arange(-120.0, 120.0, 4.0)
    H = np.clip(14.0 * (1 - ((y + 8.0) / 70.0) ** 2), 0, None) + rng.normal(0, 0.2, y.size)
    f = A.parabola_fit(y, H, level=3.0)
    assert f["H_max"] == pytest.approx(14.0, rel=0.02) and f["y_c"] == pytest.approx(-8.0, abs=1.0)
    assert f["Y"] == pytest.approx(70.0, rel=0.02)
    assert math.isnan(A.parabola_fit(y, y * 0 + 1.0, level=3.0)["Y"])


def test_power_law_with_a_virtual_origin():
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 400.0, 50)
    v = 6.0 * (t + 25.0) ** 0.4 * np.exp(rng.normal(0, 0.003, t.size))
    f = A.power_law_origin_fit(t, v)
    assert f["p"] == pytest.approx(0.4, abs=0.02) and f["t_v"] == pytest.approx(-25.0, abs=4.0)
    assert f["rms_log"] < 0.01
    plain = A.power_law_fit(t, v)[1]  # ignoring the origin biases the exponent
    assert abs(plain - 0.4) > abs(f["p"] - 0.4)


def test_power_law_with_a_virtual_origin_is_not_reported_for_a_straight_decline():
    # a near-linear decline (the paper-size spreading's H over t = 0-322: 48 -> 42.5 radii) pins no power law:
    # the origin runs off to many spans before the data and p to the linear limit (-3.3 with t_v = -6 358 there)
    rng = np.random.default_rng(5)
    t = np.linspace(20.0, 320.0, 70)
    f = A.power_law_origin_fit(t, (48.0 - 0.018 * (t - 20.0)) * np.exp(rng.normal(0, 0.002, t.size)))
    assert math.isnan(f["p"]) and math.isnan(f["t_v"]) and math.isnan(f["A"]) and f["rms_log"] < 0.01


def test_planar_similarity_matches_the_continuum_module_and_conserves_volume():

    t = np.array([10.0, 100.0, 1000.0])
    Y, Hm = A.planar_similarity(t, V=5e4, mu=0.4, speed=1.0)
    np.testing.assert_allclose(Y, S.planar_extent(t, volume=5e4, mu=0.4, speed=1.0), rtol=1e-12)
    np.testing.assert_allclose(Hm, S.planar_hmax(t, volume=5e4, mu=0.4, speed=1.0), rtol=1e-12)
    # int H^2 dy of the parabola H_max (1 - y^2/Y^2) is (16/15) H_max^2 Y, and V = int H^2 dy / (2 mu)
    np.testing.assert_allclose(16 / 15 * Hm**2 * Y / (2 * 0.4), 5e4, rtol=1e-12)


def test_similarity_ratios_of_the_exact_solution_are_one():
    t = np.linspace(50.0, 400.0, 30)
    Y, H = A.planar_similarity(t + 30.0, V=2e4, mu=0.35, speed=1.0)
    r = A.similarity_ratios(t, Y, H, V=2e4, mu=0.35, speed=1.0)
    assert r["Y_ratio"] == pytest.approx(1.0, abs=1e-6) and r["H_ratio"] == pytest.approx(1.0, abs=1e-6)
    assert r["t_v_Y_sim"] == pytest.approx(-30.0, abs=1e-4) and r["r2_Y"] > 0.999999
    r2 = A.similarity_ratios(t, 1.1 * Y, H, V=2e4, mu=0.35, speed=1.0)
    assert r2["Y_ratio"] == pytest.approx(1.1, rel=1e-6)


class _Frame(dict):
    step = 0


def test_spread_series_of_a_packed_mound():
    # a simple cubic packing cut to h(x, y) = 12 (1 - y^2 / 40^2)(1 - x / 36) against the blade
    a = 2.0
    pts = []
    for x in np.arange(1.0, 60.0, a):
        for y in np.arange(-79.0, 80.0, a):
            top = 12.0 * max(0.0, 1 - (y / 40.0) ** 2) * max(0.0, 1 - x / 36.0)
            for z in np.arange(1.0, top - 1.0 + 1e-9, a):
                pts.append((x, y + 80.0, z))
    p = np.array(pts)
    fr = _Frame(x=p[:, 0], y=p[:, 1], z=p[:, 2])
    ser = A.spread_series([fr], y_centre=80.0, h_layer=0.0, x_edges=np.arange(0.0, 64.1, 4.0),
                          y_edges=np.arange(0.0, 160.1, 4.0), dt=1.0)
    assert ser["H"][0] == pytest.approx(12.0 * (1 - 4 / 36), abs=1.5)  # the blade cells' mean over x in 0..8
    assert ser["Y_fit"][0] == pytest.approx(40.0, rel=0.08)
    assert -ser["y_minus"][0] == pytest.approx(ser["y_plus"][0], abs=2.0) and 30 < ser["Y"][0] < 40
    assert 24 < ser["X"][0] < 36
    assert ser["V"][0] == pytest.approx(len(p) * a**3, rel=0.1)  # each sphere fills a cube of side a
    assert ser["H_lateral"].shape == (1, 40) and ser["h_centre"].shape == (1, 16)


def test_quadratic_edges_are_the_zeros_of_the_fitted_surface():
    """The paper's rule (figure dem-similarity): p(0, Y) = p(X, 0) = 0 for a quadratic fitted to the mound; on an
    exact quadratic cap the zeros come back to 1e-9, with noise to a fraction of a cell, and beyond the threshold's."""
    y = np.arange(-200.0, 200.0, 4.0) + 2.0
    x = np.arange(0.0, 120.0, 4.0) + 2.0
    cap = lambda u, c, w: 30.0 * (1 - ((u - c) / w) ** 2)  # noqa: E731
    c0 = cap(0.0, 7.0, 120.0)  # one surface: the lateral profile at x = 0 and the centre row at y = 0 meet there
    H, h = np.clip(cap(y, 7.0, 120.0), 0, None), np.clip(c0 - 0.5 * x - 0.002 * x**2, 0, None)
    ym, yp, X = A.quadratic_edges(y, H, x, h, level=2.0)
    X_true = (-0.5 + math.sqrt(0.25 + 4 * 0.002 * c0)) / (2 * 0.002)
    assert (ym, yp, X) == pytest.approx((7.0 - 120.0, 7.0 + 120.0, X_true), abs=1e-9)
    rng = np.random.default_rng(3)
    noisy = A.quadratic_edges(y, H + rng.normal(0, 0.3, y.size), x, h + rng.normal(0, 0.3, x.size), level=2.0)
    assert noisy == pytest.approx((ym, yp, X), abs=2.0)
    thr = A.lateral_edges(y, H, level=2.0)
    assert ym < thr[0] and yp > thr[1]  # the zeros lie beyond where the cap crosses the threshold
    # no cap: NaN
    assert np.isnan(A.quadratic_edges(y, np.full(y.size, 5.0) + 0.01 * y**2, x, h, level=2.0)[:2]).all()
    assert np.isnan(A.quadratic_edges(y[:3], H[:3], x, h, level=2.0)).all()
    e = A.spread_edges(y, np.stack([H, H]), x, np.stack([h, h]), edge_level=2.0)
    assert e["Y_quad"][0] == pytest.approx(120.0, abs=1e-9) and e["X_quad"][1] == pytest.approx(X_true, abs=1e-9)


def test_domain_check_fails_from_the_first_frame_whose_edges_reach_the_boundary():
    t = np.arange(5.0)
    e = {"y_minus": np.array([-50.0, -60, -70, -80, -95]), "y_plus": np.array([50.0, 60, 70, 80, 85]),
         "y_minus_quad": np.array([-55.0, -65, -75, -91, np.nan]), "y_plus_quad": np.full(5, 60.0)}
    d = A.domain_check(t, e, half_width=100.0)
    assert not d["domain_ok"] and d["domain_first_failed_time"] == 3.0  # the quadratic edge at 91 % of the half-width
    assert d["domain_ratio_last"] == pytest.approx(0.95) and d["domain_ratio_max"] == pytest.approx(0.95)
    ok = A.domain_check(t[:3], {k: v[:3] for k, v in e.items()}, half_width=100.0)
    assert ok["domain_ok"] and np.isnan(ok["domain_first_failed_time"]) and ok["domain_ratio_last"] == pytest.approx(0.75)
    lost = {**e, "y_plus": np.array([50.0, 60, 70, 80, np.nan])}  # an edge not found before the boundary
    assert A.domain_check(t, lost, half_width=1000.0)["domain_first_failed_time"] == 4.0
    # the joint fit's Y0 (1 + t/t0)^p1 reaches the half-width at t0 ((hw/Y0)^(1/p1) - 1)
    r = A.domain_check(t, e, half_width=100.0, joint={"": {"Y0": 50.0, "p1": 0.5, "t0": 10.0}})
    assert r["domain_reach_time_joint"] == pytest.approx(30.0)
