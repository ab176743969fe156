"""Board corners: detection, symmetric sub-pixel refinement, canonical order (docs/spec.md §2).

All functions take arrays; nothing here reads files.  Image points are in
pixels (OpenCV convention: origin at the centre of the top-left pixel).

Chessboards (:func:`detect_chessboard`) go through a cascade, cheapest first,
each result checked (a regular grid whose squares alternate in colour):

1. ``findChessboardCornersSB`` on the image reduced to at most
   ``DETECT_MAX_SIDE`` px (fast, robust to blur and noise; without
   ``CALIB_CB_NORMALIZE_IMAGE``, whose histogram equalization loses boards
   in glare), and on a large image the classic ``findChessboardCorners``
   on the reduced image with ``CALIB_CB_FAST_CHECK``;
2. the gate: unless ``cv2.checkChessboard`` (OpenCV's fast check) finds
   the board's squares at either size or after contrast equalization, the
   image has no board (an image without one is rejected in well under a
   second at 1600x1200, where plain ``findChessboardCorners`` takes 10 s);
3. plain OpenCV's ``findChessboardCorners`` at full size (adaptive
   threshold, normalized), then the exhaustive and normalized variants of
   the SB detector, both detectors on a contrast-equalized image (CLAHE;
   glare, uneven light), the classic detector with quad filtering, and on a
   large image ``findChessboardCornersSB`` at full size.

Every stage's corners are refined at full size (``cornerSubPix``, then the
point-symmetry refinement :func:`refine_corners_symmetric`).  ChArUco boards
(:func:`detect_charuco`) use OpenCV's ``CharucoDetector``: its marker ids
number the corners (see :mod:`calibration.boards`), partial views included.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from calibration.boards import CharucoBoard, charuco_spec_index, is_charuco, opencv_charuco_board, square_is_black
from profilometry.core.errors import ParameterError
from profilometry.core.rig import Board

__all__ = [
    "BoardView",
    "find_board",
    "find_corners",
    "refine_corners_symmetric",
    "canonical_order",
    "detect_raw_corners",
    "detect_chessboard",
    "detect_charuco",
    "detect_partial_chessboard",
    "orient_corner0",
    "check_corner0",
    "CORNER0_NAMES",
    "MIN_PARTIAL",
    "DETECT_MAX_SIDE",
    "MIN_CHARUCO_CORNERS",
]

logger = logging.getLogger(__name__)

#: Longest side, px, of the reduced image the first, fast detector sees.
DETECT_MAX_SIDE = 1000
#: Fewest ChArUco corners (over at least two rows and two columns) that make a usable view.
MIN_CHARUCO_CORNERS = 8

_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)


def _grey(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return img


@dataclass
class BoardView:
    """Corners of one board found in one image.

    Attributes
    ----------
    corners : ndarray of shape (N, 2)
        Image positions, px, in canonical order.
    ids : ndarray of int, shape (N,)
        Their canonical indices ``j*cols + i`` (all of ``0 .. cols*rows-1``,
        in order, for a whole chessboard).
    method : str
        Which detector stage found them.
    """

    corners: np.ndarray
    ids: np.ndarray
    method: str = ""

    def object_points(self, board: Board) -> np.ndarray:
        """Board-frame positions (N, 3), mm, of these corners."""
        return board.object_points()[self.ids]

    def complete(self, board: Board) -> bool:
        """Every inner corner was found."""
        return len(self.ids) == board.cols * board.rows


def _reduced(grey: np.ndarray, max_side: int) -> tuple[np.ndarray, int]:
    f = max(1, int(np.ceil(max(grey.shape) / float(max_side))))
    if f == 1:
        return grey, 1
    return cv2.resize(grey, (grey.shape[1] // f, grey.shape[0] // f), interpolation=cv2.INTER_AREA), f


def _grid_ok(c: np.ndarray, board: Board) -> bool:
    """A detector's grid (rows*cols, 2) is a plausible board: finite, rows and columns smooth and evenly spaced."""
    if c is None or len(c) != board.cols * board.rows or not np.all(np.isfinite(c)):
        return False
    return _grid_regular(c.reshape(board.rows, board.cols, 2))


def _grid_regular(G: np.ndarray) -> bool:
    """A grid (r, k, 2), px, with rows and columns smooth and evenly spaced."""
    if not np.all(np.isfinite(G)) or G.shape[0] < 2 or G.shape[1] < 2:
        return False
    d1 = np.linalg.norm(np.diff(G, axis=1), axis=2)
    d2 = np.linalg.norm(np.diff(G, axis=0), axis=2)
    sp = np.median(np.concatenate([d1.ravel(), d2.ravel()]))
    if not sp > 2.0 or d1.min() < 0.3 * sp or d2.min() < 0.3 * sp:
        return False
    # second differences along rows and columns: perspective and distortion bend a grid only slowly
    s1 = np.linalg.norm(np.diff(G, 2, axis=1), axis=2) if G.shape[1] > 2 else np.zeros(1)
    s2 = np.linalg.norm(np.diff(G, 2, axis=0), axis=2) if G.shape[0] > 2 else np.zeros(1)
    return bool(max(s1.max(), s2.max()) < 0.35 * sp)


