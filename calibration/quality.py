"""The calibration's verdict: good, usable or redo, with the reason, from the figures in ``rig.json`` ``quality``.

Every rule compares one figure that needs no ground truth with two limits
(``usable`` above the first, ``redo`` above the second); the worst level
wins and the reason names the figures that decided it.  The limits are in
:data:`LIMITS` (px for the camera, mm for the sheet, fractions for coverage)
and can be passed in to suit a rig.
"""

from __future__ import annotations

import math

import numpy as np

from profilometry.core.geometry import Camera, Plane, project_points, sheet_scales

__all__ = ["LIMITS", "verdict", "LEVELS", "SENSITIVITY_LIMITS", "sensitivity", "sensitivity_warnings"]

LEVELS = ("good", "usable", "redo")

#: figure -> (usable above, redo above); coverage is a floor: (usable below, redo below).
#: The split-half difference compares two cameras calibrated from half the views each: at best twice the
#: error of the camera from all views, more where half the views constrain the distortion poorly (on the
#: rendered sets 1-20 times the true error), hence its wider limits.
LIMITS = {
    "intrinsics_rms_px": (0.3, 1.0),
    "intrinsics_cv_p90_px": (0.5, 2.0),
    "intrinsics_coverage": (0.35, 0.15),
    "table_rms_px": (0.3, 1.0),
    "laser_plane_error_mm": (0.15, 0.5),
    "laser_plane_cv_mm": (0.4, 1.5),
    "table_line_offset_mm": (0.3, 1.0),
}


#: the set-up's sensitivity (not the calibration's accuracy): warn when the camera sees the sheet at less than this
#: angle (deg) somewhere in the field, or when a pixel of line shift is more than this many mm of height (median over
#: the field): a 0.2 px centre error is then 0.4 mm, and the chain's windows, blade skip and corner zone grow
SENSITIVITY_LIMITS = {"ray_sheet_angle_deg_min": 15.0, "height_mm_per_px_median": 2.0}


def sensitivity(camera: Camera, sheet: Plane, *, x_range=(0.0, 300.0), z_range=(0.0, 100.0), n: int = 31) -> dict:
    """The set-up's sensitivity over the field: mm of height per pixel and the angle of the camera rays to the sheet.

    The part of the sheet with ``x`` in ``x_range`` and ``z`` in ``z_range``
    (world mm) that the camera sees (inside the image) is sampled on an
    ``n`` x 5 grid; :func:`profilometry.core.geometry.sheet_scales` gives,
    at each point, the mm of height per pixel of line shift, the mm per
    pixel along the line and the angle between the camera ray and the sheet.

    Returns
    -------
    dict
        ``height_mm_per_px_median``, ``height_mm_per_px_max``,
        ``along_mm_per_px_median``, ``ray_sheet_angle_deg_min``,
        ``ray_sheet_angle_deg_median`` and ``sensitivity_field_mm``
        (``[x0, x1, z0, z1]`` of the sampled points in view); None values when
        the sheet is not in view.
    """
    xs, zs = np.meshgrid(np.linspace(float(x_range[0]), float(x_range[1]), n), np.linspace(float(z_range[0]), float(z_range[1]), 5))
    xs, zs = xs.ravel(), zs.ravel()
    nrm = np.asarray(sheet.normal, dtype=np.float64)
    P = np.column_stack([xs, (sheet.d - nrm[0] * xs - nrm[2] * zs) / nrm[1], zs])
    uv = project_points(camera, P)
    W, H = camera.image_size
    seen = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
    keys = ("height_mm_per_px_median", "height_mm_per_px_max", "along_mm_per_px_median", "ray_sheet_angle_deg_min",
            "ray_sheet_angle_deg_median", "sensitivity_field_mm")
    if not seen.any():
        return dict.fromkeys(keys)
    sc = sheet_scales(camera, sheet, xs[seen], zs[seen])
    h, a, ang = sc.height_mm_per_px, sc.along_mm_per_px, sc.ray_angle_deg
    ok = np.isfinite(h) & np.isfinite(a) & np.isfinite(ang)
    if not ok.any():
        return dict.fromkeys(keys)
    return {
        "height_mm_per_px_median": float(np.median(h[ok])),
        "height_mm_per_px_max": float(np.max(h[ok])),
        "along_mm_per_px_median": float(np.median(a[ok])),
        "ray_sheet_angle_deg_min": float(np.min(ang[ok])),
        "ray_sheet_angle_deg_median": float(np.median(ang[ok])),
        "sensitivity_field_mm": [float(xs[seen].min()), float(xs[seen].max()), float(zs[seen].min()), float(zs[seen].max())],
    }


