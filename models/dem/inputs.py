"""Pure functions that build the LAMMPS inputs of the planar bulldozer.

Nothing here runs LAMMPS or touches files: each function returns arrays or
text that :mod:`models.dem.run` writes and runs.  Coordinates are
dimensionless (radii); the blade face is x = 0, the base plane's top z = 0.

Particle types: 1 mobile, 2 base (translating at ``-speed`` along x), 3 blade
(fixed).  Base and blade share the single ``fix freeze`` (so that
``pair_style granular`` treats them as infinitely massive); the blade force is
read from a ``fix setforce`` defined *before* it (``compute group/group``
would drop friction).
"""

from __future__ import annotations

import math
import re

import numpy as np

from models.dem.params import DELTA, ContactParams, SlotParams

__all__ = [
    "MOBILE", "BASE", "BLADE", "Box", "slot_box", "base_grid", "blade_grid",
    "initial_positions", "data_file_text", "slot_input_text", "collision_input_text",
    "half_cone_clip", "replicate_y",
]

MOBILE, BASE, BLADE = 1, 2, 3
#: particle density giving mass 1 for radius 1
DENSITY = 3.0 / (4.0 * math.pi)


class Box(tuple):
    """``(xlo, xhi, ylo, yhi, zlo, zhi)`` of the simulation box (radii)."""

    __slots__ = ()

    def __new__(cls, xlo, xhi, ylo, yhi, zlo, zhi):
        return super().__new__(cls, (float(xlo), float(xhi), float(ylo), float(yhi), float(zlo), float(zhi)))


def slot_box(p: SlotParams) -> Box:
    """The periodic box of the slot: x in [-behind, nx - behind] DELTA, y in [0, ny DELTA]."""
    return Box(-p.behind * DELTA, (p.nx - p.behind) * DELTA, 0.0, p.ny * DELTA, -2.0, p.blade_height + 20.0)


def base_grid(box: Box, *, spacing: float = DELTA) -> np.ndarray:
    """Centres of the base particles: a rectangular grid at z = -1.

    Parameters
    ----------
    box : Box
        The box; its x and y lengths must be whole multiples of ``spacing``.

    Returns
    -------
    ndarray of shape (nx * ny, 3)
    """
    nx = round((box[1] - box[0]) / spacing)
    ny = round((box[3] - box[2]) / spacing)
    if abs(nx * spacing - (box[1] - box[0])) > 1e-6 or abs(ny * spacing - (box[3] - box[2])) > 1e-6:
        raise ValueError("box lengths must be whole multiples of the grid spacing")
    x = box[0] + (np.arange(nx) + 0.5) * spacing
    y = box[2] + (np.arange(ny) + 0.5) * spacing
    X, Y = np.meshgrid(x, y, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, -1.0)])


def blade_grid(box: Box, *, bottom: float, top: float, spacing: float = DELTA) -> np.ndarray:
    """Centres of the blade particles: a grid in (y, z) at x = -1 (face at x = 0).

    Parameters
    ----------
    bottom, top : float
        Heights of the blade's base and top above the plane (radii); the
        lowest particles touch ``bottom``.

    Returns
    -------
    ndarray of shape (n, 3)
    """
    ny = round((box[3] - box[2]) / spacing)
    y = box[2] + (np.arange(ny) + 0.5) * spacing
    nz = max(1, int(math.floor((top - bottom - 2.0) / spacing)) + 1)
    z = bottom + 1.0 + np.arange(nz) * spacing
    Y, Z = np.meshgrid(y, z, indexing="ij")
    return np.column_stack([np.full(Y.size, -1.0), Y.ravel(), Z.ravel()])


