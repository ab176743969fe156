"""The laser sheet from boards crossed by the laser line.

Per pose: the board's plane (from its corners), the laser pixels (by colour,
laser-on minus laser-off when a pair is given), a sub-pixel centre across the
line, only on the board's sheet of paper -- its squares and the white
margin around them, as far as the paper is found to reach in the image
(:func:`sheet_margins`), never beyond its edge onto the frame, the table or
whatever lies behind -- back-projected onto the board plane.  Over all poses:
RANSAC, then least squares.  Checks without ground truth: leave-one-pose-out
cross-validation (:func:`crossvalidate_sheet`) and the line seen on the bare
table (:func:`check_table_line`).  Pure functions on arrays; world and camera
points in mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from profilometry.core.colours import laser_bgr
from profilometry.core.errors import ParameterError
from profilometry.core.geometry import Camera, Plane, pixels_to_normalized, rotation_matrix
from profilometry.core.rig import Board

__all__ = [
    "laser_signal",
    "board_region_mask",
    "line_centres",
    "laser_points_on_board",
    "SheetFit",
    "fit_sheet",
    "sheet_region",
    "plane_distance_on",
    "SheetCrossValidation",
    "crossvalidate_sheet",
    "TableLineCheck",
    "table_line_points",
    "check_table_line",
    "DEFAULT_MARGIN_FRACTION",
    "MAX_MARGIN_SQUARES",
    "sheet_margins",
    "reject_outlier_poses",
    "PoseRejection",
    "LOO_FLOOR_MM",
    "STRAIGHT_TOL_MM",
]

#: Default paper trusted beyond the outer squares, in squares: None, found in the image (:func:`sheet_margins`).
#: A number overrides it (negative: an inset, e.g. -0.1 keeps to the squares, a tenth of a square in from their outline).
DEFAULT_MARGIN_FRACTION = None
#: The farthest, in squares, the paper is looked for beyond the outer squares (a margin as bright as the
#: background with no visible edge is taken to end there).
MAX_MARGIN_SQUARES = 2.0


def laser_signal(on: np.ndarray, off: np.ndarray | None = None, *, colour: str = "red", normalize: bool = True) -> np.ndarray:
    """Laser strength (H, W) float32 from a BGR laser-on image and optionally its laser-off pair.

    With ``off``: the colour-weighted difference ``on - off`` divided by the
    laser-off brightness in the same channels, so that the line has the same
    profile on black squares and white paper (the albedo cancels).  Without it:
    the laser's channel minus the mean of the others (a top-hat of the grey
    level for a white laser).
    """
    w = laser_bgr(colour)
    on = np.asarray(on, dtype=np.float32)
    if on.ndim == 2:
        on = np.repeat(on[:, :, None], 3, axis=2)
    wn = (w / (w @ w)).astype(np.float32)
    if off is not None:
        off = np.asarray(off, dtype=np.float32)
        if off.ndim == 2:
            off = np.repeat(off[:, :, None], 3, axis=2)
        d = (on - off) @ wn
        if not normalize:
            return d.astype(np.float32)
        base = off @ (w / w.sum()).astype(np.float32)
        floor = max(4.0, 0.03 * float(np.percentile(base, 99)))
        return (d / np.maximum(base, floor)).astype(np.float32)
    if colour == "white":
        grey = on.mean(axis=2)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (21, 21))
        return cv2.morphologyEx(grey, cv2.MORPH_TOPHAT, k).astype(np.float32)
    m = int(np.argmax(w))
    others = [c for c in range(3) if c != m]
    return (on[:, :, m] - on[:, :, others].mean(axis=2)).astype(np.float32)


def _margins4(margin_mm) -> np.ndarray:
    """Per-side margins (4,) mm beyond the outer squares: ``[x-, x+, y-, y+]`` from one number or four."""
    m = np.asarray(margin_mm, dtype=np.float64).ravel()
    return np.repeat(m, 4) if m.size == 1 else m[:4]


def _board_outline_px(camera: Camera, board: Board, rvec_bc, tvec_bc, margin_mm, n: int = 40) -> np.ndarray:
    s = board.square_mm
    mx0, mx1, my0, my1 = _margins4(margin_mm)
    x0, x1 = -s - mx0, board.cols * s + mx1
    y0, y1 = -s - my0, board.rows * s + my1
    t = np.linspace(0, 1, n, endpoint=False)
    edges = [
        np.column_stack([x0 + t * (x1 - x0), np.full(n, y0)]),
        np.column_stack([np.full(n, x1), y0 + t * (y1 - y0)]),
        np.column_stack([x1 - t * (x1 - x0), np.full(n, y1)]),
        np.column_stack([np.full(n, x0), y1 - t * (y1 - y0)]),
    ]
    pts = np.vstack(edges)
    P = np.column_stack([pts, np.zeros(len(pts))])
    uv, _ = cv2.projectPoints(P, np.asarray(rvec_bc, float), np.asarray(tvec_bc, float), camera.camera_matrix, camera.dist_coeffs)
    return uv.reshape(-1, 2)


def board_region_mask(camera: Camera, board: Board, rvec_bc, tvec_bc, *, margin_mm) -> np.ndarray:
    """Boolean mask (H, W) of the board's paper seen in the image: squares plus ``margin_mm``.

    ``camera`` supplies intrinsics and image size; the pose is board-to-camera.
    ``margin_mm``: one margin for every side, or four ``[x-, x+, y-, y+]``
    (:func:`sheet_margins`).
    """
    uv = _board_outline_px(camera, board, rvec_bc, tvec_bc, margin_mm)
    mask = np.zeros((camera.height, camera.width), np.uint8)
    cv2.fillPoly(mask, [np.round(uv * 16).astype(np.int32).reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def sheet_margins(grey: np.ndarray, camera: Camera, board: Board, rvec_bc, tvec_bc, *, max_margin_mm: float | None = None,
                  n_profiles: int = 24) -> np.ndarray:
    """How far the board's paper reaches beyond its outer squares, side by side, as seen in the image: (4,) mm.

    Along ``n_profiles`` lines across each side of the squares' outline
    (board frame, outwards), the image is sampled every half pixel.  The
    paper is what stays brighter than halfway between the outer squares'
    black and white and changes by less than 12 % of that contrast over two
    pixels: it ends where it meets the frame, the table or the background
    (darker, or a step) or at the image's edge.  Each profile's run, less
    2.5 px (the edge's blur), is its margin; a side's margin is the lower
    quartile of its profiles' (a clip or a finger on the paper shortens a
    few), never less than a tenth of a square inside the squares.  A side
    whose paper shows no edge before ``max_margin_mm`` (a background as
    bright as the paper) gets that inset too: where its paper ends is not
    known, so only the squares are trusted there.

    Parameters
    ----------
    grey : ndarray (H, W)
        The pose's image (laser off where there is one), grey levels.
    camera : Camera
        Intrinsics and image size.
    board : Board
    rvec_bc, tvec_bc : array (3,)
        Board-to-camera pose.
    max_margin_mm : float, optional
        Default :data:`MAX_MARGIN_SQUARES` squares.

    Returns
    -------
    ndarray (4,)
        Margins, mm, beyond the outer squares: ``[x-, x+, y-, y+]``
        (x- the side at ``x = -square``, y+ the one at ``y = rows * square``).
    """
    s = float(board.square_mm)
    mmax = MAX_MARGIN_SQUARES * s if max_margin_mm is None else float(max_margin_mm)
    img = cv2.GaussianBlur(np.asarray(grey, dtype=np.float32), (0, 0), 0.7)
    H, W = img.shape[:2]
    K, D = camera.camera_matrix, camera.dist_coeffs
    rv, tv = np.asarray(rvec_bc, float), np.asarray(tvec_bc, float)
    x_lo, x_hi, y_lo, y_hi = -s, board.cols * s, -s, board.rows * s
    # (edge point at t, outward unit vector) per side
    sides = [
        (lambda t: np.column_stack([np.full_like(t, x_lo), t]), np.array([-1.0, 0.0]), (y_lo, y_hi)),
        (lambda t: np.column_stack([np.full_like(t, x_hi), t]), np.array([1.0, 0.0]), (y_lo, y_hi)),
        (lambda t: np.column_stack([t, np.full_like(t, y_lo)]), np.array([0.0, -1.0]), (x_lo, x_hi)),
        (lambda t: np.column_stack([t, np.full_like(t, y_hi)]), np.array([0.0, 1.0]), (x_lo, x_hi)),
    ]
    out = np.full(4, -0.1 * s)

    def project(P2):
        P = np.column_stack([P2, np.zeros(len(P2))])
        uv, _ = cv2.projectPoints(P, rv, tv, K, D)
        return uv.reshape(-1, 2)

    for k, (edge, nrm, (a, b)) in enumerate(sides):
        t = np.linspace(a + 0.25 * s, b - 0.25 * s, n_profiles)
        mid = edge(np.array([0.5 * (a + b)]))
        px_per_mm = float(np.linalg.norm(np.diff(project(np.vstack([mid, mid + nrm])), axis=0)))
        if not np.isfinite(px_per_mm) or px_per_mm <= 1e-3:
            continue
        step = 0.5 / px_per_mm
        d = np.arange(-0.45 * s, mmax + step, step)[:4000]
        E = edge(t)
        P2 = E[:, None, :] + d[None, :, None] * nrm[None, None, :]
        uv = project(P2.reshape(-1, 2)).reshape(len(t), len(d), 2)
        inside = (uv[..., 0] >= 0) & (uv[..., 0] <= W - 1) & (uv[..., 1] >= 0) & (uv[..., 1] <= H - 1) & np.isfinite(uv).all(axis=2)
        m = np.ascontiguousarray(np.where(inside[..., None], uv, -10.0), dtype=np.float32)
        v = cv2.remap(img, m[..., 0], m[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
        v = np.where(inside, v, np.nan)
        sq = v[:, (d < -0.1 * s)]
        if not np.isfinite(sq).any():
            continue
        white, black = np.nanpercentile(sq, 90), np.nanpercentile(sq, 10)
        contrast = white - black
        if not contrast > 10.0:
            continue
        thr = black + 0.5 * contrast
        lag = 4  # two pixels
        i0 = int(np.searchsorted(d, 3.0 / px_per_mm))
        margins = []
        for row in v:
            j = i0
            while j < len(d) and np.isfinite(row[j]) and row[j] > thr and abs(row[j] - row[max(j - lag, i0)]) < 0.12 * contrast:
                j += 1
            margins.append(d[min(j, len(d) - 1)] - 2.5 / px_per_mm if j > i0 else -0.1 * s)
        m_side = float(np.percentile(margins, 25))
        # no edge seen before max_margin_mm (a background as bright as the paper): where the paper ends is not known
        out[k] = -0.1 * s if m_side >= d[-1] - 3.0 / px_per_mm else max(m_side, -0.1 * s)
    return out


def line_centres(
    signal: np.ndarray,
    mask: np.ndarray,
    *,
    detect: np.ndarray | None = None,
    albedo: np.ndarray | None = None,
    max_albedo_change: float = 0.15,
    edge_fallback: bool = False,
    level: float = 0.3,
    max_width: int = 25,
    min_snr: float = 6.0,
) -> np.ndarray:
    """Sub-pixel centres (M, 2) ``(u, v)`` of a laser line crossing a masked region.

    The line's path comes from the strongest pixels of ``detect`` (default
    ``signal``, lightly smoothed), fitted by a robust quadratic; each column (for a
    mostly horizontal line) or row is then scanned: the peak inside the mask,
    the contiguous run above ``level * peak`` and its centroid weighted by
    ``signal - level * peak``.  Runs that touch the mask's edge (the line
    leaving the board) or are wider than ``max_width`` are rejected; so are
    peaks below ``min_snr`` robust noise levels.  With ``albedo`` (the
    laser-off image, grey), cross-sections where the surface brightness
    changes by more than ``max_albedo_change`` (relative) across the run -- a
    square's edge running through the stripe, which would pull the centroid --
    are measured on the signal divided by the albedo instead
    (``edge_fallback``) or rejected.

    Its length (about 90 lines) is one pass over the cross-sections with each rejection
    rule beside the reason for it; split apart, the rules would need the same six arrays.
    """
    s = np.asarray(signal, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    vals = s[m]
    if vals.size < 10:
        return np.empty((0, 2))
    med = np.median(vals)
    noise = 1.4826 * np.median(np.abs(vals - med)) + 1e-6
    top = np.percentile(vals, 99.9)
    thr = max(med + min_snr * noise, med + 0.2 * (top - med))
    det = cv2.GaussianBlur(np.asarray(signal if detect is None else detect, dtype=np.float32), (0, 0), 1.2)
    dv = det[m]
    dmed = float(np.median(dv))
    dtop = float(np.percentile(dv, 99.9))
    dnoise = 1.4826 * float(np.median(np.abs(dv - dmed))) + 1e-6
    strong = max(dmed + 8 * dnoise, dmed + 0.3 * (dtop - dmed))
    vv, uu = np.nonzero(m & (det > strong))
    if len(uu) < 5:
        return np.empty((0, 2))
    pts = np.column_stack([uu, vv]).astype(np.float64)
    ctr = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - ctr, full_matrices=False)
    horizontal = abs(vt[0, 0]) >= abs(vt[0, 1])
    S, M = (s, m) if horizontal else (s.T, m.T)
    Al = None
    if albedo is not None:
        Al = np.asarray(albedo, dtype=np.float64)
        Al = Al if horizontal else Al.T
        albedo_floor = max(4.0, 0.03 * float(np.percentile(Al[M], 99)))
    a_, b_ = (pts[:, 0], pts[:, 1]) if horizontal else (pts[:, 1], pts[:, 0])
    # the line's path: a robust quadratic b(a) through the strongest pixels
    ok = np.ones(len(a_), bool)
    coef = None
    for _ in range(4):
        if ok.sum() < 5:
            return np.empty((0, 2))
        deg = 2 if np.ptp(a_[ok]) > 20 else 1
        coef = np.polyfit(a_[ok] - ctr[0 if horizontal else 1], b_[ok], deg)
        res = b_ - np.polyval(coef, a_ - ctr[0 if horizontal else 1])
        sig = max(1.4826 * np.median(np.abs(res[ok])), 0.7)
        ok = np.abs(res) < 3 * sig + 1.0
    out, peaks = [], []
    n_rows = S.shape[0]
    half = max(4, max_width // 2)
    for col in range(S.shape[1]):
        mc = M[:, col]
        if not mc.any():
            continue
        pred = float(np.polyval(coef, col - ctr[0 if horizontal else 1]))
        lo, hi = int(np.floor(pred - half)), int(np.ceil(pred + half))
        if lo < 1 or hi > n_rows - 2:
            continue
        seg = np.where(mc[lo : hi + 1], S[lo : hi + 1, col], -np.inf)
        p = lo + int(np.argmax(seg))
        peak = S[p, col]
        if not mc[p] or not peak > thr:
            continue
        lev = med + level * (peak - med)
        a = p
        while a > 0 and mc[a - 1] and S[a - 1, col] > lev:
            a -= 1
        b = p
        while b < n_rows - 1 and mc[b + 1] and S[b + 1, col] > lev:
            b += 1
        # the run must end inside the mask, on both sides (else the line leaves the paper)
        if a == 0 or b == n_rows - 1 or not mc[a - 1] or not mc[b + 1]:
            continue
        if b - a + 1 > max_width or b - a + 1 < 2:
            continue
        idx = np.arange(a, b + 1)
        wts = S[a : b + 1, col] - lev
        if Al is not None:
            lo2, hi2 = max(a - 2, 0), min(b + 3, n_rows)
            seg_a = Al[lo2:hi2, col]
            if seg_a.max() - seg_a.min() > max_albedo_change * max(seg_a.max(), 1.0):
                if not edge_fallback:
                    continue
                # a square's edge runs through the stripe: divide the albedo out and
                # take the centroid of the ratio over the same cross-section
                ratio = S[lo2:hi2, col] / np.maximum(seg_a, albedo_floor)
                rp = int(np.argmax(ratio))
                rlev = level * ratio[rp]
                idx = np.arange(lo2, hi2)
                wts = np.clip(ratio - rlev, 0, None)
                if rp == 0 or rp == len(ratio) - 1 or wts.sum() <= 0:
                    continue
        c = float((wts * idx).sum() / wts.sum())
        out.append((col, c) if horizontal else (c, col))
        peaks.append(peak)
    if peaks:
        peaks = np.asarray(peaks)
        good = peaks > (0.1 if albedo is not None else 0.25) * np.median(peaks)
        out = [o for o, g in zip(out, good) if g]
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


#: Laser points farther than this (mm, in the board's plane) from the straight line through the others are dropped.
STRAIGHT_TOL_MM = 0.5


def _straight(b: np.ndarray, trusted: np.ndarray, tol_mm: float) -> np.ndarray:
    """Points (N, 2) of board coordinates, mm, on one straight line: bool (N,) (fit first to ``trusted`` where 10 or more)."""
    ok = trusted.copy() if trusted.sum() >= 10 else np.ones(len(b), bool)
    for _ in range(5):
        if ok.sum() < 2:
            return ok
        c = b[ok].mean(axis=0)
        _, _, vt = np.linalg.svd(b[ok] - c, full_matrices=False)
        r = np.abs((b - c) @ vt[1])
        sig = 1.4826 * float(np.median(r[ok]))
        new = r < max(tol_mm, 4.0 * sig)
        if np.array_equal(new, ok):
            break
        ok = new
    return ok


def laser_points_on_board(uv: np.ndarray, camera: Camera, board: Board, rvec_bc, tvec_bc, *, margin_mm,
                          straight_tol_mm: float | None = STRAIGHT_TOL_MM) -> tuple[np.ndarray, np.ndarray]:
    """Back-project line pixels (M, 2) onto the board's plane; keep those on the paper.

    ``margin_mm``: the paper beyond the outer squares, one number or four ``[x-, x+, y-, y+]``.
    ``straight_tol_mm``: on a flat sheet the laser line is straight; points
    farther than this (or 4 robust sigmas) from the line through the others
    -- the line on whatever lies beyond the paper's edge, back-projected onto
    the wrong plane, or on a curled margin -- are dropped (the line is fitted
    to the points on the squares first, where there are 10).  None: not checked.

    Returns
    -------
    X_cam : ndarray (K, 3)
        Camera-frame points, mm.
    keep : ndarray of bool (M,)
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    if len(uv) == 0:
        return np.empty((0, 3)), np.zeros(0, bool)
    R = rotation_matrix(rvec_bc)
    t = np.asarray(tvec_bc, float).ravel()
    nrm = R[:, 2]
    xy = pixels_to_normalized(camera, uv)
    d = np.column_stack([xy, np.ones(len(xy))])
    s = (nrm @ t) / (d @ nrm)
    X = s[:, None] * d
    b = (X - t) @ R
    sq = board.square_mm
    mx0, mx1, my0, my1 = _margins4(margin_mm)
    keep = (
        np.isfinite(s) & (s > 0)
        & (b[:, 0] >= -sq - mx0) & (b[:, 0] <= board.cols * sq + mx1)
        & (b[:, 1] >= -sq - my0) & (b[:, 1] <= board.rows * sq + my1)
    )
    if straight_tol_mm is not None and keep.sum() >= 3:
        on_squares = (b[:, 0] >= -sq) & (b[:, 0] <= board.cols * sq) & (b[:, 1] >= -sq) & (b[:, 1] <= board.rows * sq)
        idx = np.flatnonzero(keep)
        keep[idx[~_straight(b[idx, :2], on_squares[idx], float(straight_tol_mm))]] = False
    return X[keep], keep


