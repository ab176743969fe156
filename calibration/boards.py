"""Board kinds: the plain chessboard of docs/spec.md §2 and the ChArUco board.

A :class:`CharucoBoard` is a chessboard whose white squares carry ArUco
markers (OpenCV's ``cv2.aruco.CharucoBoard``).  The markers name every inner
corner, so the corners are found, and put in order, even when only part of
the board is in view: partial boards near the image corners are what
constrain a lens's distortion.

**Sizes.**  ``COLSxROWS`` counts inner corners for both kinds: ``charuco:9x6``
is OpenCV's ``CharucoBoard((10, 7), square, marker, dictionary)``, printed
with ``board.generateImage`` (OpenCV >= 4.6, whose top-left square is black;
with an odd number of square rows the older "legacy" pattern is the same).

**Canonical order (docs/spec.md §2, extended).**  OpenCV numbers the
ChArUco corners row by row from the top-left of the printed image (x to the
right, y *down* the print, so its z axis points into the paper).  Here corner
(i, j) at board coordinates (i*s, j*s, 0) is OpenCV's corner
``(ROWS - 1 - j) * COLS + i``: corner 0 is the first corner of OpenCV's last
row (the inner corner nearest the bottom-left of the print), x runs along the
printed rows, y up the print, z out of the printed face.  With an even number
of inner rows (odd number of square rows, e.g. 9x6) the outer square
diagonal to corner 0 is black, exactly as on a chessboard; with an odd number
it is white, and the ids decide.  The ids give the order directly; no
orientation test is needed.

Parsing (:func:`parse_board`): ``"9x6"`` is a chessboard, ``"charuco:9x6"``
or ``"charuco:9x6:DICT_5X5_100"`` a ChArUco board (default dictionary
``DICT_5X5_100``; the marker side defaults to 0.75 squares).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from profilometry.core.errors import ParameterError
from profilometry.core.rig import Board

__all__ = [
    "CharucoBoard",
    "parse_board",
    "is_charuco",
    "board_to_dict",
    "board_from_dict",
    "aruco_dictionary",
    "opencv_charuco_board",
    "charuco_spec_index",
    "charuco_marker_cells",
    "square_is_black",
    "DEFAULT_DICTIONARY",
    "DEFAULT_MARKER_FRACTION",
]

DEFAULT_DICTIONARY = "DICT_5X5_100"
DEFAULT_MARKER_FRACTION = 0.75


def aruco_dictionary(name: str):
    """OpenCV's predefined ArUco dictionary ``name`` (e.g. ``"DICT_5X5_100"``); ParameterError naming ``dictionary``."""
    key = str(name).upper()
    if not key.startswith("DICT_") or not hasattr(cv2.aruco, key):
        raise ParameterError("dictionary", f"unknown ArUco dictionary {name!r} (OpenCV names such as DICT_4X4_50, DICT_5X5_100, DICT_6X6_250)")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key))


@dataclass(frozen=True)
class CharucoBoard(Board):
    """A ChArUco board with ``cols x rows`` inner corners (module docstring for the order).

    Parameters
    ----------
    cols, rows : int
        Inner corners (squares: ``cols + 1`` by ``rows + 1``).
    square_mm : float
        Side of a square, mm.
    dictionary : str
        OpenCV ArUco dictionary name.
    marker_mm : float, optional
        Side of a marker, mm (default 0.75 squares).
    """

    dictionary: str = DEFAULT_DICTIONARY
    marker_mm: float | None = None

    @property
    def symmetric(self) -> bool:
        """Never: the markers' ids name every corner."""
        return False

    def __post_init__(self):
        d = aruco_dictionary(self.dictionary)
        object.__setattr__(self, "dictionary", str(self.dictionary).upper())
        if self.marker_mm is None:
            object.__setattr__(self, "marker_mm", DEFAULT_MARKER_FRACTION * float(self.square_mm))
        if not 0 < float(self.marker_mm) < float(self.square_mm):
            raise ParameterError("marker_mm", f"must be between 0 and the square size {self.square_mm:g} mm, got {self.marker_mm}")
        if self.cols < 2 or self.rows < 2:
            raise ParameterError("board", f"need at least 2x2 inner corners, got {self.cols}x{self.rows}")
        need = ((self.cols + 1) * (self.rows + 1)) // 2
        have = len(d.bytesList)
        if need > have:
            raise ParameterError("board", f"a {self.cols}x{self.rows} ChArUco board needs {need} markers; {self.dictionary} has {have}")


def is_charuco(board: Board) -> bool:
    """True for a :class:`CharucoBoard`."""
    return isinstance(board, CharucoBoard)


