"""Calibration figures (PNG, matplotlib's Agg backend)."""

from __future__ import annotations

import os

import numpy as np

from profilometry.core.files import atomic_path
from profilometry.core.geometry import Camera, Plane, project_points, sheet_scales

__all__ = ["plot_corner_residuals", "plot_laser_points", "plot_intrinsics_crossval", "plot_sheet_crossval", "plot_sensitivity"]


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


def plot_intrinsics_crossval(cv, image_size, path: str | os.PathLike, *, verdict: str = ""):
    """Split-half projection difference over the image (px), cells never covered by a board hatched.

    ``cv`` : :class:`calibration.intrinsics.IntrinsicsCrossValidation`.
    """
    plt = _fig()
    W, H = image_size
    fig, ax = plt.subplots(figsize=(8, 6.4), dpi=100)
    vmax = max(float(np.percentile(cv.diff, 99)), 1e-3)
    im = ax.imshow(cv.diff, extent=(-0.5, W - 0.5, H - 0.5, -0.5), cmap="viridis", vmin=0, vmax=vmax, interpolation="nearest")
    never = cv.coverage == 0
    if never.any():
        nx, ny = cv.diff.shape[1], cv.diff.shape[0]
        cw, ch = W / nx, H / ny
        for j, i in zip(*np.nonzero(never)):
            ax.add_patch(plt.Rectangle((i * cw - 0.5, j * ch - 0.5), cw, ch, fill=False, hatch="///", edgecolor="white", linewidth=0))
    try:
        cs = ax.contour(cv.u, cv.v, cv.diff, levels=[0.1, 0.3, 1.0], colors=["white", "orange", "red"], linewidths=1)
        ax.clabel(cs, fmt="%.1f px", fontsize=7)
    except ValueError:  # no level inside the range
        pass
    fig.colorbar(im, ax=ax, label="difference between the two halves' cameras, px", shrink=0.8)
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_title(
        f"intrinsics cross-validation: median {cv.median_px:.3f} px, 90% {cv.p90_px:.3f} px over the boards' area;\n"
        f"covered {100 * cv.covered_fraction:.0f}% of the image (hatched: never covered)" + (f"\n{verdict}" if verdict else ""),
        fontsize=9,
    )
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)


def plot_sheet_crossval(cv, plane, points, path: str | os.PathLike, *, table_line=None, labels=None, verdict: str = ""):
    """Leave-one-pose-out check of the sheet: each pose's line in the sheet, and its distance from the others' fit.

    ``cv`` : :class:`calibration.sheet.SheetCrossValidation`; ``points`` the poses' world points (list of (M_k, 3)).
    """
    plt = _fig()
    n = plane.normal
    e_h = np.cross(n, [0.0, 0.0, 1.0])
    e_h /= np.linalg.norm(e_h)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5), dpi=100, gridspec_kw={"width_ratios": [3, 2]})
    labels = labels or [f"pose {k + 1}" for k in range(len(points))]
    for k, P in enumerate(points):
        P = np.asarray(P).reshape(-1, 3)
        a1.plot(P @ e_h, P[:, 2], ".", ms=1.5, label=labels[k])
    R = cv.region
    a1.plot(R @ e_h, R[:, 2], "+", color="0.7", ms=3, label="region judged")
    if table_line is not None and table_line.n_points:
        a1.plot(table_line.points @ e_h, table_line.points[:, 2], ".", color="k", ms=1, label=f"table line ({table_line.offset_mm:+.2f} mm)")
    a1.set_xlabel("along the sheet (horizontal), mm")
    a1.set_ylabel("height z, mm")
    a1.legend(fontsize=7, markerscale=4)
    a1.set_title(f"sheet error (jackknife) {cv.error_mm:.3f} mm RMS, {cv.error_max_mm:.3f} mm max", fontsize=9)
    x = np.arange(len(points))
    a2.bar(x - 0.2, cv.per_pose_rms_mm, 0.4, label="RMS")
    a2.bar(x + 0.2, cv.per_pose_bias_mm, 0.4, label="mean (signed)")
    a2.axhline(0, color="k", lw=0.5)
    a2.set_xticks(x, [str(k + 1) for k in x])
    a2.set_xlabel("held-out pose")
    a2.set_ylabel("distance from the others' sheet, mm")
    a2.legend(fontsize=7)
    a2.set_title(f"leave-one-pose-out {cv.loo_rms_mm:.3f} mm RMS", fontsize=9)
    if verdict:
        fig.suptitle(verdict, fontsize=9)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)


def plot_sensitivity(camera: Camera, sheet: Plane, path: str | os.PathLike, *, x_range=(0.0, 300.0), z_range=(0.0, 100.0),
                     title: str | None = None):
    """mm of height per pixel of line shift over the sheet (x, z in world mm), the ray-sheet angle as contours (deg).

    Blank where the camera does not see the sheet (outside the image).
    """
    plt = _fig()
    xs = np.linspace(float(x_range[0]), float(x_range[1]), 121)
    zs = np.linspace(float(z_range[0]), float(z_range[1]), 41)
    X, Z = np.meshgrid(xs, zs)
    sc = sheet_scales(camera, sheet, X.ravel(), Z.ravel())
    n = np.asarray(sheet.normal, dtype=np.float64)
    P = np.column_stack([X.ravel(), (sheet.d - n[0] * X.ravel() - n[2] * Z.ravel()) / n[1], Z.ravel()])
    uv = project_points(camera, P)
    W, H = camera.image_size
    seen = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
    hpx = np.where(seen, sc.height_mm_per_px, np.nan).reshape(X.shape)
    ang = np.where(seen, sc.ray_angle_deg, np.nan).reshape(X.shape)
    fig, ax = plt.subplots(figsize=(8, 4), dpi=100)
    im = ax.pcolormesh(X, Z, hpx, shading="auto", cmap="viridis")
    fig.colorbar(im, ax=ax, label="mm of height per pixel")
    if np.isfinite(ang).sum() > 4:
        cs = ax.contour(X, Z, ang, colors="white", linewidths=0.8)
        ax.clabel(cs, fmt="%.0f°", fontsize=8)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_title(title or "set-up sensitivity on the laser sheet (contours: angle of the camera rays to the sheet)", fontsize=9)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)