def initial_positions(p: SlotParams, *, spacing: float = 2.1, wedge: float = 30.0, jitter: float = 0.02) -> np.ndarray:
    """Mobile particles on a loose cubic lattice: a layer plus a wedge at the blade.

    Lattice sites are taken in order of ``z - e(x)`` with ``e(x) = wedge
    max(0, 1 - x / (2 wedge))`` (a wedge of slope 1/2 against the blade over
    a layer of uniform depth) until ``p.particles`` are placed.  Above the gap
    no particle is put behind the blade.  The packing then settles under
    gravity (packing fraction 0.45 -> ~0.6).

    Returns
    -------
    ndarray of shape (p.particles, 3)
        Centres (radii).

    Raises
    ------
    ValueError
        If the box cannot hold that many particles.
    """
    rng = np.random.default_rng(p.seed)
    box = slot_box(p)
    h = spacing / 2 + 0.02
    xs = np.arange(box[0] + h, box[1] - h + 1e-9, spacing)
    ys = np.arange(box[2] + h, box[3] - h + 1e-9, spacing)
    zs = np.arange(1.0 + h - 1.0 + 0.05, p.blade_height - 2.0, spacing)
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    X, Y, Z = X.ravel(), Y.ravel(), Z.ravel()
    bottom = p.gap if p.layer else 0.0
    near_blade = np.abs(X + 1.0) < 2.0 + h
    keep = ~(near_blade & (Z > bottom - h))
    if p.layer:
        keep &= ~((X < -1.0) & (Z > bottom - h))
    else:
        keep &= ~(X < -1.0)
    X, Y, Z = X[keep], Y[keep], Z[keep]
    if X.size < p.particles:
        raise ValueError(f"particles: the box holds at most {X.size} particles at this spacing, got {p.particles}")
    excess = wedge * np.clip(1.0 - X / (2.0 * wedge), 0.0, 1.0) * (X > 0)
    order = np.lexsort((rng.random(X.size), Z - excess))[: p.particles]
    pos = np.column_stack([X[order], Y[order], Z[order]])
    pos += rng.uniform(-jitter, jitter, size=pos.shape)
    return pos


def data_file_text(box: Box, positions: dict[int, np.ndarray], *, velocities: dict[int, np.ndarray] | None = None,
                   title: str = "profilometry DEM") -> str:
    """A LAMMPS data file (``atom_style sphere``) for particles of radius 1, mass 1.

    Parameters
    ----------
    box : Box
    positions : dict of int to ndarray of shape (n, 3)
        Centres per particle type.
    velocities : dict of int to ndarray of shape (n, 3), optional
        Velocities per type (others are zero; the section then lists every atom).

    Returns
    -------
    str
    """
    lines = [f"# {title}", "", f"{sum(len(v) for v in positions.values())} atoms", f"{max(positions)} atom types", ""]
    lines += [f"{box[0]:.10g} {box[1]:.10g} xlo xhi", f"{box[2]:.10g} {box[3]:.10g} ylo yhi", f"{box[4]:.10g} {box[5]:.10g} zlo zhi", ""]
    lines += ["Atoms # sphere", ""]
    ident = 1
    vel_lines = []
    for t in sorted(positions):
        arr = np.asarray(positions[t], dtype=float).reshape(-1, 3)
        vel = None if velocities is None or t not in velocities else np.asarray(velocities[t], float).reshape(-1, 3)
        for k, (x, y, z) in enumerate(arr):
            lines.append(f"{ident} {t} 2 {DENSITY:.12g} {x:.8f} {y:.8f} {z:.8f}")
            if velocities is not None:  # LAMMPS wants a line for every atom
                v = vel[k] if vel is not None else (0.0, 0.0, 0.0)
                vel_lines.append(f"{ident} {v[0]:.8g} {v[1]:.8g} {v[2]:.8g} 0 0 0")
            ident += 1
    if vel_lines:
        lines += ["", "Velocities", ""] + vel_lines
    return "\n".join(lines) + "\n"


def _contact_lines(c: ContactParams) -> list[str]:
    if c.style == "gran/hooke/history":  # k_t NULL: LAMMPS' 2/7 k_n
        g = c.gamma_n()
        return [
            f"pair_style gran/hooke/history {c.k_n:.10g} NULL {g:.10g} {c.x_gamma_t * g:.10g} {c.mu:.10g} 1",
            "pair_coeff * *",
            f"timestep {c.dt:.10g}",
        ]
    if c.style == "gran/hooke":
        g = c.gamma_n()
        return [
            f"pair_style gran/hooke {c.k_n:.10g} NULL {g:.10g} {c.x_gamma_t * g:.10g} {c.mu:.10g} 1",
            "pair_coeff * *",
            f"timestep {c.dt:.10g}",
        ]
    return [
        "pair_style granular",
        f"pair_coeff * * hooke {c.k_n:.10g} {c.restitution:.10g} tangential linear_nohistory {c.x_gamma_t:.10g} {c.mu:.10g} damping coeff_restitution",
        f"timestep {c.dt:.10g}",
    ]


