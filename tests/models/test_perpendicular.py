"""The perpendicular mu(I) profile, eq. (B.10), by quadrature."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from models.perpendicular import (
    G_MM_S2,
    OverturningError,
    friction_coefficient,
    inertia_number,
    inertial_bracket,
    perpendicular_profile,
    perpendicular_profile_for,
    surface_slope,
)
from profilometry.core.errors import InputError

MU1, MU2 = math.tan(math.radians(21)), math.tan(math.radians(30))
KW = dict(mu1=MU1, mu2=MU2, I0=0.3, d=1.0, g=G_MM_S2)


def _x_of_h_reference(h, *, H, speed, b, **kw):
    """x(h) = int_h^H bracket/mu dh' by adaptive quadrature (in ln(h + b))."""
    f = lambda s: math.exp(s) / -float(surface_slope(math.exp(s) - b, speed=speed, b=b, **kw))  # noqa: E731
    val, _ = quad(f, math.log(h + b), math.log(H + b), epsabs=0, epsrel=1e-12, limit=200)
    return val


@pytest.mark.parametrize("speed,b", [(12.5, 0.0), (500.0, 0.0), (125.0, 20.0), (375.0, 20.0)])
def test_quadrature_converged_to_1e_6(speed, b):
    prof = perpendicular_profile(H=50.0, speed=speed, b=b, **KW)
    for k in (len(prof.h) // 3, len(prof.h) - 1):
        ref = _x_of_h_reference(prof.h[k], H=50.0, speed=speed, b=b, **KW)
        assert prof.x[k] == pytest.approx(ref, rel=1e-6)
    assert np.all(np.diff(prof.x) > 0) and np.all(np.diff(prof.h) < 0)
    assert not prof.overturned


def test_bulk_slope_is_mu1_for_slow_flow():
    prof = perpendicular_profile(H=50.0, speed=12.5, b=0.0, **KW)  # Omega = 0.05 rad/s at r0 = 25 cm
    slope_at_blade = (prof.h[1] - prof.h[0]) / (prof.x[1] - prof.x[0])
    assert -slope_at_blade == pytest.approx(MU1, rel=5e-3)
    assert prof.froude == pytest.approx(12.5 / math.sqrt(G_MM_S2 * 50.0))


def test_slow_flow_front_angle_tends_to_atan_mu2():
    """b = 0: near the front I >> I0 while U_b^2/(g h) << 1, so the slope tends to mu2 as U_b -> 0."""
    errors = []
    for speed in (10.0, 1.0, 0.1):
        prof = perpendicular_profile(H=50.0, speed=speed, b=0.0, h_floor=1e-3, **KW)
        front = -(prof.h[-1] - prof.h[-2]) / (prof.x[-1] - prof.x[-2])
        errors.append(abs(math.degrees(math.atan(front)) - 30.0))
    assert errors[0] > errors[1] > errors[2]
    assert errors[-1] < 0.1  # degrees


def test_fast_flow_on_dry_plane_makes_a_skirt():
    """b = 0 with inertia: the front flattens (slope below mu1) and reaches further out."""
    slow = perpendicular_profile(H=50.0, speed=12.5, b=0.0, **KW)
    fast = perpendicular_profile(H=50.0, speed=500.0, b=0.0, **KW)
    front = -(fast.h[-1] - fast.h[-2]) / (fast.x[-1] - fast.x[-2])
    assert front < 0.5 * MU1
    assert fast.x[-1] > slow.x[-1]


def test_incoming_layer_steepens_front_and_overturns_above_sqrt_gb():
    b = 20.0
    crit = math.sqrt(G_MM_S2 * b)
    ok = perpendicular_profile(H=50.0, speed=0.95 * crit, b=b, **KW)
    front = -(ok.h[-1] - ok.h[-2]) / (ok.x[-1] - ok.x[-2])
    assert front > 5 * MU2 and ok.h[-1] == 0.0
    with pytest.raises(OverturningError, match="overturns"):
        perpendicular_profile(H=50.0, speed=1.05 * crit, b=b, **KW)
    over = perpendicular_profile(H=50.0, speed=1.05 * crit, b=b, allow_overturn=True, **KW)
    assert over.overturned and 0 < over.h_vertical < b
    assert float(inertial_bracket(over.h_vertical, speed=1.05 * crit, b=b, g=G_MM_S2)) == pytest.approx(0.0, abs=1e-10)
    assert over.h[-1] == pytest.approx(over.h_vertical)


def test_froude_number_equals_speed():
    x1, h1 = perpendicular_profile_for(H_mm=50, speed_mm_s=200.0, mu1_deg=21, mu2_deg=30, I0=0.3, d_mm=1)
    fr = 200.0 / math.sqrt(G_MM_S2 * 50)
    x2, h2 = perpendicular_profile_for(H_mm=50, froude=fr, mu1_deg=21, mu2_deg=30, I0=0.3, d_mm=1)
    np.testing.assert_allclose(x1, x2, rtol=1e-12)
    np.testing.assert_allclose(h1, h2, rtol=1e-12)


def test_pieces_match_the_paper_formulas():
    h, U, b, d, g = 30.0, 100.0, 5.0, 1.0, G_MM_S2
    I = 5 * d * h * U / (2 * math.sqrt(g) * (h + b) ** 2.5)
    assert float(inertia_number(h, speed=U, b=b, d=d, g=g)) == pytest.approx(I)
    assert float(friction_coefficient(0.3, mu1=0.4, mu2=0.6, I0=0.3)) == pytest.approx(0.5)


@pytest.mark.parametrize("bad", [dict(H_mm=-1), dict(d_mm=0), dict(b_mm=-2), dict(mu1_deg=95), dict(mu2_deg=10)])
def test_bad_values_name_the_parameter(bad):
    kw = dict(H_mm=50, speed_mm_s=10.0, mu1_deg=21, mu2_deg=30, I0=0.3, d_mm=1, b_mm=0)
    kw.update(bad)
    name = next(iter(bad)).replace("_mm", "").replace("_deg", "")
    with pytest.raises(InputError, match=name):
        perpendicular_profile_for(**kw)
