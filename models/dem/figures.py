"""Figures of DEM results (matplotlib, Agg): the paper's figures 17 and 18 from summaries."""

from __future__ import annotations

import os
from pathlib import Path


__all__ = ["summary_figure", "profiles_figure"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path) -> Path:
    from profilometry.plots import save_figure

    fig.tight_layout()
    path = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _scale_note(runs: list[dict]) -> str:
    parts = sorted({(r["particles"], r["layer"]) for r in runs}, key=lambda t: not t[1])
    txt = ", ".join(f"{n} particles ({'layer' if lay else 'no layer'})" for n, lay in parts)
    passes = ", ".join(f"{r['passes_run']:.1f}" for r in runs)
    return f"reduced runs: {txt}; passes {passes}"


def summary_figure(runs: list[dict], path: str | os.PathLike) -> Path:
    """H, angle, M_w and (mu_x, mu_z) against |U_b| (paper, figure 17) -> PNG at ``path``.

    ``runs`` are dicts as returned by :func:`models.dem.io.load_bundled`.
    """
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(9, 7))
    for lay, mk in ((True, "s"), (False, "^")):
        rr = sorted([r for r in runs if r["layer"] == lay], key=lambda r: r["speed"])
        if not rr:
            continue
        U = [r["speed"] for r in rr]
        lab = "with layer" if lay else "no layer"
        ax[0, 0].plot(U, [r["H"] for r in rr], mk + "-", label=lab)
        ax[0, 1].plot(U, [r["theta_deg"] for r in rr], mk + "-", label=lab)
        ax[1, 0].plot(U, [r["M_w"] for r in rr], mk + "-", label=lab)
        ax[1, 1].plot(U, [r["mu_x"] for r in rr], mk + "-", label=f"$\\mu_x$ {lab}")
        ax[1, 1].plot(U, [r["mu_z"] for r in rr], mk + "--", mfc="none", label=f"$\\mu_z$ {lab}")
    for a, t in zip(ax.ravel(), ["H (radii)", "angle (deg)", "$M_w$ (particles)", "friction coefficients"]):
        a.set_xlabel("$|U_b|$")
        a.set_ylabel(t)
        if a.lines:
            a.legend(fontsize=8)
    fig.suptitle("DEM narrow slot, steady state\n" + _scale_note(runs), fontsize=9)
    return _save(plt, fig, path)


def profiles_figure(runs: list[dict], path: str | os.PathLike) -> Path:
    """Steady profiles h(x) and master curves h/H against x/H (paper, figure 18) -> PNG."""
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(10, 7))
    for col, lay in enumerate((True, False)):
        for r in sorted([r for r in runs if r["layer"] == lay], key=lambda r: r["speed"]):
            lab = f"|U_b|={r['speed']:g}, Fr={r['froude']:.2f}"
            ax[0, col].plot(r["x"], r["h"], label=lab)
            ax[1, col].plot(r["s"], r["h_over_H"], label=lab)
        ax[0, col].set_title("with layer" if lay else "no layer", fontsize=9)
        ax[0, col].set_xlabel("x (radii)")
        ax[0, col].set_ylabel("h (radii)")
        ax[1, col].set_xlabel("x / H")
        ax[1, col].set_ylabel("(h - h_layer) / H")
        ax[1, col].set_xlim(0, 4)
        for a in ax[:, col]:
            if a.lines:
                a.legend(fontsize=7)
    fig.suptitle("DEM narrow slot, steady profiles\n" + _scale_note(runs), fontsize=9)
    return _save(plt, fig, path)
