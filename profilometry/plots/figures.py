"""Figures in the paper's style (PNG, matplotlib's Agg backend; never shown on screen).

- :func:`plot_master_curve`: scaled profiles h/H against x/H, the mean with
  the grey standard-deviation band and the dashed theta_M line (figures 6b, 7);
- :func:`plot_master_curves`: several master curves on one figure (figures 8, 9);
- :func:`plot_depth_series`: H(y0, t) with the switch from rapid adjustment
  to slow lateral spreading (figure 4);
- :func:`plot_lateral`: lateral profiles H(y) coloured by increasing time (figures 10, 11);
- :func:`plot_edge_tracks`: y-, y+, y_max and H_max against Omega t and,
  where the scales are known, y/y0 and H_max/H0 against t/t0 (figures 12, 13).

Every function writes the file atomically and returns its path.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from profilometry.core.files import save_figure  # noqa: E402

__all__ = ["plot_master_curve", "plot_master_curves", "plot_depth_series", "plot_lateral", "plot_edge_tracks"]





def _theta_line(ax, s_tip: float, theta: float, **kw):
    if np.isfinite(s_tip) and s_tip > 0:
        ax.plot([0.0, s_tip], [1.0, 0.0], "k--", lw=1.0, label=rf"$\theta_M$ = {theta:.1f}$^\circ$", **kw)


def plot_master_curve(mc, path: str | os.PathLike, *, show_profiles: bool = True, title: str | None = None) -> Path:
    """Scaled profiles, mean, grey std band (the profiles' spread), red band (the mean's measurement uncertainty) and the dashed theta_M line.

    Parameters
    ----------
    mc : MasterCurve
    path : path-like
        Output PNG.
    show_profiles : bool
        Draw the individual scaled profiles (when ``mc.scaled`` holds them).
    title : str, optional
    """
    fig = Figure(figsize=(6.0, 4.0))
    ax = fig.subplots()
    s, mean, std = np.asarray(mc.s), np.asarray(mc.mean), np.asarray(mc.std)
    ax.fill_between(s, mean - std, mean + std, color="0.75", lw=0, label="±1 std")
    if show_profiles and mc.scaled is not None:
        for row in np.asarray(mc.scaled):
            ax.plot(s, row, color="0.45", lw=0.4, alpha=0.6)
    ax.plot(s, mean, "k-", lw=1.5, label=f"mean of {len(mc.H)} profiles")
    parts = [np.asarray(p, dtype=np.float64) for p in (mc.mean_std_stat, mc.mean_std_sys) if p is not None]
    if parts:
        # the measurement's own uncertainty of the mean, beside (not instead of) the profiles' spread
        u = np.sqrt(sum(np.nan_to_num(p, nan=0.0) ** 2 for p in parts))
        u[~np.isfinite(parts[0])] = np.nan
        ax.fill_between(s, mean - u, mean + u, color="C3", alpha=0.5, lw=0, label="±1σ of the mean (measurement: stat, sys)")
    _theta_line(ax, mc.s_tip, mc.theta_M_deg)
    ax.set_xlabel("$x/H$")
    ax.set_ylabel("$h/H$")
    ax.set_ylim(-0.05, 1.1)
    tip = mc.s_tip if np.isfinite(mc.s_tip) else np.nanmax(s)
    ax.set_xlim(0, 1.15 * tip)
    ax.legend(frameon=False, fontsize=8)
    ax.set_title(title or str(mc.attrs.get("material", "")), fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_master_curves(mcs, path: str | os.PathLike, *, labels=None, title: str | None = None) -> Path:
    """Several master curves (means with their theta_M lines) on one figure."""
    mcs = list(mcs)
    labels = list(labels) if labels is not None else [str(m.attrs.get("material", f"#{k}")) for k, m in enumerate(mcs)]
    fig = Figure(figsize=(6.0, 4.0))
    ax = fig.subplots()
    tips = []
    for k, (mc, lab) in enumerate(zip(mcs, labels)):
        c = f"C{k % 10}"
        ax.plot(mc.s, mc.mean, color=c, lw=1.4, label=f"{lab} ({mc.theta_M_deg:.1f}°)")
        if np.isfinite(mc.s_tip):
            ax.plot([0, mc.s_tip], [1, 0], color=c, ls="--", lw=0.8)
            tips.append(mc.s_tip)
    ax.set_xlabel("$x/H$")
    ax.set_ylabel("$h/H$")
    ax.set_ylim(-0.05, 1.1)
    if tips:
        ax.set_xlim(0, 1.15 * max(tips))
    ax.legend(frameon=False, fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_depth_series(series, path: str | os.PathLike, *, title: str | None = None) -> Path:
    """H(y0, t) with the switch from rapid adjustment (RA) to slow lateral spreading (SLS).

    Parameters
    ----------
    series : DepthSeries
        From :func:`profilometry.analysis.master.depth_series`.
    """
    fig = Figure(figsize=(6.0, 3.5))
    ax = fig.subplots()
    ax.plot(series.time, series.H, "k.", ms=3)
    ts = series.t_switch
    if np.isfinite(ts):
        ax.axvline(ts, color="0.3", lw=1.0)
        top = np.nanmax(series.H) if np.isfinite(series.H).any() else 1.0
        ax.text(ts, 1.02 * top, "RA  ", ha="right", va="bottom", fontsize=8)
        ax.text(ts, 1.02 * top, "  SLS", ha="left", va="bottom", fontsize=8)
    ax.set_xlabel("$t$ / s")
    ax.set_ylabel(f"$H(y_0, t)$ / mm   ($y_0$ = {series.y0:.0f} mm)")
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_lateral(lat, path: str | os.PathLike, *, scaled: bool = False, title: str | None = None) -> Path:
    """Lateral profiles H(y) of each sweep coloured by increasing time, edges marked.

    Parameters
    ----------
    lat : LateralSet
    scaled : bool
        Plot H/H0 against y/y0 (needs ``H0_mm`` and ``y0_mm`` in the attributes).
    """
    from matplotlib import cm, colors

    fig = Figure(figsize=(6.5, 4.0))
    ax = fig.subplots()
    H0 = lat.attrs.get("H0_mm")
    y0 = lat.attrs.get("y0_mm")
    if scaled and not (H0 and y0):
        raise ValueError("scaled: the lateral set has no H0_mm / y0_mm attributes")
    fy = 1.0 / float(y0) if scaled else 1.0
    fh = 1.0 / float(H0) if scaled else 1.0
    t = np.asarray(lat.time)
    fin = np.isfinite(t)
    norm = colors.Normalize(vmin=float(np.min(t[fin])) if fin.any() else 0.0, vmax=float(np.max(t[fin])) if fin.any() else 1.0)
    cmap = matplotlib.colormaps["viridis"]
    for k in range(len(t)):
        c = cmap(norm(t[k])) if np.isfinite(t[k]) else "0.5"
        ax.plot(lat.y * fy, lat.H[k] * fh, color=c, lw=1.0)
    thr = float(lat.attrs.get("edge_mm", 0.0) or 0.0)
    ax.plot(lat.y_minus * fy, np.full(len(t), thr * fh), "k|", ms=6)
    ax.plot(lat.y_plus * fy, np.full(len(t), thr * fh), "k|", ms=6)
    sm = cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, label="$t$ / s")
    ax.set_xlabel("$y/y_0$" if scaled else "$y$ / mm")
    ax.set_ylabel("$H/H_0$" if scaled else "$H(y, t)$ / mm")
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_edge_tracks(lats, path: str | os.PathLike, *, labels=None, title: str | None = None) -> Path:
    """Edge tracks of one or several experiments against Omega t (and t/t0 when known).

    Top row: y-, y+ (markers) and y_max (line) against Omega t, and H_max
    against Omega t.  Bottom row (when every set has ``H0_mm``, ``t0_s`` and
    ``y0_mm``): y/y0 against t/t0 and H_max/H0 against t/t0.

    Parameters
    ----------
    lats : LateralSet or sequence of LateralSet
    labels : sequence of str, optional
    """
    if not isinstance(lats, list | tuple):
        lats = [lats]
    labels = list(labels) if labels is not None else [str(l.attrs.get("material", f"#{k}")) for k, l in enumerate(lats)]
    have_scales = all(all(l.attrs.get(k) for k in ("H0_mm", "t0_s", "y0_mm")) for l in lats)
    rows = 2 if have_scales else 1
    fig = Figure(figsize=(9.0, 3.5 * rows))
    axes = np.atleast_2d(fig.subplots(rows, 2))
    markers = "os+dx^v<>"
    for k, (lat, lab) in enumerate(zip(lats, labels)):
        c, mk = f"C{k % 10}", markers[k % len(markers)]
        omega = lat.attrs.get("omega_rad_s")
        try:
            omega = float(omega)
        except (TypeError, ValueError):
            omega = math.nan
        tt = lat.time * omega if np.isfinite(omega) else lat.time
        ax = axes[0, 0]
        ax.plot(tt, lat.y_minus, mk, color=c, ms=4, mfc="none", label=f"{lab}")
        ax.plot(tt, lat.y_plus, mk, color=c, ms=4, mfc="none")
        ax.plot(tt, lat.y_max, "-", color=c, lw=1.0)
        axes[0, 1].plot(tt, lat.H_max, mk, color=c, ms=4, mfc="none", label=lab)
        xl = r"$\Omega t$" if np.isfinite(omega) else "$t$ / s"
        axes[0, 0].set_xlabel(xl)
        axes[0, 1].set_xlabel(xl)
        if have_scales:
            t0, y0, H0 = (float(lat.attrs[k]) for k in ("t0_s", "y0_mm", "H0_mm"))
            ax = axes[1, 0]
            ax.plot(lat.time / t0, lat.y_minus / y0, mk, color=c, ms=4, mfc="none", label=lab)
            ax.plot(lat.time / t0, lat.y_plus / y0, mk, color=c, ms=4, mfc="none")
            ax.plot(lat.time / t0, lat.y_max / y0, "-", color=c, lw=1.0)
            axes[1, 1].plot(lat.time / t0, lat.H_max / H0, mk, color=c, ms=4, mfc="none", label=lab)
    axes[0, 0].set_ylabel(r"$y_-$, $y_+$ (markers), $y_{max}$ (line) / mm")
    axes[0, 1].set_ylabel("$H_{max}$ / mm")
    if have_scales:
        axes[1, 0].set_xlabel("$t/t_0$")
        axes[1, 1].set_xlabel("$t/t_0$")
        axes[1, 0].set_ylabel(r"$y_\pm/y_0$, $y_{max}/y_0$")
        axes[1, 1].set_ylabel("$H_{max}/H_0$")
    axes[0, 1].legend(frameon=False, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)