def _clahe(grey: np.ndarray) -> np.ndarray:
    tile = max(2, int(round(max(grey.shape) / 200)))
    return cv2.createCLAHE(clipLimit=3.0, tileGridSize=(tile, tile)).apply(grey)


def _sharpen(grey: np.ndarray, sigma: float = 2.0, amount: float = 1.5) -> np.ndarray:
    """Unsharp mask: a blurred marker's cells decoded more often."""
    g = grey.astype(np.float32)
    return np.clip(g + amount * (g - cv2.GaussianBlur(g, (0, 0), sigma)), 0, 255).astype(np.uint8)


def _classic(img: np.ndarray, size, fast: bool, filter_quads: bool = False):
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    if fast:
        flags |= cv2.CALIB_CB_FAST_CHECK
    if filter_quads:
        flags |= cv2.CALIB_CB_FILTER_QUADS
    ok, c = cv2.findChessboardCorners(img, size, flags=flags)
    return c.reshape(-1, 2).astype(np.float64) if ok and c is not None else None


def _sb(img: np.ndarray, size, exhaustive: bool = False, normalize: bool = False):
    # no CALIB_CB_NORMALIZE_IMAGE by default: its histogram equalization loses boards in glare
    flags = (cv2.CALIB_CB_NORMALIZE_IMAGE if normalize else 0) | (cv2.CALIB_CB_EXHAUSTIVE if exhaustive else 0)
    ok, c = cv2.findChessboardCornersSB(img, size, flags=flags)
    return c.reshape(-1, 2).astype(np.float64) if ok and c is not None else None


def _to_full(c: np.ndarray | None, f: int) -> np.ndarray | None:
    # pixel centres: x_full = f * (x_small + 0.5) - 0.5
    return None if c is None else f * (c + 0.5) - 0.5


def _subpix(grey: np.ndarray, c: np.ndarray, spacing: float) -> np.ndarray:
    half = int(np.clip(round(0.3 * spacing), 2, 10))
    out = cv2.cornerSubPix(grey, np.ascontiguousarray(c, dtype=np.float32).reshape(-1, 1, 2), (half, half), (-1, -1), _SUBPIX)
    out = out.reshape(-1, 2).astype(np.float64)
    # cornerSubPix may run off on a blurred or saturated corner: keep the detector's position there
    bad = ~np.all(np.isfinite(out), axis=1) | (np.linalg.norm(out - c, axis=1) > 0.5 * half + 1.0)
    out[bad] = c[bad]
    return out


def detect_chessboard(grey: np.ndarray, board: Board) -> tuple[np.ndarray, str] | None:
    """Inner corners (rows*cols, 2), px, in the detector's own order, and the stage that found them; or None.

    See the module docstring for the cascade.  An image without a board is
    rejected at the gate (measured 0.06-0.16 s at 1600x1200; plain
    ``findChessboardCorners`` takes 2-12 s on the same images).
    """
    size = (board.cols, board.rows)
    small, f = _reduced(grey, DETECT_MAX_SIDE)
    tried: list[str] = []

    def attempt(name, fn):
        tried.append(name)
        c = fn()
        return (c, name) if _grid_ok(c, board) else None

    stages = [("sb", lambda: _to_full(_sb(small, size), f))]
    if f > 1:
        stages.append(("classic-reduced", lambda: _to_full(_classic(small, size, fast=True), f)))
    for name, fn in stages:
        got = attempt(name, fn)
        if got is not None:
            return got
    # the gate: OpenCV's own fast check (cv2.checkChessboard) at either size or after equalization; the
    # classic detector's CALIB_CB_FAST_CHECK alone is not enough (on a textured table it lets a
    # 5-second search through at 1600x1200)
    eq_small = _clahe(small)
    likely = cv2.checkChessboard(small, size) or (f > 1 and cv2.checkChessboard(grey, size)) or cv2.checkChessboard(eq_small, size)
    if not likely:
        logger.debug(f"no {board.cols}x{board.rows} board likely (tried {', '.join(tried)})")
        return None
    stages = [
        ("classic", lambda: _classic(grey, size, fast=True)),
        ("sb-exhaustive", lambda: _to_full(_sb(small, size, exhaustive=True), f)),
        ("sb-normalized", lambda: _to_full(_sb(small, size, normalize=True), f)),
        ("clahe-sb", lambda: _to_full(_sb(eq_small, size), f)),
        ("classic-quads", lambda: _classic(grey, size, fast=True, filter_quads=True)),
        ("clahe-classic", lambda: _classic(_clahe(grey) if f > 1 else eq_small, size, fast=True)),
    ]
    if f > 1:
        stages.append(("sb-full", lambda: _sb(grey, size)))
    for name, fn in stages:
        got = attempt(name, fn)
        if got is not None:
            return got
    logger.debug(f"a {board.cols}x{board.rows} board looked likely but no detector found it (tried {', '.join(tried)})")
    return None


