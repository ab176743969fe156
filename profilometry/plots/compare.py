"""Figures of the experiment against the continuum model and the DEM."""

from __future__ import annotations

import math
import os

import numpy as np

from profilometry.core.files import save_figure

__all__ = ["plot_master_comparison", "plot_lateral_comparison"]


def plot_master_comparison(path: str | os.PathLike, s, mean, std, curves: dict, *, title: str = "", theta_M_deg: float | None = None):
    """Master curve with its grey std band against model and DEM curves; PNG at ``path``.

    ``curves`` maps a label to ``(s, h/H)`` or ``(s, h/H, style_dict)``.
    """
    from matplotlib.figure import Figure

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
