"""Experiment against the continuum models and DEM: gaps as numbers, the DEM curves to compare with, and figures.

Pure functions on arrays (the DEM runs are given, e.g. :func:`profilometry.io.dem.load_bundled`'s); the figures are drawn by :func:`plot_master_comparison`
and :func:`plot_lateral_comparison` (matplotlib ``Figure`` objects, no pyplot state).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from profilometry.core.measures import reached_steady

__all__ = [
    "curve_gap",
    "master_gaps",
    "lateral_gaps",
    "interpolate_by_froude",
    "DemCurve",
    "dem_slot_size",
    "dem_curves",
]


def curve_gap(s_a, f_a, s_b, f_b, *, s_max: float | None = None) -> float:
    """RMS difference of two curves f_a(s_a), f_b(s_b) over their common s range.

    Parameters
    ----------
    s_a, f_a : ndarray of shape (n,)
        The reference curve (e.g. the experiment's master curve h/H against x/H).
    s_b, f_b : ndarray of shape (m,)
        The other curve, interpolated linearly onto ``s_a``.  Beyond its tip a
        curve is taken as 0 (no material) so that curves of different length
        still compare.
    s_max : float, optional
        Upper end of the comparison (default: the larger of the two tips).

    Returns
    -------
    float
        RMS of ``f_a - f_b`` (dimensionless for master curves); NaN if the
        curves share no point.
    """
    s_a, f_a = np.asarray(s_a, float), np.asarray(f_a, float)
    s_b, f_b = np.asarray(s_b, float), np.asarray(f_b, float)
    ok_b = np.isfinite(s_b) & np.isfinite(f_b)
    if ok_b.sum() < 2:
        return math.nan
    s_b, f_b = s_b[ok_b], f_b[ok_b]
    order = np.argsort(s_b)
    s_b, f_b = s_b[order], f_b[order]
    top = s_max if s_max is not None else max(np.nanmax(s_a[np.isfinite(f_a)]) if np.isfinite(f_a).any() else 0.0, s_b[-1])
    m = np.isfinite(f_a) & (s_a >= max(s_a.min(), s_b[0])) & (s_a <= top)
    if m.sum() == 0:
        return math.nan
    fb = np.interp(s_a[m], s_b, f_b, right=0.0)
    return float(np.sqrt(np.mean((f_a[m] - fb) ** 2)))


def _on_grid(s, s_c, f_c):
    """A master curve on the grid ``s``: NaN before its first point, 0 beyond its tip (no material)."""
    s_c, f_c = np.asarray(s_c, float), np.asarray(f_c, float)
    ok = np.isfinite(s_c) & np.isfinite(f_c)
    if ok.sum() < 2:
        return np.full(len(s), np.nan), math.nan
    order = np.argsort(s_c[ok])
    sc, fc = s_c[ok][order], f_c[ok][order]
    return np.interp(s, sc, fc, left=np.nan, right=0.0), float(sc[-1])


def interpolate_by_froude(froude: float, runs: list[dict]) -> dict | None:
    """A DEM master curve at the Froude number ``froude``, interpolated linearly in Fr between two runs.

    The two runs whose Froude numbers bracket ``froude`` are weighted
    ``(1 - w, w)`` with ``w = (Fr - Fr_lo) / (Fr_hi - Fr_lo)``, point by point
    in ``s = x/H`` (a curve is 0 beyond its tip), and so are their wedge depths
    ``H``.  Outside the runs' range the nearest end run is returned as it is
    (``inside`` False): nothing is extrapolated.

    Parameters
    ----------
    froude : float
        The experiment's Froude number (:func:`profilometry.core.scales.froude_number`).
    runs : list of dict
        Each with ``name``, ``froude``, ``s`` and ``h_over_H`` (ndarrays of shape (n,)) and ``H``
        (wedge depth, radii); the runs' Froude numbers must come from the same function.

    Returns
    -------
    dict or None
        ``s``, ``h_over_H`` (on the first run's ``s`` grid, NaN beyond the
        longer tip), ``froude``, ``H`` (radii), ``H_grains`` (``H / 2``: grain
        diameters), ``weights`` (run name to weight), ``inside`` (bool),
        ``theta_deg`` (the runs' theta_M, weighted alike; NaN without it) and
        ``friction`` (the grains' contact friction mu_p from ``attrs["params"]``,
        NaN when unknown or not one value): the DEM's material; None without
        runs of finite Froude number.
    """
    rs = sorted((r for r in runs if np.isfinite(r["froude"])), key=lambda r: r["froude"])
    if not rs or not np.isfinite(froude):
        return None
    s = np.asarray(rs[0]["s"], float)
    if froude <= rs[0]["froude"] or froude >= rs[-1]["froude"] or len(rs) == 1:
        r = rs[0] if froude <= rs[0]["froude"] else rs[-1]
        inside = bool(froude == r["froude"])
        f, _ = _on_grid(s, r["s"], r["h_over_H"])
        pairs = [(r, 1.0)]
    else:
        k = int(np.searchsorted([r["froude"] for r in rs], froude))
        lo, hi = rs[k - 1], rs[k]
        w = (froude - lo["froude"]) / (hi["froude"] - lo["froude"])
        (f_lo, tip_lo), (f_hi, tip_hi) = _on_grid(s, lo["s"], lo["h_over_H"]), _on_grid(s, hi["s"], hi["h_over_H"])
        f = (1.0 - w) * f_lo + w * f_hi
        f[s > max(tip_lo, tip_hi)] = np.nan
        pairs, inside = [(lo, 1.0 - w), (hi, w)], True
    H = float(sum(wt * float(r["H"]) for r, wt in pairs))
    theta = float(sum(wt * float(r.get("theta_deg", math.nan)) for r, wt in pairs))
    friction = sorted({float(r["attrs"]["params"]["contact"]["mu"]) for r, _ in pairs
                       if "contact" in r.get("attrs", {}).get("params", {})})
    return {"s": s, "h_over_H": f, "froude": float(froude) if inside else float(pairs[0][0]["froude"]), "H": H,
            "H_grains": H / 2.0, "weights": {r["name"]: float(wt) for r, wt in pairs}, "inside": bool(inside),
            "theta_deg": theta, "friction": friction[0] if len(friction) == 1 else math.nan}


def master_gaps(s, mean, curves: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, float]:
    """RMS gap between the experiment's master curve and each named curve (s, h/H)."""
    return {name: curve_gap(s, mean, cs, cf) for name, (cs, cf) in curves.items()}


def _track_gap(t_a, v_a, t_b, v_b) -> float:
    t_a, v_a, t_b, v_b = (np.asarray(a, float) for a in (t_a, v_a, t_b, v_b))
    ok = np.isfinite(t_b) & np.isfinite(v_b)
    if ok.sum() < 2:
        return math.nan
    m = np.isfinite(v_a) & (t_a >= t_b[ok].min()) & (t_a <= t_b[ok].max())
    if not m.any():
        return math.nan
    return float(np.sqrt(np.mean((v_a[m] - np.interp(t_a[m], t_b[ok], v_b[ok])) ** 2)))


def lateral_gaps(exp, model) -> dict[str, float]:
    """RMS differences (mm) of the edge tracks and H_max between two :class:`LateralSet` s.

    The model's tracks are interpolated in time onto the experiment's sweeps.
    """
    return {
        f"{name}_rms_mm": _track_gap(exp.time, getattr(exp, name), model.time, getattr(model, name))
        for name in ("y_minus", "y_plus", "y_max", "H_max")
    }


@dataclass
class DemCurve:
    """A DEM steady master curve to compare with (a bundled run, or runs interpolated in Froude number).

    Attributes
    ----------
    label : str
        Legend text (display only: numbers are picked by the fields below).
    s, h_over_H : ndarray
        The curve, x/H and h/H.
    speed, froude : float
        |U_b| (sqrt(g r); NaN for an interpolated curve) and its Froude number.
    layer : bool
        Run(s) with the underlying layer.
    nearest : bool
        The curve the summary's DEM gap is measured against: the runs with the layer interpolated
        at the experiment's Froude number (:func:`interpolate_by_froude`).
    H_grains : float
        The DEM wedge depth H in grain diameters.
    """

    label: str
    s: np.ndarray
    h_over_H: np.ndarray
    speed: float
    froude: float
    layer: bool
    nearest: bool = False
    H_grains: float = float("nan")


def dem_slot_size(runs: list[dict], froude: float | None, *, layer: bool = True) -> int | None:
    """The slot length (``slot_nx``) whose runs with (``layer``) or without the layer a comparison at ``froude``
    interpolates between.

    The largest slot (the paper's 150 DELTA before the reduced 60) whose
    runs bracket ``froude``; when none does (or it is unknown), the slot with
    the most runs of that kind (the larger on a tie), whose nearest end run
    is then used.  None without runs of that kind.
    """
    kind = [r for r in runs if bool(r["layer"]) == layer]
    sizes = sorted({int(r["slot_nx"]) for r in kind})
    if not sizes:
        return None
    if froude is not None and np.isfinite(froude):
        for n in reversed(sizes):
            frs = [float(r["froude"]) for r in kind if int(r["slot_nx"]) == n]
            if len(frs) >= 2 and min(frs) <= froude <= max(frs):
                return n
    return max(sizes, key=lambda n: (sum(int(r["slot_nx"]) == n for r in kind), n))


def dem_curves(runs: list[dict], *, froude: float | None = None) -> list[DemCurve]:
    """The DEM master curves to compare with, from ``runs`` (:func:`profilometry.io.dem.load_bundled`; empty: none).

    The runs with the layer, and those without, each interpolated linearly in
    Froude number at ``froude`` (:func:`interpolate_by_froude`;
    the slowest run when it is unknown, the nearest end run outside their range;
    the runs of one slot size, :func:`dem_slot_size`).  The layer's curve is the
    one the gap is measured against (``nearest``).  Both Froude numbers are
    :func:`profilometry.core.scales.froude_number`'s.  Runs that never reached a steady
    window (:func:`profilometry.core.measures.reached_steady`) are not compared with.
    """
    runs = [r for r in runs if reached_steady(r["attrs"])]
    out = []
    for layer in (True, False):
        size = dem_slot_size(runs, froude, layer=layer)
        kind = [r for r in runs if bool(r["layer"]) == layer and r["slot_nx"] == size]
        if not kind:
            continue
        target = froude if froude is not None and np.isfinite(froude) else min(r["froude"] for r in kind)
        it = interpolate_by_froude(target, kind)
        if it is None:
            continue
        how = ("interpolated: " + " + ".join(f"{w:.2f}×{n}" for n, w in it["weights"].items()) if it["inside"]
               else f"nearest run {next(iter(it['weights']))}")
        what = "DEM" if layer else "DEM no layer"
        grains = f"spheres μ_p = {it['friction']:g}" if np.isfinite(it["friction"]) else "spheres"  # the DEM's material
        out.append(DemCurve(label=f"{what} ({grains}, θ_M {it['theta_deg']:.1f}°) at Fr={it['froude']:.2f} ({how}), "
                                  f"H = {it['H_grains']:.0f} grains",
                            s=it["s"], h_over_H=it["h_over_H"], speed=float("nan"), froude=it["froude"], layer=layer,
                            nearest=layer, H_grains=it["H_grains"]))
    return out
