"""Surface velocity by PIV (issue 19): image side, world mapping, file, figure, command line.

The accuracy targets run on the virtual rig (:mod:`profilometry.synthetic.flow`)
with known motion, 640 x 480 frames, one sample per pixel:

- rigid rotation of the table (a dune at rest in it): RMS vector error below
  2 % of the table's speed at the dune's centre over the valid nodes;
- an avalanche on the dune with a lateral component of 10 % of the table's
  speed: sign recovered at 95 % of the nodes where it is at least 90 % of its
  peak, and its mean there within 15 % of the true mean (1.5 % of the table's
  speed).
"""

from __future__ import annotations

import dataclasses
import doctest
import hashlib
import json
import re
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import xarray as xr
from openpiv import validation
from scipy.ndimage import fourier_shift

from profilometry.analysis.piv import pair as piv_pair_module
from profilometry.analysis.piv import world as piv_world_module
from profilometry.analysis.piv.driver import piv_from_files
from profilometry.analysis.piv.heights import HeightGrid, heights_from_profiles, pixels_to_world_on_surface
from profilometry.analysis.piv.images import blade_mask, grey_for_piv, laser_line_mask
from profilometry.analysis.piv.pair import PivField, piv_pair
from profilometry.analysis.piv.sequence import REUSE_MAX_INVALID
from profilometry.analysis.piv.validation import normalized_median_test, replace_outliers, validate_displacements
from profilometry.analysis.piv.world import default_world_grid, world_velocity
from profilometry.app.cli import main
from profilometry.core.errors import ParameterError
from profilometry.core.files import save_figure
from profilometry.core.geometry import Camera, Plane, intersect_rays_plane, look_at_pose, pixel_rays, project_points
from profilometry.core.types import ProfileSet
from profilometry.io.h5 import Dataset, described, write_dataset
from profilometry.io.piv import PIV_VARIABLES, read_piv
from profilometry.io.profiles import write_profiles
from profilometry.io.rig import save_rig
from profilometry.plots import piv as piv_plots
from profilometry.synthetic import flow

SEED = 20240919


# ---------------------------------------------------------------------------
# scenes (built once per module: the ray hits are the costly part)
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def table_scene():
    """Rigid rotation, a dune uniform along y (what one laser profile describes exactly)."""
    return flow.rotating_table_scene(lateral=False, supersample=1, seed=SEED)


@pytest.fixture(scope="module")
def table_pair(table_scene):
    return table_scene.frame(0), table_scene.frame(1)


@pytest.fixture(scope="module")
def avalanche():
    sc = flow.avalanche_scene(supersample=1, seed=SEED + 1, lateral_fraction=0.1)
    return sc, sc.frame(0), sc.frame(1)


def _truth_heights(scene, step=1.0):
    xs = np.arange(-10.0, 320.0, step)
    ys = np.arange(0.0, 620.0, step)
    return HeightGrid(xs, ys, scene.height_grid(xs, ys))


def _measure(scene, fa, fb, heights, **options):
    colour = scene.rig.laser_colour
    ga, gb = grey_for_piv(fa, colour), grey_for_piv(fb, colour)
    mask = blade_mask(scene.camera, heights) | laser_line_mask(fa, colour) | laser_line_mask(fb, colour)
    field = piv_pair(ga, gb, mask=mask, **options)
    x, y = default_world_grid(field, scene.camera, heights)
    sv = world_velocity(field, scene.camera, heights, dt_s=1.0 / scene.fps, x_mm=x, y_mm=y)
    X, Y = np.meshgrid(x, y)
    return field, sv, X, Y


# ---------------------------------------------------------------------------
# the truth
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("motion", [flow.TableRotation(0.2, 20.0), flow.AvalancheFlow(flow.TableRotation(0.2, 20.0))])
def test_the_flows_move_material_at_their_velocity(motion):
    rng = np.random.default_rng(SEED)
    x, y = rng.uniform(-20.0, 150.0, 2000), rng.uniform(120.0, 380.0, 2000)
    dt = 1e-3
    xa, ya = motion.backtrace(x, y, dt)  # where it was dt ago
    xb, yb = motion.backtrace(x, y, -dt)  # where it will be in dt
    u, v = motion.velocity(x, y)
    np.testing.assert_allclose((xb - xa) / (2 * dt), u, atol=2e-3)
    np.testing.assert_allclose((yb - ya) / (2 * dt), v, atol=2e-3)
    x0, y0 = motion.backtrace(*motion.backtrace(x, y, -0.2), 0.2)  # there and back
    np.testing.assert_allclose(np.c_[x0, y0], np.c_[x, y], atol=0.02)


