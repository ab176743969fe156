"""Camera intrinsics from chessboard views, with outlier views dropped and uncertainties."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from profilometry.core.errors import ParameterError

__all__ = ["IntrinsicsResult", "calibrate_intrinsics", "MIN_VIEWS"]

MIN_VIEWS = 6


@dataclass
class IntrinsicsResult:
    """Result of :func:`calibrate_intrinsics`.

    Attributes
    ----------
    camera_matrix : ndarray (3, 3)
    dist_coeffs : ndarray (5,)
        ``k1, k2, p1, p2, k3``.
    rms : float
        Reprojection RMS over the views kept, px.
    per_view_rms : ndarray (n_kept,)
    used : list of int
        Indices (into the input lists) of the views kept.
    dropped : list of int
        Outlier views removed before the refit.
    std : dict
        One-sigma uncertainties of fx, fy, cx, cy (px) and k1, k2, p1, p2, k3.
    rvecs, tvecs : list of ndarray (3,)
        Board-to-camera poses of the kept views.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    rms: float
    per_view_rms: np.ndarray
    used: list
    dropped: list = field(default_factory=list)
    std: dict = field(default_factory=dict)
    rvecs: list = field(default_factory=list)
    tvecs: list = field(default_factory=list)


def _run(obj, img, size):
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, dist, rvecs, tvecs, std_i, _std_e, per_view = cv2.calibrateCameraExtended(
        [o.astype(np.float32) for o in obj], [p.reshape(-1, 1, 2).astype(np.float32) for p in img], tuple(size), None, None, criteria=crit
    )
    return rms, K, dist.ravel()[:5], rvecs, tvecs, std_i.ravel(), per_view.ravel()


def _per_view_rms(obj, img, K, dist, rvecs, tvecs):
    out = []
    for o, p, r, t in zip(obj, img, rvecs, tvecs):
        uv, _ = cv2.projectPoints(o.astype(np.float64), r, t, K, dist)
        out.append(np.sqrt(np.mean(np.sum((uv.reshape(-1, 2) - p.reshape(-1, 2)) ** 2, axis=1))))
    return np.asarray(out)


def calibrate_intrinsics(object_points, image_points, image_size, *, outlier_factor: float = 3.0, min_views: int = MIN_VIEWS) -> IntrinsicsResult:
    """Calibrate a pinhole camera with 5-coefficient distortion from board views.

    Parameters
    ----------
    object_points : list of ndarray (N, 3)
        Board-frame corners, mm (the same for every view of one board).
    image_points : list of ndarray (N, 2)
        Detected corners, px, in the same order.
    image_size : (int, int)
        ``(width, height)``.
    outlier_factor : float
        Views whose RMS exceeds ``outlier_factor`` times the median are dropped
        and the camera refitted (once).
    min_views : int

    Returns
    -------
    IntrinsicsResult
    """
    n = len(image_points)
    if n < min_views:
        raise ParameterError("image_points", f"corners of only {n} board view(s); need at least {min_views}")
    rms, K, dist, rvecs, tvecs, std, _ = _run(object_points, image_points, image_size)
    per = _per_view_rms(object_points, image_points, K, dist, rvecs, tvecs)
    used = list(range(n))
    dropped: list[int] = []
    med = float(np.median(per))
    bad = [i for i in range(n) if per[i] > outlier_factor * med]
    if bad and n - len(bad) >= min_views:
        dropped = bad
        used = [i for i in range(n) if i not in bad]
        rms, K, dist, rvecs, tvecs, std, _ = _run([object_points[i] for i in used], [image_points[i] for i in used], image_size)
        per = _per_view_rms([object_points[i] for i in used], [image_points[i] for i in used], K, dist, rvecs, tvecs)
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]
    return IntrinsicsResult(
        camera_matrix=K,
        dist_coeffs=dist,
        rms=float(np.sqrt(np.mean(per**2))),
        per_view_rms=per,
        used=used,
        dropped=dropped,
        std={k: float(v) for k, v in zip(names, std[: len(names)])},
        rvecs=[np.asarray(r).ravel() for r in rvecs],
        tvecs=[np.asarray(t).ravel() for t in tvecs],
    )
