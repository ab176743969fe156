"""The surface h(x, y) of traverse sweeps, its volume and the mass check (issue 15, points 4 and 5)."""

import numpy as np
import pytest
import xarray as xr

from profilometry.analysis.surface import cross_section_areas, grid_sweep, mass_check, surface_from_profiles, surface_volume
from profilometry.app.cli import main
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.materials import get_material
from profilometry.io.profiles import write_profiles
from profilometry.io.surface import SURFACE_VARIABLES, read_surface, write_surface
from profilometry.plots.surface import plot_surface
from profilometry.synthetic.dune import DuneModel, synthetic_profiles, traverse_frames


def sweep_experiment(seed, *, y_start=60.0, y_end=700.0, n_sweeps=3, **kw):
    m = DuneModel(**kw)
    t, y = traverse_frames(12.0, y_start=y_start, y_end=y_end, speed_mm_s=250.0, fps=100.0, n_sweeps=n_sweeps, pause_s=10.0)
    ps = synthetic_profiles(m, t, y, noise_mm=0.3, dropout_fraction=0.2, rng=np.random.default_rng(seed))
    return m, ps


@pytest.fixture(scope="module")
def whole():
    m, ps = sweep_experiment(3)
    return m, ps, surface_from_profiles(ps)


def _gridded_truth_volume(m, t):
    """The synthetic dune's volume at time t, integrated on a fine grid (independent of V = m / rho)."""
    x = np.linspace(0.0, 300.0, 1201)
    y = np.linspace(0.0, 1000.0, 2001)
    h = m.height(x[None, :], y[:, None], t)
    return float(np.trapezoid(np.trapezoid(h, x, axis=1), y))


@pytest.mark.parametrize("seed, kw", [(3, {}), (4, dict(material="sand", mass_g=750.0)), (5, dict(material="grit", mass_g=1500.0, r0_mm=350.0))])
def test_volume_of_a_complete_sweep_within_3_percent(seed, kw):
    m, ps = sweep_experiment(seed, **kw)
    surf = surface_from_profiles(ps)
    assert surf.complete.all()
    for k in range(len(surf.time)):
        truth = _gridded_truth_volume(m, surf.time[k])
        assert truth == pytest.approx(m.volume_mm3, rel=2e-3)  # the grid integral agrees with V = m / rho
        assert surf.volume_mm3[k] == pytest.approx(truth, rel=0.03)
    # the weighed mass lies within what table 1's densities allow for the measured volume
    assert np.all(surf.mass_loose_g <= m.mass_g) and np.all(m.mass_g <= surf.mass_compacted_g)


def test_a_sweep_that_misses_an_edge_is_partial():
    m, ps = sweep_experiment(6, y_start=60.0, y_end=300.0, n_sweeps=2)
    surf = surface_from_profiles(ps)
    assert not surf.complete.any()
    assert np.all(surf.volume_mm3 < 0.9 * m.volume_mm3)


def test_grid_sweep_leaves_gaps_unfilled():
    yf = np.array([0.0, 1.0, 2.0, 5.0, 6.0])  # a gap of three steps between 2 and 5
    hf = np.outer(yf, np.ones(5))
    hf[1, 2] = np.nan
    g = grid_sweep(yf[::-1], hf[::-1], np.arange(-1.0, 7.5, 0.5), max_gap_mm=1.5)
    yg = np.arange(-1.0, 7.5, 0.5)
    assert np.isnan(g[yg < 0]).all() and np.isnan(g[yg > 6]).all()
    assert np.isnan(g[(yg > 2) & (yg < 5)]).all()
    assert g[yg == 0.5, 0] == pytest.approx(0.5) and g[yg == 5.5, 4] == pytest.approx(5.5)
    # the blind point of frame 1 is NaN on its line and between it and its neighbours, not elsewhere
    assert np.isnan(g[(yg >= 0.5) & (yg <= 1.5), 2]).all() and g[yg == 1.0, 1] == pytest.approx(1.0)
    with pytest.raises(ParameterError, match="max_gap_mm"):
        grid_sweep(yf, hf, yg, max_gap_mm=0.0)


def test_areas_fill_the_blind_zone_and_volume_bridges_unseen_rows():
    x = np.arange(0.0, 10.5, 0.5)
    wedge = np.clip(4.0 - x, 0.0, None)  # area 8
    h = np.tile(wedge, (4, 1))
    h[:, x < 3.0] = np.nan  # blind zone
    h[1, 12:14] = np.nan  # a dropout along x
    A = cross_section_areas(x, h, np.full(4, 4.0))
    assert A == pytest.approx(8.0)
    assert surface_volume(np.arange(4.0), np.array([8.0, np.nan, 8.0, np.nan])) == pytest.approx(24.0)


def test_mass_check_from_table_1():
    ball = get_material("ballotini_1mm")
    mc = mass_check(1e6, material="ballotini")
    assert mc["mass_loose_g"] == pytest.approx(1e3 * ball.rho_loose_g_cm3)
    assert mc["mass_compacted_g"] == pytest.approx(1e3 * ball.rho_compacted_g_cm3)