def test_rotation_agrees_with_the_texture_turning_with_the_table():
    tex = flow.BlackWhiteSand(np.random.default_rng(SEED), extent_mm=300.0, centre=(-20.0, 0.0))
    table = flow.TableRotation(0.2, 20.0)
    rng = np.random.default_rng(SEED + 1)
    x, y = rng.uniform(0.0, 150.0, 500), rng.uniform(150.0, 250.0, 500)
    t = 0.4
    np.testing.assert_allclose(tex.albedo(*table.backtrace(x, y, t), 0.0), tex.albedo(x, y, 0.2 * t), atol=1e-5)
    assert 0.3 < (tex.image > 0.5).mean() < 0.7  # black and white grains, half and half


# ---------------------------------------------------------------------------
# image side
# ---------------------------------------------------------------------------


def _texture(rng, shape=(192, 256), sigma=1.2):
    return (255.0 * cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), sigma)).astype(np.float32)


@pytest.mark.parametrize("shift", [(0.3, -0.7), (2.45, 1.2), (-5.6, 3.3)])
def test_known_subpixel_shift_is_recovered(shift):
    rng = np.random.default_rng(SEED)
    a = _texture(rng)
    du, dv = shift
    b = np.fft.ifft2(fourier_shift(np.fft.fft2(a), (dv, du))).real.astype(np.float32)  # exact band-limited shift
    f = piv_pair(a, b, window_px=32, overlap_px=16)
    assert f.valid.mean() > 0.95
    inner = f.valid.copy()
    inner[[0, -1], :] = inner[:, [0, -1]] = False
    err = np.hypot(f.u[inner] - du, f.v[inner] - dv)
    assert np.sqrt(np.mean(err**2)) < 0.03 and err.max() < 0.08
    one = piv_pair(a, b, window_px=32, overlap_px=16, passes=1)  # plain FFT: peak locking, larger errors
    assert np.sqrt(np.mean(np.hypot(one.u - du, one.v - dv)[one.valid] ** 2)) > np.sqrt(np.mean(err**2))


