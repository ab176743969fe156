"""Chessboards, ChArUco boards, the table and laser lines rendered through a distorted pinhole camera.

Every pixel is ray-cast: its sample positions are undistorted with the exact
OpenCV inversion (:func:`profilometry.core.geometry.pixels_to_normalized`), the rays
are intersected with the board plane and with the table plane z = 0 (nearest
hit wins), and the radiance of the hit is evaluated there.  Pixels near an
edge (square, paper margin, board outline, horizon) or on the laser stripe are
supersampled with an ``n x n`` box filter; the undistorted directions of those
sub-pixel samples are interpolated bilinearly from the exact per-pixel map
(the map is smooth on the scale of a pixel: the interpolation error, measured
on the two example cameras, is at most 2e-5 px and 1e-4 px).

Board frame (docs/spec.md §2): corner (i, j) at ``(i*s, j*s, 0)``; square
``(a, b)`` (covering ``[a*s, (a+1)*s] x [b*s, (b+1)*s]``, ``a = -1 .. cols-1``,
``b = -1 .. rows-1``) is black when ``a + b`` is even, so the outer square
diagonal to corner 0 is black; z is out of the printed face.  The paper
extends ``margin_mm`` beyond the squares and is white.  A
:class:`calibration.boards.CharucoBoard` is rendered as OpenCV prints it
(``cv2.aruco.CharucoBoard.generateImage``), its markers' cells traced exactly
like the squares, in the board frame of :mod:`calibration.boards`.

What real photographs add, on request: optical blur (``blur_px``, a Gaussian
point-spread function applied to the radiance before the sensor), a specular
highlight on the paper (``Scene.glare``), uneven light, sensor noise, JPEG,
boards partly out of view (:func:`partial_board_poses`).

Units: world and board coordinates in mm, images in pixels, radiance in grey
levels (255 = saturation).
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from calibration.boards import board_to_dict, charuco_marker_cells, is_charuco, square_is_black
from profilometry.core.colours import laser_bgr
from profilometry.core.files import atomic_path
from profilometry.core.geometry import Camera, Plane, look_at_pose, pixels_to_normalized, project_points, rotation_matrix
from profilometry.core.rig import Board
from profilometry.synthetic._sensor import expose, jpeg_roundtrip

__all__ = [
    "Scene",
    "board_corners_world",
    "project_board_corners",
    "board_outline_world",
    "table_board_pose",
    "render_board_image",
    "render_scene",
    "random_board_poses",
    "random_laser_poses",
    "partial_board_poses",
    "render_calibration_set",
    "render_photo_set",
    "image_corner_of_corner0",
    "camera_to_dict",
    "camera_from_dict",
    "example_camera",
]

BLACK_ALBEDO = 0.05
WHITE_ALBEDO = 0.85

# labels of the surfaces a sample can hit
_BLACK, _WHITE, _MARGIN, _TABLE, _BACKGROUND = 0, 1, 2, 3, 4


# --------------------------------------------------------------------------- poses
def _rvec(R: np.ndarray) -> np.ndarray:
    r, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    return r.ravel()


def _rot_z(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def table_board_pose(board: Board, origin_xy, yaw_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Board-to-world pose of the table board lying printed face up on z = 0.

    Parameters
    ----------
    board : Board
    origin_xy : sequence of 2 floats
        World (x, y) in mm of corner 0.
    yaw_deg : float
        Rotation of the board's x axis from the world x axis about z, degrees.

    Returns
    -------
    rvec, tvec : ndarray of shape (3,)
        ``X_world = R(rvec) @ X_board + tvec`` (mm).
    """
    x0, y0 = (float(v) for v in origin_xy)
    return _rvec(_rot_z(yaw_deg)), np.array([x0, y0, 0.0])


def board_corners_world(board: Board, board_rvec, board_tvec) -> np.ndarray:
    """World positions (cols*rows, 3) in mm of the inner corners, canonical order."""
    R = rotation_matrix(board_rvec)
    return board.object_points() @ R.T + np.asarray(board_tvec, dtype=np.float64).reshape(3)


def project_board_corners(camera: Camera, board: Board, board_rvec, board_tvec) -> np.ndarray:
    """True image positions (cols*rows, 2) in px of the inner corners, canonical order (NaN if behind)."""
    return project_points(camera, board_corners_world(board, board_rvec, board_tvec))


def board_outline_world(board: Board, board_rvec, board_tvec, *, margin_mm: float = 0.0) -> np.ndarray:
    """World corners (4, 3) of the squares' outline extended by ``margin_mm`` (the paper's edge)."""
    s = board.square_mm
    lo_x, hi_x = -s - margin_mm, board.cols * s + margin_mm
    lo_y, hi_y = -s - margin_mm, board.rows * s + margin_mm
    pts = np.array([[lo_x, lo_y, 0], [hi_x, lo_y, 0], [hi_x, hi_y, 0], [lo_x, hi_y, 0]], dtype=np.float64)
    R = rotation_matrix(board_rvec)
    return pts @ R.T + np.asarray(board_tvec, dtype=np.float64).reshape(3)


# --------------------------------------------------------------------------- scene
@dataclass(frozen=True)
class Scene:
    """What lies in front of the camera besides the board.

    Parameters
    ----------
    table_albedo : float
        Mean albedo of the table (z = 0).
    table_texture : float
        Relative amplitude of a smooth, corner-free texture on the table.
    table_extent : tuple of 4 floats or None
        ``(xmin, xmax, ymin, ymax)`` of the table in world mm; outside it the
        background is seen.  None: an infinite table.
    background_albedo : float
        Albedo of whatever lies beyond the table (or above the horizon).
    exposure : float
        Grey level of a white, fully lit surface of albedo 1.
    ambient : float
        Fraction of the light that does not depend on the surface orientation.
    light_direction : sequence of 3 floats
        Direction towards the (distant) light, world frame.
    uneven : float
        Strength of uneven illumination: a smooth world-space gradient and a
        vignetting of ``uneven`` at the image corners (0 = even light).
    table : bool
        False: no table at all (a board held up in front of a plain background).
    glare : float
        Peak radiance (grey levels) of a specular highlight on the board's
        paper, added to black and white alike (0 = none; 150 and more
        saturates the white squares and greys the black ones).
    glare_centre : (float, float)
        Where the highlight peaks, as fractions of the image width and height.
    glare_radius : float
        Its Gaussian radius, a fraction of the image width.
    """

    table_albedo: float = 0.35
    table_texture: float = 0.15
    table_extent: tuple[float, float, float, float] | None = None
    background_albedo: float = 0.12
    exposure: float = 230.0
    ambient: float = 0.55
    light_direction: tuple[float, float, float] = (0.25, -0.35, 1.0)
    uneven: float = 0.0
    table: bool = True
    glare: float = 0.0
    glare_centre: tuple[float, float] = (0.5, 0.5)
    glare_radius: float = 0.12