def parse_board(text: str, square_mm: float = 25.0, marker_mm: float | None = None) -> Board:
    """A board from ``"COLSxROWS"`` (chessboard) or ``"charuco:COLSxROWS[:DICT]"`` (ChArUco).

    Parameters
    ----------
    text : str
        ``"9x6"``, ``"charuco:9x6"`` or ``"charuco:9x6:DICT_5X5_100"``.
    square_mm : float
    marker_mm : float, optional
        ChArUco marker side, mm (default 0.75 squares); not allowed for a chessboard.

    Raises
    ------
    ParameterError
        Naming ``board``, ``square_mm``, ``marker_mm`` or ``dictionary``.
    """
    parts = str(text).strip().split(":")
    if parts[0].lower() != "charuco":
        if len(parts) != 1:
            raise ParameterError("board", f"expected COLSxROWS or charuco:COLSxROWS[:DICT], got {text!r}")
        if marker_mm is not None:
            raise ParameterError("marker_mm", "only a ChArUco board has markers (use --board charuco:COLSxROWS)")
        return Board.parse(parts[0], square_mm)
    if len(parts) not in (2, 3):
        raise ParameterError("board", f"expected charuco:COLSxROWS[:DICT] such as charuco:9x6:DICT_5X5_100, got {text!r}")
    try:
        c, r = (int(v) for v in parts[1].lower().split("x"))
    except ValueError:
        raise ParameterError("board", f"expected charuco:COLSxROWS[:DICT] such as charuco:9x6:DICT_5X5_100, got {text!r}") from None
    if not square_mm > 0:
        raise ParameterError("square_mm", f"must be positive, got {square_mm}")
    return CharucoBoard(c, r, float(square_mm), parts[2] if len(parts) == 3 else DEFAULT_DICTIONARY, None if marker_mm is None else float(marker_mm))


def board_to_dict(board: Board) -> dict:
    """JSON-ready description: ``{"kind", "cols", "rows", "square_mm"[, "dictionary", "marker_mm"]}``."""
    out = {"kind": "charuco" if is_charuco(board) else "chessboard", "cols": board.cols, "rows": board.rows, "square_mm": float(board.square_mm)}
    if is_charuco(board):
        out.update(dictionary=board.dictionary, marker_mm=float(board.marker_mm))
    return out


def board_from_dict(d: dict, fallback: Board | None = None) -> Board:
    """Inverse of :func:`board_to_dict`; ``fallback`` when ``d`` is empty (an older rig file)."""
    if not d:
        return fallback if fallback is not None else Board()
    if d.get("kind", "chessboard") == "charuco":
        return CharucoBoard(int(d["cols"]), int(d["rows"]), float(d["square_mm"]), str(d.get("dictionary", DEFAULT_DICTIONARY)), d.get("marker_mm"))
    return Board(int(d["cols"]), int(d["rows"]), float(d["square_mm"]))


def opencv_charuco_board(board: CharucoBoard):
    """The matching ``cv2.aruco.CharucoBoard`` (squares ``(cols+1, rows+1)``, OpenCV >= 4.6 pattern)."""
    b = cv2.aruco.CharucoBoard((board.cols + 1, board.rows + 1), float(board.square_mm), float(board.marker_mm), aruco_dictionary(board.dictionary))
    b.setLegacyPattern(False)
    return b


def charuco_spec_index(board: Board, opencv_ids) -> np.ndarray:
    """Canonical corner indices ``j*cols + i`` of OpenCV ChArUco corner ids (N,)."""
    ids = np.asarray(opencv_ids, dtype=np.int64).ravel()
    r, i = np.divmod(ids, board.cols)
    return (board.rows - 1 - r) * board.cols + i


def square_is_black(board: Board, a, b) -> np.ndarray:
    """Colour of square ``(a, b)`` (covering ``[a s, (a+1) s] x [b s, (b+1) s]``, a, b >= -1): True where black.

    Chessboard: black when ``a + b`` is even (the outer square diagonal to
    corner 0 is black).  ChArUco: the OpenCV print's top-left square is black,
    i.e. black when ``a + b + rows`` is even.
    """
    a = np.asarray(a)
    b = np.asarray(b)
    k = a + b + (board.rows if is_charuco(board) else 0)
    return (k % 2) == 0


def charuco_marker_cells(board: CharucoBoard) -> tuple[np.ndarray, np.ndarray]:
    """The printed markers, for renderers: ``(index, cells)``.

    Returns
    -------
    index : ndarray of int, shape (rows+1, cols+1)
        For square ``(a, b)`` of the board frame, ``index[b + 1, a + 1]`` is the
        marker it carries (-1: none, a black square).
    cells : ndarray of bool, shape (n_markers, k, k)
        ``k = marker bits + 2`` cells per side (the black border included),
        True where white, row 0 at the marker's top in the print (OpenCV's y).
        In the board frame, cell ``(cx, cy)`` covers
        ``x - (a s + g) in [cx c, (cx+1) c]`` and
        ``((b+1) s - g) - y in [cy c, (cy+1) c]`` with ``g = (s - marker)/2``
        and ``c = marker / k``.
    """
    ob = opencv_charuco_board(board)
    d = aruco_dictionary(board.dictionary)
    k = d.markerSize + 2
    ids = np.asarray(ob.getIds()).ravel()
    s = float(board.square_mm)
    index = np.full((board.rows + 1, board.cols + 1), -1, dtype=np.int64)
    cells = np.zeros((len(ids), k, k), dtype=bool)
    for n, (mid, pts) in enumerate(zip(ids, ob.getObjPoints())):
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        qx, qy = int(np.floor(p[:, 0].mean() / s)), int(np.floor(p[:, 1].mean() / s))  # OpenCV square, y down the print
        a, b = qx - 1, board.rows - 1 - qy
        index[b + 1, a + 1] = n
        cells[n] = cv2.aruco.generateImageMarker(d, int(mid), k) > 127
    return index, cells
