"""The model figures of the paper, by its numbers: figures 14-17 (PNG, matplotlib's Agg backend).

* :func:`figure_perpendicular` - perpendicular mu(I) profiles for a set of
  rotation rates, b = 0 and b > 0 (figure 14);
* :func:`figure_planar` - the planar bulldozer from a Gaussian converging onto
  the similarity solution (figure 15);
* :func:`figure_rotating` - the rotating bulldozer (delta = 0) from a parabolic
  mound converging onto its similarity solution (figure 16);
* :func:`figure_three_shapes` - the rotating bulldozer with delta = 2 cm from
  three initial shapes, against an experiment's edge tracks (figure 17);
* :func:`figure_mu_i_fit` - the mu(I) law fitted to master curves against each of them
  (no figure of the paper; :func:`models.fit.fit_mu_i`).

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
from models.fit import master_model  # noqa: E402
from models.lateral import Grid, LateralSolution, planar_equation, rotating_equation, rotating_model, solve  # noqa: E402
from models.perpendicular import perpendicular_profile  # noqa: E402
from models.rheology import TABLE_RADIUS_MM  # noqa: E402
from profilometry.core.files import save_figure  # noqa: E402
from profilometry.core.scales import G_MM_S2  # noqa: E402
from profilometry.core.types import LateralSet  # noqa: E402

__all__ = ["FIGURE14_OMEGAS", "FIGURE17", "FIGURE17_SHAPES", "figure_perpendicular", "figure_planar", "figure_rotating",
           "figure_three_shapes", "figure_mu_i_fit", "planar_figure_run", "rotating_figure_run", "three_shapes_runs"]

#: The rotation rates of the paper's figures 9 and 14, rad/s.
FIGURE14_OMEGAS = (0.05, 0.1, 0.2, 0.4, 0.8, 1.0, 1.5, 2.0)


def _save(fig, path) -> Path:
    path = save_figure(fig, path, dpi=130)
    plt.close(fig)
    return path


def figure_perpendicular(
    path: str | os.PathLike,
    *,
    H_mm: float = 50.0,
    r0_mm: float = 250.0,
    omegas=FIGURE14_OMEGAS,
    b_mm=(0.0, 20.0),
    mu1_deg: float = 21.0,
    mu2_deg: float = 30.0,
    I0: float = 0.3,
    d_mm: float = 1.0,
    g_mm_s2: float = G_MM_S2,
) -> Path:
    """Figure 14: h(x) from eq. (B.10) for each rotation rate (|U_b| = Omega r0), one panel per b.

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
    """The run of figure 15: H(y, 0) = exp(-y^2/10) + 1e-4, snapshots equally spaced in t^2 (units mu/|U_b|)."""
    grid = Grid.uniform(-half_width, half_width, cells)
    t = np.sqrt(np.linspace(0.0, t_end**2, n_snapshots + 1))
    return solve(planar_equation(), grid, np.exp(-grid.centers**2 / 10), t)


def rotating_figure_run(*, t_end: float = 500.0, n_snapshots: int = 20, y0: float = 1.0, width: float = 0.5,
                        length: float | None = None, fine: float = 0.02, stretch: float = 1.01) -> LateralSolution:
    """The run of figure 16: a parabolic mound (int H^2 = 1, centred at y0), delta = 0, twenty snapshots equally spaced
    in t^2 up to t = 500 mu/Omega (the paper's caption).

    The grid follows the dune: cells of ``fine`` (y0 units) over the mound, then each ``stretch`` times the last out to
    ``length`` (default 1.3 times the similarity solution's y+ at ``t_end``: 193 y0 at t = 500), some 560 cells where a
    uniform grid of the initial resolution would need 10^4.
    """
    if length is None:
        length = 1.3 * float(_sim.rotating_extent(t_end, volume=0.5, mu=1.0, omega=1.0))
    y_fine = y0 + 2.0 * width
    edges = list(np.arange(0.0, y_fine, fine))
    dy = fine
    while edges[-1] < length:
        edges.append(edges[-1] + dy)
        dy *= stretch
    grid = Grid(np.asarray(edges))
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


#: The paper's figure 17 (aquarium sand, section 4.2): mu = tan 36, mu_s = tan 33, delta = 2 cm, Omega = 0.05 rad/s, y0 = 25 cm, m = 1 kg.
FIGURE17 = {"mu": math.tan(math.radians(36.0)), "mu_s": math.tan(math.radians(33.0)), "omega_rad_s": 0.05, "delta_mm": 20.0,
            "y0_mm": 250.0, "mass_g": 1000.0}