def test_window_centres_follow_the_opencv_pixel_convention():
    rng = np.random.default_rng(SEED)
    a = _texture(rng, (128, 160))
    f = piv_pair(a, a, window_px=32, overlap_px=16)
    # windows [k*16, k*16 + 31] centred on the image: centres at half-integers
    assert np.allclose(np.diff(f.x), 16) and np.allclose(np.diff(f.y), 16)
    assert f.x[0] == pytest.approx(((160 - (len(f.x) - 1) * 16 - 32) // 2) + 15.5)
    assert np.allclose(f.u[f.valid], 0.0, atol=1e-3) and np.allclose(f.v[f.valid], 0.0, atol=1e-3)


def test_normalized_median_test_is_openpivs_formula():
    rng = np.random.default_rng(SEED)
    u, v = rng.normal(size=(12, 15)), rng.normal(size=(12, 15))
    u[3, 4] = v[3, 4] = np.nan
    u[0, :3] = v[0, :3] = np.nan
    r = normalized_median_test(u, v, eps_px=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for thr in (0.5, 1.0, 2.0, 3.0):
            assert np.array_equal(validation.local_norm_median_val(u, v, 0.1, thr, size=1), r > thr)


def test_validation_flags_planted_outliers_and_replaces_them():
    rng = np.random.default_rng(SEED)
    yy, xx = np.mgrid[0:15, 0:20].astype(float)
    u = 2.0 + 0.05 * xx + 0.01 * rng.normal(size=xx.shape)
    v = -1.0 + 0.03 * yy + 0.01 * rng.normal(size=xx.shape)
    s2n = np.full(u.shape, 5.0)
    planted = [(3, 4), (7, 11), (12, 2)]
    for i, j in planted:
        u[i, j] += 3.0
    s2n[10, 15] = 1.0  # a weak peak
    bad = validate_displacements(u, v, s2n)
    expected = np.zeros(u.shape, bool)
    for i, j in planted + [(10, 15)]:
        expected[i, j] = True
    assert np.array_equal(bad, expected)
    uf, vf = replace_outliers(u, v, bad, np.zeros_like(bad))
    for i, j in planted:
        assert uf[i, j] == pytest.approx(2.0 + 0.05 * j, abs=0.05)


def test_grey_comes_from_the_channel_with_least_laser_light():
    rng = np.random.default_rng(SEED)
    img = rng.integers(0, 255, (8, 9, 3), dtype=np.uint8)
    assert np.array_equal(grey_for_piv(img, "red"), img[..., 0].astype(np.float32))  # blue sees least red
    assert np.array_equal(grey_for_piv(img, "green"), img[..., 2].astype(np.float32))
    assert np.array_equal(grey_for_piv(img, "blue"), img[..., 2].astype(np.float32))
    assert np.array_equal(grey_for_piv(img, "white"), cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32))
    with pytest.raises(ParameterError, match="laser_colour"):
        grey_for_piv(img, "purple")


def test_mask_excludes_the_laser_line(table_scene):
    sc = dataclasses.replace(table_scene, laser=True)
    frame = sc.frame(0)
    stripe = sc.stripe()
    mask = laser_line_mask(frame, sc.rig.laser_colour)
    line = stripe > 0.2
    assert line.sum() > 500
    assert mask[line].mean() > 0.99  # the line is masked...
    assert mask.mean() < 4.0 * (stripe > 0.05).mean() + 0.005  # ...and little else
    assert not laser_line_mask(table_scene.frame(0), "red").any()  # no line, no mask
    # no valid vector next to the line, on the world grid either
    heights = _truth_heights(sc)
    field, sv, X, Y = _measure(sc, frame, sc.frame(1), heights)
    near = np.abs(Y - sc.rig.laser_plane.d) < 3.0
    assert near.any() and not sv.valid[near].any()
    assert field.masked.any() and sv.valid.mean() > 0.4


@pytest.fixture(scope="module")
def white(table_scene):
    """The table scene under a white laser, ten frames."""
    sc = dataclasses.replace(table_scene, laser=True, rig=dataclasses.replace(table_scene.rig, laser_colour="white"))
    return sc, sc.frames(10)


def test_white_laser_line_is_masked_from_the_minimum_of_frames(white, table_scene):
    """Black-and-white grains under a white laser: one frame cannot tell the line from white grains, nine can."""
    sc, frames = white
    frames = frames[:9]
    stripe = sc.stripe()
    mask = laser_line_mask(frames, "white")
    assert mask[stripe > 0.2].mean() > 0.99
    assert mask.mean() < 2.0 * (stripe > 0.05).mean() + 0.005
    assert laser_line_mask(frames[0], "white").mean() > 0.2  # a single frame: the white grains too
    assert not laser_line_mask(table_scene.frames(9), "white").any()  # no line, no mask


def test_blade_mask_is_what_lies_at_x_below_the_margin(table_scene):
    cam = table_scene.camera
    m = blade_mask(cam, HeightGrid.flat(), margin_mm=2.0)
    W, H = cam.image_size
    rng = np.random.default_rng(SEED)
    uv = np.column_stack([rng.uniform(0, W - 1, 400), rng.uniform(0, H - 1, 400)])
    o, D = pixel_rays(cam, uv)
    P = intersect_rays_plane(o, D, Plane([0, 0, 1.0], 0.0))
    far = np.abs(P[:, 0] - 2.0) > 3.0  # away from the boundary (the mask is computed every 4th pixel)
    iu, iv = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    assert np.array_equal(m[iv, iu][far], (P[:, 0] < 2.0)[far])


# ---------------------------------------------------------------------------
# world side
# ---------------------------------------------------------------------------


def _oblique_camera():
    rvec, tvec = look_at_pose([180.0, -150.0, 420.0], [90.0, 200.0, 0.0])
    return Camera([[900.0, 0, 319.5], [0, 900.0, 239.5], [0, 0, 1]], (-0.08, 0.02, 0.0, 0.0, 0.0), rvec, tvec, (640, 480))


def test_rays_meet_a_tilted_plane_where_geometry_says():
    cam = _oblique_camera()
    a, b, c = -0.45, 0.12, 30.0  # z = a x + b y + c
    xs, ys = np.arange(-200.0, 500.0, 10.0), np.arange(-200.0, 700.0, 10.0)
    X, Y = np.meshgrid(xs, ys)
    grid = HeightGrid(xs, ys, a * X + b * Y + c)  # bilinear: exact on a plane
    plane = Plane.from_point_normal([0.0, 0.0, c], [-a, -b, 1.0])
    rng = np.random.default_rng(SEED)
    uv = np.column_stack([rng.uniform(0, 639, 500), rng.uniform(0, 479, 500)])
    o, D = pixel_rays(cam, uv)
    P = intersect_rays_plane(o, D, plane)
    inside = (P[:, 0] > xs[0]) & (P[:, 0] < xs[-1]) & (P[:, 1] > ys[0]) & (P[:, 1] < ys[-1])
    Q = pixels_to_world_on_surface(cam, uv, grid)
    np.testing.assert_allclose(Q[inside], P[inside], atol=1e-6)


def test_world_mapping_of_a_known_displacement_on_a_tilted_plane():
    """A uniform in-plane velocity on z = a x + b y + c, imaged exactly, comes back exactly."""
    cam = _oblique_camera()
    a, b, c = -0.5, 0.2, 25.0
    xs, ys = np.arange(-300.0, 600.0, 5.0), np.arange(-300.0, 800.0, 5.0)
    X, Y = np.meshgrid(xs, ys)
    grid = HeightGrid(xs, ys, a * X + b * Y + c)
    Vh = np.array([-35.0, 12.0])
    V = np.array([Vh[0], Vh[1], a * Vh[0] + b * Vh[1]])  # stays on the plane
    dt = 0.08
    cx, cy = np.arange(24.0, 616.0, 16.0), np.arange(24.0, 456.0, 16.0)
    CX, CY = np.meshgrid(cx, cy)
    centres = np.column_stack([CX.ravel(), CY.ravel()])
    # S, E on the plane with E - S = V dt and the mean of their pixels at the window centre (fixed point)
    M = pixels_to_world_on_surface(cam, centres, grid)
    for _ in range(30):
        pS, pE = project_points(cam, M - 0.5 * V * dt), project_points(cam, M + 0.5 * V * dt)
        M = M + pixels_to_world_on_surface(cam, centres, grid) - pixels_to_world_on_surface(cam, 0.5 * (pS + pE), grid)
    np.testing.assert_allclose(0.5 * (pS + pE), centres, atol=1e-9)
    d = (pE - pS).reshape(CX.shape + (2,))
    field = PivField(cx, cy, d[..., 0], d[..., 1], np.full(CX.shape, 9.0), np.ones(CX.shape, bool),
                         np.zeros(CX.shape, bool), 32, 16)
    x, y = default_world_grid(field, cam, grid, step_mm=10.0)
    sv = world_velocity(field, cam, grid, dt_s=dt, x_mm=x, y_mm=y)
    ok = sv.valid
    assert ok.sum() > 300
    np.testing.assert_allclose(sv.U_x[ok], V[0], atol=1e-6)
    np.testing.assert_allclose(sv.U_y[ok], V[1], atol=1e-6)
    np.testing.assert_allclose(sv.U_z[ok], V[2], atol=1e-6)
    np.testing.assert_allclose(sv.speed[ok], np.linalg.norm(V), atol=1e-6)
    np.testing.assert_allclose(sv.U_x_surface[ok], V[0] * np.sqrt(1 + a * a), atol=1e-5)
    np.testing.assert_allclose(sv.U_y_surface[ok], V[1] * np.sqrt(1 + b * b), atol=1e-5)


def test_nodes_hidden_behind_the_dune_are_not_valid():
    cam = _oblique_camera()  # looks along +y from y = -150
    xs, ys = np.arange(-50.0, 400.0, 2.0), np.arange(-100.0, 600.0, 2.0)
    X, Y = np.meshgrid(xs, ys)
    wall = np.where((Y > 150) & (Y < 170) & (X > 0) & (X < 250), 150.0, 0.0)
    grid = HeightGrid(xs, ys, wall)
    cx, cy = np.arange(24.0, 616.0, 16.0), np.arange(24.0, 456.0, 16.0)
    shape = (len(cy), len(cx))
    field = PivField(cx, cy, np.ones(shape), np.zeros(shape), np.full(shape, 9.0), np.ones(shape, bool), np.zeros(shape, bool), 32, 16)
    sv = world_velocity(field, cam, grid, dt_s=0.04, x_mm=np.arange(20.0, 230.0, 10.0), y_mm=np.array([185.0, 400.0]))
    assert not sv.valid[0].any()  # just behind the wall: hidden
    assert sv.valid[1].mean() > 0.8


def test_heights_from_profiles():
    x = np.linspace(0.0, 100.0, 11)
    h1 = np.tile(np.linspace(40.0, 0.0, 11), (3, 1))
    g = heights_from_profiles(x, np.array([0.0, 1.0, 2.0]), h1 * [[1.0], [2.0], [3.0]], np.full(3, 250.0), t=1.2)
    assert g(np.array([0.0]), np.array([-1e4]))[0] == pytest.approx(80.0)  # nearest in time, uniform along y
    ys = np.array([200.0, 210.0, 220.0, 200.0, 210.0, 220.0])
    hs = np.vstack([np.full(11, v) for v in (1.0, 2.0, 3.0, 10.0, 20.0, 30.0)])
    hs[4, 3] = np.nan
    hs[4, 3:6] = np.nan  # the line lost over a few grains...
    hs[4, 5] = 26.0
    hs[5, 8:] = np.nan  # ... and beyond the dune's front
    g = heights_from_profiles(x, np.arange(6.0), hs, ys, t=4.0)  # the second sweep
    assert g(np.array([80.0, 80.0, 80.0]), np.array([205.0, 230.0, 215.0])).tolist() == pytest.approx([15.0, 0.0, 10.0])
    assert g(np.array([30.0, 40.0]), np.array([210.0, 210.0])).tolist() == pytest.approx([22.0, 24.0])  # bridged along x
    assert g(np.array([90.0]), np.array([220.0]))[0] == 0.0  # NaN beyond the last seen point counts as the layer


def test_measured_surface_is_averaged_over_the_windows_footprint():
    x = np.arange(0.0, 200.0, 1.0)
    rng = np.random.default_rng(SEED)
    ramp = 50.0 - 0.4 * x
    g = HeightGrid(x, np.array([250.0]), ramp + rng.normal(0.0, 0.3, len(x)))
    s = g.smoothed(16.0)
    inner = (x > 10) & (x < 190)
    assert np.std((s.h[0] - ramp)[inner]) < 0.3 / np.sqrt(16) * 1.5  # the noise averaged over 16 samples...
    assert abs(np.mean((s.h[0] - ramp)[inner])) < 0.05  # ... a linear surface kept
    assert g.smoothed(1.0) is g and HeightGrid.flat().smoothed(20.0).h.tolist() == [[0.0, 0.0]]


# ---------------------------------------------------------------------------
# accuracy on the virtual rig
# ---------------------------------------------------------------------------


def test_rigid_rotation_speed_error_below_2_percent_of_the_table_speed(table_scene, table_pair):
    sc = table_scene
    field, sv, X, Y = _measure(sc, *table_pair, _truth_heights(sc))
    Ut, Vt = sc.velocity(X, Y)
    ok = sv.valid
    U0 = sc.table_speed_mm_s
    assert ok.sum() > 500
    err = np.hypot(sv.U_x - Ut, sv.U_y - Vt)[ok] / U0
    speed_err = np.abs(np.hypot(sv.U_x, sv.U_y) - np.hypot(Ut, Vt))[ok] / U0
    assert np.sqrt(np.mean(err**2)) < 0.02
    assert np.sqrt(np.mean(speed_err**2)) < 0.02
    assert abs(np.mean((sv.U_x - Ut)[ok])) / U0 < 0.005 and abs(np.mean((sv.U_y - Vt)[ok])) / U0 < 0.005
    # U_x varies linearly with the radius: the fitted slope is -Omega
    slope = np.polyfit(Y[ok], sv.U_x[ok], 1)[0]
    assert slope == pytest.approx(-sc.table.omega_rad_s, rel=0.02)
    # the visible, unmasked table in front of the blade is measured (>= 85 % of its nodes)
    seen = np.isfinite(sv.U_x) & (X > 10)
    assert ok[seen].mean() > 0.85


def test_lateral_component_of_the_avalanche_is_recovered(avalanche):
    sc, fa, fb = avalanche
    field, sv, X, Y = _measure(sc, fa, fb, _truth_heights(sc))
    ok = sv.valid
    U0 = sc.table_speed_mm_s
    ua, va = sc.flow.excess_velocity(X, Y)
    assert sc.flow.lateral_mm_s == pytest.approx(0.1 * U0)
    lateral = sv.U_y - sc.table.velocity(X, Y)[1]  # what the table does not explain
    core = ok & (va >= 0.9 * sc.flow.lateral_mm_s)
    assert core.sum() >= 15
    assert (lateral[core] > 0).mean() >= 0.95
    assert lateral[core].mean() == pytest.approx(va[core].mean(), rel=0.15)
    # the avalanche down the slope too, and the whole field to 2 % of the table speed (RMS)
    Ut, Vt = sc.velocity(X, Y)
    fast = ok & (ua >= 0.8 * sc.flow.avalanche_mm_s)
    assert (sv.U_x - sc.table.velocity(X, Y)[0])[fast].mean() == pytest.approx(ua[fast].mean(), rel=0.15)
    assert np.sqrt(np.mean((np.hypot(sv.U_x - Ut, sv.U_y - Vt)[ok] / U0) ** 2)) < 0.02


# ---------------------------------------------------------------------------
# file, figure, command line
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, table_scene, table_pair):
    """Three frames of the table scene, its rig and one laser profile of the dune."""
    d = tmp_path_factory.mktemp("piv")
    sc = table_scene
    frames = [*table_pair, sc.frame(2)]
    (d / "frames").mkdir()
    for k, f in enumerate(frames):
        assert cv2.imwrite(str(d / "frames" / f"frame_{k:03d}.png"), f)
    save_rig(sc.rig, d / "rig.json")
    x = np.arange(0.0, 300.5, 0.5)
    y0 = sc.rig.laser_plane.d
    h = sc.height(x, np.full_like(x, y0))
    write_profiles(d / "profiles.h5", ProfileSet(x, np.array([0.0, 0.04, 0.08]), np.tile(h, (3, 1)), np.full(3, y0),
                                                 np.full((3, len(x)), 100.0), {"source": "synthetic"}))
    return d


def test_cli_writes_piv_h5_that_opens_in_xarray_with_units(run_dir, table_scene, capsys):
    out = run_dir / "piv.h5"
    rc = main(["piv", str(run_dir / "frames"), "--rig", str(run_dir / "rig.json"), "--fps", "25", "--profiles", str(run_dir / "profiles.h5"),
               "--plot", str(run_dir / "piv.png"), "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert "2 pairs" in capsys.readouterr().err
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        assert ds["U_x"].dims == ("time", "y", "x") and ds.sizes["time"] == 2
        for name in ("U_x", "U_y", "speed", "valid"):
            assert name in ds
        assert ds["valid"].dtype == bool
        for name, var in ds.variables.items():
            if var.dtype.kind == "f":
                assert var.attrs["units"] == PIV_VARIABLES[name][0] and var.attrs["long_name"], name
        assert ds["U_x"].attrs["units"] == "mm s-1" and ds["x"].attrs["units"] == "mm" and ds["time"].attrs["units"] == "s"
        assert (ds.attrs["window_px"], ds.attrs["overlap_px"], ds.attrs["dt_frames"]) == (32, 16, 1)
        assert ds.attrs["rig_sha256"] == hashlib.sha256((run_dir / "rig.json").read_bytes()).hexdigest()
        assert len(ds.attrs["source_sha256"]) == 64 and ds.attrs["command"].startswith("profilometry piv ")
        assert "uniform along y" in ds.attrs["surface_from"]
        assert ds.attrs["predictor"].startswith("the previous pair's field")
        np.testing.assert_allclose(ds["time"], [0.02, 0.06])
        np.testing.assert_allclose(ds["dt"], 0.04)
    # the heights from the one profile are the dune's: the field is as accurate as with the truth
    ps = read_piv(out)
    X, Y = np.meshgrid(ps.x, ps.y)
    Ut, Vt = table_scene.velocity(X, Y)
    ok = ps.valid[0]
    err = np.hypot(ps.U_x[0] - Ut, ps.U_y[0] - Vt)[ok] / table_scene.table_speed_mm_s
    assert ok.sum() > 500 and np.sqrt(np.mean(err**2)) < 0.02
    assert np.nanmax(ps.h) > 40.0  # the dune was used
    png = (run_dir / "piv.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000


def test_the_previous_field_as_predictor_is_as_accurate(table_scene, table_pair):
    sc = table_scene
    heights = _truth_heights(sc)
    mask = blade_mask(sc.camera, heights)
    fa, fb = (grey_for_piv(f) for f in table_pair)
    fc = grey_for_piv(sc.frame(2))
    first = piv_pair(fa, fb, mask=mask)
    again = piv_pair(fb, fc, mask=mask)
    reused = piv_pair(fb, fc, mask=mask, passes=2, predictor=first)  # one deformed pass
    errs = []
    for f in (again, reused):
        x, y = default_world_grid(f, sc.camera, heights, step_mm=9.0)
        sv = world_velocity(f, sc.camera, heights, dt_s=1.0 / sc.fps, x_mm=x, y_mm=y)
        X, Y = np.meshgrid(x, y)
        Ut, Vt = sc.velocity(X, Y)
        errs.append(np.sqrt(np.mean((np.hypot(sv.U_x - Ut, sv.U_y - Vt)[sv.valid] / sc.table_speed_mm_s) ** 2)))
    assert errs[1] < 0.02 and errs[1] < 1.2 * errs[0]
    with pytest.raises(ParameterError, match="passes"):
        piv_pair(fb, fc, passes=1, predictor=first)
    # a predictor that is wrong from window to window leaves many outliers (the driver then starts afresh)
    rng = np.random.default_rng(SEED)
    wrong = dataclasses.replace(first, u=first.u + rng.normal(0.0, 6.0, first.u.shape), v=first.v + rng.normal(0.0, 6.0, first.v.shape))
    bad = piv_pair(fb, fc, mask=mask, passes=2, predictor=wrong)
    assert bad.valid[~bad.masked].mean() < 1.0 - REUSE_MAX_INVALID


def test_driver_is_one_call_with_every_option(run_dir):
    p = piv_from_files(run_dir / "frames", run_dir / "rig.json", fps=25.0, window_px=24, overlap_px=12, dt_frames=2, passes=2,
                       x_range=(0.0, 150.0), y_range=(100.0, 300.0), step_mm=10.0, reuse=False, out=run_dir / "b.h5", quiet=True)
    ps = read_piv(p)
    assert len(ps.time) == 1 and ps.dt[0] == pytest.approx(0.08) and ps.frame.tolist() == [0]
    assert ps.x[0] == 0.0 and ps.x[-1] == 150.0 and ps.y[0] == 100.0 and ps.y[-1] == 300.0
    assert ps.attrs["window_px"] == 24 and ps.attrs["dt_frames"] == 2 and ps.attrs["surface_from"].startswith("none")
    assert ps.attrs["predictor"] == "each pair afresh (2 passes)"
    assert json.loads(ps.attrs["rig"])["format"] == "profilometry-rig/1"


@pytest.mark.parametrize(
    "extra, flag",
    [
        (["--window", "4"], "--window"),
        (["--window", "32", "--overlap", "40"], "--overlap"),
        (["--dt-frames", "0"], "--dt-frames"),
        (["--passes", "0"], "--passes"),
        (["--fps", "-1"], "--fps"),
        (["--x-range", "5"], "--x-range"),
        (["--y-range", "9,3"], "--y-range"),
        (["--step", "0"], "--step"),
        (["--count", "0"], "--count"),
        (["--window", "4000"], "--window"),
        (["--profiles", "a.h5", "--surface", "b.h5"], "--surface"),
        (["--profiles", "missing.h5"], "missing.h5"),
    ],
)
def test_cli_bad_options_are_exit_2_with_one_line(run_dir, capsys, extra, flag):
    out = run_dir / "bad.h5"
    rc = main(["piv", str(run_dir / "frames"), "--rig", str(run_dir / "rig.json"), "--fps", "25", "-o", str(out), "--quiet", *extra])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and flag in err, err
    assert not out.exists() and not list(run_dir.glob(".bad.h5*"))


def test_cli_needs_a_frame_rate_for_images_and_a_rig(run_dir, capsys):
    assert main(["piv", str(run_dir / "frames"), "--rig", str(run_dir / "rig.json"), "-o", str(run_dir / "c.h5")]) == 2
    assert "--fps" in capsys.readouterr().err
    assert main(["piv", str(run_dir / "frames"), "--rig", str(run_dir / "nope.json"), "--fps", "25", "-o", str(run_dir / "c.h5")]) == 2
    assert "nope.json" in capsys.readouterr().err


def test_white_laser_run(white, tmp_path):
    sc, frames = white
    for k, f in enumerate(frames):
        assert cv2.imwrite(str(tmp_path / f"f{k:02d}.png"), f)
    save_rig(sc.rig, tmp_path / "rig.json")
    x = np.arange(0.0, 300.5, 0.5)
    h = sc.height(x, np.full_like(x, sc.rig.laser_plane.d))
    write_profiles(tmp_path / "p.h5", ProfileSet(x, [0.0], h[None], [sc.rig.laser_plane.d], np.full((1, len(x)), 100.0)))
    ps = read_piv(piv_from_files(tmp_path, tmp_path / "rig.json", fps=25.0, profiles=tmp_path / "p.h5", count=2,
                                 out=tmp_path / "w.h5", quiet=True))
    X, Y = np.meshgrid(ps.x, ps.y)
    Ut, Vt = sc.velocity(X, Y)
    for k in range(2):
        ok = ps.valid[k]
        assert not ok[np.abs(Y - sc.rig.laser_plane.d) < 3.0].any()
        assert np.sqrt(np.mean((np.hypot(ps.U_x[k] - Ut, ps.U_y[k] - Vt)[ok] / sc.table_speed_mm_s) ** 2)) < 0.02


def test_surface_file_gives_the_heights(run_dir, table_scene):
    xs, ys = np.arange(-10.0, 320.0, 1.0), np.arange(0.0, 620.0, 2.0)
    h = table_scene.height_grid(xs, ys)[None]
    write_dataset(run_dir / "surface.h5", Dataset(coords={"x": xs, "y": ys, "sweep": np.arange(1)},
                                                 data_vars={"h": (("sweep", "y", "x"), h), "time": (("sweep",), np.zeros(1))},
                                                 attrs={"format": "profilometry-surface/1"},
                                                 var_attrs=described({"x": ("mm", "x"), "y": ("mm", "y"), "h": ("mm", "height"),
                                                                      "time": ("s", "time")})))
    p = piv_from_files(run_dir / "frames", run_dir / "rig.json", fps=25.0, surface=run_dir / "surface.h5", count=1, out=run_dir / "s.h5", quiet=True)
    ps = read_piv(p)
    X, Y = np.meshgrid(ps.x, ps.y)
    np.testing.assert_allclose(ps.h[0], table_scene.height(X, Y), atol=0.05)
    assert "sweep nearest in time" in ps.attrs["surface_from"]


def test_figure_is_a_matplotlib_figure_on_agg(run_dir, tmp_path):
    ps = read_piv(piv_from_files(run_dir / "frames", run_dir / "rig.json", fps=25.0, count=1, out=tmp_path / "p.h5", quiet=True))
    fig = piv_plots.piv_figure(ps, ys=[150.0, 200.0, 300.0], surface=True)
    assert len(fig.axes) >= 3 and type(fig).__name__ == "Figure"
    p = save_figure(fig, tmp_path / "f.png")
    assert p.read_bytes()[:4] == b"\x89PNG"
    src = Path(piv_plots.__file__).read_text()
    assert "pyplot" not in src and not re.search(r"\bshow\(", src)
    with pytest.raises(ParameterError, match="time_index"):
        piv_plots.mean_field(ps, "U_x", time_index=99)


def test_docstring_examples_run():
    for module in (piv_pair_module, piv_world_module, flow):
        res = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert res.failed == 0
    assert doctest.testmod(piv_pair_module).attempted + doctest.testmod(piv_world_module).attempted >= 2


def test_heights_from_profiles_hold_the_first_seen_height_over_the_blind_strip_at_the_blade():
    """The strip the extraction leaves unmeasured at the blade is dune, not the layer: no cliff beside the blade."""
    x = np.arange(-2.0, 40.0, 1.0)
    h = np.clip(40.0 - x, 0.0, None)
    h[(x >= -2) & (x < 4)] = np.nan  # behind the blade and the blind strip
    h[x > 35] = np.nan  # beyond the last seen point
    grid = heights_from_profiles(x, np.array([0.0]), h[None, :], np.array([100.0]), t=0.0)
    at = grid(np.array([-1.0, 0.0, 2.0, 4.0, 10.0, 38.0]), np.full(6, 100.0))
    np.testing.assert_allclose(at, [0.0, 36.0, 36.0, 36.0, 30.0, 0.0])


def test_fields_are_written_as_they_come_and_an_interrupted_run_resumes(run_dir, monkeypatch):
    """The writer gets every pair's field when it is computed; a run stopped after its first pair resumes to the same file."""
    from profilometry.analysis.piv import driver
    from profilometry.io.piv import PivWriter

    kw = dict(fps=25.0, profiles=run_dir / "profiles.h5", quiet=True)
    whole = read_piv(piv_from_files(run_dir / "frames", run_dir / "rig.json", out=run_dir / "whole.h5", **kw))
    out = run_dir / "resumed.h5"
    put = PivWriter.put

    def put_then_stop(self, field, *, time, frame):
        put(self, field, time=time, frame=frame)
        self.flush()  # what a chunk does: the pair is on disk
        if frame == 0:
            raise KeyboardInterrupt

    monkeypatch.setattr(PivWriter, "put", put_then_stop)
    with pytest.raises(KeyboardInterrupt):
        driver.compute_piv(run_dir / "frames", run_dir / "rig.json", out=out, **kw)
    monkeypatch.setattr(PivWriter, "put", put)
    partial = out.with_name(out.name + ".partial")
    assert not out.exists() and partial.exists()
    with pytest.raises(ParameterError, match="resume"):  # other options: not the same run
        driver.compute_piv(run_dir / "frames", run_dir / "rig.json", out=out, window_px=24, overlap_px=12, resume=True, **kw)
    res = driver.compute_piv(run_dir / "frames", run_dir / "rig.json", out=out, resume=True, **kw)
    assert res.resumed == 1 and res.pairs == 2 and not partial.exists()
    ps = res.piv
    assert ps.frame.tolist() == whole.frame.tolist() == [0, 1]
    np.testing.assert_allclose(ps.time, whole.time)
    np.testing.assert_array_equal(ps.x, whole.x)
    np.testing.assert_allclose(ps.U_x[0], whole.U_x[0], equal_nan=True)  # the pair written before the stop
    ok = ps.valid[1] & whole.valid[1]  # the pair after the resume, computed afresh (the whole run refined the previous field)
    diff = np.hypot(ps.U_x[1] - whole.U_x[1], ps.U_y[1] - whole.U_y[1])[ok] / np.median(whole.speed[1][ok])
    assert ok.sum() > 500 and np.median(diff) < 0.01 and np.percentile(diff, 99) < 0.05


@pytest.fixture(scope="module")
def turning_table():
    """A flat table of 2 mm black-and-white grains (about 10 px) turning under a camera looking down, 6-24 px per frame."""
    return flow.rotating_table_scene(H_mm=0.0, omega_rad_s=0.35, width=1024, height=768, focal_px=2400.0,
                                     camera_centre=[110.0, 160.0, 500.0], camera_target=[130.0, 160.0, 0.0], grain_mm=2.0,
                                     supersample=1, seed=SEED)


def test_large_displacements_of_a_turning_table_keep_their_vectors(turning_table, tmp_path, capsys):
    """`profilometry piv` with its defaults, 6-24 px per frame on grains of 10 px: >= 90 % of the nodes valid, median error <= 1 %.

    (Before the predictor on four-times windows and the signal to noise taken outside the peak's own lobe: 40 % valid.)
    """
    sc = turning_table
    sc.write_frames(tmp_path / "frames", 3)
    save_rig(sc.rig, tmp_path / "rig.json")
    out = tmp_path / "piv.h5"
    assert main(["piv", str(tmp_path / "frames"), "--rig", str(tmp_path / "rig.json"), "--fps", "25", "-o", str(out), "--quiet"]) == 0, \
        capsys.readouterr().err
    ps = read_piv(out)
    X, Y = np.meshgrid(ps.x, ps.y)
    Ut, Vt = sc.velocity(X, Y)
    # the true image displacement of every node over one frame: 6 to 24 px
    P = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    Q = np.column_stack([X.ravel() + Ut.ravel() / sc.fps, Y.ravel() + Vt.ravel() / sc.fps, np.zeros(X.size)])
    seen = np.isfinite(ps.U_x[0])
    px = np.hypot(*(project_points(sc.camera, Q) - project_points(sc.camera, P)).T).reshape(X.shape)[seen]
    assert px.min() < 8.0 and px.max() > 20.0 and seen.mean() > 0.9
    for k in range(len(ps.time)):
        ok = ps.valid[k]
        err = np.hypot(ps.U_x[k] - Ut, ps.U_y[k] - Vt)[ok] / sc.table_speed_mm_s
        assert ok[seen].mean() >= 0.9 and ok.mean() >= 0.85, (k, ok[seen].mean(), ok.mean())
        assert np.median(err) <= 0.01, (k, np.median(err))
