"""Pinhole camera with OpenCV lens distortion, planes, rays: the one geometry.

Conventions (docs/spec.md §1): world points in mm, x perpendicular to the
blade, y along it, z up; image points (u, v) in pixels, u along columns, v
down rows, origin at the centre of the top-left pixel (OpenCV).  The camera
pose is ``world_to_camera``: ``X_cam = R @ X_world + t`` with ``R`` the
Rodrigues rotation of ``rvec``.

All functions take and return plain arrays; nothing here reads files.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from profilometry.core.errors import ParameterError

__all__ = [
    "Camera",
    "Plane",
    "project_points",
    "pixels_to_normalized",
    "pixel_rays",
    "intersect_rays_plane",
    "pixels_to_world_on_plane",
    "rays_to_surface",
    "HeightFn",
    "world_to_camera_points",
    "rotation_matrix",
    "look_at_pose",
    "SheetScales",
    "sheet_scales",
    "BLUR_SIGMAS",
    "blur_reach_mm",
]

#: a vectorised surface ``height(x, y) -> z`` (world mm in, mm out)
HeightFn = Callable[[np.ndarray, np.ndarray], np.ndarray]

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)


def rotation_matrix(rvec) -> np.ndarray:
    """Rotation matrix of shape (3, 3) from a Rodrigues vector of shape (3,)."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return R


@dataclass(frozen=True)
class Camera:
    """A calibrated pinhole camera placed in the world frame.

    Parameters
    ----------
    camera_matrix : ndarray of shape (3, 3)
        Intrinsics ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    dist_coeffs : ndarray of shape (5,)
        OpenCV distortion ``(k1, k2, p1, p2, k3)``.
    rvec, tvec : ndarray of shape (3,)
        World-to-camera pose: ``X_cam = R(rvec) @ X_world + tvec`` (tvec in mm).
    image_size : tuple of int
        ``(width, height)`` in pixels.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    image_size: tuple[int, int]
    R: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        K = np.asarray(self.camera_matrix, dtype=np.float64).reshape(3, 3)
        dist = np.zeros(5)
        dc = np.asarray(self.dist_coeffs, dtype=np.float64).ravel()
        dist[: min(5, dc.size)] = dc[:5]
        object.__setattr__(self, "camera_matrix", K)
        object.__setattr__(self, "dist_coeffs", dist)
        object.__setattr__(self, "rvec", np.asarray(self.rvec, dtype=np.float64).reshape(3))
        object.__setattr__(self, "tvec", np.asarray(self.tvec, dtype=np.float64).reshape(3))
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        object.__setattr__(self, "R", rotation_matrix(self.rvec))

    @property
    def centre(self) -> np.ndarray:
        """Camera centre in world mm, shape (3,)."""
        return -self.R.T @ self.tvec

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]


@dataclass(frozen=True)
class Plane:
    """The plane ``normal . X = d`` (world mm), with ``|normal| = 1``."""

    normal: np.ndarray
    d: float

    def __post_init__(self):
        n = np.asarray(self.normal, dtype=np.float64).reshape(3)
        norm = np.linalg.norm(n)
        if not np.isfinite(norm) or norm == 0:
            raise ValueError("normal: must be a non-zero finite 3-vector")
        object.__setattr__(self, "normal", n / norm)
        object.__setattr__(self, "d", float(self.d) / norm)

    @classmethod
    def from_point_normal(cls, point, normal) -> Plane:
        """Plane through ``point`` (3,) with normal ``normal`` (3,)."""
        n = np.asarray(normal, dtype=np.float64)
        n = n / np.linalg.norm(n)
        return cls(n, float(n @ np.asarray(point, dtype=np.float64)))

    def signed_distance(self, points) -> np.ndarray:
        """Signed distance in mm of points of shape (N, 3) from the plane, shape (N,)."""
        return np.asarray(points, dtype=np.float64) @ self.normal - self.d

    def oriented(self, axis: int = 1) -> Plane:
        """The same plane with ``normal[axis] >= 0`` (docs/spec.md §3: laser sheets have n_y > 0)."""
        if self.normal[axis] < 0:
            return Plane(-self.normal, -self.d)
        return self


def world_to_camera_points(camera: Camera, points) -> np.ndarray:
    """World points (N, 3) in mm to camera-frame points (N, 3) in mm."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return P @ camera.R.T + camera.tvec


def project_points(camera: Camera, points) -> np.ndarray:
    """Project world points of shape (N, 3), mm, to pixels of shape (N, 2), distortion included.

    Points behind the camera (z_cam <= 0) come back as NaN.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if P.shape[0] == 0:
        return np.empty((0, 2))
    uv, _ = cv2.projectPoints(P.reshape(-1, 1, 3), camera.rvec, camera.tvec, camera.camera_matrix, camera.dist_coeffs)
    uv = uv.reshape(-1, 2)
    behind = world_to_camera_points(camera, P)[:, 2] <= 0
    uv[behind] = np.nan
    return uv


def pixels_to_normalized(camera: Camera, uv) -> np.ndarray:
    """Undistort pixels (N, 2) into normalized image coordinates (N, 2) (x/z, y/z).

    Uses OpenCV's iterative inversion with a tight tolerance (100 iterations,
    1e-14), accurate to far below a micro-pixel for sound lenses.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    out = np.full_like(uv, np.nan)
    ok = np.all(np.isfinite(uv), axis=1)
    if ok.any():
        xy = cv2.undistortPoints(uv[ok].reshape(-1, 1, 2), camera.camera_matrix, camera.dist_coeffs, criteria=_UNDISTORT_CRITERIA)
        out[ok] = xy.reshape(-1, 2)
    return out


