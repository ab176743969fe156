"""Camera intrinsics from board views: outlier views dropped (with reasons), uncertainties,
and accuracy without ground truth (split-half cross-validation and coverage, mrcal-style)."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from profilometry.core.errors import ParameterError

__all__ = [
    "IntrinsicsResult",
    "calibrate_intrinsics",
    "MIN_VIEWS",
    "OUTLIER_FLOOR_PX",
    "IntrinsicsCrossValidation",
    "crossvalidate_intrinsics",
    "projection_difference",
    "coverage_map",
    "intrinsics_covariance",
    "INTRINSIC_NAMES",
]

MIN_VIEWS = 6
#: the order of the intrinsic parameters in ``IntrinsicsResult.std`` and ``IntrinsicsResult.cov`` (OpenCV's)
INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
#: A view is an outlier only above this reprojection RMS (px), however good the others are.
OUTLIER_FLOOR_PX = 0.3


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
    drop_reasons : dict
        ``{index: reason}`` for each dropped view (its RMS against the rule).
    std : dict
        One-sigma uncertainties of fx, fy, cx, cy (px) and k1, k2, p1, p2, k3.
    rvecs, tvecs : list of ndarray (3,)
        Board-to-camera poses of the kept views.
    cov : ndarray (9, 9) or None
        Covariance of the intrinsics in the order of ``INTRINSIC_NAMES``
        (:func:`intrinsics_covariance`; its diagonal is ``std`` squared): the
        distortion coefficients are strongly correlated, so moving each by its
        own sigma overstates what their uncertainty does to a ray.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    rms: float
    per_view_rms: np.ndarray
    used: list
    dropped: list = field(default_factory=list)
    drop_reasons: dict = field(default_factory=dict)
    std: dict = field(default_factory=dict)
    rvecs: list = field(default_factory=list)
    tvecs: list = field(default_factory=list)
    cov: np.ndarray | None = None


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


def intrinsics_covariance(object_points, image_points, camera_matrix, dist_coeffs, rvecs, tvecs) -> np.ndarray:
    """Covariance of the 9 intrinsics of a calibration, the views' poses marginalised.

    Gauss-Newton at the solution: the Jacobian of every corner's reprojection
    (:func:`cv2.projectPoints`) with respect to the intrinsics (shared) and each
    view's pose (6 parameters of its own); the intrinsics' block of the inverse
    normal matrix is the inverse of its Schur complement, scaled by the
    residual variance ``sum r^2 / (2 N - 9 - 6 V)``.  Its diagonal is what
    OpenCV's ``calibrateCameraExtended`` gives as standard deviations; the
    off-diagonal terms are the correlations it does not give.

    Parameters
    ----------
    object_points, image_points : list of ndarray (N_k, 3) and (N_k, 2)
        The views used (board mm, detected px).
    camera_matrix : ndarray (3, 3)
    dist_coeffs : ndarray (5,)
    rvecs, tvecs : list of ndarray (3,)
        The views' poses from the calibration.

    Returns
    -------
    ndarray (9, 9)
        In the order of ``INTRINSIC_NAMES`` (px for fx, fy, cx, cy).
    """
    K = np.asarray(camera_matrix, dtype=np.float64)
    D = np.ravel(np.asarray(dist_coeffs, dtype=np.float64))[:5]
    A = np.zeros((9, 9))
    schur = np.zeros((9, 9))
    ss, n_obs = 0.0, 0
    for o, p, r, t in zip(object_points, image_points, rvecs, tvecs):
        uv, jac = cv2.projectPoints(np.asarray(o, np.float64).reshape(-1, 3), np.ravel(r), np.ravel(t), K, D)
        res = uv.reshape(-1, 2) - np.asarray(p, np.float64).reshape(-1, 2)
        ss += float(np.sum(res**2))
        n_obs += res.size
        J_e, J_i = jac[:, :6], jac[:, 6:15]  # rvec, tvec | fx, fy, cx, cy, k1, k2, p1, p2, k3
        B = J_i.T @ J_e
        A += J_i.T @ J_i
        schur += B @ np.linalg.solve(J_e.T @ J_e, B.T)
    dof = n_obs - 9 - 6 * len(rvecs)
    if dof <= 0:
        raise ParameterError("image_points", f"{n_obs} coordinates cannot fix 9 intrinsics and {len(rvecs)} poses")
    return ss / dof * np.linalg.inv(A - schur)


def calibrate_intrinsics(
    object_points,
    image_points,
    image_size,
    *,
    outlier_factor: float = 3.0,
    outlier_floor_px: float = OUTLIER_FLOOR_PX,
    min_views: int = MIN_VIEWS,
) -> IntrinsicsResult:
    """Calibrate a pinhole camera with 5-coefficient distortion from board views.

    Parameters
    ----------
    object_points : list of ndarray (N_k, 3)
        Board-frame corners, mm, per view (a partial ChArUco view has fewer).
    image_points : list of ndarray (N_k, 2)
        Detected corners, px, in the same order.
    image_size : (int, int)
        ``(width, height)``.
    outlier_factor, outlier_floor_px : float
        A view is dropped (and the camera refitted, once) only if its RMS
        exceeds both ``outlier_factor`` times the median of the views and
        ``outlier_floor_px``: on clean data, where every view fits to a few
        hundredths of a pixel, no view is "far above the median" enough.
    min_views : int

    Returns
    -------
    IntrinsicsResult
    """
    n = len(image_points)
    if n < min_views:
        raise ParameterError("image_points", f"corners of only {n} board view(s); need at least {min_views}")
    if not outlier_floor_px >= 0:
        raise ParameterError("outlier_floor_px", f"must be >= 0, got {outlier_floor_px}")
    rms, K, dist, rvecs, tvecs, std, _ = _run(object_points, image_points, image_size)
    per = _per_view_rms(object_points, image_points, K, dist, rvecs, tvecs)
    used = list(range(n))
    dropped: list[int] = []
    reasons: dict[int, str] = {}
    med = float(np.median(per))
    limit = max(outlier_factor * med, outlier_floor_px)
    bad = [i for i in range(n) if per[i] > limit]
    if bad and n - len(bad) >= min_views:
        dropped = bad
        reasons = {
            i: f"reprojection RMS {per[i]:.3f} px above max({outlier_factor:g} x median {med:.3f} px, {outlier_floor_px:g} px) = {limit:.3f} px"
            for i in bad
        }
        used = [i for i in range(n) if i not in bad]
        rms, K, dist, rvecs, tvecs, std, _ = _run([object_points[i] for i in used], [image_points[i] for i in used], image_size)
        per = _per_view_rms([object_points[i] for i in used], [image_points[i] for i in used], K, dist, rvecs, tvecs)
    names = list(INTRINSIC_NAMES)
    kept_obj, kept_img = [object_points[i] for i in used], [image_points[i] for i in used]
    try:
        cov = intrinsics_covariance(kept_obj, kept_img, K, dist, rvecs, tvecs)
    except (np.linalg.LinAlgError, ParameterError):
        cov = None  # degenerate views: the marginal sigmas alone
    return IntrinsicsResult(
        camera_matrix=K,
        dist_coeffs=dist,
        rms=float(np.sqrt(np.mean(per**2))),
        per_view_rms=per,
        used=used,
        dropped=dropped,
        drop_reasons=reasons,
        std={k: float(v) for k, v in zip(names, std[: len(names)])},
        rvecs=[np.asarray(r).ravel() for r in rvecs],
        tvecs=[np.asarray(t).ravel() for t in tvecs],
        cov=cov,
    )


def coverage_map(image_points, image_size, *, grid: tuple[int, int] = (32, 24)) -> np.ndarray:
    """How many views' boards covered each cell of a ``grid`` (nx, ny) over the image.

    A view covers the convex hull of its detected corners.

    Returns
    -------
    ndarray of int, shape (ny, nx)
    """
    nx, ny = grid
    W, H = image_size
    counts = np.zeros((ny, nx), dtype=np.int32)
    # rasterize each hull at 8x the grid, then pool: a cell counts as covered when half of it is
    k = 8
    for p in image_points:
        q = np.asarray(p, dtype=np.float64).reshape(-1, 2)
        if len(q) < 3:
            continue
        hull = cv2.convexHull(np.round(np.column_stack([q[:, 0] * nx * k / W, q[:, 1] * ny * k / H]) * 16).astype(np.int32))
        m = np.zeros((ny * k, nx * k), np.uint8)
        cv2.fillConvexPoly(m, hull, 1, lineType=cv2.LINE_8, shift=4)
        counts += (m.reshape(ny, k, nx, k).mean(axis=(1, 3)) >= 0.5).astype(np.int32)
    return counts


def _unproject(K, D, uv: np.ndarray) -> np.ndarray:
    xy = cv2.undistortPoints(uv.reshape(-1, 1, 2).astype(np.float64), K, D, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14))
    v = np.column_stack([xy.reshape(-1, 2), np.ones(len(uv))])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _project(K, D, v: np.ndarray) -> np.ndarray:
    uv, _ = cv2.projectPoints(v.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    return uv.reshape(-1, 2)


def projection_difference(camera_a, camera_b, image_size, *, grid: tuple[int, int] = (32, 24), fit_mask: np.ndarray | None = None):
    """Pixel distance between where two intrinsics calibrations see the same rays (mrcal's projection difference).

    Each grid pixel is unprojected by camera A to a ray (at infinity),
    rotated by the rotation that best aligns the two cameras' rays over
    ``fit_mask`` (the two solves' camera frames differ by an unobservable
    rotation), and projected by camera B.

    Parameters
    ----------
    camera_a, camera_b : (camera_matrix, dist_coeffs)
    image_size : (int, int)
    grid : (int, int)
        ``(nx, ny)`` cell centres.
    fit_mask : ndarray of bool, shape (ny, nx), optional
        Cells used to fit the rotation (default all).

    Returns
    -------
    diff : ndarray, shape (ny, nx)
        px.
    u, v : ndarray, shape (ny, nx)
        The cell centres, px.
    """
    nx, ny = grid
    W, H = image_size
    u, v = np.meshgrid((np.arange(nx) + 0.5) * W / nx - 0.5, (np.arange(ny) + 0.5) * H / ny - 0.5)
    q = np.column_stack([u.ravel(), v.ravel()])
    Ka, Da = (np.asarray(x, float) for x in camera_a)
    Kb, Db = (np.asarray(x, float) for x in camera_b)
    ra, rb = _unproject(Ka, Da, q), _unproject(Kb, Db, q)
    w = np.ones(len(q)) if fit_mask is None else np.asarray(fit_mask, bool).ravel().astype(float)
    if w.sum() < 3:
        w = np.ones(len(q))
    # Procrustes: the rotation taking A's rays onto B's rays
    M = (rb * w[:, None]).T @ ra
    U, _, Vt = np.linalg.svd(M)
    R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    uv_b = _project(Kb, Db, ra @ R.T)
    diff = np.linalg.norm(uv_b - q, axis=1).reshape(ny, nx)
    return diff, u, v


@dataclass
class IntrinsicsCrossValidation:
    """Split-half cross-validation of the intrinsics (see :func:`crossvalidate_intrinsics`).

    Attributes
    ----------
    diff : ndarray (ny, nx)
        Projection difference, px, between the two halves' cameras at each cell.
    u, v : ndarray (ny, nx)
        Cell centres, px.
    coverage : ndarray of int (ny, nx)
        Views covering each cell (all views used).
    covered_fraction : float
        Fraction of cells covered by at least one board.
    median_px, p90_px : float
        Median and 90th percentile of ``diff`` over the covered cells.
    max_px : float
        Largest ``diff`` anywhere (uncovered cells included: extrapolation).
    halves : (list of int, list of int)
        Indices of the views in each half.
    """

    diff: np.ndarray
    u: np.ndarray
    v: np.ndarray
    coverage: np.ndarray
    covered_fraction: float
    median_px: float
    p90_px: float
    max_px: float
    halves: tuple


def crossvalidate_intrinsics(object_points, image_points, image_size, *, grid: tuple[int, int] = (32, 24), min_half: int = 4) -> IntrinsicsCrossValidation:
    """Calibrate the two halves of the views separately and compare their projections over the image.

    The views are split alternately (0, 2, 4, ... and 1, 3, 5, ...).  The
    difference of two independent half-solutions is, where the noise
    dominates, about twice the error of the solution from all views; where
    no board ever was (``coverage == 0``) it shows how far the lens model is
    extrapolating.

    Raises
    ------
    ParameterError
        Naming ``image_points`` when fewer than ``2 * min_half`` views are given.
    """
    n = len(image_points)
    if n < 2 * min_half:
        raise ParameterError("image_points", f"{n} views cannot be split into two halves of {min_half}; shoot more views")
    halves = (list(range(0, n, 2)), list(range(1, n, 2)))
    cams = []
    for h in halves:
        _, K, D, *_ = _run([object_points[i] for i in h], [image_points[i] for i in h], image_size)
        cams.append((K, D))
    cov = coverage_map(image_points, image_size, grid=grid)
    covered = cov > 0
    diff, u, v = projection_difference(cams[0], cams[1], image_size, grid=grid, fit_mask=covered)
    inside = diff[covered] if covered.any() else diff.ravel()
    return IntrinsicsCrossValidation(
        diff=diff, u=u, v=v, coverage=cov, covered_fraction=float(covered.mean()),
        median_px=float(np.median(inside)), p90_px=float(np.percentile(inside, 90)), max_px=float(diff.max()), halves=halves,
    )
