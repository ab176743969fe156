"""The dune's surface h(x, y) as a shaded relief, one panel per chosen sweep (the paper's 3-D topography panel).

- :func:`plot_surface`: the height as colour, shaded by a light from the
  north-west (:class:`matplotlib.colors.LightSource`), with contours every
  few mm; unseen cells light grey; the blade along x = 0; each panel titled
  with its time, volume and whether the sweep was complete.

The function writes the file atomically and returns its path.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib import cm  # noqa: E402
from matplotlib.colors import LightSource, Normalize  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from profilometry.core.files import save_figure  # noqa: E402

__all__ = ["plot_surface", "default_sweeps"]


def default_sweeps(n: int, most: int = 3) -> list[int]:
    """The sweeps a figure shows by default: the first, the last and evenly spaced ones between (at most ``most``)."""
    if n <= most:
        return list(range(n))
    return sorted({int(round(v)) for v in np.linspace(0, n - 1, most)})


def plot_surface(surf, path: str | os.PathLike, *, sweeps=None, title: str | None = None) -> Path:
    """Shaded relief of the surface h(x, y) of some sweeps of a surface set.

    Parameters
    ----------
    surf : SurfaceSet
        ``h`` of shape (nsweep, ny, nx), mm, on the grids ``y`` (ny,) and ``x`` (nx,), mm.
    path : path
        Output image (PNG).
    sweeps : sequence of int, optional
        Sweep indices, one panel each (default :func:`default_sweeps`).
    title : str, optional
        Figure title.

    Returns
    -------
    Path
    """
    n = len(surf.time)
    chosen = default_sweeps(n) if sweeps is None else [int(k) for k in sweeps]
    if not chosen or any(not 0 <= k < n for k in chosen):
        raise ValueError(f"sweeps: must be indices in [0, {n}), got {chosen!r}")
    h = np.asarray(surf.h, dtype=np.float64)
    top = float(np.nanmax(h[chosen])) if np.isfinite(h[chosen]).any() else 1.0
    # the x range the dune occupies (plus a margin), so that the panels are not mostly flat layer
    seen_x = np.flatnonzero(np.nanmax(np.where(np.isfinite(h[chosen]), h[chosen], 0.0), axis=(0, 1)) > 0.05 * top)
    x_hi = float(surf.x[min(seen_x[-1] + len(surf.x) // 20, len(surf.x) - 1)]) if len(seen_x) else float(surf.x[-1])
    cols = surf.x <= x_hi
    x = surf.x[cols]
    norm = Normalize(vmin=0.0, vmax=max(top, 1e-6))
    cmap = matplotlib.colormaps["cividis"]
    ls = LightSource(azdeg=315, altdeg=35)
    fig = Figure(figsize=(7.0, 1.2 + 1.9 * len(chosen)))
    axes = np.atleast_1d(fig.subplots(len(chosen), 1, sharex=True, squeeze=False)[:, 0])
    dx = float(np.median(np.diff(x))) if len(x) > 1 else 1.0
    dy = float(np.median(np.diff(surf.y))) if len(surf.y) > 1 else 1.0
    extent = (surf.y[0], surf.y[-1], x[0], x[-1])
    for ax, k in zip(axes, chosen):
        hk = h[k][:, cols].T  # (nx, ny): x up the panel, y along it
        seen = np.isfinite(hk)
        rgb = ls.shade(np.where(seen, hk, 0.0), cmap=cmap, norm=norm, blend_mode="soft", vert_exag=1.0, dx=dy, dy=dx)
        rgb[~seen] = (0.88, 0.88, 0.88, 1.0)
        ax.imshow(rgb, origin="lower", extent=extent, aspect="auto", interpolation="nearest")
        if seen.any() and top > 0:
            levels = np.arange(5.0, top, 5.0 if top > 12 else 1.0)
            if len(levels):
                ax.contour(surf.y, x, np.where(seen, hk, np.nan), levels=levels, colors="k", linewidths=0.4, alpha=0.6)
        state = "complete" if bool(surf.complete[k]) else "partial"
        vol = surf.volume_mm3[k]
        vtxt = f"V = {vol / 1000.0:.4g} cm³" if np.isfinite(vol) else "V unknown"
        ax.set_title(f"sweep {k}: t = {surf.time[k]:.1f} s, {vtxt} ({state})", fontsize=8)
        ax.set_ylabel("$x$ / mm")
    axes[-1].set_xlabel("$y$ along the blade / mm")
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=list(axes), label="$h$ / mm", shrink=0.9)
    if title:
        fig.suptitle(title, fontsize=9)
    return save_figure(fig, path)