#: Its three initial shapes and their line styles (the caption's: triangle dotted, rearranged sandpile solid, limited dashed).
FIGURE17_SHAPES = (("triangle", ":", "triangle"), ("sandpile", "-", "rearranged sandpile"), ("limited-sandpile", "--", "slope-limited sandpile"))


def three_shapes_runs(*, volume_mm3: float, t_end_s: float = 60.0, every_s: float = 5.0, table_radius_mm: float | None = TABLE_RADIUS_MM,
                      mu: float = FIGURE17["mu"], mu_s: float = FIGURE17["mu_s"], omega_rad_s: float = FIGURE17["omega_rad_s"],
                      delta_mm: float = FIGURE17["delta_mm"], y0_mm: float = FIGURE17["y0_mm"], cell_mm: float = 1.0,
                      edge_mm: float | None = None) -> dict:
    """The runs of figure 17: the rotating model from each of the three initial shapes, one grid for all.

    Returns
    -------
    dict
        ``{shape: LateralSet}`` with snapshots every ``every_s`` s from 0 to ``t_end_s``.
    """
    times = np.arange(0.0, t_end_s + 0.5 * every_s, every_s)
    out = {}
    for shape, _, _ in FIGURE17_SHAPES:
        out[shape] = rotating_model(mu=mu, omega_rad_s=omega_rad_s, delta_mm=delta_mm, volume_mm3=volume_mm3, y0_mm=y0_mm,
                                    times_s=times, initial=shape, mu_s=mu_s, cell_mm=cell_mm, edge_mm=edge_mm,
                                    table_radius_mm=table_radius_mm)
    return out