def detect_raw_corners(grey: np.ndarray, board: Board) -> np.ndarray | None:
    """Inner corners (rows*cols, 2) in the detector's own order, refined with ``cornerSubPix``; or None."""
    got = detect_chessboard(grey, board)
    if got is None:
        return None
    c = got[0]
    sp = float(np.median(_local_spacing(c.reshape(board.rows, board.cols, 2))))
    return _subpix(grey, c, sp)


@functools.lru_cache(maxsize=8)
def _charuco_detector(board: CharucoBoard):
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    cp = cv2.aruco.CharucoParameters()
    cp.tryRefineMarkers = True
    return cv2.aruco.CharucoDetector(opencv_charuco_board(board), cp, params)


def detect_charuco(grey: np.ndarray, board: CharucoBoard, *, min_corners: int = MIN_CHARUCO_CORNERS) -> tuple[np.ndarray, np.ndarray, str] | None:
    """ChArUco corners (N, 2) px and their canonical indices (N,), sorted, and the stage; or None.

    A view is kept when at least ``min_corners`` corners over two or more
    rows and columns are found (fewer cannot constrain a pose).
    """
    det = _charuco_detector(board)
    best = None
    stages = [("charuco", lambda: grey), ("clahe-charuco", lambda: _clahe(grey)), ("sharpened-charuco", lambda: _sharpen(grey))]
    if max(grey.shape) <= DETECT_MAX_SIDE:
        # small markers in a small, soft image: decode them at twice the size
        stages.append(("upsampled-charuco", lambda: _sharpen(cv2.resize(grey, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC))))
    for name, make in stages:
        img = make()
        cc, ids, _mc, _mids = det.detectBoard(img)
        if ids is None or cc is None or len(ids) == 0:
            continue
        idx = charuco_spec_index(board, ids)
        c = cc.reshape(-1, 2).astype(np.float64)
        if img.shape != grey.shape:
            c = (c + 0.5) / 2.0 - 0.5  # pixel centres of the doubled image back to this one
        if best is None or len(idx) > len(best[1]):
            best = (c, idx, name)
        if len(idx) >= 0.5 * board.cols * board.rows:
            break
    if best is None:
        return None
    c, idx, name = best
    o = np.argsort(idx)
    c, idx = c[o], idx[o]
    i, j = idx % board.cols, idx // board.cols
    if len(idx) < min_corners or len(np.unique(i)) < 2 or len(np.unique(j)) < 2:
        return None
    return c, idx, name