def _move_id(speed: float) -> str:
    # one fix ID per speed: a resumed run continues its fix move, a new speed starts a new one
    return "bmove_" + re.sub(r"[^0-9a-zA-Z]", "_", f"{speed:.6g}")


def slot_input_text(p: SlotParams, *, data_file: str = "slot.data", restart_file: str | None = None,
                    dump_file: str = "dump.slot", series_file: str = "series.txt",
                    restart_prefix: str = "restart.slot", restart_every: int | None = None,
                    dump: bool = True, tiled: bool = False, balance_every: int = 0,
                    reset_time: bool = False, settle: bool = False) -> str:
    """The LAMMPS input of a slot run (fresh from ``data_file`` or resumed from ``restart_file``).

    Outputs: every ``p.sample_every`` steps one line in ``series_file`` (step,
    block averages of the blade force ``F_x F_y F_z`` and of the sum of the
    mobile particles' ``vx``) and one frame of the mobile particles
    (``id x y z vx vz``) in ``dump_file``; restart files
    ``{restart_prefix}.{a,b}`` every ``restart_every`` steps and
    ``{restart_prefix}.final`` at the end.

    Parameters
    ----------
    p : SlotParams
    reset_time : bool
        After ``read_restart`` of another run, reset the clock to 0 (the base
        then starts from where it is, at the new speed).
    tiled : bool
        ``comm_style tiled`` with recursive-bisection ``fix balance`` every
        ``balance_every`` steps (for several MPI ranks).
    settle : bool
        The settling stage: the base does not move (no ``fix move``), no dump;
        the grains fall and pack under gravity for ``p.steps`` steps, then
        ``{restart_prefix}.final`` is written (the evolved state the run starts from).

    Returns
    -------
    str
    """
    p.validate()
    c = p.contact
    restart_every = restart_every or max(p.sample_every, (p.steps // 10) // p.sample_every * p.sample_every)
    n = p.sample_every
    L = [
        "# planar bulldozer, narrow slot (profilometry models.dem); dimensionless: r = m = g = 1",
        "units lj", "atom_style sphere", "dimension 3", "boundary p p m", "newton off",
        "comm_modify vel yes",
    ]
    if tiled:
        L.append("comm_style tiled")
    if restart_file:
        L.append(f"read_restart {restart_file}")
        if reset_time:
            L.append("reset_timestep 0")
    else:
        L.append(f"read_data {data_file}")
    L += [
        "neighbor 0.4 bin",
        "neigh_modify delay 0 every 1 check yes exclude type 2 2 exclude type 2 3 exclude type 3 3",
        *_contact_lines(c),
        f"group mobile type {MOBILE}", f"group base type {BASE}", f"group blade type {BLADE}",
        "group frozen union base blade",
        "fix grav mobile gravity 1.0 vector 0 0 -1",
        "fix integ mobile nve/sphere",
        *([] if settle else [f"fix {_move_id(p.speed) + ('_r' if reset_time else '')} base move linear {-p.speed:.10g} 0 0 units box"]),
        "fix bforce blade setforce 0 0 0",
        "fix frz frozen freeze",
        "compute vxsum mobile reduce sum vx",
        "variable fx equal f_bforce[1]", "variable fy equal f_bforce[2]", "variable fz equal f_bforce[3]",
        "variable vxs equal c_vxsum",
        f"fix series all ave/time 1 {n} {n} v_fx v_fy v_fz v_vxs file {series_file}",
    ]
    if tiled and balance_every:
        L.append(f"fix bal all balance {balance_every} 1.1 rcb")
    if dump and not settle:
        L += [f"dump pos mobile custom {n} {dump_file} id x y z vx vz",
              "dump_modify pos format float %.5g"]
    L += [
        "thermo_style custom step atoms ke cpu",
        f"thermo {n}",
        "thermo_modify lost error norm no flush yes",
        f"restart {restart_every} {restart_prefix}.a {restart_prefix}.b",
        f"run {p.steps} upto",
        f"write_restart {restart_prefix}.final",
    ]
    return "\n".join(L) + "\n"


def collision_input_text(c: ContactParams, *, v_normal: float, v_tangential: float = 0.0,
                         frozen_target: bool = False, start_x: float = -2.5, steps: int = 400, dump_every: int = 1,
                         out_file: str = "collision.txt") -> str:
    """Two particles colliding: particle 2 hits particle 1 (at rest, or frozen).

    Particle 1 is at the origin, particle 2 at x = ``start_x`` moving at
    ``(v_normal, v_tangential, 0)``; no gravity.  Every ``dump_every`` steps
    one line ``step vx1 vy1 vx2 vy2 wz2 fx1 fy1 x2 y2`` goes to ``out_file``.

    Returns
    -------
    str
    """
    c.validate()
    L = [
        "units lj", "atom_style sphere", "atom_modify map array", "dimension 3", "boundary f f f", "newton off",
        "comm_modify vel yes",
        "region box block -10 10 -10 10 -10 10", "create_box 2 box",
        "create_atoms 1 single 0 0 0", f"create_atoms 2 single {start_x:.10g} 0 0",
        "set group all diameter 2", f"set group all density {DENSITY:.12g}",
        "neighbor 0.4 bin", "neigh_modify delay 0 every 1 check yes",
        *_contact_lines(c),
        "group one id 1", "group two id 2",
        f"velocity two set {v_normal:.10g} {v_tangential:.10g} 0",
    ]
    if frozen_target:
        L += ["fix integ two nve/sphere", "fix f1 one setforce 0 0 0", "fix frz one freeze"]
    else:
        L += ["fix integ all nve/sphere", "fix f1 one setforce NULL NULL NULL"]
    # fx1, fy1: the force on particle 1 (from setforce's vector, taken before any reset)
    L += [
        "variable vx1 equal vx[1]", "variable vy1 equal vy[1]", "variable vx2 equal vx[2]",
        "variable vy2 equal vy[2]", "compute omp all property/atom omegaz", "compute om two reduce sum c_omp", "variable wz2 equal c_om",
        "variable fx1 equal f_f1[1]", "variable fy1 equal f_f1[2]", "variable x2 equal x[2]", "variable y2 equal y[2]",
        f"fix out all print {dump_every} \"$(step) ${{vx1}} ${{vy1}} ${{vx2}} ${{vy2}} ${{wz2}} ${{fx1}} ${{fy1}} ${{x2}} ${{y2}}\" file {out_file} screen no",
        "thermo 0",
        f"run {steps}",
    ]
    return "\n".join(L) + "\n"


def replicate_y(positions: np.ndarray, width: float, copies: int) -> np.ndarray:
    """``copies`` side-by-side copies of ``positions`` shifted by ``width`` along y.

    Parameters
    ----------
    positions : ndarray of shape (n, k), k >= 3 (x, y, z first)

    Returns
    -------
    ndarray of shape (copies * n, k)
    """
    out = []
    for k in range(copies):
        q = np.array(positions, dtype=float, copy=True)
        q[:, 1] += k * width
        out.append(q)
    return np.concatenate(out)


def half_cone_clip(positions: np.ndarray, x_profile: np.ndarray, h_profile: np.ndarray, layer_level: float,
                   *, y_centre: float) -> np.ndarray:
    """Mask of particles kept when a half-cone mound is cut against the blade.

    The mid-line profile ``h(x)`` (above ``layer_level``) is rotated about the
    origin (x = 0, y = ``y_centre``): a particle at distance ``rho`` from it is
    kept if its centre lies below ``max(layer_level, h(rho))`` (lengths in radii).

    Parameters
    ----------
    positions : ndarray of shape (n, >=3)
    x_profile, h_profile : ndarray of shape (m,)
        The steady mid-line profile (x increasing, h in radii above the plane).

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    x, y, z = positions[:, 0], positions[:, 1], positions[:, 2]
    rho = np.hypot(np.maximum(x, 0.0), y - y_centre)
    h = np.interp(rho, x_profile, np.nan_to_num(h_profile, nan=layer_level), right=layer_level)
    return z <= np.maximum(h, layer_level) - 1.0 + 1e-9
