"""How wrong each height may be: the 1-sigma of h(x) from one frame's line and from the calibration.

Two parts, kept apart because they behave differently (SPEC.md section 8:
``h_std_stat``, ``h_std_sys``, ``h_std`` their root sum of squares):

**Statistical** (:func:`height_std_stat`): the stripe centre's scatter, from
the frame's own data.  The smoothing along the line
(:func:`~profilometry.extract.triangulate.smooth_resample`) is a local
regression of the raw per-column heights ``z_j`` over a window of ``w`` mm;
its residuals ``r_j = z_j - h(x_j)`` measure the per-column scatter, locally
(a dim or speckled stretch of line has larger residuals than a bright clean
one).  Speckle makes neighbouring columns' errors alike, so the residuals'
integrated autocorrelation ``tau`` (in columns, :func:`correlation_length`)
counts how many columns make one independent sample.  At a grid point with
``n`` columns in its window the local fit's variance is then

    var h = kappa * s2 * tau' / n,    s2 = mean(r^2) / a,    tau' = tau / a,    a = 1 - p tau / n

with ``kappa`` the variance factor of the fit's value at the window's centre
(1 for straight lines, 9/4 for parabolas) and ``a`` the share of the error
the fit's ``p = degree + 1`` parameters leave in the residuals: the fit takes
the slowest part of the error, so the residuals understate both its scatter
and its correlation length (first order in ``p tau / n``; measured coverage
in the README).  It is per frame and per point, and
averages away over frames.

**Systematic** (:func:`height_std_sys`): the calibration's uncertainty
(``rig.json`` quality) propagated through the triangulation by
linearisation: every parameter is moved by its 1-sigma (a principal axis
of a covariance), the line's pixels are triangulated again, and the height
changes on the grid add in quadrature.  The parameters
(:func:`calibration_perturbations`) are the intrinsics (fx, fy, cx, cy, k1,
k2, p1, p2, k3 along the principal axes of their covariance
``intrinsics_cov``, or, in a rig.json without it, each by its own
``intrinsics_std``, which ignores their strong correlations and overstates
the error), each with the world pose re-solved
from the table board (a change of focal length is mostly absorbed by the
pose, as in the calibration itself), the world pose (the table board's
reprojection RMS ``table_rms_px`` through the pose's Gauss-Newton
covariance) and the laser sheet's offset (``laser_plane_error_mm``, the
jackknife error of the sheet where it is used).  The same for every frame
seen by the same pixels: correlated along the line and between frames, it
must not be averaged away.

All functions are pure (arrays in, arrays out); lengths in mm, pixels in px.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from profilometry.core.geometry import Camera, Plane, pixels_to_normalized, project_points

__all__ = ["KAPPA", "correlation_length", "local_mean_square", "height_std_stat", "Perturbation", "calibration_perturbations",
           "height_std_sys", "combine_std"]

#: variance factor of a local polynomial fit's value at its window's centre (uniform points), by degree
KAPPA = {0: 1.0, 1: 1.0, 2: 9.0 / 4.0}


def correlation_length(r: np.ndarray, *, max_lag: int = 40) -> float:
    """Integrated autocorrelation ``tau = 1 + 2 sum_k rho_k`` (in samples) of a residual sequence ``r`` (n,).

    The sum runs over lags until the autocorrelation first drops below zero
    (or ``max_lag``); ``tau >= 1``.  NaN entries are left out (the sequence closes up).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> round(correlation_length(rng.normal(size=4000)), 1)
    1.0
    >>> e = np.convolve(rng.normal(size=4000), np.ones(4) / 4, mode="same")  # moving mean of 4: tau = 4
    >>> 3.3 < correlation_length(e) < 4.7
    True
    """
    r = np.asarray(r, dtype=np.float64)
    r = r[np.isfinite(r)]
    n = len(r)
    if n < 8:
        return 1.0
    r = r - r.mean()
    var = float(np.dot(r, r))
    if var <= 0:
        return 1.0
    tau = 1.0
    for k in range(1, min(max_lag, n // 4) + 1):
        rho = float(np.dot(r[:-k], r[k:])) / var
        if rho <= 0:
            break
        tau += 2.0 * rho
    return tau


def block_tau(r: np.ndarray, block: int) -> float:
    """``tau`` by batch means: ``block * var(means of blocks of block samples) / var(r)`` (>= 1; 1 with too few blocks)."""
    r = np.asarray(r, dtype=np.float64)
    r = r[np.isfinite(r)]
    b = max(int(block), 1)
    k = len(r) // b
    if k < 4 or b < 2:
        return 1.0
    var = float(np.mean((r - r.mean()) ** 2))
    if var <= 0:
        return 1.0
    m = r[: k * b].reshape(k, b).mean(axis=1)
    return max(1.0, b * float(np.mean((m - r.mean()) ** 2)) / var)


def local_mean_square(x: np.ndarray, r: np.ndarray, x_grid: np.ndarray, window_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``r**2`` and the count of points ``x`` within ``window_mm / 2`` of every grid point.

    Parameters
    ----------
    x : ndarray of shape (n,), sorted, mm
    r : ndarray of shape (n,)
    x_grid : ndarray of shape (m,), mm
    window_mm : float

    Returns
    -------
    ms : ndarray of shape (m,), NaN where no point
    n : ndarray of shape (m,), int
    """
    c = np.concatenate([[0.0], np.cumsum(np.asarray(r, dtype=np.float64) ** 2)])
    lo = np.searchsorted(x, x_grid - window_mm / 2, side="left")
    hi = np.searchsorted(x, x_grid + window_mm / 2, side="right")
    n = hi - lo
    with np.errstate(invalid="ignore", divide="ignore"):
        ms = np.where(n > 0, (c[hi] - c[lo]) / np.maximum(n, 1), np.nan)
    return ms, n


