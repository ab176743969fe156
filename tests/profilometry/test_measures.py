"""profilometry.core.measures and profilometry.core.scales: the rules every part measures with."""

import math

import numpy as np
import pytest

from models import lateral as ML
from models import perpendicular as MP
from profilometry.analysis import lateral as L
from profilometry.analysis import master as M
from profilometry.core import measures as R
from profilometry.core.errors import ParameterError
from profilometry.core.scales import G_MM_S2, advection_number, depth_scale, froude_number, froude_speed, paper_scales, time_scale
from profilometry.synthetic.dune import DuneModel


def test_master_measures_of_a_straight_curve_on_a_lifted_layer():
    s = np.arange(0.0, 4.0, 0.01)
    mean = np.clip(1 - s / 2.5, 0, None) + 0.01  # the layer lies 1 % of H above z = 0
    m = R.master_measures(s, mean)
    assert R.layer_level(mean) == pytest.approx(0.01)
    assert m["s_tip"] == pytest.approx(2.5, rel=1e-9)  # where the dune meets the layer, not where it crosses 0
    assert m["theta_M_deg"] == R.theta_from_tip(m["s_tip"]) == pytest.approx(math.degrees(math.atan2(1, m["s_tip"])))
    assert m["slope_front"] == pytest.approx(0.4, rel=1e-6)
    assert all(math.isnan(v) for v in R.master_measures(s, np.full_like(s, np.nan)).values())


def test_profile_maximum_fits_the_top_or_the_three_points_around_it():
    y = np.arange(0.0, 100.0, 1.0)
    H = 30.0 - 0.01 * (y - 42.3) ** 2
    assert R.profile_maximum(y, H) == pytest.approx((42.3, 30.0))
    # three points: the interpolating parabola, exact on a parabola too
    assert R.profile_maximum(y, H, top=0.0, min_points=3, points=3) == pytest.approx((42.3, 30.0))
    # a peak too narrow for five points above 0.9 of it: the largest sample
    spike = np.where(np.abs(y - 50) < 1.5, 10.0 - np.abs(y - 50), 0.0)
    assert R.profile_maximum(y, spike) == (50.0, 10.0)
    assert all(math.isnan(v) for v in R.profile_maximum(y, np.full_like(y, np.nan)))


def test_profile_maximum_of_a_skewed_flat_top():
    """A parabola over the top is pulled towards the longer flank; the cubic finds the maximum."""
    y = np.arange(0.0, 400.0, 2.5)
    u = (y - 150.0) / 100.0
    H = 30.0 - 1.2 * u**2 + 0.4 * u**3  # maximum at y = 150, the outer flank the longer
    ym, hm = R.profile_maximum(y, H)
    assert ym == pytest.approx(150.0, abs=0.05) and hm == pytest.approx(30.0, abs=1e-3)
    assert abs(R.profile_maximum(y, H, degree=2)[0] - 150.0) > 5.0
    with pytest.raises(ParameterError, match="degree"):
        R.profile_maximum(y, H, degree=4)


def test_shape_depths_fit_the_whole_cross_section():
    rng = np.random.default_rng(3)
    x = np.arange(0.0, 60.0, 0.5)
    s = np.linspace(0.0, 2.5, 251)
    g = np.clip(1.0 - s / 2.3, 0.0, None)
    truth = np.array([40.0, 12.0, 5.0, 3.5, 1.0, 0.0])
    h = truth[:, None] * np.interp(x[None, :] / np.maximum(truth, 1e-9)[:, None], s, g, right=0.0)
    h = h + 0.3 * rng.standard_normal(h.shape)
    h[:, x < 4.0] = np.nan  # the blind zone at the blade
    H = R.shape_depths(x, h, s, g, H_hi=60.0)
    np.testing.assert_allclose(H[:4], truth[:4], atol=0.3)
    assert H[4] == 0.0 and H[5] == 0.0  # hidden in the blind zone / the bare layer
    assert np.isnan(R.shape_depths(x, np.full((1, len(x)), np.nan), s, g, H_hi=10.0)).all()
    with pytest.raises(ParameterError, match="g"):
        R.shape_depths(x, h, s[1:], g[1:], H_hi=60.0)


def test_profile_edges_end_of_data_and_gaps():
    y = np.arange(0.0, 101.0, 1.0)
    H = np.clip(20.0 - 0.5 * np.abs(y - 50.0), 0.0, None)
    assert R.profile_edges(y, H, threshold=1.0, flank=None) == pytest.approx((12.0, 88.0))
    wide = np.clip(20.0 - 0.1 * np.abs(y - 50.0), 0.0, None)  # above 1 mm everywhere
    assert all(math.isnan(v) for v in R.profile_edges(y, wide, threshold=1.0))
    assert R.profile_edges(y, wide, threshold=1.0, at_end="end") == (0.0, 100.0)
    gap = np.where((y > 20) & (y < 25), np.nan, H)  # an edge behind unseen points is unknown
    ym, yp = R.profile_edges(y, gap, threshold=1.0, flank=None)
    assert math.isnan(ym) and yp == pytest.approx(88.0)