def _sample(a: np.ndarray, pts: np.ndarray) -> np.ndarray:
    m = np.ascontiguousarray(pts.reshape(-1, 1, 2), dtype=np.float32)
    out = cv2.remap(a, m[..., 0], m[..., 1], cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(pts.shape[:-1])


def refine_corners_symmetric(grey: np.ndarray, corners: np.ndarray, *, radius, sigma: float = 1.5, iterations: int = 30) -> np.ndarray:
    """Refine X-junction positions by point symmetry.

    Near a chessboard corner the image is point-symmetric about the corner
    (two straight edges crossing; perspective keeps lines straight and any
    symmetric blur keeps the symmetry).  Gauss-Newton on
    ``sum_r w(r) (I(c + r) - I(c - r))^2`` over a disc of ``radius`` px.

    Parameters
    ----------
    grey : ndarray of shape (H, W)
    corners : ndarray of shape (N, 2)
        Initial positions, px.
    radius : float or ndarray of shape (N,)
        Window radius in px (keep it below half the distance to the next corner).
    sigma : float
        Gaussian pre-blur, px.
    iterations : int

    Returns
    -------
    ndarray of shape (N, 2)
    """
    img = np.asarray(grey, dtype=np.float32)
    if sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8)
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 2).copy()
    c0 = c.copy()
    if len(c) == 0:
        return c
    # crop to the corners' bounding box (remap's cost grows with the source image)
    R = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(c),)).copy()
    pad = int(np.ceil(R.max())) + 4
    h, w = img.shape
    x0 = int(max(0, np.floor(c[:, 0].min()) - pad))
    y0 = int(max(0, np.floor(c[:, 1].min()) - pad))
    x1 = int(min(w, np.ceil(c[:, 0].max()) + pad + 1))
    y1 = int(min(h, np.ceil(c[:, 1].max()) + pad + 1))
    # cubic splines at exact positions (cv2.remap would quantize positions to 1/32 px)
    coeffs = [ndimage.spline_filter(np.asarray(a[y0:y1, x0:x1], dtype=np.float64), order=3, mode="nearest") for a in (img, gx, gy)]
    shift = np.array([x0, y0], dtype=np.float64)
    g = np.linspace(-1, 1, 17)
    ox, oy = np.meshgrid(g, g)
    o = np.column_stack([ox.ravel(), oy.ravel()])
    r2 = (o**2).sum(1)
    keep = (r2 <= 1) & ((o[:, 1] > 0) | ((o[:, 1] == 0) & (o[:, 0] > 0)))
    o, w8 = o[keep], np.exp(-2.0 * r2[keep])
    M = len(o)
    for _ in range(iterations):
        off = o[None] * R[:, None, None]
        pts = np.concatenate([c[:, None, :] + off, c[:, None, :] - off], axis=1) - shift
        q = pts.reshape(-1, 2)
        smp = [ndimage.map_coordinates(cf, [q[:, 1], q[:, 0]], order=3, mode="nearest", prefilter=False).reshape(len(c), 2 * M) for cf in coeffs]
        e = smp[0][:, :M] - smp[0][:, M:]
        jx = smp[1][:, :M] - smp[1][:, M:]
        jy = smp[2][:, :M] - smp[2][:, M:]
        a11, a12, a22 = (w8 * jx * jx).sum(1), (w8 * jx * jy).sum(1), (w8 * jy * jy).sum(1)
        b1, b2 = -(w8 * jx * e).sum(1), -(w8 * jy * e).sum(1)
        det = a11 * a22 - a12**2
        good = np.abs(det) > 1e-9 * np.maximum(a11 * a22, 1e-30)
        det = np.where(good, det, 1.0)
        step = np.column_stack([(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det])
        step[~good] = 0.0
        n = np.linalg.norm(step, axis=1)
        lim = 0.25 * R
        step *= np.minimum(1.0, lim / np.maximum(n, 1e-12))[:, None]
        c += step
        if np.max(np.abs(step)) < 1e-4:
            break
    # never wander: a corner that moved more than a third of its window keeps its first estimate
    moved = np.linalg.norm(c - c0, axis=1) > R / 3
    c[moved] = c0[moved]
    return c


def _local_spacing(grid: np.ndarray) -> np.ndarray:
    """Distance (rows, cols) from each corner to its nearest grid neighbour, px."""
    rows, cols = grid.shape[:2]
    d = np.full((rows, cols), np.inf)
    dx = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    dy = np.linalg.norm(np.diff(grid, axis=0), axis=2)
    d[:, :-1] = np.minimum(d[:, :-1], dx)
    d[:, 1:] = np.minimum(d[:, 1:], dx)
    d[:-1, :] = np.minimum(d[:-1, :], dy)
    d[1:, :] = np.minimum(d[1:, :], dy)
    return d


def _square_means(grey: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Mean grey level (rows-1, cols-1) near the centre of each interior square of a grid (rows, cols, 2)."""
    q = 0.25
    pts = []
    for wa, wb in ((0.5, 0.5), (0.5 - q, 0.5 - q), (0.5 + q, 0.5 - q), (0.5 - q, 0.5 + q), (0.5 + q, 0.5 + q)):
        # bilinear position inside each square from its four corners
        p = ((1 - wa) * (1 - wb) * G[:-1, :-1] + wa * (1 - wb) * G[:-1, 1:] + (1 - wa) * wb * G[1:, :-1] + wa * wb * G[1:, 1:])
        pts.append(p)
    P = np.stack(pts, axis=2)  # (rows-1, cols-1, 5, 2)
    img = grey.astype(np.float32)
    vals = _sample(img, P.reshape(-1, 2)[None]).reshape(P.shape[:3])
    return np.median(vals, axis=2)


def canonical_order(corners: np.ndarray, grey: np.ndarray, board: Board) -> np.ndarray | None:
    """Put a chessboard's detected corners (rows*cols, 2) into the canonical order of docs/spec.md §2.

    The detector's grid (``cols`` per row) may start at any of the four
    corners and run either way.  Of the four flips of the grid, keep the two
    in which the board's z axis (x cross y) points at the camera (seen in the
    image as a negative 2-D cross product, since v points down); they differ
    by a half turn, which (with one even and one odd number of squares)
    swaps the colour of every square.  Keep the one whose interior squares
    are black where square (a, b) has ``a + b`` even -- the same rule that
    makes the outer square diagonal to corner 0 black -- judged by the grey
    level near the centre of every interior square, so a board whose outer
    squares are cut by the image border, or lie in glare, is still ordered.

    A symmetric board (:attr:`Board.symmetric`: a half turn maps it onto
    itself) has no unique corner 0: the colours only check that the squares
    alternate, and of the two half-turn orders the one whose corner 0 lies
    nearest the image's bottom-left is returned (any of the two serves for
    intrinsics and laser poses; :func:`orient_corner0` fixes it for the
    table board).

    Returns
    -------
    ndarray of shape (rows*cols, 2), or None if the colours do not decide.
    """
    G = np.asarray(corners, dtype=np.float64).reshape(board.rows, board.cols, 2)
    best, best_score = None, -np.inf
    a, b = np.meshgrid(np.arange(board.cols - 1), np.arange(board.rows - 1))
    black = square_is_black(board, a, b)
    h, w = grey.shape[:2]
    sym = board.symmetric
    for fr in (False, True):
        for fc in (False, True):
            g = G[::-1] if fr else G
            g = g[:, ::-1] if fc else g
            ex = g[0, 1] - g[0, 0]
            ey = g[1, 0] - g[0, 0]
            if ex[0] * ey[1] - ex[1] * ey[0] >= 0:
                continue  # z into the printed face: a mirror image
            if np.any(g[..., 0] < 0) or np.any(g[..., 0] > w - 1) or np.any(g[..., 1] < 0) or np.any(g[..., 1] > h - 1):
                return None
            m = _square_means(grey, g)
            score = float(np.mean(m[~black]) - np.mean(m[black]))
            if sym:
                # either colouring is this board (which corner is 0 is a convention): prefer corner 0 at the bottom-left
                score = abs(score) + 1e-9 * float(g[0, 0, 1] - g[0, 0, 0])
            if score > best_score:
                best, best_score = g, score
    if best is None or not best_score > 0:
        return None
    m = _square_means(grey, best)
    spread = float(np.median(np.abs(m - np.median(m))))
    if best_score < 0.2 * max(spread, 1.0):
        return None
    return np.ascontiguousarray(best.reshape(-1, 2))


#: The names ``--corner0`` takes: where the table board's corner 0 lies in the table image, as (du, dv) directions.
CORNER0_NAMES = {"top-left": (-1.0, -1.0), "top-right": (1.0, -1.0), "bottom-left": (-1.0, 1.0), "bottom-right": (1.0, 1.0)}


def _image_corner_name(d: np.ndarray) -> str:
    return ("top" if d[1] < 0 else "bottom") + "-" + ("left" if d[0] < 0 else "right")


def check_corner0(board: Board, corner0: str | None) -> str | None:
    """``corner0`` normalized (one of :data:`CORNER0_NAMES`, or None), before any image is read.

    Raises
    ------
    ParameterError
        Naming ``corner0``: not one of the names, or missing for a symmetric
        chessboard (the table board that defines the world frame needs a unique corner 0).
    """
    names = " | ".join(CORNER0_NAMES)
    if corner0 is None:
        if board.symmetric:
            raise ParameterError(
                "corner0",
                f"a {board.cols}x{board.rows} chessboard ({board.cols + 1}x{board.rows + 1} squares) has no unique corner 0, and the table "
                f"board defines the world frame: say where its corner 0 lies in the table image ({names})",
            )
        return None
    key = str(corner0).strip().lower()
    if key not in CORNER0_NAMES:
        raise ParameterError("corner0", f"must be one of {names}, got {corner0!r}")
    return key


def orient_corner0(view: BoardView, board: Board, corner0: str | None = None) -> BoardView:
    """The table board's view with corner 0 where ``corner0`` says, or where the board's pattern puts it.

    Parameters
    ----------
    view : BoardView
        The table board as :func:`find_board` found it.
    board : Board
    corner0 : str, optional
        One of :data:`CORNER0_NAMES`: the corner of the table image nearest
        which the board's corner 0 lies.  Needed for a symmetric board
        (:attr:`Board.symmetric`), whose two half-turn orders the pattern
        cannot tell apart; for a unique board (or a ChArUco board) it is
        checked against the pattern.

    Returns
    -------
    BoardView
        ``view`` itself, or, for a symmetric board, its half turn (corner ``k``
        becomes ``cols*rows - 1 - k``).

    Raises
    ------
    ParameterError
        Naming ``corner0``: missing for a symmetric board, not one of the
        names, not a corner where corner 0 can lie, or against the pattern.
    """
    key = check_corner0(board, corner0)
    if key is None:
        return view
    sym = board.symmetric
    # where the board's corner 0 and the opposite corner are in the image (a homography: partial views too)
    obj = view.object_points(board)[:, :2]
    Hm, _ = cv2.findHomography(obj, np.asarray(view.corners, np.float64), 0)
    ends = np.array([[0.0, 0.0], [(board.cols - 1) * board.square_mm, (board.rows - 1) * board.square_mm]])
    p = cv2.perspectiveTransform(ends.reshape(-1, 1, 2), Hm).reshape(2, 2)
    c = p.mean(axis=0)
    want = np.asarray(CORNER0_NAMES[key]) / np.sqrt(2.0)
    dirs = [(q - c) / max(np.linalg.norm(q - c), 1e-9) for q in p]
    score = [float(d @ want) for d in dirs]
    if max(score) < 0.5:
        raise ParameterError(
            "corner0",
            f"{key}: corner 0 of the {board.cols}x{board.rows} board can only lie at the {_image_corner_name(dirs[0])} or the "
            f"{_image_corner_name(dirs[1])} of the table image (x along its {board.cols + 1} squares, z towards the camera)",
        )
    if score[1] <= score[0]:
        return view
    if not sym:
        raise ParameterError(
            "corner0",
            f"{key}: the board's pattern puts its corner 0 at the {_image_corner_name(dirs[0])} of the table image "
            "(its corner 0 is unique); leave corner0 out",
        )
    n = board.cols * board.rows
    ids = n - 1 - np.asarray(view.ids, dtype=np.int64)
    o = np.argsort(ids)
    return BoardView(np.asarray(view.corners)[o], ids[o], view.method + "+corner0")


#: The pattern OpenCV's detector is first asked for in a chessboard partly out of view, (columns, rows).
MIN_PARTIAL = (4, 3)
#: Fewest inner corners of a chessboard partly out of view that make an intrinsics view.
MIN_PARTIAL_CORNERS = 8


def _x_junctions(grey: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Which corners of a grid (r, k, 2) are X-junctions (r, k): opposite quadrants alike, neighbouring ones unlike.

    OpenCV's detector for boards larger than the view also lines up the
    outer squares' edge against the paper margin as a row of corners; there
    the quadrants outside are both white, so opposite quadrants differ.
    """
    ex = np.gradient(G, axis=1)
    ey = np.gradient(G, axis=0)
    sp = float(np.median(np.linalg.norm(np.concatenate([ex.reshape(-1, 2), ey.reshape(-1, 2)]), axis=1)))
    img = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), max(0.6, 0.06 * sp))
    q = []
    for a, b in ((0.3, 0.3), (0.3, -0.3), (-0.3, -0.3), (-0.3, 0.3)):
        q.append(_sample(img, (G + a * ex + b * ey).reshape(-1, 2)[None]).reshape(G.shape[:2]))
    i1, i2, i3, i4 = q
    contrast = np.abs((i1 + i3) - (i2 + i4)) / 2
    asym = np.maximum(np.abs(i1 - i3), np.abs(i2 - i4))
    allq = np.concatenate([v.ravel() for v in q])
    rng = float(np.percentile(allq, 95) - np.percentile(allq, 5))
    return (contrast > 0.3 * rng) & (asym < 0.5 * contrast)


