"""Calibration figures (PNG, matplotlib's Agg backend)."""

from __future__ import annotations

import os

import numpy as np

from profilometry.core.files import atomic_path

__all__ = ["plot_corner_residuals", "plot_laser_points"]


def _fig():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _rgb(image):
    img = np.asarray(image)
    return img[:, :, ::-1] if img.ndim == 3 else img


def plot_corner_residuals(image, corners, reprojected, path: str | os.PathLike, *, title: str = "", scale: float | None = None):
    """Detected corners (N, 2) over the image with arrows to the reprojected ones (N, 2), magnified."""
    plt = _fig()
    c, r = np.asarray(corners).reshape(-1, 2), np.asarray(reprojected).reshape(-1, 2)
    res = r - c
    if scale is None:
        m = np.max(np.linalg.norm(res, axis=1)) if len(res) else 0
        scale = 30.0 / m if m > 0 else 1.0
    fig, ax = plt.subplots(figsize=(8, 6), dpi=100)
    ax.imshow(_rgb(image), cmap="gray")
    ax.plot(c[:, 0], c[:, 1], "+", color="lime", ms=6)
    ax.plot(c[0, 0], c[0, 1], "o", mfc="none", color="yellow", ms=10, label="corner 0")
    ax.quiver(c[:, 0], c[:, 1], res[:, 0] * scale, res[:, 1] * scale, color="red", angles="xy", scale_units="xy", scale=1, width=0.003)
    ax.set_title(f"{title}  (residuals x{scale:.0f})")
    ax.legend(loc="upper right")
    ax.set_axis_off()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)


def plot_laser_points(image, uv_used, path: str | os.PathLike, *, uv_rejected=None, title: str = ""):
    """Laser-line points used for the sheet (M, 2) over a calibration image; rejected ones in grey."""
    plt = _fig()
    fig, ax = plt.subplots(figsize=(8, 6), dpi=100)
    ax.imshow(_rgb(image), cmap="gray")
    if uv_rejected is not None and len(uv_rejected):
        q = np.asarray(uv_rejected).reshape(-1, 2)
        ax.plot(q[:, 0], q[:, 1], ".", color="0.6", ms=1.5, label="rejected")
    p = np.asarray(uv_used).reshape(-1, 2)
    ax.plot(p[:, 0], p[:, 1], ".", color="cyan", ms=1.5, label=f"used ({len(p)})")
    ax.set_title(title)
    ax.legend(loc="upper right")
    ax.set_axis_off()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)