def pixel_rays(camera: Camera, uv) -> tuple[np.ndarray, np.ndarray]:
    """Rays through pixels: origin (3,) = camera centre and unit directions (N, 3), world frame."""
    xy = pixels_to_normalized(camera, uv)
    d_cam = np.column_stack([xy, np.ones(len(xy))])
    d_world = d_cam @ camera.R  # R.T @ d for each row
    d_world /= np.linalg.norm(d_world, axis=1, keepdims=True)
    return camera.centre, d_world


def intersect_rays_plane(origin, directions, plane: Plane) -> np.ndarray:
    """Intersect rays ``origin + s * directions`` with a plane.

    Parameters
    ----------
    origin : ndarray of shape (3,)
    directions : ndarray of shape (N, 3)
    plane : Plane

    Returns
    -------
    ndarray of shape (N, 3)
        World points in mm; NaN where a ray is parallel to the plane or the
        intersection lies behind the origin.
    """
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    D = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    denom = D @ plane.normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (plane.d - o @ plane.normal) / denom
    bad = ~np.isfinite(s) | (s <= 0) | (np.abs(denom) < 1e-12)
    P = o + s[:, None] * D
    P[bad] = np.nan
    return P


def pixels_to_world_on_plane(camera: Camera, uv, plane: Plane) -> np.ndarray:
    """Back-project pixels (N, 2) onto a world plane: world points (N, 3) in mm (NaN if none)."""
    o, D = pixel_rays(camera, uv)
    return intersect_rays_plane(o, D, plane)


def rays_to_surface(origin, directions, height: HeightFn, *, z_max_mm: float, z_min_mm: float = 0.0, steps: int = 16,
                    iterations: int = 8) -> np.ndarray:
    """First intersection of rays with the surface ``z = height(x, y)``, known to lie in ``z_min <= z <= z_max``.

    Marches each ray in ``steps`` equal steps from the plane ``z = z_max_mm``
    down to ``z = z_min_mm`` (the first sample below the surface brackets the
    hit: a surface that hides another is found first), then refines the
    bracket by ``iterations`` steps of regula falsi (Illinois variant), exact
    in one step on a plane and to far below a micrometre on smooth surfaces.

    Parameters
    ----------
    origin : ndarray of shape (3,)
        The rays' common origin (the camera centre), above ``z_max_mm``.
    directions : ndarray of shape (N, 3)
    height : callable
        Vectorised ``height(x, y) -> z`` in mm.
    z_max_mm, z_min_mm : float
        Bounds of the surface, mm.

    Returns
    -------
    ndarray of shape (N, 3)
        World points, mm; NaN for rays that do not go down.
    """
    C = np.asarray(origin, dtype=np.float64).reshape(3)
    D = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    out = np.full(D.shape, np.nan)
    if not z_max_mm >= z_min_mm:
        raise ParameterError("z_max_mm", f"must be >= z_min_mm ({z_min_mm:g}), got {z_max_mm:g}")
    if C[2] <= z_max_mm:
        raise ParameterError("origin", f"the camera must be above the surface (z_max_mm = {z_max_mm:g}), got z = {C[2]:g}")
    down = D[:, 2] < -1e-9
    if not down.any():
        return out
    Dx, Dy, Dz = (np.ascontiguousarray(D[down, k]) for k in range(3))
    s_top = (z_max_mm + 1e-6 - C[2]) / Dz
    s_bot = (z_min_mm - 1e-6 - C[2]) / Dz

    def gap(s):  # height of the ray above the surface at parameter s, mm
        return C[2] + s * Dz - np.asarray(height(C[0] + s * Dx, C[1] + s * Dy), dtype=np.float64)

    s_lo, f_lo = s_top.copy(), gap(s_top)
    s_hi, f_hi = s_bot.copy(), gap(s_bot)
    found = np.zeros(len(Dz), dtype=bool)
    for k in range(1, steps + 1):
        s = s_top + (s_bot - s_top) * (k / steps)
        f = gap(s) if k < steps else f_hi
        hit = ~found & (f <= 0.0)
        s_hi[hit], f_hi[hit] = s[hit], f[hit]
        found |= hit
        above = ~found
        s_lo[above], f_lo[above] = s[above], f[above]
    side = np.zeros(len(Dz), dtype=np.int8)
    for _ in range(iterations):
        denom = f_lo - f_hi
        s = np.where(denom > 0, (s_lo * -f_hi + s_hi * f_lo) / np.where(denom > 0, denom, 1.0), 0.5 * (s_lo + s_hi))
        f = gap(s)
        below = f <= 0.0
        s_hi, f_hi = np.where(below, s, s_hi), np.where(below, f, f_hi)
        s_lo, f_lo = np.where(below, s_lo, s), np.where(below, f_lo, f)
        # Illinois: halve the end kept twice in a row, so that neither end stalls
        f_lo = np.where(below & (side == 1), 0.5 * f_lo, f_lo)
        f_hi = np.where(~below & (side == -1), 0.5 * f_hi, f_hi)
        side = np.where(below, 1, -1).astype(np.int8)
    denom = f_lo - f_hi
    s = np.where(denom > 0, (s_lo * -f_hi + s_hi * f_lo) / np.where(denom > 0, denom, 1.0), 0.5 * (s_lo + s_hi))
    s = np.where(found, s, np.nan)
    out[down] = np.column_stack([C[0] + s * Dx, C[1] + s * Dy, C[2] + s * Dz])
    return out