def _cells_alternate(grey: np.ndarray, G: np.ndarray) -> bool:
    """The cells of a grid (r, k, 2) are single squares of alternating colour (a grid that skipped a row has cells of two)."""
    if G.shape[0] < 2 or G.shape[1] < 2:
        return False
    img = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), 1.0)
    vals = []
    for wa, wb in ((0.3, 0.3), (0.7, 0.3), (0.3, 0.7), (0.7, 0.7)):
        p = ((1 - wa) * (1 - wb) * G[:-1, :-1] + wa * (1 - wb) * G[:-1, 1:] + (1 - wa) * wb * G[1:, :-1] + wa * wb * G[1:, 1:])
        vals.append(_sample(img, p.reshape(-1, 2)[None]).reshape(p.shape[:2]))
    V = np.stack(vals, axis=2)
    cell = V.mean(axis=2)
    spread = V.max(axis=2) - V.min(axis=2)
    contrast = float(np.percentile(V, 95) - np.percentile(V, 5))
    if not contrast > 10.0:
        return False
    steps = [np.abs(np.diff(cell, axis=a)).ravel() for a in (0, 1) if cell.shape[a] > 1]
    alternate = all(st.min() > 0.3 * contrast for st in steps) if steps else True
    return bool(alternate and spread.max() < 0.4 * contrast)