def height_std_stat(x: np.ndarray, z: np.ndarray, x_grid: np.ndarray, h: np.ndarray, *, window_mm: float, degree: int = 1,
                    outlier_mad: float = 5.0, outlier_floor_mm: float = 1.0) -> np.ndarray:
    """Statistical 1-sigma (mm) of a smoothed profile ``h`` on ``x_grid`` from its raw points (module docstring).

    Parameters
    ----------
    x, z : ndarray of shape (n,)
        The raw line points along the line (mm; NaN where none; any order).
    x_grid : ndarray of shape (m,)
        The grid of ``h`` (mm).
    h : ndarray of shape (m,)
        The smoothed heights (mm, NaN where none).
    window_mm : float
        The smoothing window (mm); 0: no smoothing (the per-column scatter itself).
    degree : {1, 2}
        The local polynomials' degree.
    outlier_mad, outlier_floor_mm : float
        Residuals beyond this many robust sigmas and this many mm are left out
        (the smoothing drops such points too).

    Returns
    -------
    ndarray of shape (m,)
        NaN where ``h`` is NaN or too few points are near.
    """
    xg = np.asarray(x_grid, dtype=np.float64)
    hg = np.asarray(h, dtype=np.float64)
    out = np.full(len(xg), np.nan)
    x = np.asarray(x, dtype=np.float64).ravel()
    z = np.asarray(z, dtype=np.float64).ravel()
    ok = np.isfinite(x) & np.isfinite(z)
    good = np.isfinite(hg)
    if ok.sum() < 8 or good.sum() < 2:
        return out
    x, z = x[ok], z[ok]
    order = np.argsort(x, kind="stable")
    x, z = x[order], z[order]
    r = z - np.interp(x, xg[good], hg[good])
    # points beyond the grid's data (an end, a gap) are not residuals of the fit
    near = (x >= xg[good][0]) & (x <= xg[good][-1])
    x, r = x[near], r[near]
    if len(r) < 8:
        return out
    mad = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    keep = np.abs(r) <= max(outlier_mad * mad, outlier_floor_mm)
    x, r = x[keep], r[keep]
    w = max(float(window_mm), 0.0)
    spacing_pts = float(np.median(np.diff(x))) if len(x) > 1 else 1.0
    tau = max(correlation_length(r), block_tau(r, int(round(w / 4 / max(spacing_pts, 1e-9)))) if w > 0 else 1.0)
    if w <= 0:
        # no smoothing: each grid value is (interpolated from) one column
        spacing = float(np.median(np.diff(x))) if len(x) > 1 else 1.0
        w = 2.0 * spacing
        kappa, fit_points = 1.0, 1.0
    else:
        kappa = KAPPA.get(int(degree), 1.0)
        fit_points = float(int(degree) + 1)
    ms, n = local_mean_square(x, r, xg, w)
    with np.errstate(invalid="ignore", divide="ignore"):
        # the fit absorbs about (degree + 1) of the n / tau independent samples of the residuals: their scatter
        # and their correlation length both lose that share (the fit takes the slowest part of the error)
        absorbed = np.clip(1.0 - fit_points * tau / np.maximum(n, 1e-9), 0.2, 1.0)
        s2 = ms / absorbed
        n_eff = n * absorbed / tau
        var = kappa * s2 / np.maximum(n_eff, 1.0) if window_mm > 0 else s2
    out = np.where(good & (n >= 3), np.sqrt(var), np.nan)
    return out


# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Perturbation:
    """One calibration parameter moved by its 1-sigma: the camera and sheet it gives, and what moved."""

    name: str
    camera: Camera
    sheet: Plane


def _with_camera(cam: Camera, *, K=None, dist=None, rvec=None, tvec=None) -> Camera:
    return Camera(cam.camera_matrix if K is None else K, cam.dist_coeffs if dist is None else dist, cam.rvec if rvec is None else rvec,
                  cam.tvec if tvec is None else tvec, cam.image_size)


def _table_corners(board: dict | None, centre_xy) -> np.ndarray:
    """World points (N, 3) of a table board (z = 0) around ``centre_xy``: a stand-in for the board the world pose came from."""
    b = board or {}
    cols, rows, sq = int(b.get("cols", 9)), int(b.get("rows", 6)), float(b.get("square_mm", 25.0))
    i, j = np.meshgrid(np.arange(cols) - (cols - 1) / 2, np.arange(rows) - (rows - 1) / 2)
    return np.column_stack([centre_xy[0] + sq * i.ravel(), centre_xy[1] + sq * j.ravel(), np.zeros(i.size)])


def _resolve_pose(cam: Camera, K, dist, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The world pose a camera with intrinsics ``K, dist`` finds from the pixels where ``cam`` sees ``corners``."""
    uv = project_points(cam, corners).astype(np.float64)
    ok, rvec, tvec = cv2.solvePnP(corners.astype(np.float64), uv, np.asarray(K, np.float64), np.asarray(dist, np.float64),
                                  np.asarray(cam.rvec, np.float64).reshape(3, 1).copy(), np.asarray(cam.tvec, np.float64).reshape(3, 1).copy(),
                                  useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return np.asarray(cam.rvec, float), np.asarray(cam.tvec, float)
    return rvec.ravel(), tvec.ravel()


def _pose_axes(cam: Camera, corners: np.ndarray, sigma_px: float) -> list[np.ndarray]:
    """Principal 1-sigma moves (6,) of the pose ``(rvec, tvec)`` from corner noise ``sigma_px``: ``sigma^2 (J^T J)^-1``."""
    p0 = np.concatenate([np.ravel(cam.rvec), np.ravel(cam.tvec)]).astype(np.float64)
    f0 = project_points(cam, corners).ravel()
    J = np.empty((f0.size, 6))
    for k in range(6):
        d = 1e-6 if k < 3 else 1e-4
        p = p0.copy()
        p[k] += d
        J[:, k] = (project_points(_with_camera(cam, rvec=p[:3], tvec=p[3:]), corners).ravel() - f0) / d
    try:
        cov = sigma_px**2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return []
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    return [np.sqrt(max(wk, 0.0)) * V[:, k] for k, wk in enumerate(w)]


_INTRINSICS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


def _num(q: dict, key: str) -> float | None:
    v = q.get(key)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) and v > 0 else None


def _intrinsics_axes(cov) -> np.ndarray | None:
    """The principal axes of a 9 x 9 intrinsics covariance, each scaled by its sigma (rows); None unless valid."""
    try:
        C = np.asarray(cov, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if C.shape != (9, 9) or not np.isfinite(C).all() or not np.allclose(C, C.T, rtol=1e-6, atol=0.0):
        return None
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    if w.min() < -1e-9 * max(w.max(), 0.0) or w.max() <= 0:
        return None  # not a covariance
    keep = w > 1e-12 * w.max()
    return (V[:, keep] * np.sqrt(w[keep])).T


def calibration_perturbations(camera: Camera, sheet: Plane, quality: dict, *, board: dict | None = None,
                              centre_xy=(0.0, 0.0)) -> list[Perturbation]:
    """The calibration's parameters each moved by 1-sigma (module docstring), from ``rig.json``'s quality.

    Parameters
    ----------
    camera, sheet : the rig's camera and laser sheet
    quality : dict
        ``rig.json``'s quality: ``intrinsics_cov`` (the 9 x 9 covariance of fx,
        fy, cx, cy, k1, k2, p1, p2, k3: the intrinsics move along its principal
        axes), else ``intrinsics_std`` (dict of 1-sigma of fx, fy, cx, cy in px
        and k1...k3, each moved alone), ``table_rms_px``,
        ``laser_plane_error_mm``; absent figures contribute nothing.
    board : dict, optional
        ``rig.json``'s board (cols, rows, square_mm): the table board whose
        pose fixed the world frame.
    centre_xy : (float, float)
        Where (world mm) the table board stood; the line's middle stands in.

    Returns
    -------
    list of Perturbation
    """
    out: list[Perturbation] = []
    corners = _table_corners(board, centre_xy)
    std = quality.get("intrinsics_std") or {}
    K0 = np.asarray(camera.camera_matrix, dtype=np.float64)
    D0 = np.zeros(5)
    d_in = np.ravel(np.asarray(camera.dist_coeffs, dtype=np.float64))
    D0[:min(5, d_in.size)] = d_in[:5]
    # the intrinsics' moves (fx fy cx cy k1 k2 p1 p2 k3): along the principal axes of their covariance, where
    # rig.json has it (the correlated parameters move together), else each by its own sigma
    axes = _intrinsics_axes(quality.get("intrinsics_cov"))
    if axes is not None:
        moves = [(f"intrinsics_axis_{j}", move) for j, move in enumerate(axes)]
    elif isinstance(std, dict):
        sig = {name: _num(std, name) for name in _INTRINSICS}
        moves = [(name, sig[name] * np.eye(len(_INTRINSICS))[k]) for k, name in enumerate(_INTRINSICS) if sig[name] is not None]
    else:
        moves = []
    for name, move in moves:
        K, D = K0.copy(), D0.copy()
        K[(0, 1, 0, 1), (0, 1, 2, 2)] += move[:4]
        D += move[4:]
        rvec, tvec = _resolve_pose(camera, K, D, corners)
        out.append(Perturbation(name, _with_camera(camera, K=K, dist=D, rvec=rvec, tvec=tvec), sheet))
    s_px = _num(quality, "table_rms_px")
    if s_px is not None:
        for k, move in enumerate(_pose_axes(camera, corners, s_px)):
            p = np.concatenate([np.ravel(camera.rvec), np.ravel(camera.tvec)]) + move
            out.append(Perturbation(f"pose_{k}", _with_camera(camera, rvec=p[:3], tvec=p[3:]), sheet))
    s_d = _num(quality, "laser_plane_error_mm")
    if s_d is not None:
        out.append(Perturbation("sheet_offset", camera, Plane(sheet.normal, float(sheet.d) + s_d)))
    return out


def height_std_sys(camera: Camera, sheet: Plane, points: np.ndarray, x_grid: np.ndarray,
                   perturbations: list[Perturbation], *, max_points: int = 64) -> np.ndarray:
    """Systematic 1-sigma (mm) of the heights on ``x_grid`` of a line whose world points are ``points``.

    The points' pixels (where ``camera`` sees them) are triangulated again
    with every perturbed camera and sheet; the changes of the height profile
    (linearly interpolated onto the grid, so a shift along x counts too) add
    in quadrature.

    Parameters
    ----------
    camera, sheet : the nominal rig
    points : ndarray of shape (n, 3)
        World points of the line (mm; NaN rows where none).
    x_grid : ndarray of shape (m,), mm
    perturbations : list of Perturbation (:func:`calibration_perturbations`)
    max_points : int
        At most this many of the points (evenly spaced along the line) are
        triangulated again: the calibration's error varies slowly along the
        line, so a subsample gives it (at an eighth of the cost on a
        1000-column line).

    Returns
    -------
    ndarray of shape (m,)
        0 without perturbations; NaN outside the points' x span.
    """
    xg = np.asarray(x_grid, dtype=np.float64)
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    ok = np.isfinite(P).all(axis=1)
    if ok.sum() < 2:
        return np.full(len(xg), np.nan)
    P = P[ok]
    inside = (xg >= P[:, 0].min()) & (xg <= P[:, 0].max())
    if len(P) > max_points:
        # evenly along the line, both ends kept
        P = P[np.unique(np.linspace(0, len(P) - 1, int(max_points)).round().astype(int))]
    if not perturbations:
        return np.where(inside, 0.0, np.nan)
    uv = project_points(camera, P)

    def on_grid(Q):
        o = np.argsort(Q[:, 0], kind="stable")
        return np.interp(xg, Q[o, 0], Q[o, 2])

    base = on_grid(P)
    var = np.zeros(len(xg))
    # every perturbed rig's rays at once: the undistortion (the cost) once per distinct set of intrinsics,
    # then the rays and their intersections with the perturbed sheets as (perturbation, point) arrays
    m = len(perturbations)
    xy = np.empty((m, len(uv), 2))
    groups: dict[bytes, list[int]] = {}
    for i, p in enumerate(perturbations):
        key = np.asarray(p.camera.camera_matrix, np.float64).tobytes() + np.asarray(p.camera.dist_coeffs, np.float64).tobytes()
        groups.setdefault(key, []).append(i)
    for idx in groups.values():
        xy[idx] = pixels_to_normalized(perturbations[idx[0]].camera, uv)
    R = np.stack([p.camera.R for p in perturbations])
    C = np.stack([p.camera.centre for p in perturbations])
    N = np.stack([p.sheet.normal for p in perturbations])
    d = np.array([p.sheet.d for p in perturbations])
    D = np.einsum("mnj,mjk->mnk", np.concatenate([xy, np.ones((m, len(uv), 1))], axis=2), R)  # row @ R: R.T @ ray
    denom = np.einsum("mnk,mk->mn", D, N)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (d - np.einsum("mk,mk->m", C, N))[:, None] / denom
    bad = ~np.isfinite(t) | (t <= 0) | (np.abs(denom) < 1e-12)  # as core.geometry.intersect_rays_plane
    Q = C[:, None, :] + t[..., None] * D
    Q[bad] = np.nan
    for Qm in Q:
        good = np.isfinite(Qm).all(axis=1)
        if good.sum() < 2:
            continue
        var += (on_grid(Qm[good]) - base) ** 2
    return np.where(inside, np.sqrt(var), np.nan)


def combine_std(*parts: np.ndarray) -> np.ndarray:
    """Root sum of squares of independent 1-sigma parts (NaN where any part is NaN)."""
    return np.sqrt(sum(np.asarray(p, dtype=np.float64) ** 2 for p in parts))