def test_file_is_xarray_openable_with_units_and_reads_back(whole, tmp_path):
    _, _, surf = whole
    path = write_surface(tmp_path / "surface.h5", surf)
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        assert ds["h"].dims == ("sweep", "y", "x")
        assert ds["time"].dims == ("sweep",) and ds["volume_mm3"].dims == ("sweep",)
        for name in list(ds.data_vars) + list(ds.coords):
            assert ds[name].attrs["units"] == SURFACE_VARIABLES[name][0] and ds[name].attrs["long_name"], name
        assert list(ds.attrs["complete"]) == [1] * len(surf.time)
        assert np.isnan(ds["h"].values[0, :, 0]).all()  # the blind zone at the blade is unseen, not 0
    back = read_surface(path)
    np.testing.assert_array_equal(back.h, surf.h)
    np.testing.assert_allclose(back.volume_mm3, surf.volume_mm3)
    assert back.complete.all() and back.attrs["material"] == "ballotini_1mm"


def test_a_file_with_a_bad_complete_attribute_is_refused(whole, tmp_path):
    import h5py

    _, _, surf = whole
    path = write_surface(tmp_path / "surface.h5", surf)
    with h5py.File(path, "r+") as f:
        f.attrs["complete"] = np.array([1, 2, 0], dtype=np.int8)
    with pytest.raises(InputError, match="complete"):
        read_surface(path)


def test_figure(whole, tmp_path):
    _, _, surf = whole
    png = plot_surface(surf, tmp_path / "surface.png", title="t")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="sweeps"):
        plot_surface(surf, tmp_path / "bad.png", sweeps=[7])


def test_surface_cli(whole, tmp_path, capsys):
    m, ps, _ = whole
    prof = write_profiles(tmp_path / "profiles.h5", ps)
    out, png = tmp_path / "surface.h5", tmp_path / "surface.png"
    assert main(["surface", str(prof), "--plot", str(png), "-o", str(out)]) == 0
    assert "3 sweeps (3 complete)" in capsys.readouterr().err
    surf = read_surface(out)
    assert surf.volume_mm3 == pytest.approx(m.volume_mm3, rel=0.03) and png.is_file()
    assert main(["surface", str(prof), "--edge", "-1", "-o", str(tmp_path / "bad.h5")]) == 2
    assert "--edge" in capsys.readouterr().err and not (tmp_path / "bad.h5").exists()


def _sample_generator():
    """sample_data/make_sample_data.py as a module: the sample's camera, sheet and dune (the truth it was rendered from)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "sample_data" / "make_sample_data.py"
    spec = importlib.util.spec_from_file_location("make_sample_data", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
@pytest.mark.parametrize("t, step_mm, y_start, y_end, seed", [(10.0, 10.0, 40.0, 560.0, 7), (6.0, 8.0, 70.0, 490.0, 8)])
def test_volume_of_a_rendered_sweep_within_3_percent(t, step_mm, y_start, y_end, seed):
    """Frames rendered with the sample's camera and speckle, the laser swept across the whole dune (frozen at time t),
    extracted and gridded: the volume within 3 % of the rendered dune's (integrated on a 0.25 x 0.5 mm grid).
    Measured: -0.73 % and +0.07 %."""
    from profilometry.core.geometry import Plane
    from profilometry.core.rig import Rig
    from profilometry.core.types import ProfileSet
    from profilometry.extract.extractor import LineExtractor
    from profilometry.synthetic.laser import GrainTexture, LaserRenderer

    M = _sample_generator()
    rng = np.random.default_rng(seed)
    cam, sheet = M.rig_truth()
    dune = DuneModel(**M.DUNE)
    surf = dune.surface(t)
    renderer = LaserRenderer(cam, colour="red", stripe_fwhm_px=3.5, power=190.0, supersample=1)
    texture = GrainTexture(rng, grain_mm=1.0, contrast=0.2, mean=0.6, extent_mm=600.0, centre=(-dune.delta_mm, 0.0))
    x = np.arange(0.0, 160.0, 0.5)
    ex = LineExtractor(Rig(cam, sheet, "red"), x)
    ys = np.arange(y_start, y_end + 1e-9, step_mm)
    H, Y = [], []
    for k, yv in enumerate(ys):
        dy = yv - dune.y0_mm
        frame, _ = renderer.render(Plane(sheet.normal, sheet.d + sheet.normal[1] * dy), surf, rng=rng, x_range=(0.0, 160.0),
                                   table_angle=dune.omega_rad_s * t, texture=texture, speckle_contrast=0.5, speckle_px=1.3,
                                   ambient=30.0, ambient_gradient=(0.25, -0.2), read_noise=1.0, shot_noise=0.2, blade_height=70.0)
        if k == 0:
            ex.prepare(frame, dy)
        h, _, y_sheet = ex.process(frame, dy)
        H.append(h)
        Y.append(y_sheet)
    H = np.array(H)
    ps = ProfileSet(x, t + 0.01 * np.arange(len(ys)), H, np.array(Y), np.ones_like(H), {"material": "ballotini_1mm", "mass_g": 250.0})
    s = surface_from_profiles(ps)
    xf, yf = np.arange(0.0, 400.0, 0.25), np.arange(-200.0, 900.0, 0.5)
    Xf, Yf = np.meshgrid(xf, yf)
    truth = float(np.nansum(np.clip(surf(Xf, Yf), 0.0, None))) * 0.25 * 0.5
    assert s.complete.tolist() == [True]
    assert abs(float(s.volume_mm3[0]) / truth - 1) < 0.03, (float(s.volume_mm3[0]), truth)
