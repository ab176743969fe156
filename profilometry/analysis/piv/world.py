"""Image displacements -> the surface velocity on a world grid (mm/s), through the camera onto the surface.

Part of :mod:`profilometry.analysis.piv` (see there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from profilometry.analysis.piv.heights import HeightGrid, pixels_to_world_on_surface
from profilometry.analysis.piv.pair import PivField
from profilometry.core.errors import ParameterError
from profilometry.core.files import check_allocation
from profilometry.core.geometry import Camera, project_points

__all__ = ["check_grid", "SurfaceVelocity", "in_surface_components", "default_world_grid", "window_velocities", "window_footprint_mm", "world_velocity"]


@dataclass
class SurfaceVelocity:
    """The surface velocity of one frame pair on a world grid (mm, mm/s).

    Attributes
    ----------
    x : ndarray of shape (nx,), mm
    y : ndarray of shape (ny,), mm
    U_x, U_y : ndarray of shape (ny, nx)
        Horizontal components (the velocity projected onto the table plane), mm/s.
    U_z : ndarray of shape (ny, nx)
        Vertical component, mm/s.
    speed : ndarray of shape (ny, nx)
        ``|(U_x, U_y, U_z)|``, the speed of the surface material, mm/s.
    U_x_surface, U_y_surface : ndarray of shape (ny, nx)
        In-surface components along the local slope: arc length per second
        along the surface's x and y lines, ``U_x sqrt(1 + h_x^2)`` and
        ``U_y sqrt(1 + h_y^2)``, mm/s.
    h : ndarray of shape (ny, nx)
        Surface height used, mm.
    s2n : ndarray of shape (ny, nx)
        Signal-to-noise ratio of the nearest vector.
    valid : ndarray of bool, shape (ny, nx)
        Seen by the camera, not masked, and interpolated from vectors that passed validation.
    dt_s : float
        Time between the two frames, s.
    """

    x: np.ndarray
    y: np.ndarray
    U_x: np.ndarray
    U_y: np.ndarray
    U_z: np.ndarray
    speed: np.ndarray
    U_x_surface: np.ndarray
    U_y_surface: np.ndarray
    h: np.ndarray
    s2n: np.ndarray
    valid: np.ndarray
    dt_s: float


def in_surface_components(U_x, U_y, h_x, h_y) -> tuple[np.ndarray, np.ndarray]:
    """In-surface components along the local slope: ``(U_x sqrt(1 + h_x^2), U_y sqrt(1 + h_y^2))``.

    A grain moving with the horizontal velocity ``(U_x, U_y)`` on the surface
    ``z = h(x, y)`` has the velocity ``U_x (1, 0, h_x) + U_y (0, 1, h_y)``; its
    components along the unit tangents of the surface's x and y lines are
    the arc lengths per second along them.

    Examples
    --------
    >>> [float(c) for c in in_surface_components(3.0, 0.0, 4.0 / 3.0, 0.0)]  # 3 mm/s across a 53 deg slope
    [5.0, 0.0]
    """
    U_x, U_y = np.asarray(U_x, dtype=np.float64), np.asarray(U_y, dtype=np.float64)
    return U_x * np.sqrt(1.0 + np.asarray(h_x) ** 2), U_y * np.sqrt(1.0 + np.asarray(h_y) ** 2)


def default_world_grid(field: PivField, camera: Camera, height: HeightGrid, *, step_mm: float | None = None,
                       x_min_mm: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A world grid (x, y) covering the unmasked windows, at about their spacing.

    The window centres are back-projected onto the surface; the grid spans
    their x (from ``x_min_mm``, the blade by default) and y ranges, with the
    median distance between neighbouring centres (rounded to 0.5 mm) as step.

    Returns
    -------
    x, y : ndarray of shape (nx,), (ny,), mm
    """
    X, Y = np.meshgrid(field.x, field.y)
    keep = ~field.masked
    if not keep.any():
        raise ParameterError("field", "every window is masked: nothing to put on a world grid")
    P = pixels_to_world_on_surface(camera, np.column_stack([X.ravel(), Y.ravel()]), height).reshape(X.shape + (3,))
    if step_mm is None:
        dx = np.linalg.norm(np.diff(P, axis=1), axis=2)[keep[:, 1:] & keep[:, :-1]]
        dy = np.linalg.norm(np.diff(P, axis=0), axis=2)[keep[1:, :] & keep[:-1, :]]
        d = np.concatenate([dx.ravel(), dy.ravel()])
        d = d[np.isfinite(d)]
        step_mm = max(0.5 * round(float(np.median(d)) / 0.5), 0.5) if len(d) else 5.0
    if not step_mm > 0:
        raise ParameterError("step_mm", f"must be positive, got {step_mm}")
    pts = P[keep]
    pts = pts[np.all(np.isfinite(pts), axis=1) & (pts[:, 0] >= x_min_mm)]
    if len(pts) == 0:
        raise ParameterError("field", f"no unmasked window sees the surface at x >= {x_min_mm:g} mm")
    x0 = max(x_min_mm, step_mm * math.ceil(pts[:, 0].min() / step_mm))
    y0 = step_mm * math.ceil(pts[:, 1].min() / step_mm)
    check_grid((x0, float(pts[:, 0].max())), (y0, float(pts[:, 1].max())), step_mm, "step_mm")
    x = np.arange(x0, pts[:, 0].max() + 1e-9, step_mm)
    y = np.arange(y0, pts[:, 1].max() + 1e-9, step_mm)
    return x, y


