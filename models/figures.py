"""Figures of the paper's figures 11, 12 and 13 type (PNG, matplotlib's Agg backend).

* :func:`figure_perpendicular` - perpendicular mu(I) profiles for a set of
  rotation rates, b = 0 and b > 0 (figure 11);
* :func:`figure_planar` - the planar bulldozer from a Gaussian converging onto
  the similarity solution (figure 12);
* :func:`figure_rotating` - the rotating bulldozer (delta = 0) from a parabolic
  mound converging onto its similarity solution (figure 13).

The computations are the library's; these functions only draw and save.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

from models import initial as _initial  # noqa: E402
from models import similarity as _sim  # noqa: E402
from models.lateral import Grid, LateralSolution, planar_equation, rotating_equation, solve  # noqa: E402
from models.perpendicular import perpendicular_profile  # noqa: E402
from profilometry.core.files import save_figure  # noqa: E402
from profilometry.core.scales import G_MM_S2  # noqa: E402

__all__ = ["FIGURE11_OMEGAS", "figure_perpendicular", "figure_planar", "figure_rotating", "planar_figure_run", "rotating_figure_run"]

#: The rotation rates of the paper's figures 10-11, rad/s.
FIGURE11_OMEGAS = (0.05, 0.1, 0.2, 0.4, 0.8, 1.0, 1.5, 2.0)


def _save(fig, path) -> Path:
    path = save_figure(fig, path, dpi=130)
    plt.close(fig)
    return path


def figure_perpendicular(
    path: str | os.PathLike,
    *,
    H_mm: float = 50.0,
    r0_mm: float = 250.0,
    omegas=FIGURE11_OMEGAS,
    b_mm=(0.0, 20.0),
    mu1_deg: float = 21.0,
    mu2_deg: float = 30.0,
    I0: float = 0.3,
    d_mm: float = 1.0,
    g_mm_s2: float = G_MM_S2,
) -> Path:
    """Figure 11: h(x) from eq. (B.10) for each rotation rate (|U_b| = Omega r0), one panel per b.

    Overturning fronts (|U_b| >= sqrt(g b)) are drawn down to the depth where
    they become vertical and marked with a cross.
    """
    mu1, mu2 = math.tan(math.radians(mu1_deg)), math.tan(math.radians(mu2_deg))
    fig, axes = plt.subplots(1, len(b_mm), figsize=(5.5 * len(b_mm), 4.2), squeeze=False)
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(omegas)))
    for ax, b in zip(axes[0], b_mm, strict=True):
        for om, c in zip(omegas, colours, strict=True):
            p = perpendicular_profile(H=H_mm, speed=om * r0_mm, mu1=mu1, mu2=mu2, I0=I0, d=d_mm, b=b, g=g_mm_s2, allow_overturn=True)
            label = f"$\\Omega$={om:g} rad/s, Fr={p.froude:.2f}" + (" (overturns)" if p.overturned else "")
            ax.plot(p.x / 10, p.h / 10, color=c, label=label)
            if p.overturned:
                ax.plot([p.x[-1] / 10] * 2, [p.h[-1] / 10, 0], color=c, ls=":")
                ax.plot(p.x[-1] / 10, p.h[-1] / 10, "x", color=c)
        ax.set_xlabel("x (cm)")
        ax.set_ylabel("h (cm)")
        ax.set_title(f"b = {b / 10:g} cm")
        ax.set_ylim(bottom=0)
        ax.set_xlim(left=0)
        ax.legend(fontsize=6.5)
    fig.suptitle(f"eq. (B.10): $\\mu_1$=tan {mu1_deg:g}°, $\\mu_2$=tan {mu2_deg:g}°, $I_0$={I0:g}, H={H_mm / 10:g} cm, d={d_mm:g} mm, r0={r0_mm / 10:g} cm", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def planar_figure_run(*, t_end: float = 1e3, n_snapshots: int = 10, half_width: float = 60.0, cells: int = 480) -> LateralSolution:
    """The run of figure 12: H(y, 0) = exp(-y^2/10) + 1e-4, snapshots equally spaced in t^2 (units mu/|U_b|)."""
    grid = Grid.uniform(-half_width, half_width, cells)
    t = np.sqrt(np.linspace(0.0, t_end**2, n_snapshots + 1))
    return solve(planar_equation(), grid, np.exp(-grid.centers**2 / 10), t)


def rotating_figure_run(*, t_end: float = 50.0, n_snapshots: int = 20, y0: float = 1.0, width: float = 0.5,
                        length: float = 40.0, cells: int = 1200) -> LateralSolution:
    """The run of figure 13: a parabolic mound (int H^2 = 1, centred at y0), delta = 0, snapshots equally spaced in t^2."""
    grid = Grid.uniform(0.0, length, cells)
    t = np.sqrt(np.linspace(0.0, t_end**2, n_snapshots + 1))
    return solve(rotating_equation(0.0), grid, _initial.parabola(grid.centers, volume=0.5, mu=1.0, y0=y0, width=width), t)


def _similarity_insets(ax_in, t, tracks, sims, labels):
    for (v, s, lab, st) in zip(tracks, sims, labels, ("-", "--", "-."), strict=False):
        ax_in.loglog(t, v, "k" + st, lw=1, label=lab)
        ax_in.loglog(t, s, "r.", ms=3)
    ax_in.legend(fontsize=6)
    ax_in.tick_params(which="both", labelsize=6)
    ax_in.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax_in.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax_in.set_xlabel("t", fontsize=6)


def figure_planar(path: str | os.PathLike, solution: LateralSolution | None = None) -> Path:
    """Figure 12: the planar bulldozer converging onto eqs. (pbsim1)-(pbsim2)."""
    sol = planar_figure_run() if solution is None else solution
    V = sol.dune_mass()[0] / 2.0
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k in range(1, len(sol.t)):
        ax.plot(sol.y, sol.H[k], "k-", lw=0.8)
        ax.plot(sol.y, _sim.planar_profile(sol.y, sol.t[k], volume=V, mu=1, speed=1), "r--", lw=0.7)
    ax.plot(sol.y, sol.H[0], "k:", lw=0.8)
    ax.set_xlabel("y")
    ax.set_ylabel("H")
    ax.set_title(f"planar bulldozer, eq. (pb): Gaussian $e^{{-y^2/10}}$ + $10^{{-4}}$ to t = {sol.t[-1]:g} $\\mu/|U_b|$", fontsize=9)
    t = sol.t[1:]
    _, yp = sol.edges()
    _, hm = sol.maximum()
    ins = ax.inset_axes([0.68, 0.55, 0.3, 0.4])
    _similarity_insets(ins, t, [yp[1:], hm[1:]],
                       [_sim.planar_extent(t, volume=V, mu=1, speed=1), _sim.planar_hmax(t, volume=V, mu=1, speed=1)],
                       ["Y(t)", "$H_{max}$(t)"])
    fig.tight_layout()
    return _save(fig, path)


def figure_rotating(path: str | os.PathLike, solution: LateralSolution | None = None) -> Path:
    """Figure 13: the rotating bulldozer (delta = 0) converging onto eqs. (ssrot1)-(ssrot2)."""
    sol = rotating_figure_run() if solution is None else solution
    V = sol.dune_mass()[0] / 2.0
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k in range(1, len(sol.t)):
        ax.plot(sol.y, sol.H[k], "k-", lw=0.8)
        ax.plot(sol.y, _sim.rotating_profile(sol.y, sol.t[k], volume=V, mu=1, omega=1), "r--", lw=0.7)
    ax.plot(sol.y, sol.H[0], "k:", lw=0.8)
    ax.set_xlabel("y / y0")
    ax.set_ylabel("H / H0")
    ax.set_ylim(0, 1.1 * sol.H[1].max())
    ax.set_title(f"rotating bulldozer, eq. (advectiondiffusion), $\\delta$ = 0, to t = {sol.t[-1]:g} $\\mu/\\Omega$", fontsize=9)
    t = sol.t[1:]
    _, yp = sol.edges()
    ym, hm = sol.maximum()
    ins = ax.inset_axes([0.62, 0.5, 0.36, 0.45])
    _similarity_insets(
        ins, t, [yp[1:], ym[1:], hm[1:]],
        [_sim.rotating_extent(t, volume=V, mu=1, omega=1), _sim.rotating_ymax(t, volume=V, mu=1, omega=1),
         _sim.rotating_hmax(t, volume=V, mu=1, omega=1)],
        ["$y_+$", "$y_{max}$", "$H_{max}$"],
    )
    fig.tight_layout()
    return _save(fig, path)
