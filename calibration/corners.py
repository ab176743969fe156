"""Chessboard corners: detection, symmetric sub-pixel refinement, canonical order (SPEC.md section 2).

All functions take arrays; nothing here reads files.  Image points are in
pixels (OpenCV convention: origin at the centre of the top-left pixel).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from profilometry.core.rig import Board

__all__ = ["find_corners", "refine_corners_symmetric", "canonical_order", "detect_raw_corners"]


def _grey(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return img


def detect_raw_corners(grey: np.ndarray, board: Board) -> np.ndarray | None:
    """Inner corners (rows*cols, 2) in the detector's own order, or None.

    ``findChessboardCornersSB`` (exhaustive, accuracy flags) first; if it fails
    the classic detector refined with ``cornerSubPix``.
    """
    size = (board.cols, board.rows)
    flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE
    # large images: detect at half size (the symmetric refinement restores full accuracy)
    if max(grey.shape) > 1000:
        small = cv2.resize(grey, (grey.shape[1] // 2, grey.shape[0] // 2), interpolation=cv2.INTER_AREA)
        ok, c = cv2.findChessboardCornersSB(small, size, flags=flags)
        if ok and c is not None and len(c) == board.cols * board.rows:
            c = c.reshape(-1, 2).astype(np.float64) * 2.0 + 0.5
            return cv2.cornerSubPix(grey, c.astype(np.float32).reshape(-1, 1, 2), (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)).reshape(-1, 2).astype(np.float64)
    ok, c = cv2.findChessboardCornersSB(grey, size, flags=flags)
    if ok and c is not None and len(c) == board.cols * board.rows:
        return c.reshape(-1, 2).astype(np.float64)
    ok, c = cv2.findChessboardCorners(grey, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if ok and c is not None and len(c) == board.cols * board.rows:
        c = cv2.cornerSubPix(grey, c.astype(np.float32), (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4))
        return c.reshape(-1, 2).astype(np.float64)
    return None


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


def _patch_mean(grey: np.ndarray, H: np.ndarray, centre_xy, half: float = 0.25) -> float:
    """Mean grey level over a patch of the board (square units) mapped by homography H."""
    t = np.linspace(-half, half, 5)
    gx, gy = np.meshgrid(t + centre_xy[0], t + centre_xy[1])
    pts = np.column_stack([gx.ravel(), gy.ravel()]).reshape(-1, 1, 2)
    uv = cv2.perspectiveTransform(pts, H).reshape(-1, 2)
    h, w = grey.shape
    if np.any(~np.isfinite(uv)) or np.any(uv < 0) or np.any(uv[:, 0] > w - 1) or np.any(uv[:, 1] > h - 1):
        return np.nan
    return float(_sample(grey.astype(np.float32), uv[None])[0].mean())


def canonical_order(corners: np.ndarray, grey: np.ndarray, board: Board) -> np.ndarray | None:
    """Put detected corners (rows*cols, 2) into the canonical order of SPEC section 2.

    The detector's grid (``cols`` per row) may start at any of the four
    corners and run either way.  Of the four flips of the grid, keep those in
    which the board's z axis (x cross y) points at the camera (seen in the
    image as a negative 2-D cross product, since v points down), then the one
    whose outer square diagonal to corner 0 is black (sampled in the image
    through a homography of the nearby corners, against its two white
    neighbours, so uneven light does not matter).

    Returns
    -------
    ndarray of shape (rows*cols, 2), or None if the outer squares cannot be seen.
    """
    G = np.asarray(corners, dtype=np.float64).reshape(board.rows, board.cols, 2)
    best, best_score = None, -np.inf
    k = min(3, board.cols, board.rows)
    for fr in (False, True):
        for fc in (False, True):
            g = G[::-1] if fr else G
            g = g[:, ::-1] if fc else g
            ex = g[0, 1] - g[0, 0]
            ey = g[1, 0] - g[0, 0]
            if ex[0] * ey[1] - ex[1] * ey[0] >= 0:
                continue  # z into the printed face: a mirror image
            src = np.array([[i, j] for j in range(k) for i in range(k)], dtype=np.float64)
            dst = g[:k, :k].reshape(-1, 2)
            H, _ = cv2.findHomography(src, dst, 0)
            if H is None:
                continue
            diag = _patch_mean(grey, H, (-0.5, -0.5))
            n1 = _patch_mean(grey, H, (-0.5, 0.5))
            n2 = _patch_mean(grey, H, (0.5, -0.5))
            score = 0.5 * (n1 + n2) - diag
            if np.isfinite(score) and score > best_score:
                best, best_score = g, score
    if best is None or not best_score > 0:
        return None
    return np.ascontiguousarray(best.reshape(-1, 2))


def find_corners(image: np.ndarray, board: Board, *, refine: bool = True) -> np.ndarray | None:
    """Find a chessboard's inner corners in canonical order.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, 3)
        8-bit grey or BGR image.
    board : Board
    refine : bool
        Apply :func:`refine_corners_symmetric` after the detector.

    Returns
    -------
    ndarray of shape (cols*rows, 2) in px, canonical order (index ``j*cols + i``
    for corner (i, j)), or None when the board is not found whole or its
    orientation cannot be decided.
    """
    grey = _grey(image)
    c = detect_raw_corners(grey, board)
    if c is None:
        return None
    c = canonical_order(c, grey, board)
    if c is None:
        return None
    if refine:
        sp = _local_spacing(c.reshape(board.rows, board.cols, 2)).ravel()
        c = refine_corners_symmetric(grey, c, radius=np.clip(0.35 * sp, 2.5, 25.0))
    return c