@functools.lru_cache(maxsize=4)
def _normalized_map_cached(key: bytes, K_bytes: bytes, d_bytes: bytes, w: int, h: int) -> np.ndarray:
    K = np.frombuffer(K_bytes, dtype=np.float64).reshape(3, 3)
    dist = np.frombuffer(d_bytes, dtype=np.float64)
    cam = Camera(K, dist, np.zeros(3), np.zeros(3), (w, h))
    # one pixel of padding on every side so that sub-pixel samples interpolate everywhere
    u, v = np.meshgrid(np.arange(-1, w + 1, dtype=np.float64), np.arange(-1, h + 1, dtype=np.float64))
    xy = pixels_to_normalized(cam, np.column_stack([u.ravel(), v.ravel()]))
    out = xy.reshape(h + 2, w + 2, 2)
    out.setflags(write=False)
    return out


def _normalized_map(camera: Camera) -> np.ndarray:
    """Exact undistorted normalized coordinates (H+2, W+2, 2) of pixel centres -1..W, -1..H."""
    K = np.ascontiguousarray(camera.camera_matrix, dtype=np.float64).tobytes()
    d = np.ascontiguousarray(camera.dist_coeffs, dtype=np.float64).tobytes()
    return _normalized_map_cached(K + d, K, d, camera.width, camera.height)


