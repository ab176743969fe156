"""The rig: everything needed to turn pixels into world points (``rig.json``, docs/spec.md §3)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from profilometry.core.colours import LASER_COLOURS
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import software_string, utc_now
from profilometry.core.geometry import Camera, Plane

__all__ = ["Board", "Rig", "RIG_FORMAT", "rig_to_dict", "rig_from_dict"]

RIG_FORMAT = "profilometry-rig/1"


@dataclass(frozen=True)
class Board:
    """A chessboard with ``cols x rows`` inner corners of ``square_mm`` squares (docs/spec.md §2)."""

    cols: int = 9
    rows: int = 6
    square_mm: float = 25.0

    @property
    def symmetric(self) -> bool:
        """True when a half turn maps the printed pattern onto itself (COLS+1 and ROWS+1 squares both odd or both even).

        Such a board has no unique corner 0: fine for intrinsics and laser poses, but
        the table board that defines the world frame then needs corner 0 stated.
        """
        return (self.cols + self.rows) % 2 == 0

    def object_points(self) -> np.ndarray:
        """Board-frame corner positions (cols*rows, 3) in mm, canonical order: index = j*cols + i."""
        i, j = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        return np.column_stack([i.ravel() * self.square_mm, j.ravel() * self.square_mm, np.zeros(i.size)])

    @classmethod
    def parse(cls, board: str, square_mm: float = 25.0) -> Board:
        """Board from ``"COLSxROWS"`` (e.g. ``"9x6"``) and the square size in mm.

        Raises :class:`ParameterError` naming ``board`` or ``square_mm``.
        """
        try:
            c, r = (int(v) for v in str(board).lower().split("x"))
        except ValueError:
            raise ParameterError("board", f"expected COLSxROWS such as 9x6, got {board!r}") from None
        if c < 2 or r < 2:
            raise ParameterError("board", f"need at least 2x2 inner corners, got {board!r}")
        if not square_mm > 0:
            raise ParameterError("square_mm", f"must be positive, got {square_mm}")
        return cls(c, r, float(square_mm))


@dataclass(frozen=True)
class Rig:
    """A calibrated camera plus laser sheet.

    Attributes
    ----------
    camera : Camera
    laser_plane : Plane
        The sheet ``n . X = d`` in world mm, ``|n| = 1``, ``n_y > 0``.
    laser_colour : str
        One of ``red, green, blue, white``.
    board : Board
    quality : dict
        Calibration quality figures (docs/spec.md §3).
    extra : dict
        Any other keys of the rig file, kept on rewrite.
    """

    camera: Camera
    laser_plane: Plane
    laser_colour: str = "red"
    board: Board = field(default_factory=Board)
    quality: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.laser_colour not in LASER_COLOURS:
            raise ParameterError("laser_colour", f"must be one of {', '.join(LASER_COLOURS)}, got {self.laser_colour!r}")
        object.__setattr__(self, "laser_plane", self.laser_plane.oriented(1))


def rig_to_dict(rig: Rig) -> dict:
    """The JSON-ready dictionary of a rig (docs/spec.md §3)."""
    cam = rig.camera
    out = {
        "format": RIG_FORMAT,
        "image_size": [cam.width, cam.height],
        "camera_matrix": cam.camera_matrix.tolist(),
        "dist_coeffs": cam.dist_coeffs.tolist(),
        "world_to_camera": {"rvec": cam.rvec.tolist(), "tvec": cam.tvec.tolist()},
        "laser_plane": {"normal": rig.laser_plane.normal.tolist(), "d": float(rig.laser_plane.d)},
        "laser_colour": rig.laser_colour,
        "board": {"cols": rig.board.cols, "rows": rig.board.rows, "square_mm": rig.board.square_mm},
        "quality": {k: (float(v) if isinstance(v, (np.floating, float)) else v) for k, v in rig.quality.items()},
        "created": rig.extra.get("created", utc_now()),
        "software": rig.extra.get("software", software_string()),
    }
    for k, v in rig.extra.items():
        out.setdefault(k, v)
    return out


def _get(d: dict, key: str, source: str, where: str = ""):
    if not isinstance(d, dict):
        raise InputError(f"{source}: {where or 'the rig'} must be a JSON object")
    if key not in d:
        raise InputError(f"{source}: missing key {(where + '.' if where else '') + key!r}")
    return d[key]


#: Bounds of plausible rig values: a lab camera, a table of a few metres (mm, px).
MAX_IMAGE_PX = 100_000
MAX_FOCAL_PX = 1e7
MAX_DISTANCE_MM = 1e6
MAX_DIST_COEFF = 1e4


def _numbers(value, key: str, source: str, shape: tuple[int, ...]) -> np.ndarray:
    """A finite float array of ``shape`` from a JSON value (numbers only: no booleans, strings or nulls)."""

    def flat(v):
        if isinstance(v, list):
            for x in v:
                yield from flat(x)
        else:
            yield v

    items = list(flat(value)) if isinstance(value, list) else [value]
    bad = [x for x in items if isinstance(x, bool) or not isinstance(x, (int, float))]
    if bad or not items:
        shown = repr(bad[0]) if bad else "[]"
        raise InputError(f"{source}: {key} must hold numbers, got {shown}")
    want = "x".join(map(str, shape)) or "one"
    try:
        arr = np.asarray(value, dtype=np.float64)
    except ValueError:  # ragged lists
        raise InputError(f"{source}: {key} must be {want} numbers, got {value!r}") from None
    if arr.shape != shape and not (len(shape) == 1 and arr.size == shape[0]):
        raise InputError(f"{source}: {key} must be {'x'.join(map(str, shape))} numbers, got shape {'x'.join(map(str, arr.shape)) or 'scalar'}")
    if not np.isfinite(arr).all():
        raise InputError(f"{source}: {key} must be finite, got {value!r}")
    return arr.reshape(shape)


def _check_range(ok: bool, source: str, key: str, problem: str) -> None:
    if not ok:
        raise InputError(f"{source}: {key} {problem}")


def rig_from_dict(d: dict, source: str = "rig") -> Rig:
    """Validate a rig dictionary and build a :class:`Rig`; errors name ``source`` and the key.

    Checked: the format; every number finite (no NaN, inf, null, boolean or
    string in a numeric field); the image size positive whole pixels; focal
    lengths positive and the principal point inside the image; a camera matrix
    of the form ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``; distortion
    coefficients of plausible size; the laser sheet's normal non-zero and the
    sheet seen at an angle (the camera centre not in it); the world origin (on
    the table, at the blade) in front of the camera; the board's size and square.
    """
    if not isinstance(d, dict):
        raise InputError(f"{source}: not a rig (expected a JSON object)")
    fmt = d.get("format")
    if fmt != RIG_FORMAT:
        raise InputError(f"{source}: format is {fmt!r}, expected {RIG_FORMAT!r}")
    size_v = _get(d, "image_size", source)
    size_a = _numbers(size_v, "image_size", source, (2,))
    _check_range(bool(np.all(size_a == np.round(size_a)) and np.all(size_a >= 1) and np.all(size_a <= MAX_IMAGE_PX)), source,
                 "image_size", f"must be [W, H] in whole pixels between 1 and {MAX_IMAGE_PX}, got {size_v!r}")
    size = [int(v) for v in size_a]
    K = _numbers(_get(d, "camera_matrix", source), "camera_matrix", source, (3, 3))
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    _check_range(0 < fx <= MAX_FOCAL_PX and 0 < fy <= MAX_FOCAL_PX, source, "camera_matrix",
                 f"focal lengths must be positive (and below {MAX_FOCAL_PX:g} px), got fx = {fx:g}, fy = {fy:g}")
    _check_range(0 <= cx <= size[0] and 0 <= cy <= size[1], source, "camera_matrix",
                 f"principal point ({cx:g}, {cy:g}) must lie inside the {size[0]}x{size[1]} image")
    _check_range(K[1, 0] == 0 and K[2, 0] == 0 and K[2, 1] == 0 and K[2, 2] == 1, source, "camera_matrix",
                 "must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
    _check_range(abs(K[0, 1]) <= max(fx, fy), source, "camera_matrix", f"skew {K[0, 1]:g} is implausible")
    dist_v = _get(d, "dist_coeffs", source)
    if not isinstance(dist_v, list) or not 4 <= len(np.ravel(np.asarray(dist_v, dtype=object))) <= 14:
        raise InputError(f"{source}: dist_coeffs must be a list of 4 to 14 numbers (OpenCV), got {dist_v!r}")
    dist = _numbers(dist_v, "dist_coeffs", source, (len(np.ravel(np.asarray(dist_v, dtype=object))),))
    _check_range(bool(np.all(np.abs(dist) <= MAX_DIST_COEFF)), source, "dist_coeffs", f"are implausibly large: {dist_v!r}")
    w2c = _get(d, "world_to_camera", source)
    rvec = _numbers(_get(w2c, "rvec", source, "world_to_camera"), "world_to_camera.rvec", source, (3,))
    tvec = _numbers(_get(w2c, "tvec", source, "world_to_camera"), "world_to_camera.tvec", source, (3,))
    _check_range(bool(np.all(np.abs(rvec) <= 4 * np.pi)), source, "world_to_camera.rvec", f"is not a rotation vector: {rvec.tolist()}")
    _check_range(bool(np.all(np.abs(tvec) <= MAX_DISTANCE_MM)), source, "world_to_camera.tvec",
                 f"must be within {MAX_DISTANCE_MM:g} mm, got {tvec.tolist()}")
    lp = _get(d, "laser_plane", source)
    normal = _numbers(_get(lp, "normal", source, "laser_plane"), "laser_plane.normal", source, (3,))
    dval = float(_numbers(_get(lp, "d", source, "laser_plane"), "laser_plane.d", source, ()))
    _check_range(bool(np.all(np.abs(normal) <= MAX_DISTANCE_MM)), source, "laser_plane.normal",
                 f"must be a direction of moderate size (components up to {MAX_DISTANCE_MM:g}), got {normal.tolist()}")
    _check_range(float(np.linalg.norm(normal)) > 1e-9, source, "laser_plane.normal", "must be non-zero")
    _check_range(abs(dval) <= MAX_DISTANCE_MM * float(np.linalg.norm(normal)), source, "laser_plane.d",
                 f"must be within {MAX_DISTANCE_MM:g} mm, got {dval:g}")
    b = d.get("board", {})
    if b is None:
        b = {}
    if not isinstance(b, dict):
        raise InputError(f"{source}: board must be a JSON object with cols, rows, square_mm, got {b!r}")
    try:
        board = Board(_whole(b.get("cols", 9), "board.cols", source), _whole(b.get("rows", 6), "board.rows", source),
                      float(_numbers(b.get("square_mm", 25.0), "board.square_mm", source, ())))
    except TypeError:
        raise InputError(f"{source}: board must hold numbers") from None
    _check_range(2 <= board.cols <= 1000 and 2 <= board.rows <= 1000 and 0 < board.square_mm <= 1e4, source, "board",
                 f"needs 2 to 1000 inner corners each way and a square of (0, 10000] mm, got {b!r}")
    colour = d.get("laser_colour", "red")
    if not isinstance(colour, str):
        raise InputError(f"{source}: laser_colour must be one of {', '.join(LASER_COLOURS)}, got {colour!r}")
    quality = d.get("quality", {})
    if quality is None:
        quality = {}
    if not isinstance(quality, dict):
        raise InputError(f"{source}: quality must be a JSON object, got {quality!r}")
    known = {"format", "image_size", "camera_matrix", "dist_coeffs", "world_to_camera", "laser_plane", "laser_colour", "board", "quality"}
    extra = {k: v for k, v in d.items() if k not in known}
    plane = Plane(normal, dval)
    try:
        cam = Camera(K, dist, rvec, tvec, tuple(size))
        rig = Rig(cam, plane, colour, board, dict(quality), extra)
    except ParameterError as exc:  # a key of the file, not a parameter of the caller
        raise InputError(f"{source}: {exc}") from None
    # the sheet must be seen at an angle: a camera centre in (or nearly in) the sheet sees it edge-on
    centre = cam.centre
    reach = max(float(np.linalg.norm(centre)), 1.0)
    off = abs(float(plane.signed_distance(centre[None, :])[0]))
    _check_range(off > 1e-3 * reach, source, "laser_plane",
                 f"passes through the camera centre (distance {off:.3g} mm): the camera would see the sheet edge-on")
    # the world origin (on the table, at the blade face) is what the camera films
    z_origin = float(cam.tvec[2])
    _check_range(z_origin > 0, source, "world_to_camera", f"puts the world origin behind the camera (z = {z_origin:g} mm)")
    _check_range(_table_line_in_view(cam, plane), source, "laser_plane",
                 "draws its line on the table (z = 0) nowhere in the camera's view (sheet parallel to the table, or camera looking away)")
    return rig


def _table_line_in_view(cam: Camera, plane: Plane) -> bool:
    """Whether some point of the sheet's line on the table (z = 0) is in front of the camera and inside its image."""
    n = plane.normal
    horizontal = float(np.hypot(n[0], n[1]))
    if horizontal < 1e-6:
        return False  # the sheet is parallel to the table
    direction = np.array([-n[1], n[0], 0.0]) / horizontal
    foot = plane.d / horizontal**2 * np.array([n[0], n[1], 0.0])
    # points from the line's foot out to +-80 m, densely near it (distortion left out: a bound, not a projection)
    t = np.sinh(np.linspace(-12.0, 12.0, 4001))
    pts = foot[None, :] + t[:, None] * direction[None, :]
    xc = pts @ cam.R.T + cam.tvec
    ahead = xc[:, 2] > 1e-6
    if not ahead.any():
        return False
    K = cam.camera_matrix
    u = K[0, 0] * xc[ahead, 0] / xc[ahead, 2] + K[0, 1] * xc[ahead, 1] / xc[ahead, 2] + K[0, 2]
    v = K[1, 1] * xc[ahead, 1] / xc[ahead, 2] + K[1, 2]
    inside = (u >= 0) & (u <= cam.width) & (v >= 0) & (v <= cam.height)
    return bool(inside.any())


def _whole(v, key: str, source: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v != int(v):
        raise InputError(f"{source}: {key} must be a whole number, got {v!r}")
    return int(v)