@pytest.mark.parametrize(
    "call, param",
    [
        (lambda: R.profile_edges(np.arange(5.0), np.ones(4), threshold=1.0), "H"),
        (lambda: R.profile_edges(np.arange(5.0), np.ones(5), threshold=math.nan), "threshold"),
        (lambda: R.profile_edges(np.arange(5.0), np.ones(5), threshold=1.0, at_end="wall"), "at_end"),
        (lambda: R.profile_maximum(np.arange(5.0), np.ones(5), points=4), "points"),
        (lambda: R.profile_maximum(np.arange(5.0), np.ones(5), top=2.0), "top"),
        (lambda: R.tip_position(np.arange(5.0), np.ones(5), front=(0.3, 0.03)), "front"),
        (lambda: R.local_slopes(np.arange(5.0), np.ones(5), 2.0, fraction=0.0), "fraction"),
        (lambda: R.resample_scaled(np.arange(5.0), np.ones((2, 5)), [1.0], [0.0]), "H"),
        (lambda: depth_scale(mu=0.5, volume_mm3=-1.0, y0_mm=250.0), "volume_mm3"),
        (lambda: time_scale(mu=0.5, y0_mm=250.0, omega_rad_s=0.0, H0_mm=20.0), "omega_rad_s"),
        (lambda: froude_number(1.0, 1.0, layer=0.0, g=0.0), "g"),
        (lambda: froude_number(1.0, 1.0, layer=-1.0), "layer"),
    ],
)
def test_bad_parameters_are_named(call, param):
    with pytest.raises(ParameterError) as e:
        call()
    assert e.value.param == param and str(e.value).startswith(f"{param}: ")


def test_scales():
    assert G_MM_S2 == 9810.0
    # the paper's local Froude number: the depth above the plane, H + b
    assert froude_number(250.0 * 0.05, 50.0, layer=0.0) == pytest.approx(0.25 * 0.05 / math.sqrt(9.81 * 0.05))
    assert froude_number(250.0 * 0.05, 35.0, layer=15.0) == pytest.approx(0.25 * 0.05 / math.sqrt(9.81 * 0.05))
    assert froude_number(-2.0, 3.0, layer=1.0, g=1.0) == 1.0
    fr = froude_number(np.array([1.0, 1.0, 1.0]), np.array([1.0, 0.0, np.nan]), layer=0.0, g=1.0)
    assert fr[0] == 1.0 and np.isnan(fr[1:]).all()
    assert froude_number(1.0, 0.0, layer=4.0, g=1.0) == 0.5  # at the layer's level the depth is b
    u = froude_speed(np.array([0.1, 0.3]), 40.0, layer=20.0, g=1.0)
    np.testing.assert_allclose(froude_number(u, 40.0, layer=20.0, g=1.0), [0.1, 0.3], rtol=1e-12)
    H0 = depth_scale(mu=0.5, volume_mm3=6.0e5, y0_mm=250.0)
    assert H0 == math.sqrt(2 * 0.5 * 6.0e5 / 250.0)
    assert time_scale(mu=0.5, y0_mm=250.0, omega_rad_s=-0.05, H0_mm=H0) == 0.5 * 250.0 / (0.05 * H0)
    assert advection_number(mu=0.5, delta_mm=0.0, H0_mm=H0) == 0.0
    assert paper_scales(mu=0.5, volume_mm3=6.0e5, y0_mm=250.0, omega_rad_s=0.05, delta_mm=20.0) == {
        "H0_mm": H0, "t0_s": 0.5 * 250.0 / (0.05 * H0), "C": 0.5 * 20.0 / H0}
    assert set(paper_scales(mu=0.5, volume_mm3=6.0e5, y0_mm=250.0, omega_rad_s=math.nan)) == {"H0_mm"}


def test_the_scales_have_one_home():
    assert MP.G_MM_S2 == G_MM_S2 and MP.froude_number is froude_number
    # the analyses use the rules of core, and no longer hand them out under a second address
    assert not {"G_MM_S2", "resample_scaled", "layer_level", "tip_position"} & set(M.__all__)
    assert not {"paper_scales", "profile_edges", "profile_maximum"} & set(L.__all__)
    m = DuneModel()
    sc = ML.rescaling(mu=m.mu, omega_rad_s=m.omega_rad_s, delta_mm=m.delta_mm, volume_mm3=m.volume_mm3, y0_mm=m.y0_mm)
    d = paper_scales(mu=m.mu, volume_mm3=m.volume_mm3, y0_mm=m.y0_mm, omega_rad_s=m.omega_rad_s, delta_mm=m.delta_mm)
    assert (sc.H0, sc.t0, sc.C) == (m.H0_mm, m.t0_s, m.C) == (d["H0_mm"], d["t0_s"], d["C"])
