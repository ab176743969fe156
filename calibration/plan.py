"""Which board poses a sheet calibration still needs (``profilometry calibrate --plan``).

The sheet is a plane; its error at a point ``(h, z)`` of the sheet (``h``
along the table, ``z`` the height) is, to first order, ``c + a h + b z``
along its normal.  Each board pose gives one line segment of the sheet, and
errs as a whole (its board's pose error moves its whole line), so a pose
counts as its segment's two ends, each with the per-pose error ``sigma``
(measured by the leave-one-pose-out cross-validation where there are poses
enough, otherwise a stated default).  From that the predicted RMS error of
the sheet over the working region (``h`` over the span of the lines, ``z``
from the table to ``height_range``), and, pose by pose, what is missing:

- **lifts**: lines at every third of the working height (a board on blocks);
- **tilts**: boards tilted sideways both ways (lines sloping within the
  sheet), and towards and away from the camera (different board normals,
  so that the boards' own pose errors do not all push the same way);
- **count**: four poses at least (three to cross-validate, one to spare);
- then, while the predicted error is above the target, the candidate pose
  (height, slope) that lowers it most.

Pure functions; world mm, degrees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from profilometry.core.errors import ParameterError
from profilometry.core.geometry import Plane

__all__ = ["PoseLine", "pose_line", "SheetPlan", "plan_sheet_poses", "DEFAULT_POSE_SIGMA_MM"]

#: Per-pose error of a line when no cross-validation measured it, mm (typical of a 640x480 webcam at 0.6 m).
DEFAULT_POSE_SIGMA_MM = 0.05


def _sheet_axes(sheet: Plane) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = sheet.normal
    e_h = np.cross(n, [0.0, 0.0, 1.0])
    nn = np.linalg.norm(e_h)
    if nn < 1e-9:
        raise ParameterError("sheet", "the sheet is horizontal: it never meets the table")
    e_h /= nn
    e_v = np.cross(e_h, n)
    if e_v[2] < 0:
        e_v = -e_v
    nh = np.array([n[0], n[1], 0.0])
    p0 = (sheet.d / (nh @ nh)) * nh  # the point of the table line nearest the world z axis
    return e_h, e_v, p0


def _h_direction(sheet: Plane) -> str:
    """The world axis that +h mostly follows, as text (``"+x"``)."""
    e_h = _sheet_axes(sheet)[0]
    k = int(np.argmax(np.abs(e_h[:2])))
    return ("+" if e_h[k] > 0 else "-") + "xy"[k]


@dataclass
class PoseLine:
    """One board pose as the sheet sees it.

    Attributes
    ----------
    h : (float, float)
        The line segment's ends along the table direction of the sheet, mm.
    z : (float, float)
        Their heights above the table, mm.
    slope_deg : float
        The segment's angle from horizontal within the sheet (sideways tilt).
    lean_deg : float
        The board normal's tilt towards (+) or away from (-) the camera
        across the sheet, degrees from vertical.
    label : str
    """

    h: tuple[float, float]
    z: tuple[float, float]
    slope_deg: float
    lean_deg: float
    label: str = ""


def pose_line(points: np.ndarray, board_normal, sheet: Plane, camera_centre, *, label: str = "") -> PoseLine:
    """Summarize a pose's laser points (M, 3) and board normal (3,), world mm, against the sheet."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(P) < 2:
        raise ParameterError("points", f"a pose needs two or more laser points, got {len(P)}")
    e_h, e_v, p0 = _sheet_axes(sheet)
    h = (P - p0) @ e_h
    z = P[:, 2]
    # the segment: a robust line through the points in (h, z)
    A = np.column_stack([h - h.mean(), z - z.mean()])
    _, _, vt = np.linalg.svd(A, full_matrices=False)
    d = vt[0] if vt[0][0] >= 0 else -vt[0]
    t = A @ d
    lo, hi = np.percentile(t, [1, 99])
    ends_h = h.mean() + np.array([lo, hi]) * d[0]
    ends_z = z.mean() + np.array([lo, hi]) * d[1]
    slope = float(np.degrees(np.arctan2(d[1], d[0])))
    nb = np.asarray(board_normal, dtype=np.float64)
    nb = nb / np.linalg.norm(nb)
    if nb[2] < 0:
        nb = -nb
    towards = np.asarray(camera_centre, float) - P.mean(axis=0)
    across = sheet.normal * np.sign(sheet.normal @ towards if sheet.normal @ towards != 0 else 1.0)
    lean = float(np.degrees(np.arctan2(nb @ across, nb[2])))
    return PoseLine((float(ends_h[0]), float(ends_h[1])), (float(ends_z[0]), float(ends_z[1])), slope, lean, label)


