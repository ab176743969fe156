"""Experiment against the continuum models and DEM: gaps as numbers, and figures.

Pure functions on arrays; the figures are drawn by :func:`plot_master_comparison`
and :func:`plot_lateral_comparison` (matplotlib ``Figure`` objects, no pyplot state).
"""

from __future__ import annotations

import math
import os

import numpy as np

__all__ = [
    "curve_gap",
    "master_gaps",
    "lateral_gaps",
    "plot_master_comparison",
    "plot_lateral_comparison",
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


def plot_master_comparison(path: str | os.PathLike, s, mean, std, curves: dict, *, title: str = "", theta_M_deg: float | None = None):
    """Master curve with its grey std band against model and DEM curves; PNG at ``path``.

    ``curves`` maps a label to ``(s, h/H)`` or ``(s, h/H, style_dict)``.
    """
    from matplotlib.figure import Figure

    from profilometry.plots.figures import save_figure

    s, mean, std = (np.asarray(a, float) for a in (s, mean, std))
    fig = Figure(figsize=(6.0, 4.0))
    ax = fig.subplots()
    ax.fill_between(s, mean - std, mean + std, color="0.8", label="experiment ± std")
    ax.plot(s, mean, "k-", lw=1.8, label="experiment (mean)")
    if theta_M_deg is not None and np.isfinite(theta_M_deg):
        tip = 1.0 / math.tan(math.radians(theta_M_deg))
        ax.plot([0, tip], [1, 0], "k--", lw=1, label=f"θ_M = {theta_M_deg:.1f}°")
    styles = ["C0-", "C1-", "C2-", "C3-", "C4-", "C5-", "C6-", "C7-"]
    for k, (label, c) in enumerate(curves.items()):
        cs, cf = c[0], c[1]
        kw = c[2] if len(c) > 2 else {}
        ax.plot(cs, cf, styles[k % len(styles)], lw=1.2, label=label, **kw)
    ax.set_xlabel("x / H")
    ax.set_ylabel("h / H")
    ax.set_ylim(0, 1.15)
    low = np.flatnonzero(np.isfinite(mean) & (mean < 0.02))
    tip = s[low[0]] if len(low) else np.nanmax(s)
    ax.set_xlim(0, 1.3 * tip if np.isfinite(tip) and tip > 0 else None)
    ax.legend(fontsize=7, frameon=False)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_lateral_comparison(path: str | os.PathLike, exp, model=None, *, title: str = ""):
    """Edge tracks y-, y+, y_max and H_max of an experiment (markers) and a model (lines)."""
    from matplotlib.figure import Figure

    from profilometry.plots.figures import save_figure

    fig = Figure(figsize=(9.0, 3.6))
    a1, a2 = fig.subplots(1, 2)
    for name, mk in (("y_minus", "o"), ("y_plus", "s"), ("y_max", "+")):
        a1.plot(exp.time, getattr(exp, name), mk, ms=4, mfc="none", label=f"{name} (exp.)")
    a2.plot(exp.time, exp.H_max, "o", ms=4, mfc="none", label="H_max (exp.)")
    if model is not None:
        for name, st in (("y_minus", "C0-"), ("y_plus", "C1-"), ("y_max", "C2-")):
            a1.plot(model.time, getattr(model, name), st, lw=1.2, label=f"{name} (model)")
        a2.plot(model.time, model.H_max, "C3-", lw=1.2, label="H_max (model)")
    a1.set_xlabel("t (s)")
    a1.set_ylabel("y (mm)")
    a2.set_xlabel("t (s)")
    a2.set_ylabel("H_max (mm)")
    for a in (a1, a2):
        a.legend(fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)
