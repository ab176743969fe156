"""The lateral-spreading solver against the paper's similarity solutions (section 4.2)."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import curve_fit

from models import initial
from models import similarity as sim
from models.figures import rotating_figure_run
from models.lateral import (
    EDGE,
    FILM,
    Grid,
    SpreadingEquation,
    edge_positions,
    maximum_position,
    planar_equation,
    planar_model,
    rescaling,
    rotating_equation,
    rotating_model,
    solve,
)
from models.lateral import drivers as D
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.measures import profile_edges, profile_maximum


def _power_law_exponent(t, v, guess):
    """Exponent of v = A (t - t*)^alpha fitted over the given (late) times."""
    (A, t_star, alpha), _ = curve_fit(lambda t, A, ts, a: A * (t - ts) ** a, t, v, p0=[v[-1] / t[-1] ** guess, 0.0, guess])
    return alpha


@pytest.fixture(scope="module")
def planar():
    """Figure 15 of the paper: H(y, 0) = exp(-y^2/10) + 1e-4, up to t = 1e3 mu/|U_b| (half domain, symmetric)."""
    grid = Grid.uniform(0.0, 60.0, 240)
    t = np.sqrt(np.linspace(0.0, 1e6, 21))
    return solve(planar_equation(), grid, np.exp(-grid.centers**2 / 10), t)


@pytest.fixture(scope="module")
def rotating():
    """Rotating bulldozer, delta = 0, rescaled units: a half-parabola at the axis, up to t = 50 mu/Omega."""
    grid = Grid.uniform(0.0, 40.0, 400)
    t = np.linspace(0.0, 50.0, 26)
    return solve(rotating_equation(0.0), grid, initial.parabola(grid.centers, volume=1.0, mu=1.0, y0=0.0, width=1.0), t)


def test_planar_conserves_int_H2(planar):
    m = planar.mass()
    assert_allclose(m, m[0], rtol=1e-8)


def test_planar_exponents_2_5_and_minus_1_5(planar):
    late = planar.t >= 300
    _, y_plus = planar.edges()
    _, h_max = planar.maximum()
    assert abs(_power_law_exponent(planar.t[late], y_plus[late], 0.4) / 0.4 - 1) < 0.01
    assert abs(_power_law_exponent(planar.t[late], h_max[late], -0.2) / -0.2 - 1) < 0.01


def test_planar_prefactors_within_2_percent(planar):
    V = 2 * planar.dune_mass()[0] / 2  # full dune = twice the half domain; mu = |U_b| = 1 units
    _, y_plus = planar.edges()
    _, h_max = planar.maximum()
    t = planar.t[-1]
    assert abs(y_plus[-1] / sim.planar_extent(t, volume=V, mu=1.0, speed=1.0) - 1) < 0.02
    assert abs(h_max[-1] / sim.planar_hmax(t, volume=V, mu=1.0, speed=1.0) - 1) < 0.02
    # and the shape: the parabola of eq. (pbsim1)
    shape = sim.planar_profile(planar.y, t, volume=V, mu=1.0, speed=1.0)
    assert np.max(np.abs(planar.H[-1] - planar.film - shape)) < 0.02 * h_max[-1]


def test_rotating_conserves_int_H2(rotating):
    m = rotating.mass()
    assert_allclose(m, m[0], rtol=1e-8)


def test_rotating_exponents_2_3_and_minus_1_3(rotating):
    late = rotating.t >= 20
    _, y_plus = rotating.edges()
    _, h_max = rotating.maximum()
    assert abs(_power_law_exponent(rotating.t[late], y_plus[late], 2 / 3) / (2 / 3) - 1) < 0.01
    assert abs(_power_law_exponent(rotating.t[late], h_max[late], -1 / 3) / (-1 / 3) - 1) < 0.01


def test_rotating_prefactors_and_position_of_maximum(rotating):
    V = rotating.dune_mass()[0] / 2  # mu = Omega = 1 units
    _, y_plus = rotating.edges()
    y_max, h_max = rotating.maximum()
    t = rotating.t[-1]
    assert abs(y_plus[-1] / sim.rotating_extent(t, volume=V, mu=1.0, omega=1.0) - 1) < 0.02
    assert abs(h_max[-1] / sim.rotating_hmax(t, volume=V, mu=1.0, omega=1.0) - 1) < 0.02
    # the paper's y_max = Y / (3 sqrt 3), Y the outer edge y_+
    assert abs(y_max[-1] / y_plus[-1] * 3 * math.sqrt(3) - 1) < 0.01


def _cell_average(f, edges, sub=64):
    yy = np.linspace(edges[0], edges[-1], (edges.size - 1) * sub + 1)
    yy = 0.5 * (yy[1:] + yy[:-1])
    return f(yy).reshape(edges.size - 1, sub).mean(axis=1)


@pytest.mark.parametrize("equation", [planar_equation(), rotating_equation(0.0)], ids=["planar", "rotating"])
def test_second_order_under_grid_refinement(equation):
    """L1 error of q = H^2 against a fine grid falls by 4 per halving of dy: observed order ~ 2."""
    q = {}
    for n in (40, 80, 160, 640):
        grid = Grid.uniform(0.0, 12.0, n)
        q0 = _cell_average(lambda y: np.exp(-((y - 3.0) ** 2) / 2), grid.edges)
        sol = solve(equation, grid, np.sqrt(q0), [0.0, 1.0], film=0.0, rtol=1e-8, atol=1e-13)
        q[n] = sol.H[-1] ** 2
    err = [np.sum(np.abs(q[n] - q[640].reshape(n, -1).mean(axis=1))) * 12.0 / n for n in (40, 80, 160)]
    order = np.log2(np.array(err[:-1]) / np.array(err[1:]))
    assert np.all(order > 1.8), order


@pytest.mark.parametrize("equation", [planar_equation(), rotating_equation(0.3)], ids=["planar", "rotating-C"])
def test_jacobian_is_exact_and_conservative(equation):
    rng = np.random.default_rng(3)
    grid = Grid(np.cumsum(np.r_[0.0, rng.uniform(0.5, 1.5, 30)]))
    eq = SpreadingEquation(**{**equation.__dict__, "background": 1e-2})
    q = rng.uniform(0.01, 1.0, 30)
    J = eq.jacobian(q, grid).toarray()
    eps = 1e-7
    num = np.column_stack([(eq.rate(q + eps * e, grid) - eq.rate(q - eps * e, grid)) / (2 * eps) for e in np.eye(30)])
    assert_allclose(J, num, atol=1e-6)
    assert_allclose(grid.widths @ J, 0.0, atol=1e-12)  # d/dq of int q dy is zero
    assert abs(grid.widths @ eq.rate(q, grid)) < 1e-12


def test_film_alone_is_steady_with_advection():
    grid = Grid.uniform(0.0, 5.0, 50)
    sol = solve(rotating_equation(0.5), grid, np.zeros(50), [0.0, 10.0])
    assert_allclose(sol.H, 1e-4, rtol=1e-9)


def test_offset_delta_sweeps_the_dune_outwards():
    grid = Grid.uniform(0.0, 8.0, 200)
    H0 = initial.parabola(grid.centers, volume=0.5, mu=1.0, y0=1.0, width=0.5)
    y_max = {}
    for C in (0.0, 0.5):
        sol = solve(rotating_equation(C), grid, H0, [0.0, 2.0])
        assert_allclose(sol.mass(), sol.mass()[0], rtol=1e-8)
        y_max[C] = sol.maximum()[0][-1]
    assert y_max[0.5] > y_max[0.0] + 0.5


def test_edges_and_maximum_interpolate():
    y = np.linspace(-2, 2, 401)
    H = np.clip(1 - y**2, 1e-4, None)
    lo, hi = edge_positions(y, H, EDGE)
    assert_allclose([lo, hi], [-math.sqrt(1 - EDGE), math.sqrt(1 - EDGE)], atol=1e-4)  # O(dy^2)
    ym, hm = maximum_position(y + 0.0013, H)
    assert_allclose([ym, hm], [0.0013, 1.0], atol=1e-9)


def test_rescaled_form_collapses_experiments_with_the_same_C():
    """Eq. (scal): two experiments with equal C = mu delta / H0 (and the same scaled initial shape)
    have the same H/H0 against y/y0 and t/t0."""
    mu = math.tan(math.radians(36))
    runs = []
    for V, y0 in ((2e5, 150.0), (6e5, 250.0)):
        H0 = math.sqrt(2 * mu * V / y0)
        delta = 0.2 * H0 / mu
        sc = rescaling(mu=mu, omega_rad_s=0.1, delta_mm=delta, volume_mm3=V, y0_mm=y0)
        lat = rotating_model(mu=mu, omega_rad_s=0.1, delta_mm=delta, volume_mm3=V, y0_mm=y0, t_end_s=2 * sc.t0,
                             n_snapshots=3, initial="gaussian", width_mm=y0 / 4)
        assert lat.attrs["C"] == pytest.approx(0.2)
        runs.append(lat)
    a, b = runs
    assert_allclose(a.time / a.attrs["t0_s"], b.time / b.attrs["t0_s"])
    assert_allclose(a.y_plus / a.attrs["y0_mm"], b.y_plus / b.attrs["y0_mm"], rtol=1e-3)
    assert_allclose(a.H_max / a.attrs["H0_mm"], b.H_max / b.attrs["H0_mm"], rtol=1e-3)
    V_model = np.sum(a.H[0] ** 2 - a.attrs["film_mm"] ** 2) * (a.y[1] - a.y[0]) / (2 * mu)
    assert V_model == pytest.approx(2e5, rel=0.01)


def test_planar_model_physical_units():
    lat = planar_model(mu=0.45, ub_mm_s=10.0, volume_mm3=1e5, y0_mm=100.0, t_end_s=20.0, n_snapshots=4,
                       initial="parabola", width_mm=40.0)
    assert lat.attrs["geometry"] == "planar" and lat.attrs["kind"] == "model"
    assert np.all(np.diff(lat.y_plus) > 0) and np.all(np.diff(lat.y_minus) < 0)
    assert_allclose(lat.y_max, 100.0, atol=0.5)  # symmetric spreading about y0


def test_rotating_model_rejects_bad_values():
    with pytest.raises(InputError, match="mu"):
        rotating_model(mu=-1, omega_rad_s=0.1, delta_mm=0, volume_mm3=1e5, y0_mm=200, t_end_s=10, n_snapshots=3)
    with pytest.raises(InputError, match="crosses y = 0"):
        rotating_model(mu=0.7, omega_rad_s=0.1, delta_mm=0, volume_mm3=1e7, y0_mm=50, t_end_s=10, n_snapshots=3,
                       initial="triangle")


def test_model_edges_and_maximum_are_the_experiments():
    """The model's diagnostics are the experiment's functions (profilometry.core.measures) on each snapshot."""
    y = np.linspace(0.0, 4.0, 801)
    H = np.stack([np.clip(1 - ((y - c) / w) ** 2, 0, None) + FILM for c, w in ((1.5, 0.6), (2.2, 1.1), (0.3, 0.5))])
    lo, hi = edge_positions(y, H, EDGE)
    ym, hm = maximum_position(y, H)
    for k, row in enumerate(H):
        assert (lo[k], hi[k]) == profile_edges(y, row, threshold=EDGE, flank=None, at_end="end")
        assert (ym[k], hm[k]) == profile_maximum(y, row, top=0.0, min_points=3, points=3)
    # the last dune reaches the wall at y = 0: the model's inner edge is the wall, a measured one is unknown
    assert lo[2] == y[0] and math.isnan(profile_edges(y, H[2], threshold=EDGE, flank=None)[0])
    assert hi[0] == pytest.approx(2.1, abs=1e-3) and ym[1] == pytest.approx(2.2, abs=1e-9)


@pytest.mark.slow
def test_figure16_runs_to_t_500_on_a_grid_that_follows_the_dune():
    """Issue 27: figure 16 ran to t = 50 mu/Omega; the paper's caption says 500.  The stretched grid (about 560 cells)
    reaches 1.3 y+ of the similarity solution at t = 500, conserves the mass, and the run approaches eqs. (ssrot1)-(ssrot2):
    at t = 500 y+ within 2 % (measured 1.3 %) and H_max within 0.5 % (0.1 %)."""
    sol = rotating_figure_run()
    assert sol.t[-1] == pytest.approx(500.0) and len(sol.t) == 21 and sol.grid.size < 1000
    assert sol.grid.edges[-1] > 1.25 * sim.rotating_extent(500.0, volume=0.5, mu=1.0, omega=1.0)
    _, yp = sol.edges()
    _, hm = sol.maximum()
    assert yp[-1] == pytest.approx(sim.rotating_extent(500.0, volume=0.5, mu=1.0, omega=1.0), rel=0.02)
    assert hm[-1] == pytest.approx(sim.rotating_hmax(500.0, volume=0.5, mu=1.0, omega=1.0), rel=0.005)
    assert_allclose(sol.dune_mass(), sol.dune_mass()[0], rtol=1e-9)


class _Planned(Exception):
    """Raised in place of the solver: the run passed its guards."""


def test_the_rotating_similarity_run_to_t_5000_passes_the_guard(monkeypatch):
    """Issue 27: ``model lateral`` refused the rotating similarity run to t = 5000 t0 (3.49e5 cells against a cap of
    200 000 on the largest grid the domain doubling may reach).  The guard is now on the grid the run starts on (time,
    :data:`MAX_CELLS`) and on memory for the largest: the run is accepted, on 6.9e4 cells (the solver replaced here)."""
    seen = {}

    def planned(make_grid, equation, initial_on, t_hat, **kw):
        seen["cells"], seen["t_end"] = make_grid(1.0).size, t_hat[-1]
        raise _Planned

    monkeypatch.setattr(D, "_run_growing", planned)
    with pytest.raises(_Planned):
        rotating_model(mu=1.0, omega_rad_s=1.0, delta_mm=0.0, volume_mm3=0.5, y0_mm=1.0, t_end_s=5000.0, initial="parabola",
                       width_mm=0.5)
    assert seen["t_end"] == pytest.approx(5000.0) and 5e4 < seen["cells"] < 1e5 and 8 * seen["cells"] > 200_000
    # what stays refused: a grid whose start is beyond the time bound, or beyond memory
    with pytest.raises(ParameterError, match="at most 4e"):
        D.check_grid(D.MAX_CELLS * 1.01, D.MAX_CELLS * 1.01, 2, param="t_end_s", what="x")
    with pytest.raises(ParameterError, match="memory"):
        D.check_grid(1e5, 1e15, 2, param="t_end_s", what="x")
    D.check_grid(3.49e5, 8 * 3.49e5, 30, param="t_end_s", what="x")  # the refused run's count, 0.9 GB at most: accepted


def test_a_long_run_shows_its_progress_on_stderr_and_quiet_silences_it(monkeypatch, capsys):
    monkeypatch.setattr(D, "PROGRESS_DELAY_S", 0.0)
    kw = dict(mu=0.7, omega_rad_s=0.1, delta_mm=0.0, volume_mm3=1e5, y0_mm=200.0, t_end_s=5.0, n_snapshots=3)
    rotating_model(progress=True, **kw)
    err = capsys.readouterr().err
    assert "lateral model on" in err and "cells" in err
    rotating_model(progress=False, **kw)
    assert capsys.readouterr().err == ""