def look_at_pose(centre, target, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera ``(rvec, tvec)`` of a camera at ``centre`` looking at ``target``.

    The image's v axis (down) is the projection of ``-up``; u completes a
    right-handed camera frame (x right, y down, z forward).  Points in mm.
    """
    c = np.asarray(centre, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - c
    z /= np.linalg.norm(z)
    upv = np.asarray(up, dtype=np.float64)
    x = np.cross(z, upv)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("up: parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.vstack([x, y, z])
    rvec, _ = cv2.Rodrigues(R)
    return rvec.ravel(), -R @ c


@dataclass(frozen=True)
class SheetScales:
    """The local scales of a camera looking at a laser sheet, at points of the sheet (see :func:`sheet_scales`).

    Attributes
    ----------
    along_mm_per_px : ndarray of shape (n,)
        mm of x along the line per pixel of the image (the line at constant height).
    height_mm_per_px : ndarray of shape (n,)
        mm of height per pixel of line shift across the line's image (the
        height resolution of a one-pixel error in the stripe's centre).
    ray_angle_deg : ndarray of shape (n,)
        Angle between the camera ray and the sheet, degrees (0: the camera
        lies in the sheet and sees no height at all; 90: it looks straight at it).
    """

    along_mm_per_px: np.ndarray
    height_mm_per_px: np.ndarray
    ray_angle_deg: np.ndarray


def sheet_scales(camera: Camera, sheet: Plane, x, z, *, step_mm: float = 0.5) -> SheetScales:
    """Local scales of the image of a laser sheet at world points ``(x, z)`` on it (lens distortion included).

    The point of the sheet at ``(x, z)`` (y from the sheet's equation) and its
    neighbours ``step_mm`` away in x and in z are projected; the image's
    derivatives give the pixels per mm along the line and, across the line's
    image direction, per mm of height.

    Parameters
    ----------
    camera : Camera
    sheet : Plane
        Its normal must not be horizontal-free along y (``normal[1] != 0``; a sheet across the blade).
    x, z : array_like, broadcast together, shape (n,)
        World mm.
    step_mm : float
        Finite-difference step, mm.

    Returns
    -------
    SheetScales
        NaN where a point is behind the camera.
    """
    x, z = np.broadcast_arrays(np.asarray(x, dtype=np.float64).ravel(), np.asarray(z, dtype=np.float64).ravel())
    n = np.asarray(sheet.normal, dtype=np.float64)

    def on_sheet(xx, zz):
        return np.column_stack([xx, (sheet.d - n[0] * xx - n[2] * zz) / n[1], zz])

    P = on_sheet(x, z)
    h = float(step_mm)
    uv_x = (project_points(camera, on_sheet(x + h, z)) - project_points(camera, on_sheet(x - h, z))) / (2 * h)
    uv_z = (project_points(camera, on_sheet(x, z + h)) - project_points(camera, on_sheet(x, z - h))) / (2 * h)
    with np.errstate(invalid="ignore", divide="ignore"):
        along = np.linalg.norm(uv_x, axis=1)
        t = uv_x / along[:, None]
        across = np.abs(uv_z[:, 0] * t[:, 1] - uv_z[:, 1] * t[:, 0])  # px of the height step normal to the line's image
        D = P - camera.centre
        D /= np.linalg.norm(D, axis=1, keepdims=True)
        angle = np.degrees(np.arcsin(np.clip(np.abs(D @ n) / np.linalg.norm(n), 0.0, 1.0)))
        return SheetScales(1.0 / along, 1.0 / across, angle)


#: how far (in stripe sigmas) the blur of a line's end, or of the corner where it meets another line, reaches
BLUR_SIGMAS = 3.0


def blur_reach_mm(camera: Camera, sheet: Plane, sigma_px: float, *, x: float = 0.0, z: float = 0.0) -> float:
    """mm along the line that the stripe's blur reaches past an end or a corner: ``BLUR_SIGMAS * sigma_px`` pixels
    times the mm per pixel along the line at world ``(x, z)`` on the sheet (the blade's corner by default).

    Returns
    -------
    float
        mm; NaN when the point is behind the camera.
    """
    sc = sheet_scales(camera, sheet, [float(x)], [float(z)])
    return float(BLUR_SIGMAS * float(sigma_px) * sc.along_mm_per_px[0])