def sensitivity_warnings(quality: dict, *, limits: dict | None = None) -> list[str]:
    """One line per weak point of the set-up's sensitivity (figures of :func:`sensitivity` in ``quality``); [] if none."""
    lim = {**SENSITIVITY_LIMITS, **(limits or {})}
    out = []
    ang = _num(quality, "ray_sheet_angle_deg_min")
    if ang is not None and ang < lim["ray_sheet_angle_deg_min"]:
        out.append(f"the camera sees the laser sheet at {ang:.1f} deg (< {lim['ray_sheet_angle_deg_min']:g}) somewhere in the field: "
                   "heights there are coarse; look at the sheet more squarely")
    hpx = _num(quality, "height_mm_per_px_median")
    if hpx is not None and hpx > lim["height_mm_per_px_median"]:
        out.append(f"one pixel of line shift is {hpx:.2f} mm of height (median over the field; > {lim['height_mm_per_px_median']:g} mm): "
                   "a coarse set-up (move the camera closer, use a longer lens or a larger angle to the sheet)")
    return out


def _num(q: dict, key: str) -> float | None:
    v = q.get(key)
    if v is None:
        return None
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def verdict(quality: dict, *, limits: dict | None = None) -> tuple[str, str, list[tuple[str, str]]]:
    """Judge a calibration from its quality figures.

    Parameters
    ----------
    quality : dict
        ``rig.json`` quality (keys as written by :func:`calibration.driver.calibrate`).
    limits : dict, optional
        Overrides of :data:`LIMITS`.

    Returns
    -------
    level : str
        ``"good"``, ``"usable"`` or ``"redo"``.
    reason : str
        One line: the findings at that level (for good, the key figures).
    findings : list of (level, text)
        Every finding, worst first.
    """
    lim = {**LIMITS, **(limits or {})}
    found: list[tuple[str, str]] = []

    def above(key: str, what: str, unit: str, fmt: str = ".3f"):
        v = _num(quality, key)
        if v is None:
            return
        lo, hi = lim[key]
        if abs(v) > hi:
            found.append(("redo", f"{what} {v:{fmt}} {unit} (> {hi:g})"))
        elif abs(v) > lo:
            found.append(("usable", f"{what} {v:{fmt}} {unit} (> {lo:g})"))

    above("intrinsics_rms_px", "corner reprojection RMS", "px")
    above("intrinsics_cv_p90_px", "the two halves of the views disagree by", "px (90th percentile over the boards' area)")
    cov = _num(quality, "intrinsics_coverage")
    if cov is not None:
        lo, hi = lim["intrinsics_coverage"]
        if cov < hi:
            found.append(("redo", f"boards covered only {100 * cov:.0f}% of the image (< {100 * hi:.0f}%): add views near the corners and edges"))
        elif cov < lo:
            found.append(("usable", f"boards covered only {100 * cov:.0f}% of the image (< {100 * lo:.0f}%): the lens model extrapolates elsewhere"))
    if quality.get("intrinsics_cv_p90_px") is None and quality.get("intrinsics_views") is not None:
        found.append(("usable", f"only {quality.get('intrinsics_views')} intrinsics views: too few to cross-check (need 8)"))
    above("table_rms_px", "table board reprojection RMS", "px")
    if quality.get("laser_plane_method", "laser-line fit") == "laser-line fit":
        above("laser_plane_error_mm", "cross-validated sheet error", "mm")
        above("laser_plane_cv_mm", "held-out poses lie off the sheet by", "mm RMS")
        critical = quality.get("laser_plane_critical_poses") or []
        if critical:
            found.append(("usable", f"without {', '.join(str(c) for c in critical)} the other poses fit no plane: the sheet rests on "
                                    f"{'it' if len(critical) == 1 else 'them'} alone (add poses)"))
        elif _num(quality, "laser_plane_error_mm") is None and (quality.get("laser_poses") or 0) < 3:
            found.append(("usable", f"{quality.get('laser_poses', 0)} laser poses: too few to cross-validate the sheet (need 3)"))
    above("table_line_offset_mm", "the sheet misses the line seen on the table by", "mm")
    order = {k: i for i, k in enumerate(LEVELS)}
    found.sort(key=lambda f: -order[f[0]])
    level = found[0][0] if found else "good"
    if level == "good":
        bits = []
        for key, text, unit in (
            ("intrinsics_cv_p90_px", "intrinsics cross-check", "px"),
            ("laser_plane_error_mm", "sheet", "mm"),
            ("table_line_offset_mm", "table line", "mm"),
        ):
            v = _num(quality, key)
            if v is not None:
                bits.append(f"{text} {v:.3f} {unit}")
        if quality.get("table_line_offset_mm") is None:
            bits.append("no reference frame: the sheet's line on the table was not checked")
        reason = "all checks pass" + (": " + ", ".join(bits) if bits else "")
    else:
        reason = "; ".join(t for lv, t in found if lv == level)
    return level, reason, found
