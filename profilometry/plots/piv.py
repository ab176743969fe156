"""Figures of the surface velocity in the style of the paper's PIV figure (section 6).

- :func:`piv_figure`: (a) optionally a raw frame; (b) the surface speed as a
  colour map over the plan (x, y) with the velocity ``(U_x, U_y)`` as arrows,
  the blade at x = 0; (c, d) ``U_x`` and ``U_y`` along x at several lateral
  positions y (dashed, continuous, dash-dotted, thick continuous, thick
  dashed, as in the paper);
- the axes-level pieces :func:`draw_speed_map` and :func:`draw_velocity_profiles`.

The figures are :class:`matplotlib.figure.Figure` objects on the Agg backend
(never shown); save them with :func:`profilometry.core.files.save_figure`.
Fields are averaged over the frame pairs (valid values only) unless one pair
is chosen.
"""

from __future__ import annotations

import warnings

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from profilometry.core.errors import ParameterError  # noqa: E402
from profilometry.io.piv import PivSet  # noqa: E402

__all__ = ["piv_figure", "draw_speed_map", "draw_velocity_profiles", "mean_field", "profile_positions"]

_STYLES = [dict(ls="--", lw=1.0), dict(ls="-", lw=1.0), dict(ls="-.", lw=1.0), dict(ls="-", lw=2.2), dict(ls="--", lw=2.2)]


def mean_field(ps: PivSet, name: str, *, time_index: int | None = None) -> np.ndarray:
    """A variable (ny, nx) of one pair, or its mean over the pairs where valid (NaN where never valid)."""
    if name not in ("U_x", "U_y", "U_z", "speed", "U_x_surface", "U_y_surface", "h", "s2n"):
        raise ParameterError("name", f"not a field of piv.h5: {name!r}")
    values = np.asarray(getattr(ps, name), dtype=np.float64)
    if len(ps.time) == 0:
        raise ParameterError("ps", "no frame pairs")
    if time_index is not None:
        if not -len(ps.time) <= time_index < len(ps.time):
            raise ParameterError("time_index", f"must lie in [0, {len(ps.time)}), got {time_index}")
        return np.where(ps.valid[time_index], values[time_index], np.nan)
    v = np.where(ps.valid, values, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # never-valid nodes
        return np.nanmean(v, axis=0)


def profile_positions(ps: PivSet, count: int = 5, *, valid_fraction: float = 0.3) -> np.ndarray:
    """``count`` lateral positions (mm, rounded to 5 mm) spread over the rows with enough valid nodes."""
    rows = np.mean(np.any(ps.valid, axis=0), axis=1) >= valid_fraction
    ys = ps.y[rows] if rows.any() else ps.y
    if len(ys) == 0:
        return np.zeros(0)
    lo, hi = float(ys.min()), float(ys.max())
    pos = np.linspace(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), count) if count > 1 else np.array([0.5 * (lo + hi)])
    pos = 5.0 * np.round(pos / 5.0)
    return np.unique(pos)


def draw_speed_map(ax, ps: PivSet, *, time_index: int | None = None, arrows: int = 18, cmap: str = "viridis"):
    """Surface speed (colour, mm/s) over the plan with ``(U_x, U_y)`` arrows; returns the mappable (for a colour bar)."""
    speed = mean_field(ps, "speed", time_index=time_index)
    ux = mean_field(ps, "U_x", time_index=time_index)
    uy = mean_field(ps, "U_y", time_index=time_index)
    m = ax.pcolormesh(ps.x, ps.y, np.ma.masked_invalid(speed), shading="nearest", cmap=cmap)
    step = max(1, int(np.ceil(max(len(ps.x), len(ps.y)) / max(arrows, 1))))
    X, Y = np.meshgrid(ps.x[::step], ps.y[::step])
    U, V = ux[::step, ::step], uy[::step, ::step]
    ok = np.isfinite(U) & np.isfinite(V)
    if ok.any():
        ax.quiver(X[ok], Y[ok], U[ok], V[ok], color="w", angles="xy", pivot="mid", width=0.004, headwidth=3.5)
    ax.axvline(0.0, color="k", lw=2.0)
    ax.set_aspect("equal")
    ax.set_xlabel("$x$ / mm")
    ax.set_ylabel("$y$ / mm")
    return m


