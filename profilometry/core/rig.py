"""The rig: everything needed to turn pixels into world points (``rig.json``, SPEC.md section 3)."""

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
    """A chessboard with ``cols x rows`` inner corners of ``square_mm`` squares (SPEC section 2)."""

    cols: int = 9
    rows: int = 6
    square_mm: float = 25.0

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
        if (c + r) % 2 == 0:
            raise ParameterError("board", f"{board} has no unique corner 0; one of COLS+1, ROWS+1 squares must be even and the other odd")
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
        Calibration quality figures (see SPEC).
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
    """The JSON-ready dictionary of a rig (SPEC section 3)."""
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


def _get(d: dict, key: str, source: str):
    if key not in d:
        raise InputError(f"{source}: missing key {key!r}")
    return d[key]


def rig_from_dict(d: dict, source: str = "rig") -> Rig:
    """Validate a rig dictionary and build a :class:`Rig`; errors name ``source`` and the key."""
    if not isinstance(d, dict):
        raise InputError(f"{source}: not a rig (expected a JSON object)")
    fmt = d.get("format")
    if fmt != RIG_FORMAT:
        raise InputError(f"{source}: format is {fmt!r}, expected {RIG_FORMAT!r}")
    try:
        size = [int(v) for v in _get(d, "image_size", source)]
        K = np.asarray(_get(d, "camera_matrix", source), dtype=float)
        dist = np.asarray(_get(d, "dist_coeffs", source), dtype=float).ravel()
        w2c = _get(d, "world_to_camera", source)
        rvec = np.asarray(_get(w2c, "rvec", source), dtype=float)
        tvec = np.asarray(_get(w2c, "tvec", source), dtype=float)
        lp = _get(d, "laser_plane", source)
        normal = np.asarray(_get(lp, "normal", source), dtype=float)
        dval = float(_get(lp, "d", source))
    except (TypeError, ValueError) as exc:
        raise InputError(f"{source}: malformed value ({exc})") from None
    if len(size) != 2 or min(size) <= 0:
        raise InputError(f"{source}: image_size must be [W, H] with positive values")
    if K.shape != (3, 3) or rvec.size != 3 or tvec.size != 3 or normal.size != 3:
        raise InputError(f"{source}: camera_matrix must be 3x3 and rvec, tvec, laser_plane.normal 3-vectors")
    b = d.get("board", {}) or {}
    board = Board(int(b.get("cols", 9)), int(b.get("rows", 6)), float(b.get("square_mm", 25.0)))
    known = {"format", "image_size", "camera_matrix", "dist_coeffs", "world_to_camera", "laser_plane", "laser_colour", "board", "quality"}
    extra = {k: v for k, v in d.items() if k not in known}
    try:
        plane = Plane(normal, dval)
    except ValueError:
        raise InputError(f"{source}: laser_plane.normal must be non-zero") from None
    try:
        return Rig(Camera(K, dist, rvec, tvec, tuple(size)), plane, str(d.get("laser_colour", "red")), board, dict(d.get("quality", {}) or {}), extra)
    except ParameterError as exc:  # a key of the file, not a parameter of the caller
        raise InputError(f"{source}: {exc}") from None