#: Bytes a world-grid node costs while the velocities are mapped onto it (its arrays and temporaries).
GRID_NODE_BYTES = 256


def check_grid(x_range, y_range, step_mm: float, param: str) -> None:
    """Refuse a world grid whose extent over its step would not fit in memory, before it is made.

    Parameters
    ----------
    x_range, y_range : (float, float)
        The grid's extent (mm).
    step_mm : float
        Its spacing (mm).
    param : str
        The parameter to name (``step_mm``, ``x_range``...).

    Raises
    ------
    ParameterError
        ``PARAM: a world grid of NX x NY points would need ... of memory``.
    """
    nx = (float(x_range[1]) - float(x_range[0])) / step_mm + 1
    ny = (float(y_range[1]) - float(y_range[0])) / step_mm + 1
    check_allocation(nx * ny * GRID_NODE_BYTES, param, what=f"a world grid of {nx:.3g} x {ny:.3g} points at {step_mm:g} mm")


def window_velocities(field: PivField, camera: Camera, height: HeightGrid, *, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The world velocity of every window: its centre's surface point and ``(E - S) / dt_s``.

    ``S`` and ``E`` are the surface points of the centre minus and plus half the
    displacement (the displacement is that of the centre, half-way in time).
    Measured heights are best given smoothed over the windows' footprint
    (:func:`window_footprint_mm`, :meth:`HeightGrid.smoothed`).

    Returns
    -------
    M : ndarray of shape (ny, nx, 3)
        Surface points of the window centres, mm (NaN where the ray misses).
    V : ndarray of shape (ny, nx, 3)
        Velocities, mm/s (NaN where masked).
    """
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ParameterError("dt_s", f"must be positive, got {dt_s}")
    X, Y = np.meshgrid(field.x, field.y)
    c = np.column_stack([X.ravel(), Y.ravel()])
    d = np.column_stack([field.u.ravel(), field.v.ravel()])
    M = pixels_to_world_on_surface(camera, c, height)
    S = pixels_to_world_on_surface(camera, c - 0.5 * d, height)
    E = pixels_to_world_on_surface(camera, c + 0.5 * d, height)
    shape = X.shape + (3,)
    return M.reshape(shape), ((E - S) / dt_s).reshape(shape)


def window_footprint_mm(field: PivField, camera: Camera, height: HeightGrid) -> float:
    """The size of an interrogation window on the surface, mm (median over the windows; NaN if none is seen).

    The spacing of neighbouring window centres' surface points times
    ``window_px / (window_px - overlap_px)``.
    """
    X, Y = np.meshgrid(field.x, field.y)
    M = pixels_to_world_on_surface(camera, np.column_stack([X.ravel(), Y.ravel()]), height).reshape(X.shape + (3,))
    with np.errstate(invalid="ignore"):
        steps = [np.linalg.norm(np.diff(M, axis=a), axis=2).ravel() for a in (0, 1) if M.shape[a] > 1]
    steps = np.concatenate(steps) if steps else np.array([np.nan])
    if not np.isfinite(steps).any():
        return math.nan
    return float(np.nanmedian(steps)) * field.window_px / max(field.window_px - field.overlap_px, 1)


def _barycentric(P: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (N, 3) of points P (N, 2) in triangles A, B, C (N, 2 each); NaN if degenerate."""
    v0, v1, v2 = B - A, C - A, P - A
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    with np.errstate(divide="ignore", invalid="ignore"):
        wb = np.where(np.abs(den) > 1e-12, (d11 * d20 - d01 * d21) / den, np.nan)
        wc = np.where(np.abs(den) > 1e-12, (d00 * d21 - d01 * d20) / den, np.nan)
    return np.column_stack([1.0 - wb - wc, wb, wc])


def world_velocity(field: PivField, camera: Camera, height: HeightGrid, *, dt_s: float, x_mm, y_mm,
                   visibility_tol_mm: float = 0.5, max_edge_factor: float = 3.0) -> SurfaceVelocity:
    """The surface velocity of a :class:`PivField` on a world grid.

    Every window gives a velocity at its centre's surface point
    (:func:`window_velocities`).  Every node ``P = (x, y, h(x, y))`` of the grid
    is projected into the image (hidden, NaN, when the ray through its pixel
    meets the surface more than ``visibility_tol_mm`` away from it, or when it
    is outside the image); the cell of window centres around its pixel, cut
    into two triangles, gives three windows, and the node's velocity is
    interpolated linearly between their velocities *in world coordinates*
    (barycentric in x, y), exact for a velocity linear in x and y such as the
    table's rotation even where the perspective and the surface make the
    image displacements vary non-linearly.  NaN next to a masked window and
    where a triangle's corners lie more than ``max_edge_factor`` times the
    median spacing of the window centres apart on the surface (an occlusion
    edge between them).

    Parameters
    ----------
    field : PivField
    camera : Camera
    height : HeightGrid
    dt_s : float
        Time between the two frames, s.
    x_mm, y_mm : ndarray of shape (nx,), (ny,)
        The world grid (mm), e.g. from :func:`default_world_grid`.

    Returns
    -------
    SurfaceVelocity
    """
    xg = np.asarray(x_mm, dtype=np.float64).ravel()
    yg = np.asarray(y_mm, dtype=np.float64).ravel()
    if len(xg) == 0 or len(yg) == 0:
        raise ParameterError("x_mm", "the world grid is empty")
    M, Vw = window_velocities(field, camera, height, dt_s=dt_s)
    X, Y = np.meshgrid(xg, yg)
    Z = height(X, Y)
    nodes = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    p = project_points(camera, nodes)
    W, H = camera.image_size
    inside = np.all(np.isfinite(p), axis=1) & (p[:, 0] >= 0) & (p[:, 0] <= W - 1) & (p[:, 1] >= 0) & (p[:, 1] <= H - 1)
    seen = pixels_to_world_on_surface(camera, np.where(inside[:, None], p, np.nan), height)
    with np.errstate(invalid="ignore"):
        visible = inside & (np.linalg.norm(seen - nodes, axis=1) < visibility_tol_mm)
    # the cell of window centres around each node's pixel, and the triangle of it that holds the pixel
    ny, nx = field.u.shape
    sx = field.x[1] - field.x[0] if nx > 1 else 1.0
    sy = field.y[1] - field.y[0] if ny > 1 else 1.0
    fi = np.where(visible, (p[:, 1] - field.y[0]) / sy, -1.0)
    fj = np.where(visible, (p[:, 0] - field.x[0]) / sx, -1.0)
    within = visible & (fi >= 0) & (fi <= ny - 1) & (fj >= 0) & (fj <= nx - 1) & (nx > 1) & (ny > 1)
    i0 = np.clip(np.floor(fi).astype(int), 0, max(ny - 2, 0))
    j0 = np.clip(np.floor(fj).astype(int), 0, max(nx - 2, 0))
    ti, tj = fi - i0, fj - j0
    upper = (ti + tj) <= 1.0  # triangle (i0, j0), (i0, j0+1), (i0+1, j0); else (i0+1, j0+1), (i0+1, j0), (i0, j0+1)
    ia = np.where(upper, i0, i0 + 1)
    ja = np.where(upper, j0, j0 + 1)
    ib, jb = np.where(upper, i0, i0 + 1), np.where(upper, j0 + 1, j0)
    ic, jc = np.where(upper, i0 + 1, i0), np.where(upper, j0, j0 + 1)
    ia, ib, ic = (np.clip(k, 0, ny - 1) for k in (ia, ib, ic))
    ja, jb, jc = (np.clip(k, 0, nx - 1) for k in (ja, jb, jc))
    A, B, C = M[ia, ja, :2], M[ib, jb, :2], M[ic, jc, :2]
    w = _barycentric(nodes[:, :2], A, B, C)
    # a triangle stretched across an occlusion edge (its corners far apart on the surface) gives nothing
    with np.errstate(invalid="ignore"):
        spacing = np.concatenate([np.linalg.norm(np.diff(M, axis=0), axis=2).ravel(), np.linalg.norm(np.diff(M, axis=1), axis=2).ravel()])
        spacing = float(np.nanmedian(spacing)) if np.isfinite(spacing).any() else np.inf
        edge = np.maximum.reduce([np.linalg.norm(B - A, axis=1), np.linalg.norm(C - A, axis=1), np.linalg.norm(C - B, axis=1)])
        within &= edge < max_edge_factor * spacing
    Vel = w[:, 0:1] * Vw[ia, ja] + w[:, 1:2] * Vw[ib, jb] + w[:, 2:3] * Vw[ic, jc]
    good = (w[:, 0] * field.valid[ia, ja] + w[:, 1] * field.valid[ib, jb] + w[:, 2] * field.valid[ic, jc])
    near = np.argmax(w, axis=1)
    s2n_c = np.stack([field.s2n[ia, ja], field.s2n[ib, jb], field.s2n[ic, jc]], axis=1)[np.arange(len(w)), near]
    use = within & np.all(np.isfinite(Vel), axis=1)
    Vel[~use] = np.nan
    shape = X.shape
    U_x, U_y, U_z = (Vel[:, k].reshape(shape) for k in range(3))
    speed = np.sqrt(U_x**2 + U_y**2 + U_z**2)
    h_x, h_y = height.slopes(X, Y)
    Us_x, Us_y = in_surface_components(U_x, U_y, h_x, h_y)
    valid = (use & (good > 0.5)).reshape(shape)
    s2n = np.where(use, s2n_c, np.nan).reshape(shape)
    return SurfaceVelocity(xg, yg, U_x, U_y, U_z, speed, Us_x, Us_y, Z, s2n, valid, float(dt_s))