def _peel(G: np.ndarray, ok: np.ndarray) -> np.ndarray | None:
    """Drop boundary rows and columns of a grid (r, k, 2) holding failed corners or set off by an uneven step.

    None if a failure is inside the grid (not a chessboard) or fewer than two rows or columns are left.
    """
    while True:
        if min(G.shape[:2]) < 2:
            return None
        sp = float(np.median(np.concatenate([np.linalg.norm(np.diff(G, axis=a), axis=2).ravel() for a in (0, 1)])))
        lines = [(ok[0], G[1] - G[0], lambda g: g[1:]), (ok[-1], G[-1] - G[-2], lambda g: g[:-1]),
                 (ok[:, 0], G[:, 1] - G[:, 0], lambda g: g[:, 1:]), (ok[:, -1], G[:, -1] - G[:, -2], lambda g: g[:, :-1])]
        # a boundary line one square too far (the detector skipped a row) or failing the X-junction test
        bad = [int((~o).sum()) + len(o) * int(not 0.6 * sp < float(np.median(np.linalg.norm(st, axis=1))) < 1.5 * sp)
               for o, st, _ in lines]
        if max(bad) == 0:
            return G if ok.all() else None  # what fails now lies inside the grid
        cut = lines[int(np.argmax(bad))][2]
        G, ok = cut(G), cut(ok)