def _design(lines: list[PoseLine]) -> np.ndarray:
    rows = []
    for ln in lines:
        for k in (0, 1):
            rows.append([1.0, ln.h[k] / 100.0, ln.z[k] / 100.0])
    return np.asarray(rows).reshape(-1, 3)


def _predicted(lines: list[PoseLine], region: np.ndarray, sigma: float) -> float:
    if len(lines) < 2:
        return float("inf")
    A = _design(lines)
    M = A.T @ A
    if np.linalg.cond(M) > 1e10:
        return float("inf")
    C = sigma**2 * np.linalg.inv(M)
    X = np.column_stack([np.ones(len(region)), region[:, 0] / 100.0, region[:, 1] / 100.0])
    return float(np.sqrt(np.mean(np.einsum("ij,jk,ik->i", X, C, X))))


@dataclass
class SheetPlan:
    """What :func:`plan_sheet_poses` found.

    Attributes
    ----------
    predicted_error_mm : float
        Predicted RMS error of the sheet over the working region with the poses so far (inf: not determined).
    sigma_mm : float
        Per-pose error used, and ``sigma_source`` where it came from.
    missing : list of str
        Poses still missing, one instruction each (empty: nothing missing).
    lines : list of PoseLine
    """

    predicted_error_mm: float
    sigma_mm: float
    sigma_source: str
    missing: list = field(default_factory=list)
    lines: list = field(default_factory=list)
    h_range: tuple = (0.0, 0.0)
    height_range: tuple = (0.0, 0.0)

    def report(self) -> str:
        """The plan as text, one instruction a line."""
        out = [f"{len(self.lines)} laser pose(s) so far:"]
        for ln in self.lines:
            out.append(
                f"  {ln.label or 'pose'}: line from h={ln.h[0]:.0f} to {ln.h[1]:.0f} mm, z={ln.z[0]:.0f} to {ln.z[1]:.0f} mm; "
                f"slope {ln.slope_deg:+.0f} deg, board leaning {ln.lean_deg:+.0f} deg"
            )
        pe = "not determined" if not np.isfinite(self.predicted_error_mm) else f"{self.predicted_error_mm:.3f} mm"
        out.append(f"predicted sheet error over h={self.h_range[0]:.0f}..{self.h_range[1]:.0f} mm, "
                   f"z={self.height_range[0]:.0f}..{self.height_range[1]:.0f} mm: {pe} (per-pose error {self.sigma_mm:.3f} mm, {self.sigma_source})")
        if not self.missing:
            out.append("nothing missing: the poses condition the sheet well")
        else:
            out.append("still missing:")
            out.extend(f"  - {m}" for m in self.missing)
        return "\n".join(out)


