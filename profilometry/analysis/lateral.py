"""Lateral profiles H(y, t) along the blade and their edge tracks (the paper's section 3.3).

Pure functions on arrays (mm, s) plus :func:`lateral_profiles`, the driver
that turns a :class:`~profilometry.io.profiles.ProfileSet` whose frames move
along y (a traverse) into a :class:`~profilometry.io.lateral.LateralSet`.

Rules
-----
Sweeps
    Consecutive frames whose y moves monotonically (steps larger than
    ``still_mm`` in one direction) form a sweep; frames at rest (a fixed laser
    position, a pause at the end of the traverse) belong to none.  Sweeps
    with fewer than ``min_frames`` frames are dropped.
H(y) per sweep
    The depth at the blade of each frame, by the same near-blade
    extrapolation as the master curves
    (:func:`profilometry.analysis.master.blade_depth`), interpolated linearly onto a
    uniform y grid (step: the median step of the traverse), NaN outside the
    sweep.
Sweep time
    The time of the sweep's frame nearest to y_max (where H_max is measured).
Maximum and edges
    :func:`profilometry.core.measures.profile_maximum` (the vertex of a
    quadratic fitted to the contiguous points with H >= 0.9 of the largest
    value, at least five, otherwise the largest value itself) and
    :func:`profilometry.core.measures.profile_edges` at the threshold
    ``edge_mm``: walking outward from y_max, the first grid points where H
    falls below it.  Because a dune thinner than ``mu x_1`` (x_1 the first x
    the laser sees near the blade) is invisible, the crossing is taken on a
    quadratic fitted to the flank between 3 times the threshold and max(9
    times the threshold, 0.4 H_max), extrapolated outward to the threshold;
    the plain linear interpolation between the grid points when the flank has
    fewer than three points.  NaN when the sweep ends before H falls below
    the threshold, or when the edge lies more than two traverse steps beyond
    the frames that saw the dune.  The continuum models and the DEM measure
    their edges with the same function (without the flank fit: they have no
    blind zone).
Scales (paper section 4.2.2)
    :func:`profilometry.core.scales.paper_scales`: ``H0 = sqrt(2 mu V / y0)``,
    ``t0 = mu y0 / (Omega H0)``, ``C = mu delta / H0``, with ``V = m / rho``
    (rho the mean of table 1's loose and compacted densities) and
    ``mu = tan(theta_M)``.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from profilometry.analysis.master import blade_depths, blade_options
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import check_allocation, software_string, utc_now
from profilometry.core.materials import get_material
from profilometry.core.measures import profile_edges, profile_maximum
from profilometry.core.scales import paper_scales
from profilometry.core.types import LateralSet

logger = logging.getLogger(__name__)

__all__ = [
    "split_sweeps",
    "grid_profile",
    "despike",
    "lateral_profiles",
    # the rules shared with the models and the DEM (profilometry.core.measures and
    # profilometry.core.scales), re-exported for this module's users
    "profile_maximum",
    "profile_edges",
    "paper_scales",
]


def split_sweeps(y, *, still_mm: float = 1e-6, min_frames: int = 5) -> list[np.ndarray]:
    """Group frames into sweeps: runs of consecutive frames moving monotonically in y.

    Parameters
    ----------
    y : ndarray of shape (n,)
        Lateral position of each frame, in frame order, mm.
    still_mm : float
        Steps of at most this size count as standing still.
    min_frames : int
        Smallest sweep kept.

    Returns
    -------
    list of ndarray of int
        Frame indices of each sweep, in order.
    """
    y = np.asarray(y, dtype=np.float64)
    if len(y) < 2:
        return []
    d = np.diff(y)
    sign = np.where(d > still_mm, 1, np.where(d < -still_mm, -1, 0))
    sweeps = []
    k = 0
    n = len(sign)
    while k < n:
        if sign[k] == 0:
            k += 1
            continue
        j = k
        while j + 1 < n and sign[j + 1] == sign[k]:
            j += 1
        idx = np.arange(k, j + 2)
        if len(idx) >= min_frames:
            sweeps.append(idx)
        k = j + 1
    return sweeps


def grid_profile(y_frames, H_frames, y_grid) -> np.ndarray:
    """H at the frames' positions, interpolated linearly onto ``y_grid`` (NaN outside them).

    Parameters
    ----------
    y_frames, H_frames : ndarray of shape (n,)
        Positions (mm) and depths (mm, NaN allowed: dropped).
    y_grid : ndarray of shape (ny,)

    Returns
    -------
    ndarray of shape (ny,)
    """
    yf = np.asarray(y_frames, dtype=np.float64)
    Hf = np.asarray(H_frames, dtype=np.float64)
    ok = np.isfinite(yf) & np.isfinite(Hf)
    yf, Hf = yf[ok], Hf[ok]
    if len(yf) < 2:
        return np.full(len(y_grid), np.nan)
    order = np.argsort(yf, kind="stable")
    return np.interp(np.asarray(y_grid, dtype=np.float64), yf[order], Hf[order], left=np.nan, right=np.nan)


def despike(values, *, n_sigma: float = 4.0, floor: float = 1.0, max_fraction: float = 0.2) -> np.ndarray:
    """Replace isolated outliers along a sweep by NaN.

    A frame whose laser line was misread (a reflection, the blade's own line)
    gives one depth far from its neighbours'; a dune's profile along the blade
    never jumps like that between neighbouring frames.  Each value is compared
    with the mean of its nearest finite neighbours on either side; the worst
    value beyond ``n_sigma`` robust standard deviations (1.4826 MAD of those
    differences over the sweep, at least ``floor``) is removed, and the test
    is repeated, at most for ``max_fraction`` of the values.

    Parameters
    ----------
    values : ndarray of shape (n,)
        Depths in sweep order, mm (NaN allowed).
    n_sigma : float
        Threshold in robust standard deviations.
    floor : float
        Smallest scale, mm (so that smooth stretches do not flag noise).
    max_fraction : float
        Largest fraction of the values that may be removed.

    Returns
    -------
    ndarray of shape (n,)
    """
    v = np.asarray(values, dtype=np.float64).copy()
    for _ in range(int(max_fraction * len(v)) + 1):
        idx = np.flatnonzero(np.isfinite(v))
        if len(idx) < 5:
            break
        f = v[idx]
        d2 = f[1:-1] - 0.5 * (f[:-2] + f[2:])
        scale = max(1.4826 * float(np.median(np.abs(d2))), floor)
        k = int(np.argmax(np.abs(d2)))
        if abs(d2[k]) <= n_sigma * scale:
            break
        v[idx[k + 1]] = np.nan
    return v


def _float_attr(attrs, key):
    v = attrs.get(key)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def lateral_profiles(
    ps,
    *,
    edge_mm: float = 1.0,
    dy: float | None = None,
    mu: float | None = None,
    y0: float | None = None,
    min_frames: int = 5,
    window_mm: float = 20.0,
    degree: int = 2,
):
    """Lateral profiles and edge tracks from the traverse sweeps of a profile set.

    Its length (about 80 lines) is the composition of the named steps (split into sweeps,
    depth at the blade per frame, despike, grid, edges and maximum per sweep, scales),
    with the attributes each step records.

    Parameters
    ----------
    ps : ProfileSet
        Profiles whose frames move along y (``ps.y``, mm).
    edge_mm : float
        Edge threshold, mm.
    dy : float, optional
        Step of the y grid, mm (default: the median step of the traverse).
    mu : float, optional
        Perpendicular slope for the scales (default tan(theta_M) of the
        material in table 1, when the file names one).
    y0 : float, optional
        Lateral position of the initial pile, mm (default the file's
        ``y0_mm``, else ``r0_mm``).
    min_frames : int
        Smallest sweep kept.
    window_mm, degree : float, int
        Near-blade extrapolation (:func:`profilometry.analysis.master.blade_depth`); skip and window scaled to the
        rig in ``ps.attrs`` (:func:`profilometry.analysis.master.blade_options`).

    Returns
    -------
    LateralSet

    Raises
    ------
    ParameterError
        Naming ``edge_mm``, ``dy``, ``mu`` or ``y0`` (not positive or not
        finite, ``dy`` larger than the swept range or so small that the grid
        would not fit in memory), or ``ps`` when the profiles hold no sweep or
        no sweep with a measurable depth.  A sweep whose edges could not be
        found is logged as a warning (the depths are kept).
    """

    if not (math.isfinite(edge_mm) and edge_mm > 0):
        raise ParameterError("edge_mm", f"must be a positive number of mm, got {edge_mm:g}")
    if mu is not None and not (math.isfinite(mu) and 0 < mu <= 100):
        raise ParameterError("mu", f"must be a slope in (0, 100], got {mu:g}")
    if y0 is not None and not math.isfinite(y0):
        raise ParameterError("y0", f"must be a finite position, got {y0:g}")
    sweeps = split_sweeps(ps.y, min_frames=min_frames)
    if not sweeps:
        raise ParameterError("ps", f"no traverse sweep (at least {min_frames} consecutive frames moving along y) in the profiles")
    steps = np.concatenate([np.abs(np.diff(ps.y[s])) for s in sweeps])
    allsw = np.concatenate(sweeps)
    y_lo, y_hi = float(np.min(ps.y[allsw])), float(np.max(ps.y[allsw]))
    if dy is None:
        dy = float(np.median(steps))
    if not (math.isfinite(dy) and dy > 0):
        raise ParameterError("dy", f"must be a positive number of mm, got {dy:g}")
    if dy > y_hi - y_lo:
        raise ParameterError("dy", f"{dy:g} mm is larger than the swept range ({y_hi - y_lo:g} mm)")
    n_y = math.floor((y_hi - y_lo) / dy + 1e-9) + 1
    check_allocation(8.0 * 3 * n_y * (len(sweeps) + 2), "dy", what=f"a y grid in steps of {dy:g} mm")
    y_grid = y_lo + dy * np.arange(n_y)
    n = len(sweeps)
    Hgrid = np.full((n, len(y_grid)), np.nan)
    times, ym, hm, yminus, yplus = (np.full(n, np.nan) for _ in range(5))
    blade = blade_options(ps, window_mm)  # skip and window scaled to the rig's pixels (issue 20)
    for k, idx in enumerate(sweeps):
        Hf = despike(blade_depths(ps.x, ps.h[idx], degree=degree, **blade), floor=max(1.0, 2.0 * edge_mm))
        Hgrid[k] = grid_profile(ps.y[idx], Hf, y_grid)
        ym[k], hm[k] = profile_maximum(y_grid, Hgrid[k])
        yminus[k], yplus[k] = profile_edges(y_grid, Hgrid[k], threshold=edge_mm, y_max=ym[k])
        # an edge extrapolated far beyond the swept range is not a measurement
        seen = ps.y[idx][np.isfinite(Hf)]
        if len(seen):
            if not (yminus[k] >= seen.min() - 2 * dy):
                yminus[k] = np.nan
            if not (yplus[k] <= seen.max() + 2 * dy):
                yplus[k] = np.nan
        ref = ym[k] if np.isfinite(ym[k]) else float(np.mean(ps.y[idx]))
        times[k] = ps.time[idx][int(np.argmin(np.abs(ps.y[idx] - ref)))]
    if not np.isfinite(Hgrid).any():
        raise ParameterError("ps", f"none of the {n} sweeps has a measurable depth at the blade (every height NaN or flat?)")
    empty = [k for k in range(n) if not np.isfinite(Hgrid[k]).any()]
    if empty:
        logger.warning("%d of %d sweeps have no measurable depth (sweeps %s): NaN in H", len(empty), n,
                       ", ".join(str(k) for k in empty[:10]) + (", ..." if len(empty) > 10 else ""))
    complete = np.isfinite(yminus) & np.isfinite(yplus)
    if not complete.any():
        logger.warning("no sweep crossed both edges (H below %g mm on both sides): y_minus, y_plus are NaN", edge_mm)
    elif not complete.all():
        logger.warning("%d of %d sweeps did not cross both edges: NaN in y_minus or y_plus", int((~complete).sum()), n)
    attrs = {
        "software": software_string(),
        "created": utc_now(),
        "kind": "experiment",
        "source": str(ps.attrs.get("source", "")),
        "edge_mm": float(edge_mm),
        "sweep_time": "time of the sweep's frame nearest to y_max",
        "H_extrapolation": f"degree-{degree} polynomial fit to the near-blade points (points {blade['skip_mm']:.3g} mm or more from the blade, window <= {blade['window_mm']:.3g} mm or 50% of the dune), evaluated at x = 0",
    }
    for key in ("material", "mass_g", "r0_mm", "omega_rad_s", "delta_mm"):
        if key in ps.attrs:
            attrs[key] = ps.attrs[key]
    if y0 is None:
        y0 = _float_attr(ps.attrs, "y0_mm") or _float_attr(ps.attrs, "r0_mm")
    if y0 is not None:
        attrs["y0_mm"] = float(y0)
    material = None
    if "material" in ps.attrs:

        try:
            material = get_material(str(ps.attrs["material"]))
        except InputError:
            material = None
    if mu is None and material is not None:
        mu = material.mu_M
        attrs["mu_source"] = f"tan(theta_M) of {material.key} in table 1"
    elif mu is not None:
        attrs["mu_source"] = "given"
    if mu is not None:
        attrs["mu"] = float(mu)
    mass = _float_attr(ps.attrs, "mass_g")
    if mu is not None and y0 is not None and mass is not None and material is not None:
        V = material.volume_mm3(mass)
        attrs["volume_mm3"] = V
        attrs.update(paper_scales(mu=float(mu), volume_mm3=V, y0_mm=float(y0), omega_rad_s=_float_attr(ps.attrs, "omega_rad_s"), delta_mm=_float_attr(ps.attrs, "delta_mm")))
    return LateralSet(y=y_grid, time=times, H=Hgrid, y_minus=yminus, y_plus=yplus, y_max=ym, H_max=hm, attrs=attrs)
