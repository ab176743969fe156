"""How a slot run's wedge evolves over many passes, and whether it crystallises by the blade (issue 28).

The steady measures of :mod:`models.dem.analysis` average a run's last steady
window; here the same rules (:func:`models.dem.analysis.surface_measures`:
free surface at half the bulk solid fraction, layer level over the last 15
radii of the box, ``H = h(x_0) - h_layer``, the experiment's tip and theta_M)
are applied to consecutive windows of ``window_passes`` passes, so that
theta, s_tip and H can be read against the number of passes.

Order by the blade: the ten Wolde-Frenkel solid-bond criterion on
Steinhardt's ``q_6`` (neighbours within :data:`NEIGHBOUR_CUTOFF` radii, a bond
solid when the normalised ``q_6`` vectors of its ends have a real dot product
above :data:`SOLID_BOND`, a grain crystalline with at least
:data:`SOLID_BONDS_MIN` solid bonds; a random close packing has a few per cent
such grains, an fcc or hcp crystal all), and frozen grains: grains that moved
less than :data:`FROZEN_MOVE` radii between two consecutive frames, in the
blade's frame (the base meanwhile moves ``|U_b| dt_frame`` radii).  Both are
counted in the region by the blade (``0 < x < H / 2``, above the layer) and,
for reference, in the incoming layer (beyond the wedge's tip).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import sph_harm_y

from models.dem import inputs as I
from models.dem.analysis import S_GRID, FieldAccumulator, slot_edges, superseded_from, surface_measures, wedge_mass_series
from models.dem.parse import iter_dump

__all__ = ["NEIGHBOUR_CUTOFF", "SOLID_BOND", "SOLID_BONDS_MIN", "FROZEN_MOVE", "solid_bonds", "order_by_blade",
           "window_series", "WINDOW_KEYS", "creep_fraction", "CONTACT_FORCE_PER_DEPTH"]

#: neighbour distance of the bond order (radii): the first minimum of g(r) of a dense packing, about 1.4 diameters
NEIGHBOUR_CUTOFF = 2.8
#: a bond is solid when Re(q6(i) . q6(j)*) of the normalised vectors exceeds this (ten Wolde, Ruiz-Montero, Frenkel 1996)
SOLID_BOND = 0.7
#: a grain is crystalline with at least this many solid bonds
SOLID_BONDS_MIN = 7
#: a grain is frozen when it moved less than this (radii) between two consecutive frames, in the blade's frame
FROZEN_MOVE = 0.5
#: the columns of :func:`window_series`
WINDOW_KEYS = ("passes", "time", "frames", "H", "h_layer", "h_blade", "theta_deg", "s_tip", "froude", "M_w",
               "crystal_blade", "crystal_layer", "frozen_blade", "grains_blade")


def solid_bonds(pos: np.ndarray, *, box: tuple[float, float, float, float], cutoff: float = NEIGHBOUR_CUTOFF) -> np.ndarray:
    """Number of solid bonds of each grain (ten Wolde-Frenkel on q_6), periodic in x and y.

    Parameters
    ----------
    pos : ndarray of shape (n, 3)
        Centres (radii).
    box : (xlo, xhi, ylo, yhi)
        The periodic box in x and y (radii).
    cutoff : float
        Neighbour distance (radii).

    Returns
    -------
    ndarray of int, shape (n,)
    """
    pos = np.asarray(pos, float)
    n = len(pos)
    if n < 2:
        return np.zeros(n, int)
    Lx, Ly = box[1] - box[0], box[3] - box[2]
    zlo = float(pos[:, 2].min())
    q = np.column_stack([np.mod(pos[:, 0] - box[0], Lx), np.mod(pos[:, 1] - box[2], Ly), pos[:, 2] - zlo])
    Lz = float(q[:, 2].max()) + 2.0 * cutoff + 1.0  # z is not periodic: a box larger than the packing
    q[:, 0] = np.minimum(q[:, 0], np.nextafter(Lx, 0))
    q[:, 1] = np.minimum(q[:, 1], np.nextafter(Ly, 0))
    pairs = cKDTree(q, boxsize=[Lx, Ly, Lz]).query_pairs(cutoff, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros(n, int)
    i, j = pairs[:, 0], pairs[:, 1]
    d = q[j] - q[i]
    d[:, 0] -= Lx * np.round(d[:, 0] / Lx)
    d[:, 1] -= Ly * np.round(d[:, 1] / Ly)
    r = np.linalg.norm(d, axis=1)
    polar = np.arccos(np.clip(d[:, 2] / r, -1.0, 1.0))
    azim = np.arctan2(d[:, 1], d[:, 0])
    m = np.arange(-6, 7)
    Y = sph_harm_y(6, m[None, :], polar[:, None], azim[:, None])  # (bonds, 13); the reversed bond: (-1)^6 Y = Y
    qlm = np.zeros((n, 13), complex)
    np.add.at(qlm, i, Y)
    np.add.at(qlm, j, Y)
    norm = np.linalg.norm(qlm, axis=1)
    qhat = np.where(norm[:, None] > 0, qlm / np.where(norm > 0, norm, 1.0)[:, None], 0.0)
    dot = np.real(np.sum(qhat[i] * np.conj(qhat[j]), axis=1))
    solid = dot > SOLID_BOND
    return np.bincount(i[solid], minlength=n) + np.bincount(j[solid], minlength=n)


def order_by_blade(frame, nxt, p, *, H: float, h_layer: float, x_tip: float) -> dict:
    """Crystalline and frozen grains by the blade in one frame (module docstring).

    Parameters
    ----------
    frame, nxt : Frame
        A dump frame and the next one (for the frozen grains; None: not counted).
    p : SlotParams
    H, h_layer, x_tip : float
        The window's depth at the blade, layer level and tip position (radii).

    Returns
    -------
    dict
        ``crystal_blade``, ``crystal_layer`` (fractions of the grains of each region that are
        crystalline), ``frozen_blade`` (fraction by the blade that is frozen) and ``grains_blade``.
    """
    box = I.slot_box(p)
    o = np.argsort(frame["id"])
    pos = np.column_stack([frame["x"], frame["y"], frame["z"]])[o]
    nb = solid_bonds(pos, box=box[:4])
    crystal = nb >= SOLID_BONDS_MIN
    x, z = pos[:, 0], pos[:, 2]
    blade = (x > 0) & (x < 0.5 * H) & (z > h_layer + 1.0)
    layer = (x > x_tip + 10.0) & (z < h_layer - 1.0)
    out = {"crystal_blade": float(crystal[blade].mean()) if blade.any() else math.nan,
           "crystal_layer": float(crystal[layer].mean()) if layer.any() else math.nan,
           "grains_blade": int(blade.sum()), "frozen_blade": math.nan}
    if nxt is not None and blade.any():
        o2 = np.argsort(nxt["id"])
        if np.array_equal(np.asarray(frame["id"])[o], np.asarray(nxt["id"])[o2]):
            L = box[1] - box[0]
            dx = np.asarray(nxt["x"])[o2] - x
            dx -= L * np.round(dx / L)
            dz = np.asarray(nxt["z"])[o2] - z
            out["frozen_blade"] = float((np.hypot(dx, dz)[blade] < FROZEN_MOVE).mean())
    return out


def _frames(wd: Path):
    dumps = sorted(wd.glob("dump.*.slot"), key=lambda f: int(f.name.split(".")[1]))
    stops = superseded_from([next((fr.step for fr in iter_dump(f)), None) for f in dumps])
    for f, stop in zip(dumps, stops):
        for fr in iter_dump(f):
            if fr.step >= stop:
                break
            yield fr


def window_series(workdir: str | os.PathLike, p, *, window_passes: float = 0.5, dx: float = 2.0, dz: float = 1.0,
                  order: bool = True) -> dict:
    """theta, s_tip, H, the layer level, M_w and the order by the blade in consecutive windows of a slot run.

    Parameters
    ----------
    workdir : path-like
        A slot run folder (its dumps and series; a run still going is read up to its last complete frame).
    p : SlotParams
    window_passes : float
        Window length in passes of the base (> 0).
    order : bool
        Also count crystalline and frozen grains by the blade (:func:`order_by_blade`) on the
        first frame of each window and the next.

    Returns
    -------
    dict of ndarray of shape (n_windows,)
        :data:`WINDOW_KEYS`: ``passes`` and ``time`` at the window's middle, ``frames`` averaged,
        the measures of :func:`models.dem.analysis.surface_measures`, ``h_blade = H + h_layer``,
        ``M_w`` (the mean of the run's series over the window) and the order counts (NaN without ``order``);
        and ``master`` of shape (n_windows, ns), each window's master curve on ``s`` (:data:`models.dem.analysis.S_GRID`).
    """
    if not window_passes > 0:
        raise ValueError(f"window_passes must be > 0, got {window_passes}")
    wd = Path(workdir)
    dt = p.contact.dt
    per_pass = p.length / (p.speed * dt)  # steps per pass
    tm, mw = wedge_mass_series(wd, p.particles, p.speed, dt)
    rows, masters = [], []
    x_edges, z_edges = slot_edges(p, dx=dx, dz=dz)

    def close(k, acc, first):
        phi, _, _ = acc.result()
        h, hl, _s, hs, m = surface_measures(phi, acc.x, acc.z, p)
        masters.append(hs)
        t_lo, t_hi = k * window_passes * per_pass * dt, (k + 1) * window_passes * per_pass * dt
        sel = (tm >= t_lo) & (tm < t_hi)
        row = {"passes": (k + 0.5) * window_passes, "time": 0.5 * (t_lo + t_hi), "frames": acc.frames, "H": m["H"],
               "h_layer": hl, "h_blade": m["H"] + hl, "theta_deg": m["theta_deg"], "s_tip": m["s_tip"],
               "froude": m["froude"], "M_w": float(np.mean(mw[sel])) if sel.any() else math.nan,
               "crystal_blade": math.nan, "crystal_layer": math.nan, "frozen_blade": math.nan, "grains_blade": 0}
        if order and first[0] is not None and np.isfinite(m["H"]):
            row.update(order_by_blade(first[0], first[1], p, H=m["H"], h_layer=hl, x_tip=m["s_tip"] * m["H"]))
        rows.append(row)

    k_cur, acc, first = None, None, [None, None]
    for fr in _frames(wd):
        k = int(fr.step / (window_passes * per_pass) + 1e-9)
        if k != k_cur:
            if acc is not None and acc.frames:
                close(k_cur, acc, first)
            k_cur, acc, first = k, FieldAccumulator(x_edges, z_edges, p.width), [fr, None]
        elif first[1] is None:
            first[1] = fr
        acc.add(fr["x"], fr["z"])
    if acc is not None and acc.frames >= 2:
        close(k_cur, acc, first)  # the last window, perhaps partial (its frames say how many)
    out = {key: np.array([r[key] for r in rows], dtype=float) for key in WINDOW_KEYS}
    out["master"] = np.array(masters, dtype=float).reshape(len(rows), len(S_GRID))
    out["s"] = S_GRID.copy()
    return out


#: the mean normal force of a contact at depth D below the surface, in m g per radius of depth: ``p 4 pi r^2 / (phi Z)``
#: with ``p = phi rho g D``, ``rho = 3 / (4 pi)`` and Z = 6 contacts (``= 3 / Z``)
CONTACT_FORCE_PER_DEPTH = 0.5


def creep_fraction(x: np.ndarray, z: np.ndarray, u: np.ndarray, w: np.ndarray, h: np.ndarray, *, h_layer: float,
                   x_tip: float, contact) -> dict:
    """Where in the wedge the viscous-regularised Coulomb law is below its cap: the creeping fraction.

    ``linear_nohistory`` friction is ``min(mu |F_n|, gamma_t |v_t|)``: a contact slipping slower than
    ``v* = mu |F_n| / gamma_t`` feels less than Coulomb friction.  With the mean contact force at depth
    D, ``|F_n| = 0.5 D`` (:data:`CONTACT_FORCE_PER_DEPTH`), and the slip across a grain taken as a
    diameter times the averaged strain rate ``|du/dz + dw/dx|``, a wedge cell creeps when ``2 |gamma_dot| < v*``.
    The wedge: ``2 < x < 0.8 x_tip``, more than 2 radii above the layer and 4 below the surface.

    Parameters
    ----------
    x, z : ndarray of shape (nx,), (nz,)
        Bin centres (radii).
    u, w : ndarray of shape (nx, nz)
        Averaged velocities in the blade frame (sqrt(g r)).
    h : ndarray of shape (nx,)
        Free surface (radii).
    h_layer, x_tip : float
        Layer level and tip position (radii).
    contact : ContactParams

    Returns
    -------
    dict
        ``creep_fraction`` (of the wedge's cells), ``v_star_median``, ``slip_median`` (sqrt(g r)) and ``cells``.
    """
    x, z, h = np.asarray(x, float), np.asarray(z, float), np.asarray(h, float)
    u, w = np.asarray(u, float), np.asarray(w, float)
    gam = np.abs(np.gradient(u, z, axis=1) + np.gradient(w, x, axis=0))
    X, Z = np.meshgrid(x, z, indexing="ij")
    depth = h[:, None] - Z
    wedge = (X > 2.0) & (X < 0.8 * x_tip) & (Z > h_layer + 2.0) & (depth > 4.0) & np.isfinite(gam)
    eta_t = contact.x_gamma_t * contact.gamma_n(0.5) * 0.5  # the tangential dashpot between two mobile grains
    v_star = contact.mu * CONTACT_FORCE_PER_DEPTH * depth / eta_t
    slip = 2.0 * gam
    if not wedge.any():
        return {"creep_fraction": math.nan, "v_star_median": math.nan, "slip_median": math.nan, "cells": 0}
    return {"creep_fraction": float(np.mean(slip[wedge] < v_star[wedge])), "v_star_median": float(np.median(v_star[wedge])),
            "slip_median": float(np.median(slip[wedge])), "cells": int(wedge.sum())}