def figure_three_shapes(path: str | os.PathLike, *, volume_mm3: float, measured: LateralSet | None = None, runs: dict | None = None,
                        **kw) -> Path:
    """Figure 17: the rotating model (delta = 2 cm) from three initial shapes of the same volume, against the edge tracks.

    Main panel: H(y, t) every 5 s for each shape (triangle dotted, rearranged
    sandpile solid, slope-limited sandpile dashed); insets: y_-, y_max, y_+
    and H_max against t, with the measured tracks of ``measured`` (an
    experiment's ``lateral.h5``) as dots.  The rim of the table, when the
    runs have one, is marked and the volume each run lost over it is in the legend.

    Parameters
    ----------
    path : path
        Output PNG.
    volume_mm3 : float
        Grain volume m / rho, mm^3 (the paper's: 1 kg of aquarium sand).
    measured : LateralSet, optional
        The experiment's edge tracks (mm, s).
    runs : dict, optional
        ``{shape: LateralSet}`` from :func:`three_shapes_runs` (computed if absent, with ``kw``).
    """
    runs = three_shapes_runs(volume_mm3=volume_mm3, **kw) if runs is None else runs
    fig = plt.figure(figsize=(10, 6.2))
    ax = fig.add_axes([0.07, 0.1, 0.56, 0.82])
    axs = [fig.add_axes([0.71, 0.56, 0.27, 0.36]), fig.add_axes([0.71, 0.1, 0.27, 0.36])]
    rim = None
    for shape, style, label in FIGURE17_SHAPES:
        lat = runs[shape]
        rim = lat.attrs.get("rim_mm", rim)
        lost = lat.attrs.get("volume_lost_mm3")
        lab = label + (f" (lost over the rim by {lat.attrs['t_lost_s']:.0f} s: {max(lost, 0.0) / lat.attrs['volume_mm3'] * 100:.1f} %)"
                       if lost is not None else "")
        for k in range(len(lat.time)):
            ax.plot(lat.y / 10, lat.H[k] / 10, "k" + style, lw=0.7, label=lab if k == 0 else None)
        for track, col in (("y_minus", "C0"), ("y_max", "C2"), ("y_plus", "C3")):
            axs[0].plot(lat.time, getattr(lat, track) / 10, col + style, lw=1)
        axs[1].plot(lat.time, lat.H_max / 10, "k" + style, lw=1)
    if measured is not None:
        for track, col, name in (("y_minus", "C0", "$y_-$"), ("y_max", "C2", "$y_{max}$"), ("y_plus", "C3", "$y_+$")):
            axs[0].plot(measured.time, getattr(measured, track) / 10, "o", color=col, ms=3, label=name + " measured")
        axs[1].plot(measured.time, measured.H_max / 10, "ko", ms=3, label="$H_{max}$ measured")
        axs[0].legend(fontsize=6)
        axs[1].legend(fontsize=6)
    if rim is not None:
        ax.axvline(rim / 10, color="0.5", lw=0.8)
        ax.text(rim / 10, ax.get_ylim()[1] * 0.95, " rim", fontsize=7, color="0.4")
        axs[0].axhline(rim / 10, color="0.5", lw=0.8)
    ax.set_xlabel("y (cm)")
    ax.set_ylabel("H (cm)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, loc="upper right")
    a = next(iter(runs.values())).attrs
    ax.set_title(f"rotating bulldozer, eq. (advectiondiffusion): $\\mu$ = {a['mu']:.3g}, $\\delta$ = {a['delta_mm'] / 10:g} cm, "
                 f"$\\Omega$ = {a['omega_rad_s']:g} rad/s, $y_0$ = {a['y0_mm'] / 10:g} cm", fontsize=9)
    axs[0].set_ylabel("$y_-$, $y_{max}$, $y_+$ (cm)", fontsize=8)
    axs[1].set_ylabel("$H_{max}$ (cm)", fontsize=8)
    axs[1].set_xlabel("t (s)", fontsize=8)
    for a_ in axs:
        a_.tick_params(labelsize=7)
    return _save(fig, path)


def figure_mu_i_fit(path: str | os.PathLike, curves, fit, *, labels=None, compare: dict | None = None) -> Path:
    """The fitted mu(I) model against every master curve (one panel each), with the fitted values +- their errors.

    Parameters
    ----------
    path : path
        Output PNG.
    curves : sequence of MasterCurve
        The master curves the fit used.
    fit : models.fit.MuIFit
        The result of :func:`models.fit.fit_mu_i` on them.
    labels : sequence of str, optional
        A title per curve (default: its Froude number and |U_b|).
    compare : dict, optional
        ``{"mu1_deg":, "mu2_deg":, "I0":}``: another law drawn dashed (e.g. the defaults).
    """
    curves = list(curves)
    n = len(curves)
    cols = min(n, 3)
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False, sharey=True)
    for k, (ax, mc) in enumerate(zip(axes.flat, curves)):
        s, mean, std = np.asarray(mc.s), np.asarray(mc.mean), np.asarray(mc.std)
        ax.fill_between(s, mean - std, mean + std, color="0.85", label="measured ± std")
        ax.plot(s, mean, "k-", lw=1.2, label="measured")
        ax.plot(fit.model_s[k], fit.model[k], "r-", lw=1.2, label="fitted μ(I) model")
        if compare is not None:
            ax.plot(s, master_model(s, H_mm=float(fit.H_mm[k]), speed_mm_s=float(fit.speed_mm_s[k]), d_mm=fit.d_mm, b_mm=fit.b_mm,
                                    **compare), "b--", lw=1, label="μ1 = {mu1_deg:g}°, μ2 = {mu2_deg:g}°, I0 = {I0:g}".format(**compare))
        ax.set_title(labels[k] if labels is not None else
                     f"Fr = {fit.froude[k]:.2f}, |U_b| = {fit.speed_mm_s[k]:.0f} mm/s, H = {fit.H_mm[k]:.0f} mm", fontsize=8)
        ax.set_xlabel("x / H")
        ax.set_ylim(bottom=0)
        ax.set_xlim(left=0)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    axes[0, 0].set_ylabel("h / H")
    axes[0, 0].legend(fontsize=7)
    text = fit.text().replace("mu1", "μ1").replace("mu2", "μ2").replace(" deg", "°")
    fig.suptitle(f"μ(I) fitted to {n} master curves (b = {fit.b_mm:g} mm, d = {fit.d_mm:g} mm): {text}; χ²/dof = {fit.chi2_reduced:.2f}",
                 fontsize=9, wrap=True)
    fig.tight_layout()
    return _save(fig, path)


def figure_planar(path: str | os.PathLike, solution: LateralSolution | None = None) -> Path:
    """Figure 15: the planar bulldozer converging onto eqs. (pbsim1)-(pbsim2)."""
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
    """Figure 16: the rotating bulldozer (delta = 0) converging onto eqs. (ssrot1)-(ssrot2)."""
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