def draw_velocity_profiles(ax_x, ax_y, ps: PivSet, ys=None, *, time_index: int | None = None, surface: bool = False) -> np.ndarray:
    """``U_x`` (on ``ax_x``) and ``U_y`` (on ``ax_y``) along x at lateral positions ``ys`` (mm; default 5 of them).

    Each line takes the grid row nearest to its y.  ``surface=True`` plots
    the in-surface components instead.  Returns the y positions used.
    """
    ys = profile_positions(ps) if ys is None else np.asarray(ys, dtype=np.float64).ravel()
    cx, cy = ("U_x_surface", "U_y_surface") if surface else ("U_x", "U_y")
    ux = mean_field(ps, cx, time_index=time_index)
    uy = mean_field(ps, cy, time_index=time_index)
    for k, yv in enumerate(ys):
        i = int(np.argmin(np.abs(ps.y - yv)))
        style = _STYLES[k % len(_STYLES)]
        label = f"$y$ = {ps.y[i]:.0f} mm"
        ax_x.plot(ps.x, ux[i], color="k", label=label, **style)
        ax_y.plot(ps.x, uy[i], color="k", label=label, **style)
    sub = r",\parallel" if surface else ""
    ax_x.set_ylabel(f"$U_{{x{sub}}}$ / mm s$^{{-1}}$")
    ax_y.set_ylabel(f"$U_{{y{sub}}}$ / mm s$^{{-1}}$")
    for ax in (ax_x, ax_y):
        ax.set_xlabel("$x$ / mm")
        ax.axhline(0.0, color="0.7", lw=0.6)
    ax_x.legend(frameon=False, fontsize=7)
    return ys


def piv_figure(ps: PivSet, *, time_index: int | None = None, ys=None, frame: np.ndarray | None = None, surface: bool = False,
               title: str | None = None) -> Figure:
    """The paper's PIV figure: (a) the raw frame (when given), (b) speed map with arrows, (c) U_x(x), (d) U_y(x).

    Parameters
    ----------
    ps : PivSet
    time_index : int, optional
        One frame pair; default the mean over all pairs (valid values).
    ys : sequence of float, optional
        Lateral positions of the profiles, mm (default: five across the data).
    frame : ndarray, optional
        A raw frame (BGR or grey) shown as panel (a).
    surface : bool
        Profiles of the in-surface components instead of the horizontal ones.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    panels = 4 if frame is not None else 3
    fig = Figure(figsize=(4.0 * panels, 4.2))
    axes = fig.subplots(1, panels)
    k = 0
    if frame is not None:
        img = np.asarray(frame)
        axes[0].imshow(img[..., ::-1] if img.ndim == 3 else img, cmap=None if img.ndim == 3 else "gray")
        axes[0].set_axis_off()
        axes[0].set_title("(a)", fontsize=9, loc="left")
        k = 1
    m = draw_speed_map(axes[k], ps, time_index=time_index)
    fig.colorbar(m, ax=axes[k], label="surface speed / mm s$^{-1}$", shrink=0.85)
    draw_velocity_profiles(axes[k + 1], axes[k + 2], ps, ys, time_index=time_index, surface=surface)
    for ax, lab in zip(axes[k:], ("(b)", "(c)", "(d)")):
        ax.set_title(lab, fontsize=9, loc="left")
    when = f"pair at t = {ps.time[time_index]:.2f} s" if time_index is not None else f"mean of {len(ps.time)} pairs"
    fig.suptitle(title or f"surface velocity ({when})", fontsize=10)
    fig.tight_layout()
    return fig