def detect_partial_chessboard(grey: np.ndarray, board: Board, *, min_size: tuple[int, int] = MIN_PARTIAL) -> tuple[np.ndarray, np.ndarray, str] | None:
    """A chessboard partly out of view: corners (N, 2) px, their indices (N,) and the stage; or None.

    OpenCV's ``findChessboardCornersSBWithMeta`` with ``CALIB_CB_LARGER``
    (the board may be larger than the pattern asked for: the corners in view
    come back as a grid), its corners checked to be X-junctions (rows along
    the paper's margin dropped), the grid checked to be regular, its cells
    single squares of alternating colour (the detector may skip a row, which
    a tilted board's foreshortening hides from the spacing) and no larger
    than the board.  A plain chessboard's squares do not say which
    part of it is in view, so the grid is numbered from corner 0, oriented
    with z towards the camera (transposed where only that fits) and shifted
    by one square where that makes its colours those of the printed board:
    a planar grid's translation within the board is absorbed by the view's
    pose, so the intrinsics do not depend on it.  (``CALIB_CB_MARKER`` boards,
    whose three circles fix the origin, are not a board kind here.)
    """
    small, f = _reduced(grey, DETECT_MAX_SIDE)
    eq = _clahe(small)
    size0 = tuple(int(v) for v in min_size)
    # the gate, as for whole boards: OpenCV's fast check for a small patch of squares (an empty view costs no search)
    if not (cv2.checkChessboard(small, size0) or cv2.checkChessboard(eq, size0)):
        return None
    G = None
    for img, size in ((small, size0), (small, (3, 3)), (eq, size0), (eq, (3, 3))):
        ok, c, meta = cv2.findChessboardCornersSBWithMeta(img, size, cv2.CALIB_CB_LARGER)
        if not (ok and c is not None and meta is not None and c.size == 2 * meta.size):
            continue
        g = _to_full(c.reshape(meta.shape[0], meta.shape[1], 2).astype(np.float64), f)
        g = _peel(g, _x_junctions(grey, g))
        if g is not None and _grid_regular(g) and _cells_alternate(grey, g) and (G is None or g.size > G.size):
            G = g
            if g.shape[0] * g.shape[1] >= 12:
                break
    if G is None:
        return None
    ex, ey = G[0, 1] - G[0, 0], G[1, 0] - G[0, 0]
    if ex[0] * ey[1] - ex[1] * ey[0] >= 0:
        G = G[::-1]  # z towards the camera
    r, k = G.shape[:2]
    if not (k <= board.cols and r <= board.rows):
        if r <= board.cols and k <= board.rows:
            G = G.transpose(1, 0, 2)[::-1]  # a transpose mirrors: flip the rows back
            r, k = k, r
        else:
            return None
    if k * r < MIN_PARTIAL_CORNERS:
        return None
    # the printed colours: square (a, b) black where a + b is even; a one-square shift fixes a grid of the other parity
    i0 = j0 = 0
    if r >= 2 and k >= 2:
        a, b = np.meshgrid(np.arange(k - 1), np.arange(r - 1))
        m = _square_means(grey, G)
        parity_ok = float(np.mean(m[((a + b) % 2) == 1]) - np.mean(m[((a + b) % 2) == 0])) > 0
        if not parity_ok and not board.symmetric:
            if k < board.cols:
                i0 = 1
            elif r < board.rows:
                j0 = 1
    jj, ii = np.meshgrid(np.arange(r) + j0, np.arange(k) + i0, indexing="ij")
    ids = (jj * board.cols + ii).ravel()
    return np.ascontiguousarray(G.reshape(-1, 2)), ids.astype(np.int64), "sb-larger"