def _interp_map(nmap: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of the padded normalized map at pixel positions (N,) -> (N, 2)."""
    gu, gv = u + 1.0, v + 1.0
    i0 = np.clip(np.floor(gu).astype(np.int64), 0, nmap.shape[1] - 2)
    j0 = np.clip(np.floor(gv).astype(np.int64), 0, nmap.shape[0] - 2)
    fu, fv = (gu - i0)[:, None], (gv - j0)[:, None]
    return (
        nmap[j0, i0] * (1 - fu) * (1 - fv)
        + nmap[j0, i0 + 1] * fu * (1 - fv)
        + nmap[j0 + 1, i0] * (1 - fu) * fv
        + nmap[j0 + 1, i0 + 1] * fu * fv
    )


def _lattice_offsets(n: int) -> np.ndarray:
    """About ``n*n`` sample offsets (N, 2) inside a pixel on a Fibonacci rank-1 lattice.

    A rank-1 lattice has N distinct, evenly spread projections on both axes,
    so the box filter of an edge at any angle is quantized to ~1/N of a pixel
    rather than the 1/n of a regular n x n grid (whose aliasing biases corner
    positions by a few hundredths of a pixel).
    """
    a, b = 1, 1
    while b < n * n:
        a, b = b, a + b
    k = np.arange(b)
    off = np.column_stack([(k + 0.5) / b, ((k * a) % b + 0.5) / b]) - 0.5
    return off


def _table_texture(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Smooth texture in [-1, 1] without corners (a few incommensurate waves, mm)."""
    t = np.sin(x / 37.0 + 0.3) * np.cos(y / 53.0 - 1.1) + 0.5 * np.sin((x + 0.6 * y) / 23.0)
    return t / 1.5


def _lambert(scene: Scene, normal_world: np.ndarray) -> float:
    L = np.asarray(scene.light_direction, dtype=np.float64)
    L = L / np.linalg.norm(L)
    lam = max(float(normal_world @ L), 0.0)
    return scene.ambient + (1.0 - scene.ambient) * lam


def _uneven(camera: Camera, scene: Scene, xw: np.ndarray, yw: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Multiplicative uneven light (N,): a world-space gradient times a vignetting."""
    gx = np.nan_to_num(xw) / 400.0
    gy = np.nan_to_num(yw) / 400.0
    grad = 1.0 + 0.5 * scene.uneven * np.tanh(0.8 * gx - 0.6 * gy + 0.2)
    cu, cv = (camera.width - 1) / 2.0, (camera.height - 1) / 2.0
    r2 = ((uv[:, 0] - cu) ** 2 + (uv[:, 1] - cv) ** 2) / (cu**2 + cv**2)
    return grad * (1.0 - scene.uneven * r2)


def _lin(c: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return c[0] * x + c[1] * y + c[2]


@dataclass
class _Setup:
    """Everything a ray needs, computed once per image: planes and axes as linear forms of (x, y, 1)."""

    camera: Camera
    board: Board
    R_b: np.ndarray
    t_b: np.ndarray
    visible: bool
    margin_mm: float
    scene: Scene
    sheet: Plane | None
    laser_sigma_mm: float
    laser_power: float
    laser_w: np.ndarray
    markers: tuple | None = None

    def __post_init__(self):
        Rw, tw = self.camera.R, self.camera.tvec
        E = Rw @ self.R_b  # board axes in the camera frame (columns)
        pb = Rw @ self.t_b + tw
        self.ex, self.ey, self.ez = E[:, 0], E[:, 1], E[:, 2]
        self.ez_pb, self.ex_pb, self.ey_pb = float(self.ez @ pb), float(self.ex @ pb), float(self.ey @ pb)
        self.nt = Rw[:, 2]
        self.nt_t = float(self.nt @ tw)
        self.Rw = Rw
        self.C = self.camera.centre
        nbw = self.R_b[:, 2]
        if nbw @ (self.C - self.t_b) < 0:  # the printed face is seen: light it from its side
            nbw = -nbw
        self.shade_board = _lambert(self.scene, nbw)
        self.shade_table = _lambert(self.scene, np.array([0.0, 0.0, 1.0]))
        if self.sheet is not None:
            self.q = Rw @ self.sheet.normal
            self.q0 = float(self.sheet.normal @ self.C - self.sheet.d)
        if self.visible and is_charuco(self.board):
            self.markers = charuco_marker_cells(self.board)


def _board_pattern(setup: _Setup, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    """Labels (N,) of board-plane samples on the paper: _BLACK, _WHITE or _MARGIN."""
    board = setup.board
    sq = board.square_mm
    a = np.floor(bx / sq)
    b = np.floor(by / sq)
    in_sq = (a >= -1) & (a <= board.cols - 1) & (b >= -1) & (b <= board.rows - 1)
    black = in_sq & square_is_black(board, a.astype(np.int64), b.astype(np.int64))
    if setup.markers is not None:
        index, cells = setup.markers
        k = cells.shape[1]
        white_sq = in_sq & ~black
        ai = np.where(white_sq, a + 1, 0).astype(np.int64)
        bi = np.where(white_sq, b + 1, 0).astype(np.int64)
        m = np.where(white_sq, index[bi, ai], -1)
        has = m >= 0
        if has.any():
            g = 0.5 * (sq - board.marker_mm)
            c = board.marker_mm / k
            lx = bx[has] - (a[has] * sq + g)
            ly = ((b[has] + 1) * sq - g) - by[has]
            cx = np.floor(lx / c).astype(np.int64)
            cy = np.floor(ly / c).astype(np.int64)
            inside = (cx >= 0) & (cx < k) & (cy >= 0) & (cy < k)
            dark = np.zeros(len(cx), dtype=bool)
            dark[inside] = ~cells[m[has][inside], cy[inside], cx[inside]]
            black[np.flatnonzero(has)[dark]] = True
    return np.where(in_sq, np.where(black, _BLACK, _WHITE), _MARGIN).astype(np.int8)


def _trace(setup: _Setup, xy: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radiance (N, 3), surface label (N,) and laser profile (N,) for normalized ray coordinates ``xy`` (N, 2).

    A ray through ``(x, y, 1)`` (camera frame) meets a plane at a depth that is
    a ratio of linear forms of ``(x, y, 1)``; so are the board coordinates and
    the world coordinates of the hit, which keeps this a few array operations
    per sample.
    """
    n = len(xy)
    x, y = xy[:, 0], xy[:, 1]
    scene, board = setup.scene, setup.board
    with np.errstate(divide="ignore", invalid="ignore"):
        if setup.visible:
            s_b = setup.ez_pb / _lin(setup.ez, x, y)
            bx = s_b * _lin(setup.ex, x, y) - setup.ex_pb
            by = s_b * _lin(setup.ey, x, y) - setup.ey_pb
            sq, mg = board.square_mm, setup.margin_mm
            on_board = (
                (s_b > 0) & np.isfinite(s_b)
                & (bx >= -sq - mg) & (bx <= board.cols * sq + mg)
                & (by >= -sq - mg) & (by <= board.rows * sq + mg)
            )
        else:
            on_board = np.zeros(n, dtype=bool)
        if scene.table:
            s_t = setup.nt_t / _lin(setup.nt, x, y)
            t_ok = (s_t > 0) & np.isfinite(s_t)
            if setup.visible:
                on_board &= ~t_ok | (s_b <= s_t * (1 + 1e-9))
            s = np.where(on_board, s_b, np.where(t_ok, s_t, np.nan)) if setup.visible else np.where(t_ok, s_t, np.nan)
            on_table = t_ok & ~on_board
        else:
            on_table = np.zeros(n, dtype=bool)
            s = np.where(on_board, s_b, np.nan) if setup.visible else np.full(n, np.nan)
    label = np.full(n, _BACKGROUND, dtype=np.int8)
    albedo = np.full(n, scene.background_albedo)
    shade = np.full(n, scene.ambient)
    need_world = scene.uneven or (scene.table_extent is not None) or on_table.any()
    if need_world:
        Rw, C = setup.Rw, setup.C
        xw = s * _lin(Rw[:, 0], x, y) + C[0]
        yw = s * _lin(Rw[:, 1], x, y) + C[1]
    if on_table.any():
        if scene.table_extent is not None:
            x0, x1, y0, y1 = scene.table_extent
            with np.errstate(invalid="ignore"):
                on_table &= (xw >= x0) & (xw <= x1) & (yw >= y0) & (yw <= y1)
        label[on_table] = _TABLE
        albedo[on_table] = scene.table_albedo * (1.0 + scene.table_texture * _table_texture(xw[on_table], yw[on_table]))
        shade[on_table] = setup.shade_table
    if on_board.any():
        lab = _board_pattern(setup, bx[on_board], by[on_board])
        label[on_board] = lab
        albedo[on_board] = np.where(lab == _BLACK, BLACK_ALBEDO, WHITE_ALBEDO)
        shade[on_board] = setup.shade_board
    lit = on_table | on_board
    if scene.uneven and lit.any():
        shade[lit] *= _uneven(setup.camera, scene, xw[lit], yw[lit], uv[lit])
    grey = scene.exposure * albedo * shade
    if scene.glare and on_board.any():
        W = setup.camera.width
        gu, gv = scene.glare_centre[0] * (W - 1), scene.glare_centre[1] * (setup.camera.height - 1)
        r = scene.glare_radius * W
        ub = uv[on_board]
        grey[on_board] += scene.glare * np.exp(-0.5 * ((ub[:, 0] - gu) ** 2 + (ub[:, 1] - gv) ** 2) / r**2)
    rad = np.repeat(grey[:, None], 3, axis=1)
    g = np.zeros(n)
    if setup.sheet is not None and setup.laser_power > 0 and lit.any():
        dist = s[lit] * _lin(setup.q, x[lit], y[lit]) + setup.q0
        g[lit] = np.exp(-0.5 * (dist / setup.laser_sigma_mm) ** 2)
        rad += (setup.laser_power * albedo * g)[:, None] * setup.laser_w[None, :]
    return rad, label, g


def _auto_laser_sigma(camera: Camera, target_world: np.ndarray, sigma_px: float) -> float:
    dist = np.linalg.norm(camera.centre - target_world)
    f = 0.5 * (camera.camera_matrix[0, 0] + camera.camera_matrix[1, 1])
    return float(sigma_px * dist / f)


def render_scene(
    camera: Camera,
    board: Board | None,
    board_rvec=None,
    board_tvec=None,
    *,
    sheet: Plane | None = None,
    laser_colour: str = "red",
    laser_power: float = 0.0,
    laser_sigma_mm: float | None = None,
    laser_sigma_px: float = 1.5,
    margin_mm: float | None = None,
    scene: Scene | None = None,
    supersample: int = 6,
) -> np.ndarray:
    """Noise-free radiance (H, W, 3), float64 grey levels (BGR), of a board (or none) on the table.

    See :func:`render_board_image` for the parameters.
    """
    if supersample < 1:
        raise ValueError(f"supersample: must be >= 1, got {supersample}")
    scene = scene or Scene()
    W, H = camera.image_size
    visible = board is not None
    if visible:
        R_b = rotation_matrix(board_rvec)
        t_b = np.asarray(board_tvec, dtype=np.float64).reshape(3)
        if margin_mm is None:
            margin_mm = 0.5 * board.square_mm
    else:
        board = Board()
        R_b, t_b = np.eye(3), np.zeros(3)
        margin_mm = 0.0
    w = laser_bgr(laser_colour)
    if sheet is not None and laser_sigma_mm is None:
        target = t_b if visible else np.array([0.0, 0.0, 0.0])
        laser_sigma_mm = _auto_laser_sigma(camera, target, laser_sigma_px)
    if laser_sigma_mm is not None and not laser_sigma_mm > 0:
        raise ValueError(f"laser_sigma_mm: must be positive, got {laser_sigma_mm}")
    setup = _Setup(camera, board, R_b, t_b, visible, float(margin_mm), scene, sheet, float(laser_sigma_mm or 1.0), float(laser_power), w)
    nmap = _normalized_map(camera)
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    uv = np.column_stack([u.ravel(), v.ravel()])
    xy = nmap[1:-1, 1:-1].reshape(-1, 2)
    rad, label, g = _trace(setup, xy, uv)
    rad = rad.reshape(H, W, 3)
    if supersample == 1:
        return rad
    label = label.reshape(H, W)
    # pixels that need the box filter: a label change within one pixel, or the laser stripe
    change = np.zeros((H, W), dtype=bool)
    change[:, 1:] |= label[:, 1:] != label[:, :-1]
    change[:, :-1] |= label[:, 1:] != label[:, :-1]
    change[1:, :] |= label[1:, :] != label[:-1, :]
    change[:-1, :] |= label[1:, :] != label[:-1, :]
    flag = cv2.dilate(change.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    stripe = np.zeros((H, W), dtype=bool)
    if sheet is not None and laser_power > 0:
        stripe = (g * laser_power > 0.3).reshape(H, W)
        stripe = cv2.dilate(stripe.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~flag
    # edges get the full lattice; the smooth stripe elsewhere a small one
    for mask, n_ss in ((flag, supersample), (stripe, min(supersample, 3))):
        jj, ii = np.nonzero(mask)
        if not len(jj):
            continue
        off = _lattice_offsets(n_ss)
        k = len(off)
        chunk = max(1, 1_000_000 // k)
        for c0 in range(0, len(jj), chunk):
            jc, ic = jj[c0 : c0 + chunk], ii[c0 : c0 + chunk]
            su = (ic[:, None] + off[None, :, 0]).ravel()
            sv = (jc[:, None] + off[None, :, 1]).ravel()
            sxy = _interp_map(nmap, su, sv)
            srad, _, _ = _trace(setup, sxy, np.column_stack([su, sv]))
            rad[jc, ic] = srad.reshape(-1, k, 3).mean(axis=1)
    return rad


def render_board_image(
    camera: Camera,
    board: Board | None,
    board_rvec=None,
    board_tvec=None,
    *,
    sheet: Plane | None = None,
    laser_colour: str = "red",
    laser_power: float = 400.0,
    laser_sigma_mm: float | None = None,
    laser_sigma_px: float = 1.5,
    margin_mm: float | None = None,
    scene: Scene | None = None,
    supersample: int = 6,
    rng: np.random.Generator | None = None,
    read_noise: float = 0.0,
    shot_noise: float = 0.0,
    jpeg_quality: int | None = None,
    grey: bool = False,
    blur_px: float = 0.0,
) -> np.ndarray:
    """Render a chessboard at any pose, optionally crossed by a laser sheet, as an 8-bit image.

    Parameters
    ----------
    camera : Camera
        Intrinsics, distortion and world-to-camera pose.
    board : Board or None
        The chessboard (None: the table alone).
    board_rvec, board_tvec : ndarray of shape (3,)
        Board-to-world pose, ``X_world = R(board_rvec) @ X_board + board_tvec`` (mm).
    sheet : Plane, optional
        The laser sheet (world mm); None or ``laser_power=0``: laser off.
    laser_colour : str
        red, green, blue or white (:func:`_sensor.laser_bgr`).
    laser_power : float
        Peak laser radiance on albedo 1, grey levels (white paper saturates above ~300).
    laser_sigma_mm : float, optional
        Gaussian half-thickness of the sheet, mm.  Default: ``laser_sigma_px``
        pixels at the distance of the board.
    laser_sigma_px : float
        See ``laser_sigma_mm``.
    margin_mm : float, optional
        White paper beyond the outer squares, mm (default half a square).
    scene : Scene, optional
        Table, background and lighting.
    supersample : int
        About ``n*n`` samples (a Fibonacci lattice) of the box filter on edge
        and stripe pixels.
    rng : numpy.random.Generator, optional
        Needed when there is noise.
    read_noise, shot_noise : float
        Sensor noise (see :func:`_sensor.expose`), grey levels.
    jpeg_quality : int, optional
        JPEG round trip at this quality (None: lossless).
    grey : bool
        Return a grey (H, W) image instead of BGR.
    blur_px : float
        Standard deviation, px, of a Gaussian blur of the radiance (defocus,
        lens softness); point-symmetric, so corners stay where they project.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3) (BGR) or (H, W)
    """
    rad = render_scene(
        camera, board, board_rvec, board_tvec, sheet=sheet, laser_colour=laser_colour,
        laser_power=laser_power if sheet is not None else 0.0, laser_sigma_mm=laser_sigma_mm,
        laser_sigma_px=laser_sigma_px, margin_mm=margin_mm, scene=scene, supersample=supersample,
    )
    if blur_px < 0:
        raise ValueError(f"blur_px: must be >= 0, got {blur_px}")
    if blur_px > 0:
        rad = cv2.GaussianBlur(rad, (0, 0), float(blur_px), borderType=cv2.BORDER_REPLICATE)
    img = expose(rad, rng=rng, read_noise=read_noise, shot_noise=shot_noise)
    if grey:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if jpeg_quality is not None:
        img = jpeg_roundtrip(img, int(jpeg_quality))
    return img


# --------------------------------------------------------------------------- random poses
def _in_view(camera: Camera, pts_world: np.ndarray, border_px: float) -> bool:
    uv = project_points(camera, pts_world)
    if not np.all(np.isfinite(uv)):
        return False
    W, H = camera.image_size
    return bool(np.all((uv[:, 0] >= border_px) & (uv[:, 0] <= W - 1 - border_px) & (uv[:, 1] >= border_px) & (uv[:, 1] <= H - 1 - border_px)))


def _outline_dense(board: Board, rvec, tvec, margin_mm: float) -> np.ndarray:
    q = board_outline_world(board, rvec, tvec, margin_mm=margin_mm)
    t = np.linspace(0, 1, 9)[:-1, None]
    return np.vstack([q[k] + t * (q[(k + 1) % 4] - q[k]) for k in range(4)])


def _pose_from_axes(ex: np.ndarray, ez: np.ndarray, centre_world: np.ndarray, board: Board) -> tuple[np.ndarray, np.ndarray]:
    ez = ez / np.linalg.norm(ez)
    ex = ex - (ex @ ez) * ez
    ex = ex / np.linalg.norm(ex)
    ey = np.cross(ez, ex)
    R = np.column_stack([ex, ey, ez])
    mid = np.array([(board.cols - 1) * board.square_mm / 2, (board.rows - 1) * board.square_mm / 2, 0.0])
    return _rvec(R), centre_world - R @ mid


def _pose_facing_camera(camera, board, Xc, rng, min_tilt_deg, max_tilt_deg):
    """A board pose centred at camera point ``Xc`` (mm), its face turned to the camera.

    Tilted from facing the camera by a random angle in [min_tilt_deg, max_tilt_deg] about a
    random axis, and rotated in its plane by up to +-30 deg around the camera's horizontal;
    the board's y axis points up in the image (right-handed, printed face to the camera).
    """
    centre_w = camera.R.T @ (Xc - camera.tvec)
    view = camera.centre - centre_w
    view /= np.linalg.norm(view)
    tilt = np.deg2rad(rng.uniform(min_tilt_deg, max_tilt_deg))
    axis = _random_unit_perp(view, rng)
    ez = np.cos(tilt) * view + np.sin(tilt) * np.cross(axis, view)
    cam_x = camera.R[0]
    ang = np.deg2rad(rng.uniform(-30, 30))
    ex0 = cam_x - (cam_x @ ez) * ez
    ex0 /= np.linalg.norm(ex0)
    ex = np.cos(ang) * ex0 + np.sin(ang) * np.cross(ez, ex0)
    return _pose_from_axes(ex, ez, centre_w, board)


def _random_unit_perp(v: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    a = rng.standard_normal(3)
    a -= (a @ v) * v
    return a / np.linalg.norm(a)


def random_board_poses(
    camera: Camera,
    board: Board,
    n: int,
    rng: np.random.Generator,
    *,
    max_tilt_deg: float = 45.0,
    min_tilt_deg: float = 10.0,
    fill: tuple[float, float] = (0.35, 0.75),
    margin_mm: float | None = None,
    border_px: float = 8.0,
    max_tries: int = 20000,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Varied board poses for intrinsics views: tilted, fully in view, spread over the image.

    Parameters
    ----------
    camera : Camera
    board : Board
    n : int
        Number of poses.
    rng : numpy.random.Generator
    max_tilt_deg, min_tilt_deg : float
        Range of the angle between the board normal and the line of sight.
    fill : (float, float)
        Range of the board's apparent width as a fraction of the image width.
    margin_mm : float, optional
        Paper margin that must be in view too (default half a square).
    border_px : float
        Minimum distance of the paper outline from the image border.

    Returns
    -------
    list of (rvec, tvec)
        Board-to-world poses.
    """
    if margin_mm is None:
        margin_mm = 0.5 * board.square_mm
    K = camera.camera_matrix
    W, H = camera.image_size
    width_mm = (board.cols + 1) * board.square_mm + 2 * margin_mm
    poses: list[tuple[np.ndarray, np.ndarray]] = []
    cell = 0
    for _ in range(max_tries):
        if len(poses) >= n:
            break
        frac = rng.uniform(*fill)
        depth = K[0, 0] * width_mm / (frac * W)
        # aim at a point spread over a 3x3 grid of image cells, cycling
        gx, gy = cell % 3, (cell // 3) % 3
        pu = W * (0.2 + 0.3 * gx + rng.uniform(-0.12, 0.12))
        pv = H * (0.2 + 0.3 * gy + rng.uniform(-0.12, 0.12))
        xy = pixels_to_normalized(camera, [[pu, pv]])[0]
        ray_c = np.array([xy[0], xy[1], 1.0])
        Xc = ray_c / np.linalg.norm(ray_c) * depth
        rvec, tvec = _pose_facing_camera(camera, board, Xc, rng, min_tilt_deg, max_tilt_deg)
        if _in_view(camera, _outline_dense(board, rvec, tvec, margin_mm), border_px):
            poses.append((rvec, tvec))
            cell += 1
    if len(poses) < n:
        raise ValueError(f"n: found only {len(poses)} board poses in view (asked for {n}); lower fill or the tilt")
    return poses


def partial_board_poses(
    camera: Camera,
    board: Board,
    n: int,
    rng: np.random.Generator,
    *,
    visible: tuple[float, float] = (0.35, 0.8),
    max_tilt_deg: float = 40.0,
    min_tilt_deg: float = 10.0,
    fill: tuple[float, float] = (0.45, 0.8),
    max_tries: int = 20000,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Board poses near the image's corners and edges, partly out of view.

    The views that constrain a lens's distortion best; a chessboard detector
    cannot use them (it needs every corner), a ChArUco detector can.

    Parameters
    ----------
    camera : Camera
    board : Board
    n : int
    rng : numpy.random.Generator
    visible : (float, float)
        Range of the fraction of the inner corners inside the image.
    max_tilt_deg, min_tilt_deg : float
        Range of the angle between the board normal and the line of sight.
    fill : (float, float)
        Range of the board's apparent width as a fraction of the image width.

    Returns
    -------
    list of (rvec, tvec)
        Board-to-world poses, aimed in turn at the four corners, then the four edges.
    """
    K = camera.camera_matrix
    W, H = camera.image_size
    width_mm = (board.cols + 1) * board.square_mm
    targets = [(0.04, 0.05), (0.96, 0.05), (0.96, 0.95), (0.04, 0.95), (0.5, 0.02), (0.98, 0.5), (0.5, 0.98), (0.02, 0.5)]
    poses: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(max_tries):
        if len(poses) >= n:
            break
        tu, tv = targets[len(poses) % len(targets)]
        frac = rng.uniform(*fill)
        depth = K[0, 0] * width_mm / (frac * W)
        pu = W * (tu + rng.uniform(-0.06, 0.06))
        pv = H * (tv + rng.uniform(-0.06, 0.06))
        # aim by the undistorted pinhole ray (the target may lie outside the image)
        ray_c = np.array([(pu - K[0, 2]) / K[0, 0], (pv - K[1, 2]) / K[1, 1], 1.0])
        Xc = ray_c / np.linalg.norm(ray_c) * depth
        rvec, tvec = _pose_facing_camera(camera, board, Xc, rng, min_tilt_deg, max_tilt_deg)
        uv = project_points(camera, board_corners_world(board, rvec, tvec))
        if not np.all(np.isfinite(uv)):
            continue
        # a distorted projection is only meaningful near the image; keep corners well outside as "out"
        inside = (uv[:, 0] >= 2) & (uv[:, 0] <= W - 3) & (uv[:, 1] >= 2) & (uv[:, 1] <= H - 3)
        f = inside.mean()
        if f > 0:
            # beyond the lens model's monotonic range a far point folds back into the image: not what a pixel sees
            Pc = board_corners_world(board, rvec, tvec)[inside] @ camera.R.T + camera.tvec
            back = pixels_to_normalized(camera, uv[inside])
            if not np.allclose(back, Pc[:, :2] / Pc[:, 2:3], atol=1e-6):
                continue
        if visible[0] <= f <= visible[1]:
            poses.append((rvec, tvec))
    if len(poses) < n:
        raise ValueError(f"n: found only {len(poses)} partial board poses (asked for {n}); widen visible or fill")
    return poses


def random_laser_poses(
    camera: Camera,
    board: Board,
    sheet: Plane,
    n: int,
    rng: np.random.Generator,
    *,
    centre_region: tuple[float, float, float, float] | None = None,
    tilt_range_deg: tuple[float, float] = (15.0, 45.0),
    height_range_mm: tuple[float, float] = (5.0, 60.0),
    margin_mm: float | None = None,
    border_px: float = 8.0,
    max_tries: int = 20000,
    line_at_mm: float | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Board poses for the laser calibration: boards at several tilts and heights crossed by the sheet.

    Each board's centre lies on the sheet, its normal is tilted by an angle in
    ``tilt_range_deg`` from the vertical towards alternating directions (so the
    boards are not parallel), its x axis roughly across the sheet, and the
    whole paper is in view and faces the camera.

    Parameters
    ----------
    camera : Camera
    board : Board
    sheet : Plane
        World mm.
    n : int
    rng : numpy.random.Generator
    centre_region : (xmin, xmax, ymin, ymax), optional
        Not used for y: the centre is put on the sheet; x is drawn in
        ``[xmin, xmax]`` (default: around where the sheet crosses the view).
    tilt_range_deg, height_range_mm : (float, float)
        Tilt of the board normal from z and height of the board centre.
    line_at_mm : float, optional
        Put the laser line along the board's x axis at board ``y = line_at_mm``
        (e.g. ``-square - margin/2``: on the printed margin only, off the squares).
        Default: the line crosses the board's centre, its x axis roughly across the sheet.

    Returns
    -------
    list of (rvec, tvec)
        Board-to-world poses.
    """
    if margin_mm is None:
        margin_mm = 0.5 * board.square_mm
    nrm = sheet.normal
    # the line where the sheet meets z = 0, and its point nearest the camera's view centre
    W, H = camera.image_size
    xy = pixels_to_normalized(camera, [[W / 2, H / 2]])[0]
    ray = camera.R.T @ np.array([xy[0], xy[1], 1.0])
    c = camera.centre
    s_hit = -c[2] / ray[2] if ray[2] != 0 else 500.0
    aim = c + s_hit * ray
    line_dir = np.cross(nrm, [0.0, 0.0, 1.0])
    line_dir /= np.linalg.norm(line_dir)
    # project aim onto the sheet within z = 0
    foot = aim - (sheet.signed_distance(aim[None])[0] / (nrm[:2] @ nrm[:2])) * np.array([nrm[0], nrm[1], 0.0])
    span = (board.cols + 1) * board.square_mm
    poses: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(max_tries):
        if len(poses) >= n:
            break
        k = len(poses)
        along = rng.uniform(-0.6, 0.6) * span
        if centre_region is not None:
            along = rng.uniform(centre_region[0], centre_region[1]) - foot[0]
        z = rng.uniform(*height_range_mm)
        p = foot + along * line_dir
        p = p + np.array([0, 0, z])
        # move within the sheet to keep the centre on it (sheet may be tilted)
        p = p - sheet.signed_distance(p[None])[0] * nrm
        tilt = np.deg2rad(rng.uniform(*tilt_range_deg))
        # alternate tilt directions: about the line direction and about the sheet normal
        az = [0.0, 180.0, 90.0, 270.0][k % 4] + rng.uniform(-25, 25)
        a = np.deg2rad(az)
        hdir = np.cos(a) * np.array([nrm[0], nrm[1], 0.0]) / np.linalg.norm(nrm[:2]) + np.sin(a) * line_dir
        ez = np.cos(tilt) * np.array([0.0, 0.0, 1.0]) + np.sin(tilt) * hdir
        if ez @ (camera.centre - p) <= 0:
            continue
        # board x roughly across the sheet (along the sheet normal) so the line crosses many squares
        ex = np.array([nrm[0], nrm[1], 0.0]) * np.cos(np.deg2rad(rng.uniform(-35, 35))) + line_dir * rng.uniform(-0.5, 0.5)
        if rng.uniform() < 0.5:
            ex = np.cross([0.0, 0.0, 1.0], ex)  # sometimes rows across the sheet instead
        if line_at_mm is not None:
            ex = np.cross(ez, nrm)  # x along the line where the sheet meets the board
        rvec, tvec = _pose_from_axes(ex, ez, p, board)
        R = rotation_matrix(rvec)
        if line_at_mm is not None:
            tvec = tvec + R[:, 1] * ((board.rows - 1) * board.square_mm / 2 - float(line_at_mm))
        # the paper must stay above the table and face the camera well enough
        outline = _outline_dense(board, rvec, tvec, margin_mm)
        if outline[:, 2].min() < 0.5:
            continue
        view = camera.centre - p
        if R[:, 2] @ view / np.linalg.norm(view) < np.cos(np.deg2rad(70)):
            continue
        if not _in_view(camera, outline, border_px):
            continue
        poses.append((rvec, tvec))
    if len(poses) < n:
        raise ValueError(f"n: found only {len(poses)} laser poses in view (asked for {n})")
    return poses


# --------------------------------------------------------------------------- calibration sets
def camera_to_dict(camera: Camera) -> dict:
    """JSON-ready dictionary of a camera (intrinsics, distortion, world-to-camera pose, size)."""
    return {
        "image_size": [camera.width, camera.height],
        "camera_matrix": camera.camera_matrix.tolist(),
        "dist_coeffs": camera.dist_coeffs.tolist(),
        "rvec": camera.rvec.tolist(),
        "tvec": camera.tvec.tolist(),
        "centre": camera.centre.tolist(),
    }


def camera_from_dict(d: dict) -> Camera:
    """Inverse of :func:`camera_to_dict`."""
    return Camera(np.asarray(d["camera_matrix"]), np.asarray(d["dist_coeffs"]), np.asarray(d["rvec"]), np.asarray(d["tvec"]), tuple(d["image_size"]))


def _write_image(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    ext = path.suffix.lower()
    with atomic_path(path) as tmp:
        ok, buf = cv2.imencode(ext, img)
        if not ok:  # pragma: no cover
            raise RuntimeError(f"{path}: cannot encode image")
        tmp.write_bytes(buf.tobytes())


def render_calibration_set(
    folder: str | os.PathLike,
    camera: Camera,
    sheet: Plane,
    board: Board,
    *,
    origin_xy=(30.0, 175.0),
    yaw_deg: float = 0.0,
    laser_colour: str = "red",
    n_intrinsics: int = 10,
    n_laser: int = 4,
    rng: np.random.Generator,
    laser_power: float = 400.0,
    laser_sigma_px: float = 1.5,
    margin_mm: float | None = None,
    scene: Scene | None = None,
    supersample: int = 6,
    read_noise: float = 1.5,
    shot_noise: float = 0.3,
    jpeg_quality: int | None = None,
    laser_on_table: bool = True,
    intrinsics_kw: dict | None = None,
    laser_kw: dict | None = None,
    n_partial: int = 0,
    partial_kw: dict | None = None,
    n_empty: int = 0,
    blur_px: float = 0.0,
    reference: bool = False,
) -> dict:
    """Render and write a full calibration set with its ground truth.

    Writes ``intrinsics/view_XX.png``, ``table.png`` (the table board at
    ``origin_xy``/``yaw_deg``, laser off), ``laser/pose_XX_on.png`` and
    ``laser/pose_XX_off.png`` and ``truth.json``, laid out for::

        profilometry calibrate --board COLSxROWS --square S \\
            --intrinsics 'FOLDER/intrinsics/*.png' --table FOLDER/table.png \\
            --origin X,Y --yaw DEG --laser-on 'FOLDER/laser/*_on.png' \\
            --laser-off 'FOLDER/laser/*_off.png' --laser-colour COLOUR -o rig.json

    With ``jpeg_quality`` the images are JPEG round-tripped at that quality
    (still stored as ``.png``, so the file names do not change).

    Parameters
    ----------
    n_partial : int
        Extra intrinsics views ``intrinsics/partial_XX.png`` of boards partly
        out of view near the image's corners and edges
        (:func:`partial_board_poses`, options ``partial_kw``).
    n_empty : int
        Extra intrinsics views ``intrinsics/empty_XX.png`` without a board.
    blur_px : float
        Gaussian blur of every image (see :func:`render_board_image`).
    reference : bool
        Also write ``reference.png``: the bare table with the laser on (the
        line where the sheet meets z = 0, as a flat reference frame sees it).

    The intrinsics views render the board held up in front of the room
    (``Scene.table = False``); the others on the table.

    Returns
    -------
    dict
        The truth (also in ``truth.json``): camera, sheet, board, origin, yaw,
        laser colour, poses and file names.
    """
    folder = Path(folder)
    scene = scene or Scene()
    margin = 0.5 * board.square_mm if margin_mm is None else float(margin_mm)
    noise = dict(read_noise=read_noise, shot_noise=shot_noise, jpeg_quality=jpeg_quality, rng=rng, supersample=supersample, scene=scene,
                 margin_mm=margin, blur_px=blur_px)
    intr = random_board_poses(camera, board, n_intrinsics, rng, margin_mm=margin, **(intrinsics_kw or {}))
    files: dict[str, list[str] | str] = {"intrinsics": [], "laser_on": [], "laser_off": []}
    held_up = replace(scene, table=False)  # boards held in front of the camera, the room behind
    for k, (rv, tv) in enumerate(intr):
        name = f"intrinsics/view_{k:02d}.png"
        _write_image(folder / name, render_board_image(camera, board, rv, tv, **{**noise, "scene": held_up}))
        files["intrinsics"].append(name)
    trv, ttv = table_board_pose(board, origin_xy, yaw_deg)
    _write_image(folder / "table.png", render_board_image(camera, board, trv, ttv, **noise))
    files["table"] = "table.png"
    lp = random_laser_poses(camera, board, sheet, n_laser, rng, margin_mm=margin, **(laser_kw or {}))
    for k, (rv, tv) in enumerate(lp):
        on = render_board_image(camera, board, rv, tv, sheet=sheet, laser_colour=laser_colour, laser_power=laser_power, laser_sigma_px=laser_sigma_px, **noise)
        off = render_board_image(camera, board, rv, tv, **noise)
        _write_image(folder / f"laser/pose_{k:02d}_on.png", on)
        _write_image(folder / f"laser/pose_{k:02d}_off.png", off)
        files["laser_on"].append(f"laser/pose_{k:02d}_on.png")
        files["laser_off"].append(f"laser/pose_{k:02d}_off.png")
    partial = partial_board_poses(camera, board, n_partial, rng, **(partial_kw or {})) if n_partial else []
    files["partial"] = []
    for k, (rv, tv) in enumerate(partial):
        name = f"intrinsics/partial_{k:02d}.png"
        _write_image(folder / name, render_board_image(camera, board, rv, tv, **{**noise, "scene": held_up}))
        files["partial"].append(name)
    files["empty"] = []
    for k in range(n_empty):
        name = f"intrinsics/empty_{k:02d}.png"
        _write_image(folder / name, render_board_image(camera, None, **{**noise, "scene": held_up if k % 2 == 0 else scene}))
        files["empty"].append(name)
    if reference:
        _write_image(folder / "reference.png", render_board_image(camera, None, sheet=sheet, laser_colour=laser_colour, laser_power=laser_power,
                                                                  laser_sigma_px=laser_sigma_px, **noise))
        files["reference"] = "reference.png"
    truth = {
        "format": "profilometry-calibration-truth/1",
        "camera": camera_to_dict(camera),
        "sheet": {"normal": sheet.oriented(1).normal.tolist(), "d": float(sheet.oriented(1).d)},
        "board": {**board_to_dict(board), "margin_mm": margin},
        "origin_xy": [float(v) for v in origin_xy],
        "yaw_deg": float(yaw_deg),
        "laser_colour": laser_colour,
        "blur_px": float(blur_px),
        "intrinsics_poses": [{"rvec": r.tolist(), "tvec": t.tolist()} for r, t in intr],
        "partial_poses": [{"rvec": r.tolist(), "tvec": t.tolist()} for r, t in partial],
        "table_pose": {"rvec": trv.tolist(), "tvec": ttv.tolist()},
        "laser_poses": [{"rvec": r.tolist(), "tvec": t.tolist()} for r, t in lp],
        "files": files,
    }
    with atomic_path(folder / "truth.json") as tmp:
        tmp.write_text(json.dumps(truth, indent=2) + "\n")
    return truth


def example_camera(kind: str = "lab") -> tuple[Camera, Plane]:
    """Two ready-made rigs: ``"lab"`` (1280x960, mild barrel distortion, sheet tilted 8 deg)
    and ``"webcam"`` (640x480, stronger distortion, sheet tilted the other way).

    Returns
    -------
    camera, sheet : Camera, Plane
    """
    if kind == "lab":
        K = np.array([[1450.0, 0, 646.3], [0, 1452.0, 475.8], [0, 0, 1]])
        dist = np.array([-0.11, 0.09, 4e-4, -3e-4, -0.02])
        rvec, tvec = look_at_pose([60.0, -120.0, 620.0], [150.0, 185.0, 0.0])
        cam = Camera(K, dist, rvec, tvec, (1280, 960))
        a = np.deg2rad(8.0)
        sheet = Plane.from_point_normal([150.0, 180.0, 0.0], [0.03, np.cos(a), np.sin(a)])
    elif kind == "webcam":
        K = np.array([[620.0, 0, 322.5], [0, 618.0, 236.0], [0, 0, 1]])
        dist = np.array([0.06, -0.18, -6e-4, 8e-4, 0.05])
        rvec, tvec = look_at_pose([260.0, -60.0, 480.0], [140.0, 180.0, 0.0])
        cam = Camera(K, dist, rvec, tvec, (640, 480))
        a = np.deg2rad(-12.0)
        sheet = Plane.from_point_normal([140.0, 175.0, 0.0], [-0.05, np.cos(a), np.sin(a)])
    else:
        raise ValueError(f"kind: must be 'lab' or 'webcam', got {kind!r}")
    return cam, sheet.oriented(1)



def image_corner_of_corner0(camera: Camera, board: Board, board_rvec, board_tvec) -> str:
    """Where a board's corner 0 lies in the image, as ``calibrate --corner0`` names it (``"top-left"`` ...)."""
    c = project_board_corners(camera, board, board_rvec, board_tvec)
    d = c[0] - 0.5 * (c[0] + c[-1])
    return ("top" if d[1] < 0 else "bottom") + "-" + ("left" if d[0] < 0 else "right")


def render_photo_set(
    folder: str | os.PathLike,
    camera: Camera,
    sheet: Plane,
    board: Board,
    *,
    rng: np.random.Generator,
    origin_xy=(30.0, 150.0),
    yaw_deg: float = 0.0,
    laser_colour: str = "red",
    n_intrinsics: int = 10,
    n_partial: int = 4,
    n_laser: int = 5,
    n_margin: int = 2,
    displaced_mm: float = 30.0,
    margin_mm: float | None = None,
    laser_kw: dict | None = None,
    **kw,
) -> dict:
    """A calibration set as labs shoot it (issue 25): :func:`render_calibration_set` plus what real sets hold.

    Besides ``n_intrinsics`` whole views, ``n_partial`` views of the board
    partly out of view; ``n_laser`` laser poses whose line crosses the board
    and runs off the paper onto the table, then ``n_margin`` poses whose line
    runs along the printed margin only (``laser/pose_XX`` numbered on); and,
    with ``displaced_mm``, the first pose's laser-on image re-rendered with
    the sheet moved that far along its normal (as if the board had been
    bumped between the laser-on and laser-off shots: a pose the others do
    not predict).  The paper's margin defaults to one square.  ``kw`` go to
    :func:`render_calibration_set` (noise, scene, supersample ...).

    Returns
    -------
    dict
        The truth (also in ``truth.json``), with ``files["margin"]`` (the
        margin-only laser-on images), ``files["displaced"]`` (the displaced
        pose's laser-on image or None), ``corner0`` (where the table board's
        corner 0 lies in the table image) and ``board["margin_mm"]``.
    """
    folder = Path(folder)
    margin = board.square_mm if margin_mm is None else float(margin_mm)
    lkw = dict(laser_kw or {})
    truth = render_calibration_set(folder, camera, sheet, board, origin_xy=origin_xy, yaw_deg=yaw_deg, laser_colour=laser_colour,
                                   n_intrinsics=n_intrinsics, n_partial=n_partial, n_laser=n_laser, rng=rng, margin_mm=margin,
                                   laser_kw=lkw, **kw)
    noise = {k: kw[k] for k in ("read_noise", "shot_noise", "jpeg_quality", "supersample", "scene", "blur_px") if k in kw}
    laser = {k: kw[k] for k in ("laser_power", "laser_sigma_px") if k in kw}
    extra = random_laser_poses(camera, board, sheet, n_margin, rng, margin_mm=margin, line_at_mm=-board.square_mm - margin / 2,
                               **lkw) if n_margin else []
    truth["files"]["margin"] = []
    for k, (rv, tv) in enumerate(extra, start=n_laser):
        on = render_board_image(camera, board, rv, tv, sheet=sheet, laser_colour=laser_colour, rng=rng, margin_mm=margin, **noise, **laser)
        off = render_board_image(camera, board, rv, tv, rng=rng, margin_mm=margin, **noise)
        _write_image(folder / f"laser/pose_{k:02d}_on.png", on)
        _write_image(folder / f"laser/pose_{k:02d}_off.png", off)
        truth["files"]["laser_on"].append(f"laser/pose_{k:02d}_on.png")
        truth["files"]["laser_off"].append(f"laser/pose_{k:02d}_off.png")
        truth["files"]["margin"].append(f"laser/pose_{k:02d}_on.png")
        truth["laser_poses"].append({"rvec": rv.tolist(), "tvec": tv.tolist()})
    truth["files"]["displaced"] = None
    if displaced_mm and n_laser:
        p = truth["laser_poses"][0]
        moved = Plane(sheet.normal, sheet.d + float(displaced_mm))
        on = render_board_image(camera, board, np.asarray(p["rvec"]), np.asarray(p["tvec"]), sheet=moved, laser_colour=laser_colour, rng=rng,
                                margin_mm=margin, **noise, **laser)
        _write_image(folder / truth["files"]["laser_on"][0], on)
        truth["files"]["displaced"] = truth["files"]["laser_on"][0]
    tp = truth["table_pose"]
    truth["corner0"] = image_corner_of_corner0(camera, board, np.asarray(tp["rvec"]), np.asarray(tp["tvec"]))
    with atomic_path(folder / "truth.json") as tmp:
        tmp.write_text(json.dumps(truth, indent=2) + "\n")
    return truth
