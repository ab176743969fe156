"""Figures of DEM results (matplotlib, Agg): the paper's figures 18-20 and 22-23 from summaries."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from models.dem.analysis import PAPER_SPREAD, power_law_fit
from models.dem.params import PAPER_NX, PAPER_SPREAD_PARTICLES
from profilometry.core.files import save_figure
from profilometry.core.measures import reached_steady

__all__ = ["summary_figure", "profiles_figure", "flow_figure", "spread_figure"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path) -> Path:

    fig.tight_layout()
    path = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _nx(r: dict) -> int:
    return int(r.get("slot_nx", r.get("attrs", {}).get("slot_nx", 60)))


def _steady(r: dict) -> bool:
    return reached_steady(r.get("attrs", {}))


def _scale_note(runs: list[dict]) -> str:
    """Sizes (slot length, grains), passes and which runs reached a steady window."""
    sizes = []
    for nx in sorted({_nx(r) for r in runs}):
        parts = sorted({(r["particles"], r["layer"]) for r in runs if _nx(r) == nx}, key=lambda t: not t[1])
        txt = ", ".join(f"{n} ({'layer' if lay else 'no layer'})" for n, lay in parts)
        sizes.append(f"{nx} x 5 DELTA{' (the paper)' if nx == PAPER_NX else ' (reduced)'}: {txt} grains")
    passes = ", ".join(f"{r['passes_run']:.1f}{'' if _steady(r) else '*'}" for r in runs)
    return "; ".join(sizes) + f"\npasses {passes} (*: no steady window found in M_w(t); dashed)"


def summary_figure(runs: list[dict], path: str | os.PathLike) -> Path:
    """H, angle, M_w and (mu_x, mu_z) against |U_b| (paper, figure 19) -> PNG at ``path``.

    ``runs`` are dicts as returned by :func:`profilometry.io.dem.load_bundled`.
    """
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(9, 7))
    for (lay, nx), mk in zip([(lay, nx) for lay in (True, False) for nx in sorted({_nx(r) for r in runs})],
                             ("s", "D", "^", "v")):
        rr = sorted([r for r in runs if r["layer"] == lay and _nx(r) == nx], key=lambda r: r["speed"])
        if not rr:
            continue
        U = [r["speed"] for r in rr]
        lab = ("with layer" if lay else "no layer") + f", {nx} DELTA"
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
    fig.suptitle("DEM narrow slot: averages over the steady window (the last half where none)\n" + _scale_note(runs),
                 fontsize=9)
    return _save(plt, fig, path)


def profiles_figure(runs: list[dict], path: str | os.PathLike) -> Path:
    """Steady profiles h(x) and master curves h/H against x/H (paper, figure 20) -> PNG."""
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(10, 7))
    for col, lay in enumerate((True, False)):
        for r in sorted([r for r in runs if r["layer"] == lay], key=lambda r: r["speed"]):
            lab = f"|U_b|={r['speed']:g}, Fr={r['froude']:.2f}, {_nx(r)} DELTA, {r['passes_run']:.1f} passes"
            ls = "-" if _steady(r) else "--"
            ax[0, col].plot(r["x"], r["h"], ls, label=lab)
            ax[1, col].plot(r["s"], r["h_over_H"], ls, label=lab)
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


def flow_figure(datasets: list, path: str | os.PathLike) -> Path:
    """Steady flow in the wedge (paper, figure 18) -> PNG: one row per slot run.

    Left: the packing fraction on the (x, z) plane with the streamlines of
    the mean velocity (blade frame) and the free surface; right: vertical
    profiles of ``u`` at the file's x stations against the Bagnold profile.

    Parameters
    ----------
    datasets : list of Dataset
        Slot files read with :func:`profilometry.io.dem.read_slot` (``phi``, ``u``,
        ``w`` on (x, z); ``h``; ``u_dem``, ``u_bagnold`` on (station, z)).
    """

    plt = _plt()
    n = len(datasets)
    fig, ax = plt.subplots(n, 2, figsize=(11, 3.6 * n), squeeze=False, gridspec_kw={"width_ratios": [2.2, 1]})
    for row, ds in zip(ax, datasets):
        a = ds.attrs
        x, z = np.asarray(ds["x"]), np.asarray(ds["z"])
        phi = np.asarray(ds["phi"], float)
        keep = x >= 0
        im = row[0].pcolormesh(x[keep], z, phi[keep].T, shading="nearest", cmap="viridis", vmin=0, vmax=0.65)
        fig.colorbar(im, ax=row[0], label="packing fraction", fraction=0.04)
        U, W = (np.where(phi > 0.2, np.asarray(ds[k], float), np.nan)[keep].T for k in ("u", "w"))
        if np.isfinite(U).sum() > 10:
            row[0].streamplot(x[keep], z, np.nan_to_num(U), np.nan_to_num(W), color="w", linewidth=0.6, density=1.2,
                              arrowsize=0.6)
        row[0].plot(x[keep], np.asarray(ds["h"])[keep], "r-", lw=1, label="free surface (half bulk packing)")
        top = np.nanmax(np.asarray(ds["h"])[keep]) if np.isfinite(ds["h"]).any() else z[-1]
        row[0].set_ylim(0, top + 6)
        row[0].set_xlim(0, x[keep][-1])
        lay = "with layer" if a.get("layer") else "no layer"
        row[0].set_title(f"{lay}, |U_b| = {float(a['speed']):g}, Fr = {float(a['froude']):.2f} "
                         f"({int(a['particles'])} particles, {int(a.get('slot_nx', 60))} DELTA, "
                         f"{float(a['passes_run']):.1f} passes)", fontsize=9)
        row[0].set_xlabel("x (radii)")
        row[0].set_ylabel("z (radii)")
        row[0].legend(fontsize=7, loc="upper right")
        for k, xs in enumerate(np.asarray(ds["station"])):
            c = f"C{k}"
            row[1].plot(np.asarray(ds["u_dem"])[k], z, "-", color=c, label=f"DEM, x = {xs:.0f}")
            row[1].plot(np.asarray(ds["u_bagnold"])[k], z, "--", color=c, label="Bagnold" if k == 0 else None)
        row[1].set_xlabel("u (sqrt(g r))")
        row[1].set_ylabel("z (radii)")
        row[1].set_ylim(0, top + 6)
        row[1].legend(fontsize=7)
    fig.suptitle("DEM narrow slot: packing fraction, streamlines, u(z) against Bagnold", fontsize=9)
    return _save(plt, fig, path)


def _mass_inset(ins, t: np.ndarray, mw: np.ndarray, a) -> None:
    """The wedge mass M_w(t) of a spreading run, normalised where it is defined, against the paper's exponent for its kind.

    M_w counts the grains moving with the blade; in the collapse of the first tens of time units it exceeds the
    number of grains, so it is normalised by its power-law fit (:func:`models.dem.analysis.power_law_fit`) over the
    window of the paper's fits (t > ``joint_t_min``, 50) at the start of that window.  The paper's exponent is -0.14
    with a layer (its figure 23a); without one the mass is constant (the powers of H, Y and X sum to -0.04).
    """
    t_fit = float(a.get("joint_t_min", 50.0))
    ok = np.isfinite(mw) & (t > 0) & (mw > 0)
    late = ok & (t > t_fit)
    A, p = power_law_fit(t[late], mw[late]) if late.sum() >= 2 else (np.nan, np.nan)
    ref = A * t_fit**p if np.isfinite(A) and np.isfinite(p) else (float(np.median(mw[late])) if late.any() else np.nan)
    if not np.isfinite(ref) or ref <= 0:
        return
    ins.loglog(t[ok & ~late], mw[ok & ~late] / ref, ".", color="0.6", ms=2)
    ins.loglog(t[late], mw[late] / ref, "k.", ms=2)
    if np.isfinite(p):
        ins.loglog(t[late], A * t[late] ** p / ref, "r-", lw=0.8)
    if a.get("layer"):
        paper = f"paper, with a layer: {PAPER_SPREAD['p_M_layer']:g}"
    else:
        s = PAPER_SPREAD["p_Y_nolayer"] + 2 * PAPER_SPREAD["p_X_nolayer"]
        paper = f"paper, no layer: constant (powers of H, Y, X sum to {s:.2f})"
    ins.set_title(f"M_w / M_w(t = {t_fit:g}), fit over t > {t_fit:g}: p = {p:.2f}\n{paper}", fontsize=5.5)
    ins.tick_params(labelsize=5)


def spread_figure(ds, path: str | os.PathLike, *, n_profiles: int = 8) -> Path:
    """Lateral spreading (paper, figures 22-23) -> PNG.

    Panels: the lateral profile along the blade H(y) at several times; the
    same scaled by its maximum and half-width against the parabola of the
    planar similarity solution; Y(t) and H(t) against ``t - t_v`` with the
    fitted power laws and the similarity exponents 2/5 and -1/5; the
    centre-line profiles scaled by H.

    Parameters
    ----------
    ds : Dataset
        A spread file (:func:`profilometry.io.dem.read_slot`).
    """

    plt = _plt()
    a = ds.attrs
    t, y = np.asarray(ds["time"]), np.asarray(ds["y"])
    lat = np.asarray(ds["H_lateral"], float)
    H, Y = np.asarray(ds["H"], float), np.asarray(ds["Y"], float)
    pick = np.unique(np.linspace(0, len(t) - 1, min(n_profiles, len(t))).round().astype(int))
    fig, ax = plt.subplots(2, 2, figsize=(10, 7.5))
    cmap = plt.get_cmap("viridis")
    for n, k in enumerate(pick):
        c = cmap(n / max(len(pick) - 1, 1))
        ax[0, 0].plot(y, lat[k], color=c, label=f"t = {t[k]:.0f}")
        if np.isfinite(H[k]) and np.isfinite(Y[k]) and H[k] > 0:
            yc = float(np.asarray(ds["y_c"])[k]) if "y_c" in ds and np.isfinite(ds["y_c"][k]) else 0.0
            ax[0, 1].plot((y - yc) / Y[k], lat[k] / H[k], ".", ms=3, color=c)
        if "h_centre" in ds:
            ax[1, 1].plot(np.asarray(ds["x"]) / H[k], np.asarray(ds["h_centre"])[k] / H[k], color=c)
    eta = np.linspace(-1, 1, 101)
    ax[0, 1].plot(eta, 1 - eta**2, "k--", label="similarity: 1 - (y/Y)$^2$")
    ax[0, 0].set_xlabel("y (radii)")
    ax[0, 0].set_ylabel("H(0, y) (radii)")
    ax[0, 0].legend(fontsize=7)
    ax[0, 1].set_xlim(-1.6, 1.6)
    ax[0, 1].set_ylim(-0.05, 1.3)
    ax[0, 1].set_xlabel("y / Y(t)")
    ax[0, 1].set_ylabel("H / H$_{max}$")
    ax[0, 1].legend(fontsize=7)
    for key, vals, p_sim, mk in (("Y", Y, 0.4, "o"), ("H", H, -0.2, "s")):
        tv = float(a.get(f"t_v_{key}", np.nan))
        tv = tv if np.isfinite(tv) else 0.0
        ok = np.isfinite(vals) & (t - tv > 0)
        A, p = float(a.get(f"A_{key}", np.nan)), float(a.get(f"p_{key}", np.nan))
        ax[1, 0].loglog(t[ok] - tv, vals[ok], mk, ms=4, mfc="none",
                        label=f"{key} (DEM)" + ("" if np.isfinite(p) else ": no free power law identified"))
        if ok.any() and np.isfinite(A) and np.isfinite(p):
            tt = np.geomspace((t[ok] - tv).min(), (t[ok] - tv).max(), 50)
            ax[1, 0].loglog(tt, A * tt**p, "-", lw=1, label=f"fit: p = {p:.3f} (similarity {p_sim:g})")
        # the paper's joint fit Y0 (1 + t/t0)^p1, X0 (1 + t/t0)^p2, H = mu X (dashed), on the same axis
        j = {k: float(a.get(f"joint_{k}", np.nan)) for k in ("Y0", "X0", "mu", "p1", "p2", "t0")}
        if ok.any() and all(np.isfinite(v) for v in j.values()):
            tj = np.geomspace(max(float(a.get("joint_t_min", 0.0)), t[ok].min()), t[ok].max(), 50)
            vj = (j["Y0"] * (1 + tj / j["t0"]) ** j["p1"] if key == "Y"
                  else j["mu"] * j["X0"] * (1 + tj / j["t0"]) ** j["p2"])
            pj = j["p1"] if key == "Y" else j["p2"]
            ax[1, 0].loglog(tj - tv, vj, "--", color="grey", lw=1,
                            label=f"joint fit (1 + t/t0)$^{{{pj:.2f}}}$ (paper {0.34 if key == 'Y' else -0.19:g} no layer)")
    if "Y_quad" in ds:  # the paper's edges: zeros of the fitted quadratic (models.dem.analysis.quadratic_edges)
        yq, pq = np.asarray(ds["Y_quad"], float), float(a.get("p_Y_quad", np.nan))
        tv = float(a.get("t_v_Y_quad", np.nan))
        tv = tv if np.isfinite(tv) else 0.0
        ok = np.isfinite(yq) & (t - tv > 0)
        ax[1, 0].loglog(t[ok] - tv, yq[ok], "^", ms=3, mfc="none", color="tab:red",
                        label="Y, zeros of the fitted quadratic (paper's rule)" + (f": p = {pq:.3f}" if np.isfinite(pq) else ""))
        if "domain_half_width" in a:
            ax[1, 0].axhline(float(a["domain_half_width"]), color="tab:red", ls=":", lw=1,
                             label=f"periodic half-width (edges at most {float(a['domain_ratio_max']):.2f} of it)")
    if "M_w" in ds and np.isfinite(np.asarray(ds["M_w"], float)).sum() > 1:
        _mass_inset(ax[1, 1].inset_axes([0.64, 0.6, 0.33, 0.33]), t, np.asarray(ds["M_w"], float), a)  # top right: x/H > 3
    ax[1, 0].set_xlabel("t - t$_v$ (virtual origin of each fit)")
    ax[1, 0].set_ylabel("radii")
    ax[1, 0].legend(fontsize=7)
    ax[1, 1].set_xlabel("x / H")
    ax[1, 1].set_ylabel("h(x, 0) / H")
    ax[1, 1].set_xlim(0, 4)
    ax[1, 1].set_ylim(-0.05, 1.3)
    lay = "with layer" if a.get("layer") else "no layer"
    paper_n = PAPER_SPREAD_PARTICLES[0 if a.get("layer") else 1]
    size = "the paper's size" if int(a["particles"]) > 0.5 * paper_n else "reduced"
    far = "" if a.get("run_finished", True) else f"unfinished at t = {float(t[-1]):.0f}, "
    note = (f"DEM lateral spreading, {lay}, |U_b| = {float(a['speed']):g}: {int(a['particles'])} particles, "
            f"{int(a['copies'])} copies of the slot ({size}; the paper: {paper_n:,} {lay})\n{far}"
            + (f"copies decorrelated {int(a['decorrelate_steps'])} steps" if int(a.get("decorrelate_steps", 0)) else
               "copies not decorrelated"))
    if np.isfinite(float(a.get("Y_ratio", np.nan))):
        note += (f"; Y / similarity {float(a['Y_ratio']):.2f}, H / similarity {float(a['H_ratio']):.2f} "
                 f"(V = {float(a['V']):.0f} r$^3$, mu_eff = {float(a['mu_eff']):.3f})")
    fig.suptitle(note, fontsize=9)
    return _save(plt, fig, path)


def evolution_figure(ds, path: str | os.PathLike, *, references: list[tuple[str, dict]] | None = None) -> Path:
    """A slot run window by window (:func:`models.dem.evolution.window_series`) -> PNG.

    Panels against the passes of the base: theta_M and s_tip; H, the depth above
    the plane at the blade and the layer level; the wedge mass M_w; the
    crystalline and frozen fractions by the blade (and the crystalline fraction
    of the incoming layer).  ``references``: (label, attributes of a bundled slot
    file) drawn as horizontal lines (its steady theta, s_tip, H).

    Parameters
    ----------
    ds : Dataset
        An evolution file (:func:`profilometry.io.dem.write_evolution`).
    """
    plt = _plt()
    a = ds.attrs
    P = np.asarray(ds["passes"], float)
    fig, ax = plt.subplots(2, 2, figsize=(10, 7))
    ax[0, 0].plot(P, ds["theta_deg"], "o-", ms=3, color="tab:blue", label="θ_M (this run)")
    ax[0, 0].set_ylabel("θ_M (deg)", color="tab:blue")
    tw = ax[0, 0].twinx()
    tw.plot(P, ds["s_tip"], "s-", ms=3, color="tab:orange", label="s_tip")
    tw.set_ylabel("s_tip = x_tip / H", color="tab:orange")
    ax[0, 1].plot(P, ds["H"], "o-", ms=3, label="H (above the layer)")
    ax[0, 1].plot(P, ds["h_blade"], "^-", ms=3, label="H + h_layer (above the plane)")
    ax[0, 1].plot(P, ds["h_layer"], "v-", ms=3, label="h_layer")
    ax[0, 1].set_ylabel("radii")
    ax[1, 0].plot(P, ds["M_w"], "o-", ms=3, color="k")
    ax[1, 0].set_ylabel("M_w (grain masses)")
    ax[1, 1].plot(P, ds["crystal_blade"], "o-", ms=3, label="crystalline, by the blade (0 < x < H/2)")
    ax[1, 1].plot(P, ds["crystal_layer"], "s-", ms=3, label="crystalline, incoming layer")
    ax[1, 1].plot(P, ds["frozen_blade"], "^-", ms=3, label="frozen, by the blade (< 0.5 r per frame)")
    ax[1, 1].set_ylim(-0.02, 1.02)
    ax[1, 1].set_ylabel("fraction of grains")
    for label, ra in references or []:
        ax[0, 0].axhline(float(ra["theta_deg"]), ls="--", lw=1, color="tab:blue")
        ax[0, 0].text(P.min(), float(ra["theta_deg"]), f" {label}: θ = {float(ra['theta_deg']):.1f}°", fontsize=7,
                      va="bottom", color="tab:blue")
        ax[0, 1].axhline(float(ra["H"]), ls="--", lw=1, color="grey")
    for k in ax.ravel():
        k.set_xlabel("passes of the base")
        k.grid(alpha=0.3)
    ax[0, 1].legend(fontsize=7)
    ax[1, 1].legend(fontsize=7)
    fig.suptitle(f"DEM slot window by window ({float(a['window_passes']):g} passes each): {a.get('slot', '')}, "
                 f"|U_b| = {float(a['speed']):g}, {'layer' if a.get('layer') else 'no layer'}", fontsize=9)
    return _save(plt, fig, path)


def creep_figure(runs: list[dict], path: str | os.PathLike) -> Path:
    """theta_M of the runs with the layer against their wedge's creeping fraction -> PNG.

    ``runs``: :func:`profilometry.io.dem.load_bundled`'s dicts with ``creep`` added
    (:func:`models.dem.evolution.creep_fraction` of each file's fields).
    """
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for nx, mk in ((PAPER_NX, "o"), (60, "s")):
        sel = sorted((r for r in runs if r["layer"] and _nx(r) == nx), key=lambda r: r["speed"])
        if not sel:
            continue
        lab = "paper size (150Δ, 20 000 grains)" if nx == PAPER_NX else "reduced (60Δ, 6 500 grains)"
        cf = [r["creep"]["creep_fraction"] for r in sel]
        th = [r["theta_deg"] for r in sel]
        ax[0].plot(cf, th, mk + "-", label=lab)
        for r, c, t in zip(sel, cf, th):
            ax[0].annotate(f"{r['speed']:g}" + ("" if _steady(r) else " (not steady)"), (c, t), fontsize=7,
                           textcoords="offset points", xytext=(4, 2))
        ax[1].plot([r["speed"] for r in sel], th, mk + "-", label=lab)
    ax[0].set_xlabel("creeping fraction of the wedge (slip < mu |F_n| / gamma_t)")
    ax[0].set_ylabel("θ_M (deg)")
    ax[0].set_title("labels: |U_b|", fontsize=8)
    ax[1].set_xlabel("|U_b| (sqrt(g r))")
    ax[1].set_ylabel("θ_M (deg)")
    for k in ax:
        k.grid(alpha=0.3)
        k.legend(fontsize=7)
    fig.suptitle("DEM with the layer: θ_M against the fraction of the wedge whose slip is below the viscous friction "
                 "law's Coulomb cap (models.dem.evolution.creep_fraction)", fontsize=9)
    return _save(plt, fig, path)