def _symmetric_radius(board: Board, spacing: np.ndarray) -> np.ndarray:
    """Refinement window radius, px, for corners with the given grid spacing (px per square)."""
    frac = 0.35
    if is_charuco(board):
        # the window must stay clear of the markers: nearest marker corner at (s - m) / sqrt(2) from a junction
        frac = min(frac, 0.85 * (board.square_mm - board.marker_mm) / np.sqrt(2) / board.square_mm)
    return np.clip(frac * spacing, 2.5, 25.0)


def _spacing_from_ids(corners: np.ndarray, ids: np.ndarray, board: Board) -> np.ndarray:
    """Distance, px, from each corner to its nearest found grid neighbour (a partial grid)."""
    pos = {int(k): n for n, k in enumerate(ids)}
    out = np.full(len(ids), np.inf)
    for n, k in enumerate(ids):
        i, j = int(k) % board.cols, int(k) // board.cols
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            ii, jj = i + di, j + dj
            if 0 <= ii < board.cols and 0 <= jj < board.rows and (jj * board.cols + ii) in pos:
                out[n] = min(out[n], float(np.linalg.norm(corners[pos[jj * board.cols + ii]] - corners[n])))
    if np.all(~np.isfinite(out)):
        return np.full(len(ids), 10.0)
    out[~np.isfinite(out)] = np.median(out[np.isfinite(out)])
    return out


def find_board(image: np.ndarray, board: Board, *, refine: bool = True, min_corners: int = MIN_CHARUCO_CORNERS,
               partial: bool = False) -> BoardView | None:
    """Find a board's inner corners, in canonical order.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, 3)
        8-bit grey or BGR image.
    board : Board or CharucoBoard
    refine : bool
        Apply :func:`refine_corners_symmetric` after the detector.
    min_corners : int
        ChArUco: fewest corners that make a view.
    partial : bool
        Chessboard: where the whole board is not found, look for part of it
        (:func:`detect_partial_chessboard`, for intrinsics views).

    Returns
    -------
    BoardView or None
        A chessboard is found whole, or (``partial``) in part; a ChArUco board may be partial.
    """
    grey = _grey(image)
    if is_charuco(board):
        got = detect_charuco(grey, board, min_corners=min_corners)
        if got is None:
            return None
        c, ids, method = got
        sp = _spacing_from_ids(c, ids, board)
    else:
        got = detect_chessboard(grey, board)
        c = None
        if got is not None:
            raw, method = got
            c = canonical_order(raw, grey, board)
            if c is None:
                logger.debug(f"{method}: the squares' colours do not decide the board's orientation")
        if c is not None:
            sp = _local_spacing(c.reshape(board.rows, board.cols, 2)).ravel()
            c = _subpix(grey, c, float(np.median(sp)))
            ids = np.arange(board.cols * board.rows)
        elif partial:
            part = detect_partial_chessboard(grey, board)
            if part is None:
                return None
            c, ids, method = part
            sp = _spacing_from_ids(c, ids, board)
            c = _subpix(grey, c, float(np.median(sp)))
        else:
            return None
    radius = _symmetric_radius(board, sp)
    if is_charuco(board) or len(ids) < board.cols * board.rows:
        # a corner whose refinement window leaves the image cannot be refined symmetrically: not used
        h, w = grey.shape
        pad = radius + 2.0
        keep = (c[:, 0] >= pad) & (c[:, 0] <= w - 1 - pad) & (c[:, 1] >= pad) & (c[:, 1] <= h - 1 - pad)
        c, ids, radius = c[keep], ids[keep], radius[keep]
        i, j = ids % board.cols, ids // board.cols
        if len(ids) < min_corners or len(np.unique(i)) < 2 or len(np.unique(j)) < 2:
            return None
    if refine:
        c = refine_corners_symmetric(grey, c, radius=radius)
    return BoardView(c, ids, method)


def find_corners(image: np.ndarray, board: Board, *, refine: bool = True) -> np.ndarray | None:
    """All of a board's inner corners in canonical order, or None (see :func:`find_board`).

    Returns
    -------
    ndarray of shape (cols*rows, 2) in px, canonical order (index ``j*cols + i``
    for corner (i, j)), or None when the board is not found whole or its
    orientation cannot be decided.
    """
    view = find_board(image, board, refine=refine)
    if view is None or not view.complete(board):
        return None
    return view.corners