@dataclass
class SheetFit:
    """The fitted laser sheet (world mm) and its quality.

    Attributes
    ----------
    plane : Plane
        ``n . X = d``, ``|n| = 1``, ``n_y > 0``.
    rms_mm : float
        RMS distance of the inliers from the plane.
    n_points : int
        Inliers used in the final least-squares fit.
    n_total : int
    inliers : ndarray of bool (n_total,)
    max_board_angle_deg : float
        Largest angle between two boards' normals (a degeneracy measure).
    """

    plane: Plane
    rms_mm: float
    n_points: int
    n_total: int
    inliers: np.ndarray
    max_board_angle_deg: float


def _lsq_plane(P: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    c = P.mean(axis=0)
    _, sv, vt = np.linalg.svd(P - c, full_matrices=False)
    n = vt[2]
    return n, float(n @ c), sv


def fit_sheet(
    points: list[np.ndarray],
    board_normals: list[np.ndarray],
    *,
    threshold_mm: float = 0.5,
    min_points: int = 50,
    min_board_angle_deg: float = 5.0,
    iterations: int = 400,
    rng: np.random.Generator | None = None,
    min_pose_points: int = 10,
    min_crossing_deg: float = 10.0,
) -> SheetFit:
    """Fit the laser sheet to line points of several board poses.

    Parameters
    ----------
    points : list of ndarray (M_k, 3)
        World points on the line, per pose, mm.
    board_normals : list of ndarray (3,)
        The board normals of those poses (world frame).
    threshold_mm : float
        RANSAC inlier distance.
    min_points : int
        Fewer inliers than this is an error.
    min_board_angle_deg : float
        If no two boards differ by this much in orientation the poses are
        degenerate (parallel boards) and this is an error.
    iterations : int
    rng : numpy.random.Generator, optional
        For the RANSAC samples (default seeded, so results are repeatable).
    min_pose_points : int
        A pose supports the plane with at least this many inliers; two
        supporting poses are needed, and more than half of the poses (the
        plane that most points agree on must be the one most poses agree on:
        lines found on only a few boards are more likely those boards' own
        texture than the sheet).
    min_crossing_deg : float
        The plane must cross every supporting board by at least this angle
        (a plane along a board is the board's texture, not the sheet).

    Returns
    -------
    SheetFit
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    N = [np.asarray(n, float) / np.linalg.norm(n) for n in board_normals]
    ang = 0.0
    for i in range(len(N)):
        for j in range(i + 1, len(N)):
            ang = max(ang, float(np.degrees(np.arccos(np.clip(abs(N[i] @ N[j]), -1, 1)))))
    if len(N) < 2:
        raise ParameterError("board_normals", f"laser points on {len(N)} board pose(s); the sheet needs at least 2 (tilted differently)")
    if ang < min_board_angle_deg:
        raise ParameterError(
            "board_normals",
            f"the laser boards are all parallel (largest angle between them {ang:.1f} deg, need {min_board_angle_deg:g}); tilt the board differently between poses"
        )
    P = np.vstack([np.asarray(p, float).reshape(-1, 3) for p in points]) if points else np.empty((0, 3))
    pose = np.concatenate([np.full(len(np.asarray(p).reshape(-1, 3)), k) for k, p in enumerate(points)]) if points else np.empty(0, int)
    if len(P) < min_points:
        raise ParameterError("points", f"only {len(P)} laser points found on the boards; need at least {min_points}")
    best_inl, best_count = None, -1
    n_all = len(P)
    for _ in range(iterations):
        idx = rng.choice(n_all, 3, replace=False)
        a, b, c = P[idx]
        n = np.cross(b - a, c - a)
        nn = np.linalg.norm(n)
        if nn < 1e-9:
            continue
        n /= nn
        inl = np.abs(P @ n - n @ a) < threshold_mm
        cnt = int(inl.sum())
        if cnt > best_count:
            best_inl, best_count = inl, cnt
    inl = best_inl
    for _ in range(5):
        n, d, sv = _lsq_plane(P[inl])
        r = P @ n - d
        sig = 1.4826 * np.median(np.abs(r[inl]))
        new = np.abs(r) < max(3.0 * sig, 1e-3)
        if new.sum() < 3 or np.array_equal(new, inl):
            inl = new if new.sum() >= 3 else inl
            break
        inl = new
    n, d, sv = _lsq_plane(P[inl])
    if inl.sum() < min_points:
        raise ParameterError("points", f"only {int(inl.sum())} laser points agree on one plane; need at least {min_points}")
    if sv[1] < 1e-3 * sv[0]:
        raise ParameterError("points", "the laser points lie on one line; use boards at different heights or tilts")
    plane = Plane(n, d).oriented(1)
    # the plane must be the sheet, not a board: its points must come from two or more poses, and it must
    # cross each of those boards (a plane along a board is that board's own texture, e.g. a white laser's
    # line lost on white squares)
    counts = np.bincount(pose[inl].astype(int), minlength=len(points))
    support = np.flatnonzero(counts >= min_pose_points)
    if len(support) < max(2, len(points) // 2 + 1):
        raise ParameterError(
            "points",
            f"the points that agree on one plane come from only {len(support)} of {len(points)} board poses; "
            "the laser line was not found on the others (with a white laser, give laser-off images)"
        )
    along = [k for k in support if np.degrees(np.arccos(min(1.0, abs(float(N[k] @ plane.normal))))) < min_crossing_deg]
    if along:
        raise ParameterError(
            "points",
            f"the fitted plane lies along board pose {along[0] + 1} (within {min_crossing_deg:g} deg): "
            "board texture, not the laser line, was found (with a white laser, give laser-off images)"
        )
    r = P[inl] @ plane.normal - plane.d
    return SheetFit(plane, float(np.sqrt(np.mean(r**2))), int(inl.sum()), n_all, inl, ang)


def sheet_region(plane: Plane, points: np.ndarray, *, n_h: int = 21, n_z: int = 11) -> np.ndarray:
    """Points (n_h*n_z, 3), world mm, on ``plane`` spanning where the sheet is used.

    Along the table (the sheet's horizontal direction) the span of ``points``
    (N, 3); in height from the table (z = 0) to the highest point.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = plane.normal
    e_h = np.cross(n, [0.0, 0.0, 1.0])
    if np.linalg.norm(e_h) < 1e-9:
        raise ParameterError("plane", "the sheet is horizontal: it never meets the table")
    e_h /= np.linalg.norm(e_h)
    e_v = np.cross(e_h, n)
    if e_v[2] < 0:
        e_v = -e_v
    # the point of the table line (sheet and z = 0) nearest the points' centre
    c = P.mean(axis=0) if len(P) else np.zeros(3)
    nh = np.array([n[0], n[1], 0.0])
    p0 = np.array([c[0], c[1], 0.0])
    p0 = p0 - (plane.signed_distance(p0[None])[0] / (nh @ nh)) * nh
    h = (P - p0) @ e_h if len(P) else np.array([-50.0, 50.0])
    zmax = max(float(P[:, 2].max()) if len(P) else 0.0, 1.0)
    hh, zz = np.meshgrid(np.linspace(h.min(), h.max(), n_h), np.linspace(0.0, zmax, n_z))
    return p0 + hh.reshape(-1, 1) * e_h + (zz.reshape(-1, 1) / e_v[2]) * e_v


def plane_distance_on(region: np.ndarray, a: Plane, b: Plane) -> np.ndarray:
    """Signed distance (N,), mm, from plane ``b`` of the points of ``region`` (N, 3) moved onto plane ``a``."""
    R = np.asarray(region, dtype=np.float64).reshape(-1, 3)
    on_a = R - a.signed_distance(R)[:, None] * a.normal
    b = b.oriented(1)
    return b.signed_distance(on_a)


@dataclass
class SheetCrossValidation:
    """Leave-one-pose-out cross-validation of the sheet (see :func:`crossvalidate_sheet`).

    Attributes
    ----------
    loo_rms_mm : float
        RMS distance of the held-out poses' points from the plane fitted to
        the other poses (the line noise and each pose's own error), each pose
        weighted by its points.
    per_pose_rms_mm, per_pose_bias_mm : ndarray (n_poses,)
        Per held-out pose, robustly: ``hypot(median, 1.4826 MAD)`` and the
        median of the signed distances (NaN where the other poses could not
        fit a plane).
    error_mm : float
        Jackknife estimate of the RMS error of the sheet fitted to all poses,
        over ``region`` (where the sheet is used): what a height measurement
        inherits from the calibration.  NaN when some pose cannot be left out
        (the others fit no plane: the sheet rests on that pose alone).
    error_max_mm : float
        Its largest value over the region (the worst-constrained part).
    region : ndarray (M, 3)
        World points on the fitted sheet where the error was evaluated.
    n_folds : int
        Poses whose leave-out fit succeeded.
    failed_folds : list of int
        Poses that could not be left out.
    """

    loo_rms_mm: float
    per_pose_rms_mm: np.ndarray
    per_pose_bias_mm: np.ndarray
    error_mm: float
    error_max_mm: float
    region: np.ndarray
    n_folds: int
    failed_folds: list


def crossvalidate_sheet(
    points: list[np.ndarray],
    board_normals: list[np.ndarray],
    *,
    fit: SheetFit | None = None,
    region: np.ndarray | None = None,
    **fit_kw,
) -> SheetCrossValidation:
    """Leave one board pose out at a time: how well do the others predict it, and how stable is the sheet?

    Parameters
    ----------
    points, board_normals :
        As for :func:`fit_sheet` (world mm).
    fit : SheetFit, optional
        The fit to all poses (computed if not given); its inliers decide
        which of a held-out pose's points count (gross outliers do not).
    region : ndarray (M, 3), optional
        Where to evaluate the sheet's error (default :func:`sheet_region` of the inliers).
    **fit_kw
        Passed to :func:`fit_sheet`.

    Returns
    -------
    SheetCrossValidation

    Notes
    -----
    With ``n`` poses and ``delta_k(x)`` the distance, at a point ``x`` of the
    region, of the plane fitted without pose ``k`` from the plane fitted to
    all, the jackknife variance of the sheet at ``x`` is
    ``(n - 1) / n * sum_k (delta_k(x) - mean_k delta_k(x))**2``; ``error_mm``
    is the root of its mean over the region.
    """
    full = fit if fit is not None else fit_sheet(points, board_normals, **fit_kw)
    sizes = [len(np.asarray(p).reshape(-1, 3)) for p in points]
    offs = np.concatenate([[0], np.cumsum(sizes)])
    inl = full.inliers if len(full.inliers) == offs[-1] else np.ones(offs[-1], bool)
    if region is None:
        allp = np.vstack([np.asarray(p, float).reshape(-1, 3) for p in points]) if points else np.empty((0, 3))
        region = sheet_region(full.plane, allp[inl])
    n = len(points)
    rms = np.full(n, np.nan)
    bias = np.full(n, np.nan)
    deltas, held, failed = [], [], []
    for k in range(n):
        rest = [i for i in range(n) if i != k]
        try:
            f = fit_sheet([points[i] for i in rest], [board_normals[i] for i in rest], **fit_kw)
        except ParameterError:
            failed.append(k)
            continue
        Pk = np.asarray(points[k], float).reshape(-1, 3)
        if len(Pk):
            # every point of the held-out pose counts (a whole line off the sheet must show), but robustly:
            # its offset is the median distance and its scatter the MAD, so a few bad centres do not dominate
            d = f.plane.signed_distance(Pk)
            med = float(np.median(d))
            scat = 1.4826 * float(np.median(np.abs(d - med)))
            rms[k] = float(np.hypot(med, scat))
            bias[k] = med
            held.append(np.full(len(d), rms[k]))
        deltas.append(plane_distance_on(region, full.plane, f.plane))
    m = len(deltas)
    if m < n:
        # a pose without which the others fit no plane: the sheet rests on it alone, its error is not known
        err = err_max = float("nan")
    elif m >= 2:
        D = np.vstack(deltas)
        var = (m - 1) / m * np.sum((D - D.mean(axis=0)) ** 2, axis=0)
        err, err_max = float(np.sqrt(var.mean())), float(np.sqrt(var.max()))
    else:  # pragma: no cover - m == n >= 3 here
        err = err_max = float("nan")
    loo = float(np.sqrt(np.mean(np.concatenate(held) ** 2))) if held else float("nan")
    return SheetCrossValidation(loo, rms, bias, err, err_max, np.asarray(region), m, failed)


@dataclass
class TableLineCheck:
    """The sheet against the laser line seen on the table (z = 0) in a reference frame.

    Attributes
    ----------
    offset_mm : float
        Mean distance, within the table plane, from the observed line to the
        line where the fitted sheet meets z = 0 (signed: along the sheet's
        horizontal normal).
    rms_mm : float
        RMS of those distances.
    n_points : int
    points : ndarray (n_points, 3)
        The observed line, world mm (z = 0).
    """

    offset_mm: float
    rms_mm: float
    n_points: int
    points: np.ndarray


def table_line_points(signal: np.ndarray, camera: Camera, *, border_px: int = 4, albedo: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The laser line on the bare table: line centres (M, 2) px and their world points (M, 3) on z = 0.

    ``signal`` (H, W): :func:`laser_signal` of the reference frame.
    """
    H, W = signal.shape[:2]
    mask = np.zeros((H, W), bool)
    mask[border_px : H - border_px, border_px : W - border_px] = True
    uv = line_centres(signal, mask, albedo=albedo, edge_fallback=albedo is not None)
    if len(uv) == 0:
        return uv, np.empty((0, 3))
    xy = pixels_to_normalized(camera, uv)
    d = np.column_stack([xy, np.ones(len(xy))]) @ camera.R  # world directions
    c = camera.centre
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -c[2] / d[:, 2]
    ok = np.isfinite(s) & (s > 0)
    return uv[ok], c + s[ok, None] * d[ok]


def check_table_line(plane: Plane, points: np.ndarray) -> TableLineCheck:
    """Compare world points (M, 3) of the line seen on the table with the sheet ``plane``."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(P) == 0:
        return TableLineCheck(float("nan"), float("nan"), 0, P)
    n = plane.normal
    nh = float(np.hypot(n[0], n[1]))
    if nh < 1e-9:
        raise ParameterError("plane", "the sheet is horizontal: it never meets the table")
    off = plane.signed_distance(P) / nh
    return TableLineCheck(float(np.mean(off)), float(np.sqrt(np.mean(off**2))), len(P), P)


#: A laser pose is an outlier only if, held out, it lies farther than this (mm RMS) off the sheet of the others.
LOO_FLOOR_MM = 0.5


@dataclass
class PoseRejection:
    """Result of :func:`reject_outlier_poses`.

    Attributes
    ----------
    kept : list of int
        Indices of the poses kept.
    dropped : dict
        ``{index: reason}`` of the poses dropped, in the order dropped.
    fit : SheetFit
        The sheet fitted to the poses kept.
    cv : SheetCrossValidation or None
        Its leave-one-pose-out cross-validation (None with fewer than 3 poses).
    """

    kept: list
    dropped: dict
    fit: SheetFit
    cv: SheetCrossValidation | None


def reject_outlier_poses(
    points: list[np.ndarray],
    board_normals: list[np.ndarray],
    *,
    floor_mm: float = LOO_FLOOR_MM,
    factor: float = 5.0,
    min_poses: int = 3,
    **fit_kw,
) -> PoseRejection:
    """Drop laser poses that the others do not predict, one at a time, worst first.

    Held out (:func:`crossvalidate_sheet`), a pose is an outlier when its
    robust RMS distance from the sheet of the other poses exceeds both
    ``floor_mm`` and the other poses' median plus ``factor`` times their
    MAD (1.4826-scaled): on clean poses, which lie a few hundredths of a
    millimetre off, no pose is "far above the others" enough; a pose whose
    board was misplaced by centimetres is.  After each drop the sheet and
    the cross-validation are redone; at least ``min_poses`` are kept.

    Parameters
    ----------
    points, board_normals :
        As for :func:`fit_sheet` (world mm).
    floor_mm, factor : float
    min_poses : int
    **fit_kw
        Passed to :func:`fit_sheet`.

    Returns
    -------
    PoseRejection

    Raises
    ------
    ParameterError
        From :func:`fit_sheet`, when all the poses fit no sheet.
    """
    kept = list(range(len(points)))
    dropped: dict[int, str] = {}
    fit = fit_sheet(points, board_normals, **fit_kw)
    while True:
        P = [points[i] for i in kept]
        N = [board_normals[i] for i in kept]
        cv = crossvalidate_sheet(P, N, fit=fit, **fit_kw) if len(kept) >= 3 else None
        if cv is None or len(kept) <= min_poses:
            return PoseRejection(kept, dropped, fit, cv)
        r = cv.per_pose_rms_mm
        if not np.isfinite(r).any():
            return PoseRejection(kept, dropped, fit, cv)
        worst = int(np.nanargmax(r))
        others = np.delete(r, worst)
        others = others[np.isfinite(others)]
        if len(others) < 2:
            return PoseRejection(kept, dropped, fit, cv)
        med = float(np.median(others))
        mad = 1.4826 * float(np.median(np.abs(others - med)))
        limit = max(floor_mm, med + factor * mad)
        if not r[worst] > limit:
            return PoseRejection(kept, dropped, fit, cv)
        rest = kept[:worst] + kept[worst + 1:]
        try:
            fit = fit_sheet([points[i] for i in rest], [board_normals[i] for i in rest], **fit_kw)
        except ParameterError:  # without it the others fit no sheet: it stays (the cross-validation shows it)
            return PoseRejection(kept, dropped, fit, cv)
        dropped[kept[worst]] = (f"held out, it lies {r[worst]:.2f} mm RMS off the sheet of the other poses (limit max({floor_mm:g} mm, "
                                f"median {med:.3f} + {factor:g} x MAD {mad:.3f}) = {limit:.3f} mm)")
        kept = rest
