"""models.dem.evolution: the bond-order criterion on known packings, and windows over a tiny run (issue 28)."""

import itertools
import math

import numpy as np
import pytest

from models.dem import DATA_DIR
from models.dem import evolution as E
from models.dem.analysis import FieldAccumulator, slot_edges, surface_measures
from models.dem.params import ContactParams
from models.dem.parse import iter_dump
from models.dem.run import load_run_params
from profilometry.app.cli import main
from profilometry.io.dem import read_slot


def _fcc(n: int, a: float) -> np.ndarray:
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    cells = np.array(list(itertools.product(range(n), range(n), range(n))), float)
    return ((cells[:, None, :] + base[None]) * a).reshape(-1, 3) + 0.1


def test_solid_bonds_find_an_fcc_crystal_and_not_a_random_packing():
    a = 2.0 * math.sqrt(2.0)  # touching spheres of radius 1: neighbours at 2, the next shell at 2.83 (beyond 2.8)
    pos = _fcc(5, a)
    nb = E.solid_bonds(pos, box=(0.0, 5 * a, 0.0, 5 * a))
    inside = (pos[:, 2] > 2.5) & (pos[:, 2] < 5 * a - 2.5)  # z is not periodic: the faces have fewer neighbours
    assert np.all(nb[inside] == 12)
    rng = np.random.default_rng(0)
    gas = rng.uniform(0, 5 * a, size=pos.shape)
    assert np.mean(E.solid_bonds(gas, box=(0.0, 5 * a, 0.0, 5 * a)) >= E.SOLID_BONDS_MIN) < 0.05
    # the x and y periodicity: a shifted crystal is the same crystal
    moved = pos + np.array([0.37 * a, 0.81 * a, 0.0])
    np.testing.assert_array_equal(E.solid_bonds(moved, box=(0.0, 5 * a, 0.0, 5 * a)), nb)


def test_windows_of_a_tiny_run_are_the_slot_rules_on_each_window(tmp_path, capsys):
    out = tmp_path / "dem.h5"
    assert main(["dem", "slot", "--speed", "2", "--nx", "20", "--ny", "3", "--particles", "500", "--gap", "6",
                 "--blade-height", "40", "--steps", "3000", "--sample-every", "250", "-q", "-o", str(out)]) == 0
    wd = tmp_path / "dem.h5.run"
    evo = tmp_path / "evo.h5"
    assert main(["dem", "passes", "--workdir", str(wd), "--window-passes", "0.05", "-o", str(evo), "-q"]) == 0
    ds = read_slot(evo)
    p = load_run_params(wd)
    per_window = 0.05 * p.length / (p.speed * p.contact.dt)  # steps
    frames = list(iter_dump(wd / "dump.0.slot"))
    assert ds.attrs["kind"] == "evolution" and len(ds["passes"]) >= 3
    np.testing.assert_allclose(np.diff(ds["passes"]), 0.05, rtol=1e-9)
    # the second window, by hand: the frames whose step falls in it, measured by surface_measures
    k = 1
    acc = FieldAccumulator(*slot_edges(p), p.width)
    for fr in frames:
        if k * per_window <= fr.step < (k + 1) * per_window:
            acc.add(fr["x"], fr["z"])
    phi, _, _ = acc.result()
    _h, hl, _s, hs, m = surface_measures(phi, acc.x, acc.z, p)
    assert ds["frames"][k] == acc.frames and ds["master"].shape == (len(ds["passes"]), len(ds["s"]))
    np.testing.assert_allclose(ds["master"][k], hs, rtol=1e-9, equal_nan=True)
    assert ds["h_layer"][k] == pytest.approx(hl, rel=1e-9) and ds["H"][k] == pytest.approx(m["H"], rel=1e-9, nan_ok=True)
    for key in ("frozen_blade", "crystal_blade", "crystal_layer"):  # fractions (NaN where the region is empty)
        f = np.asarray(ds[key])[np.isfinite(ds[key])]
        assert np.all((f >= 0) & (f <= 1))
    assert np.isnan(np.asarray(ds["frozen_blade"])[np.asarray(ds["grains_blade"]) == 0]).all()
    assert ds.var_attrs["H"]["long_name"].startswith("depth at the blade")
    assert main(["dem", "passes", "--workdir", str(tmp_path / "none"), "-o", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err
    assert "--workdir" in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "x.h5").exists()


def test_creep_fraction_of_a_uniform_shear_is_the_depth_where_the_slip_is_below_the_cap():
    """u = g z in a flat wedge of surface 60 over a layer at 20: slip 2 g against v* = mu 0.5 D / eta_t, creeping
    below the depth D* = 2 g eta_t / (0.5 mu); the fraction is the share of the wedge's cells deeper than D*."""
    c = ContactParams()
    x, z = np.arange(1.0, 100.0, 2.0), np.arange(0.5, 80.0, 1.0)
    h = np.full(x.size, 60.0)
    eta_t = c.x_gamma_t * c.gamma_n(0.5) * 0.5
    g = 0.5 * c.mu * 15.0 / (2 * eta_t)  # D* = 15 radii
    u = np.broadcast_to(g * z, (x.size, z.size)).copy()
    got = E.creep_fraction(x, z, u, np.zeros_like(u), h, h_layer=20.0, x_tip=100.0, contact=c)
    zc = z[(z > 22.0) & (60.0 - z > 4.0)]
    assert got["creep_fraction"] == pytest.approx(np.mean(60.0 - zc > 15.0), abs=1e-12)
    assert got["slip_median"] == pytest.approx(2 * g) and 0 < got["creep_fraction"] < 1


def test_the_bundled_long_run_does_not_settle_to_one_shape():
    """docs/dem.md §5(b, c): the reduced |U_b| = 1 slot run for 17 passes (models/dem/data/evolution_layer_U1.h5):
    a crystal forms by the blade and breaks up again, theta_M wanders by more than 2 degrees, the dead zone by the
    blade stays frozen, and its master curves stay within a band far narrower than the paper-size runs' gap."""
    ds = read_slot(DATA_DIR / "evolution_layer_U1.h5")
    P = np.asarray(ds["passes"])
    m = (P > 1.0) & (np.asarray(ds["frames"]) >= 15)
    assert P.max() > 16.0 and m.sum() >= 30
    th, cb = np.asarray(ds["theta_deg"])[m], np.asarray(ds["crystal_blade"])[m]
    assert th.max() - th.min() > 2.0
    k = int(np.argmax(cb))
    assert cb[k] > 0.45 and cb[k:].min() < 0.15  # crystallised by the blade, then broken up
    assert np.all(np.asarray(ds["frozen_blade"])[m] > 0.8)
    ms = np.asarray(ds["master"])[m]
    ms = ms[:, np.isfinite(ms).all(axis=0)]  # the s range every window covers
    rms = np.sqrt(np.mean((ms - ms.mean(axis=0)) ** 2, axis=1))
    assert rms.max() < 0.05  # the paper-size runs at |U_b| = 0.5 and 2 differ by 0.14