def plan_sheet_poses(
    sheet: Plane,
    lines: list[PoseLine],
    *,
    height_range: tuple[float, float] = (0.0, 100.0),
    h_range: tuple[float, float] | None = None,
    sigma_mm: float | None = None,
    target_mm: float = 0.05,
    min_poses: int = 4,
    min_slope_deg: float = 10.0,
    min_lean_deg: float = 8.0,
    max_suggestions: int = 4,
) -> SheetPlan:
    """List the board poses still missing for a well-conditioned sheet fit (module docstring).

    Parameters
    ----------
    sheet : Plane
        World mm (from a rig or a fit to the current poses).
    lines : list of PoseLine
        The poses so far (:func:`pose_line`).
    height_range : (float, float)
        Heights, mm, where the sheet will measure (the dunes' range).
    h_range : (float, float), optional
        The span along the table; default the lines' span (or 0..250 mm without lines).
    sigma_mm : float, optional
        Per-pose error; default :data:`DEFAULT_POSE_SIGMA_MM`.
    target_mm : float
        Predicted error to reach.

    Returns
    -------
    SheetPlan
    """
    if not height_range[1] > height_range[0]:
        raise ParameterError("height_range", f"need Z0 < Z1, got {height_range}")
    if h_range is None:
        if lines:
            hs = [v for ln in lines for v in ln.h]
            h_range = (min(hs), max(hs))
            if h_range[1] - h_range[0] < 50:
                mid = 0.5 * (h_range[0] + h_range[1])
                h_range = (mid - 100, mid + 100)
        else:
            h_range = (0.0, 250.0)
    source = "measured" if sigma_mm is not None else "default"
    sigma = float(sigma_mm) if sigma_mm is not None else DEFAULT_POSE_SIGMA_MM
    hh, zz = np.meshgrid(np.linspace(*h_range, 11), np.linspace(*height_range, 6))
    region = np.column_stack([hh.ravel(), zz.ravel()])
    missing: list[str] = []
    z0, z1 = height_range
    thirds = [(z0 + k * (z1 - z0) / 3, z0 + (k + 1) * (z1 - z0) / 3) for k in range(3)]
    names = ["low", "middle", "high"]
    for (a, b), name in zip(thirds, names):
        if not any(min(ln.z) <= b and max(ln.z) >= a for ln in lines):
            missing.append(f"lift: a board whose laser line lies {a:.0f}-{b:.0f} mm above the table ({name} third of the working height)")
    up = _h_direction(sheet)
    down = ("-" if up[0] == "+" else "+") + up[1]
    if not any(ln.slope_deg > min_slope_deg for ln in lines):
        missing.append(f"tilt: a board raised at one end, its laser line rising {min_slope_deg:.0f}-30 deg towards {up}")
    if not any(ln.slope_deg < -min_slope_deg for ln in lines):
        missing.append(f"tilt: a board raised at the other end, its laser line rising {min_slope_deg:.0f}-30 deg towards {down}")
    if not any(ln.lean_deg > min_lean_deg for ln in lines):
        missing.append(f"tilt: a board leaning towards the camera by {min_lean_deg:.0f}-40 deg")
    if not any(ln.lean_deg < -min_lean_deg for ln in lines):
        missing.append(f"tilt: a board leaning away from the camera by {min_lean_deg:.0f}-40 deg")
    if len(lines) < min_poses:
        missing.append(f"count: {min_poses - len(lines)} more pose(s) ({len(lines)} so far; {min_poses} let the sheet be cross-validated)")
    pred = _predicted(lines, region, sigma)
    trial = list(lines)
    width = 0.6 * (h_range[1] - h_range[0])
    hc = 0.5 * (h_range[0] + h_range[1])
    cands = []
    for zc in np.linspace(z0, z1, 5):
        for slope in (-25.0, 0.0, 25.0):
            dz = 0.5 * width * np.tan(np.radians(slope))
            za, zb = zc - dz, zc + dz
            if min(za, zb) < z0 - 1e-9:
                za, zb = za - min(za, zb) + z0, zb - min(za, zb) + z0
            cands.append(PoseLine((hc - width / 2, hc + width / 2), (float(za), float(zb)), slope, 0.0, "candidate"))
    now = pred
    for _ in range(max_suggestions):
        if now <= target_mm:
            break
        best, best_err = None, now
        for c in cands:
            e = _predicted([*trial, c], region, sigma)
            if e < best_err:
                best, best_err = c, e
        if best is None:
            break
        trial.append(best)
        zmid = 0.5 * (best.z[0] + best.z[1])
        missing.append(
            f"accuracy: a board with its line across the view at about {zmid:.0f} mm above the table"
            + (f", sloping {best.slope_deg:+.0f} deg" if best.slope_deg else ", level")
            + f" (predicted sheet error {now:.3f} -> {best_err:.3f} mm; target {target_mm:g} mm)"
        )
        now = best_err
    return SheetPlan(pred, sigma, source, missing, list(lines), tuple(h_range), tuple(height_range))
