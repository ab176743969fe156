"""Pure input builders of the DEM (no LAMMPS)."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from models.dem import inputs as I
from models.dem.params import DELTA, ContactParams, SlotParams, collision_time


def test_delta_and_time_step():
    assert DELTA == pytest.approx(3 * (2 + math.sqrt(3)) / 5)
    c = ContactParams()
    assert c.dt == pytest.approx(0.1 * math.pi * math.sqrt(0.5 / c.k_n))
    assert c.dt == pytest.approx(0.1 * collision_time(c.k_n))
    assert 0 < c.restitution < 1e-6 and c.mu == 0.3


def test_grids_spacing_and_faces():
    p = SlotParams(nx=20, ny=3)
    box = I.slot_box(p)
    base = I.base_grid(box)
    assert base.shape == (20 * 3, 3)
    assert np.allclose(base[:, 2], -1.0)  # top of the base plane at z = 0
    xs = np.unique(np.round(base[:, 0], 9))
    assert np.allclose(np.diff(xs), DELTA)
    # periodic: the wrap-around gap equals the spacing
    assert (xs[0] - box[0]) + (box[1] - xs[-1]) == pytest.approx(DELTA)
    blade = I.blade_grid(box, bottom=20.0, top=60.0)
    assert np.allclose(blade[:, 0], -1.0)  # blade face at x = 0
    assert blade[:, 2].min() == pytest.approx(21.0)
    assert blade[:, 2].max() <= 60.0
    assert np.allclose(np.diff(np.unique(np.round(blade[:, 2], 9))), DELTA)
    with pytest.raises(ValueError, match="multiples"):
        I.base_grid(I.Box(0, 10, 0, 10, 0, 10))


@pytest.mark.parametrize("layer", [True, False])
def test_initial_positions_do_not_overlap(layer):
    p = SlotParams(nx=20, ny=3, particles=600, behind=4, layer=layer, gap=6.0, blade_height=60.0)
    box = I.slot_box(p)
    mob = I.initial_positions(p)
    assert mob.shape == (600, 3)
    walls = np.vstack([I.base_grid(box), I.blade_grid(box, bottom=p.gap if layer else 0.0, top=p.blade_height)])
    L = np.array([box[1] - box[0], box[3] - box[2], 1e6])
    shifted = mob - np.array([box[0], box[2], box[4]])
    wshift = walls - np.array([box[0], box[2], box[4]])
    tree = cKDTree(np.vstack([shifted, wshift]), boxsize=L)
    pairs = tree.query_pairs(2.0)
    assert not pairs, f"{len(pairs)} overlapping pairs"
    assert (mob[:, 2] > 0.9).all()
    if not layer:
        assert (mob[:, 0] > 0).all()  # nothing behind a blade that reaches the plane
    # the wedge: more material near the blade than far from it
    near = ((mob[:, 0] > 0) & (mob[:, 0] < 10)).sum()
    far = (mob[:, 0] > box[1] - 10).sum()
    assert near > far


def test_initial_positions_too_many():
    p = SlotParams(nx=10, ny=1, particles=100000, behind=2, blade_height=30.0)
    with pytest.raises(ValueError, match="particles"):
        I.initial_positions(p)


def test_data_file_text_counts():
    box = I.Box(0, 10, 0, 10, -2, 10)
    text = I.data_file_text(box, {1: np.zeros((3, 3)) + 5, 2: np.ones((2, 3))}, velocities={1: np.ones((3, 3))})
    lines = text.splitlines()
    assert "5 atoms" in lines and "2 atom types" in lines
    i = lines.index("Atoms # sphere")
    atoms = [ln.split() for ln in lines[i + 2:i + 7]]
    assert [a[1] for a in atoms] == ["1", "1", "1", "2", "2"]
    assert all(a[2] == "2" for a in atoms)  # diameter 2
    assert float(atoms[0][3]) * 4 / 3 * math.pi == pytest.approx(1.0)  # mass 1
    assert "Velocities" in lines
    assert len(lines) - lines.index("Velocities") - 2 == 5  # every atom


def test_slot_input_text_contract():
    p = SlotParams(speed=2.5)
    text = I.slot_input_text(p)
    lines = text.splitlines()
    assert "comm_modify vel yes" in lines
    assert sum(ln.split()[:1] == ["fix"] and "freeze" in ln.split()[3:4] for ln in lines) == 1
    i_set = next(k for k, ln in enumerate(lines) if " setforce " in ln)
    i_frz = next(k for k, ln in enumerate(lines) if " freeze" in ln)
    assert i_set < i_frz and "blade" in lines[i_set]
    move = next(ln for ln in lines if " move linear " in ln)
    assert move.endswith("units box") and "-2.5 0 0" in move
    ps = next(ln for ln in lines if ln.startswith("pair_style"))
    g = p.contact.gamma_n()
    assert ps == f"pair_style gran/hooke 20000 NULL {g:.10g} {g:.10g} 0.3 1"  # the default kernel
    assert 390 < g < 400  # 99.4 % of critical damping between two grains (m_eff = 1/2, k_n = 2e4)
    lines_g = I.slot_input_text(p.replace(contact=ContactParams(style="granular"))).splitlines()
    pc = next(ln for ln in lines_g if ln.startswith("pair_coeff"))
    assert "pair_style granular" in lines_g
    assert "hooke 20000 1e-12" in pc and "linear_nohistory 1 0.3" in pc and "coeff_restitution" in pc
    assert f"run {p.steps} upto" in lines
    resumed = I.slot_input_text(p, restart_file="r.a", reset_time=True, tiled=True, balance_every=100)
    assert "read_restart r.a" in resumed and "reset_timestep 0" in resumed and "comm_style tiled" in resumed
    assert "balance 100" in resumed
    # a new speed gets a new fix move (no jump of the base), a resumed run keeps its ID
    assert move.split()[1] != next(ln for ln in resumed.splitlines() if " move " in ln).split()[1]
    with pytest.raises(ValueError, match="speed"):
        I.slot_input_text(p.replace(speed=0.0))


def test_half_cone_and_replicate():
    rng = np.random.default_rng(0)
    pos = np.column_stack([rng.uniform(0, 40, 2000), rng.uniform(0, 10, 2000), rng.uniform(1, 30, 2000)])
    big = I.replicate_y(pos, 10.0, 4)
    assert big.shape == (8000, 3) and big[:, 1].max() <= 40
    x = np.linspace(0, 40, 41)
    h = np.clip(30 - x, 5, None)
    keep = I.half_cone_clip(big, x, h, 5.0, y_centre=20.0)
    rho = np.hypot(big[:, 0], big[:, 1] - 20)
    assert (big[keep, 2] <= np.maximum(30 - rho[keep], 5) - 1 + 1e-9).all()
    assert (big[~keep, 2] > np.maximum(30 - rho[~keep], 5) - 1).all()


def test_params_round_trip_and_legacy_style():
    p = SlotParams(speed=2.0, contact=ContactParams(style="gran/hooke"))
    assert SlotParams.from_dict(p.as_dict()) == p
    legacy = p.as_dict()
    del legacy["contact"]["style"]  # a params.json written before the style was a parameter
    assert SlotParams.from_dict(legacy).contact.style == "granular"
