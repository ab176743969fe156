"""The dune's surface h(x, y, t) from traverse sweeps, its volume and the mass check.

Pure functions on arrays (mm, s) plus :func:`surface_from_profiles`, the
driver that turns a :class:`~profilometry.core.types.ProfileSet` whose frames
move along y (a traverse) into a :class:`~profilometry.io.surface.SurfaceSet`.

Rules
-----
Sweeps, y grid, sweep time, edges
    Those of :func:`profilometry.analysis.lateral.lateral_profiles` (the same
    sweeps, the same regular y grid, the same time per sweep): the surface
    and ``lateral.h5`` describe the same sweeps.
Gridding
    Each sweep's profiles h(x) (on the profiles' regular x grid, or
    interpolated onto a regular one) are interpolated linearly in y between
    the two frames that bracket each grid line (:func:`grid_sweep`).  No
    filling across a gap: a grid line whose bracketing frames lie more than
    1.5 times the sweep's median frame step apart (a lost frame), or where
    either frame did not see that x, is NaN, as is everything outside the
    swept range.
Volume
    The area of each cross-section (:func:`cross_section_areas`): the
    trapezoidal integral over the seen points, gaps along x bridged
    linearly, plus the blind zone at the blade (``0 <= x < x_1``, the first
    seen point) as the trapezoid from the depth at the blade H (the lateral
    profile's, :func:`profilometry.analysis.master.blade_depth`) to
    ``h(x_1)``.  The volume is the sum over y of the areas times the grid
    step (:func:`surface_volume`); unseen cross-sections between seen ones are
    interpolated linearly in y, those outside them count 0.
Complete sweep
    One that crossed both edges of the dune (the lateral profile's
    ``y_minus`` and ``y_plus`` both measured): only its volume is the whole
    dune's.  Any other is *partial*: its volume is that of the part seen.
Mass check (needs no ground truth)
    ``V rho`` with table 1's loose and compacted densities bound the mass of
    the pile: the weighed ``mass_g`` should lie between them
    (:func:`mass_check`).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from profilometry.analysis.lateral import lateral_profiles, split_sweeps
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import check_allocation, software_string, utc_now
from profilometry.core.materials import get_material
from profilometry.io.surface import SurfaceSet

logger = logging.getLogger(__name__)

__all__ = ["grid_sweep", "cross_section_areas", "surface_volume", "mass_check", "surface_from_profiles", "MAX_GAP_STEPS"]

#: Largest gap between the two frames that bracket a grid line, in units of the sweep's median frame step.
MAX_GAP_STEPS = 1.5


def grid_sweep(y_frames, h_frames, y_grid, *, max_gap_mm: float) -> np.ndarray:
    """One sweep's profiles interpolated linearly in y onto a regular grid, without filling gaps.

    Parameters
    ----------
    y_frames : ndarray of shape (n,)
        Lateral position of each frame, mm (strictly monotonic within a sweep, either direction).
    h_frames : ndarray of shape (n, nx)
        Heights of each frame on a common x grid, mm (NaN where not seen).
    y_grid : ndarray of shape (ny,)
        Increasing grid, mm.
    max_gap_mm : float
        Largest distance between the two frames bracketing a grid line; a wider gap is left NaN.

    Returns
    -------
    ndarray of shape (ny, nx)
        h(y, x), mm; NaN outside the frames, across gaps and where a bracketing frame has NaN.

    Raises
    ------
    ParameterError
        Naming ``h_frames`` if its rows do not match ``y_frames``, ``max_gap_mm`` if not positive.
    """
    yf = np.asarray(y_frames, dtype=np.float64)
    hf = np.asarray(h_frames, dtype=np.float64)
    yg = np.asarray(y_grid, dtype=np.float64)
    if hf.ndim != 2 or len(hf) != len(yf):
        raise ParameterError("h_frames", f"must have one row per frame ({len(yf)}), got shape {hf.shape}")
    if not (math.isfinite(max_gap_mm) and max_gap_mm > 0):
        raise ParameterError("max_gap_mm", f"must be a positive number of mm, got {max_gap_mm!r}")
    out = np.full((len(yg), hf.shape[1]), np.nan)
    ok = np.isfinite(yf)
    yf, hf = yf[ok], hf[ok]
    if len(yf) < 2:
        return out
    order = np.argsort(yf, kind="stable")
    yf, hf = yf[order], hf[order]
    j = np.clip(np.searchsorted(yf, yg, side="right") - 1, 0, len(yf) - 2)
    gap = yf[j + 1] - yf[j]
    inside = (yg >= yf[0]) & (yg <= yf[-1]) & (gap <= max_gap_mm) & (gap > 0)
    rows = np.flatnonzero(inside)
    if len(rows) == 0:
        return out
    jr = j[rows]
    w = ((yg[rows] - yf[jr]) / gap[rows])[:, None]
    a, b = hf[jr], hf[jr + 1]
    # a grid line on a frame takes that frame's heights (its neighbour may be blind there)
    val = np.where(w <= 0.0, a, np.where(w >= 1.0, b, (1.0 - w) * a + w * b))
    out[rows] = val
    return out


def cross_section_areas(x, h, H_blade) -> np.ndarray:
    """Area of each cross-section ``integral h dx`` with the blind zone at the blade filled.

    Parameters
    ----------
    x : ndarray of shape (nx,)
        Increasing x grid, mm (x = 0 the blade face).
    h : ndarray of shape (ny, nx)
        Heights, mm (NaN where not seen).
    H_blade : ndarray of shape (ny,)
        Depth at the blade of each cross-section, mm (NaN: unknown; the blind zone
        is then filled at the first seen height).

    Returns
    -------
    ndarray of shape (ny,)
        mm^2; NaN for a cross-section with no seen point.
    """
    x = np.asarray(x, dtype=np.float64)
    h = np.atleast_2d(np.asarray(h, dtype=np.float64))
    H = np.broadcast_to(np.asarray(H_blade, dtype=np.float64), (len(h),))
    area = np.full(len(h), np.nan)
    for r in range(len(h)):
        seen = np.flatnonzero(np.isfinite(h[r]))
        if len(seen) == 0:
            continue
        xs, hs = x[seen], h[r, seen]
        a = float(np.trapezoid(hs, xs)) if len(xs) > 1 else 0.0  # gaps along x bridged linearly
        x1 = max(float(xs[0]), 0.0)
        h0 = H[r] if np.isfinite(H[r]) else hs[0]
        area[r] = a + 0.5 * x1 * (h0 + hs[0])
    return area


def surface_volume(y, areas, *, dy: float | None = None) -> float:
    """Volume ``sum A(y) dy`` of the cross-sections, unseen ones between seen ones interpolated.

    Parameters
    ----------
    y : ndarray of shape (ny,)
        Regular increasing grid, mm.
    areas : ndarray of shape (ny,)
        Cross-section areas, mm^2 (NaN: not seen).
    dy : float, optional
        Grid step, mm (default ``y[1] - y[0]``).

    Returns
    -------
    float
        mm^3; NaN when no cross-section was seen.
    """
    y = np.asarray(y, dtype=np.float64)
    A = np.asarray(areas, dtype=np.float64)
    seen = np.flatnonzero(np.isfinite(A))
    if len(seen) == 0:
        return math.nan
    if dy is None:
        dy = float(y[1] - y[0]) if len(y) > 1 else 1.0
    inner = np.arange(seen[0], seen[-1] + 1)
    filled = np.interp(y[inner], y[seen], A[seen])
    return float(np.sum(filled) * dy)


def mass_check(volume_mm3, *, material) -> dict:
    """Masses the volume implies with table 1's loose and compacted densities.

    Parameters
    ----------
    volume_mm3 : float or ndarray
        Volume of the dune, mm^3.
    material : str or Material
        A table-1 material (:func:`profilometry.core.materials.get_material`).

    Returns
    -------
    dict
        ``mass_loose_g`` and ``mass_compacted_g`` (same shape as ``volume_mm3``),
        ``rho_loose_g_cm3``, ``rho_compacted_g_cm3``, ``material``.  A weighed
        mass between the two is consistent with the measured volume.
    """
    mat = get_material(material)
    V = np.asarray(volume_mm3, dtype=np.float64) / 1000.0  # cm^3
    return {"mass_loose_g": V * mat.rho_loose_g_cm3, "mass_compacted_g": V * mat.rho_compacted_g_cm3,
            "rho_loose_g_cm3": mat.rho_loose_g_cm3, "rho_compacted_g_cm3": mat.rho_compacted_g_cm3, "material": mat.key}


def _regular_x(x, h) -> tuple[np.ndarray, np.ndarray]:
    """The profiles on a regular x grid (unchanged when ``x`` already is one)."""
    x = np.asarray(x, dtype=np.float64)
    d = np.diff(x)
    if len(d) == 0 or np.allclose(d, d[0], rtol=1e-6, atol=1e-9):
        return x, np.asarray(h, dtype=np.float64)
    xr = np.linspace(x[0], x[-1], len(x))
    # a point is seen when both neighbours on the old grid are
    hr = np.array([np.interp(xr, x, row, left=np.nan, right=np.nan) for row in np.asarray(h, dtype=np.float64)])
    return xr, hr


def surface_from_profiles(ps, *, edge_mm: float = 1.0, dy: float | None = None, min_frames: int = 5) -> SurfaceSet:
    """The surface h(x, y) of each traverse sweep of a profile set, its volume and the mass check.

    Composes the named steps: the lateral profiles (sweeps, y grid, time,
    edges, depth at the blade), the gridding of each sweep, the cross-section
    areas, the volume, the masses.

    Parameters
    ----------
    ps : ProfileSet
        Profiles whose frames move along y (``ps.y``, mm).
    edge_mm : float
        Edge threshold that decides whether a sweep crossed both edges, mm.
    dy : float, optional
        Step of the y grid, mm (default: the traverse's median step).
    min_frames : int
        Smallest sweep kept.

    Returns
    -------
    SurfaceSet

    Raises
    ------
    ParameterError
        As :func:`~profilometry.analysis.lateral.lateral_profiles` (``edge_mm``,
        ``dy``, ``ps`` without a sweep), or ``dy`` when the surface grid would
        not fit in memory.
    """
    lat = lateral_profiles(ps, edge_mm=edge_mm, dy=dy, min_frames=min_frames)
    sweeps = split_sweeps(ps.y, min_frames=min_frames)
    x, h_all = _regular_x(ps.x, ps.h)
    y = lat.y
    n = len(sweeps)
    check_allocation(4.0 * n * len(y) * len(x) + 16.0 * len(y) * len(x), "dy", what=f"a surface grid of {n} x {len(y)} x {len(x)}")
    step = float(y[1] - y[0]) if len(y) > 1 else 1.0
    h = np.full((n, len(y), len(x)), np.nan, dtype=np.float32)
    volume = np.full(n, np.nan)
    for k, idx in enumerate(sweeps):
        frame_step = float(np.median(np.abs(np.diff(ps.y[idx]))))
        grid = grid_sweep(ps.y[idx], h_all[idx], y, max_gap_mm=MAX_GAP_STEPS * frame_step)
        h[k] = grid
        volume[k] = surface_volume(y, cross_section_areas(x, grid, lat.H[k]), dy=step)
    complete = np.isfinite(lat.y_minus) & np.isfinite(lat.y_plus)
    if not complete.all():
        logger.warning("%d of %d sweeps did not cross both edges of the dune: their volume is partial", int((~complete).sum()), n)
    attrs = {
        "software": software_string(),
        "created": utc_now(),
        "source": str(ps.attrs.get("source", "")),
        "edge_mm": float(edge_mm),
        "sweep_time": lat.attrs.get("sweep_time", ""),
        "gridding": f"linear in y between the frames bracketing each grid line, none across a gap wider than {MAX_GAP_STEPS:g} frame steps",
        "volume_rule": "trapezoidal cross-section areas, blind zone at the blade filled from the depth at the blade, summed over y",
    }
    for key in ("material", "mass_g", "r0_mm", "y0_mm", "omega_rad_s", "delta_mm"):
        if key in ps.attrs:
            attrs[key] = ps.attrs[key]
    mass_lo = mass_hi = np.full(n, np.nan)
    if "material" in ps.attrs:
        try:
            mc = mass_check(volume, material=str(ps.attrs["material"]))
        except InputError:
            logger.warning("material %r is not in table 1: no mass check", ps.attrs["material"])
        else:
            mass_lo, mass_hi = mc["mass_loose_g"], mc["mass_compacted_g"]
            attrs.update(material=mc["material"], rho_loose_g_cm3=mc["rho_loose_g_cm3"], rho_compacted_g_cm3=mc["rho_compacted_g_cm3"])
    return SurfaceSet(x=x, y=y, time=lat.time, h=h, volume_mm3=volume, complete=complete,
                      mass_loose_g=mass_lo, mass_compacted_g=mass_hi, attrs=attrs)
