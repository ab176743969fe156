"""How wrong each height may be: the 1-sigma of h(x) from one frame's line and from the calibration.

Two parts, kept apart because they behave differently (docs/spec.md §8:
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
           "height_std_sys", "SystematicMap", "systematic_map", "height_std_sys_mapped", "stack_rigs", "SYS_MAP_STEP_PX", "combine_std"]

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
    P = P[_subsample(P, max_points)]  # evenly along the line, both ends kept
    if not perturbations:
        return np.where(inside, 0.0, np.nan)
    uv = project_points(camera, P)
    # every perturbed rig's rays at once: the undistortion (the cost) once per distinct set of intrinsics,
    # then the rays and their intersections with the perturbed sheets as (perturbation, point) arrays
    m = len(perturbations)
    xy = np.empty((m, len(uv), 2))
    groups: dict[bytes, list[int]] = {}
    for i, p in enumerate(perturbations):
        groups.setdefault(_intrinsics_key(p.camera), []).append(i)
    for idx in groups.values():
        xy[idx] = pixels_to_normalized(perturbations[idx[0]].camera, uv)
    return np.where(inside, np.sqrt(_perturbed_variance(P, xy, perturbations, xg)), np.nan)


def _intrinsics_key(cam: Camera) -> bytes:
    """What the undistortion of a camera depends on (its matrix and distortion), as bytes."""
    return np.asarray(cam.camera_matrix, np.float64).tobytes() + np.asarray(cam.dist_coeffs, np.float64).tobytes()


def _subsample(P: np.ndarray, max_points: int) -> np.ndarray:
    """Indices of at most ``max_points`` of the rows of ``P``, evenly along the line, both ends kept."""
    if len(P) <= max_points:
        return np.arange(len(P))
    return np.unique(np.linspace(0, len(P) - 1, int(max_points)).round().astype(int))


def _on_grid(xg: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Heights (k, m) of point sets ``Q`` (k, n, 3) linearly interpolated onto the grid ``xg`` (m,), each sorted along x.

    One :func:`numpy.interp` for all sets: set ``i`` is shifted by ``i`` times a span longer than all of them, and
    the grid clipped to each set's range (as ``np.interp`` holds the end values beyond it).
    """
    o = np.argsort(Q[..., 0], axis=1, kind="stable")
    X = np.take_along_axis(Q[..., 0], o, axis=1)
    Z = np.take_along_axis(Q[..., 2], o, axis=1)
    lo, hi = min(float(X.min()), float(xg.min())), max(float(X.max()), float(xg.max()))
    shift = (2.0 * (hi - lo) + 1.0) * np.arange(len(Q))[:, None]
    xq = np.clip(xg[None, :], X[:, :1], X[:, -1:]) + shift
    return np.interp(xq.ravel(), (X + shift).ravel(), Z.ravel()).reshape(len(Q), len(xg))


def stack_rigs(perturbations: list[Perturbation]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The perturbed rigs as arrays: rotations (k, 3, 3), camera centres (k, 3), sheet normals (k, 3) and the sheets'
    ``d - C . n`` (k,) (what :func:`height_std_sys` intersects; made once per rig and traverse offset by the extractor)."""
    R = np.stack([p.camera.R for p in perturbations])
    C = np.stack([p.camera.centre for p in perturbations])
    N = np.stack([p.sheet.normal for p in perturbations])
    d = np.array([p.sheet.d for p in perturbations]) - np.einsum("mk,mk->m", C, N)
    return R, C, N, d


def _perturbed_variance(P: np.ndarray, xy: np.ndarray, perturbations: list[Perturbation], xg: np.ndarray,
                        stacked: tuple | None = None) -> np.ndarray:
    """Sum over the perturbed rigs of the squared height changes on the grid (m,) of the points ``P`` (n, 3) whose
    pixels the rigs undistort to ``xy`` (k, n, 2): the rays of every rig at once, their intersections with its sheet
    (``stacked``: :func:`stack_rigs` of ``perturbations``, when known)."""
    k = len(perturbations)
    R, C, N, dc = stacked if stacked is not None else stack_rigs(perturbations)
    D = np.matmul(np.concatenate([xy, np.ones((k, xy.shape[1], 1))], axis=2), R)  # row @ R: R.T @ ray
    denom = np.matmul(D, N[:, :, None])[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = dc[:, None] / denom
    bad = ~np.isfinite(t) | (t <= 0) | (np.abs(denom) < 1e-12)  # as core.geometry.intersect_rays_plane
    Q = C[:, None, :] + t[..., None] * D
    Q[bad] = np.nan
    base = _on_grid(xg, P[None])[0]
    var = np.zeros(len(xg))
    whole = ~bad.any(axis=1)
    if whole.any():  # (the usual case: every ray meets its sheet)
        var += np.sum((_on_grid(xg, Q[whole]) - base) ** 2, axis=0)
    for Qm in Q[~whole]:
        good = np.isfinite(Qm).all(axis=1)
        if good.sum() >= 2:
            var += (_on_grid(xg, Qm[good][None])[0] - base) ** 2
    return var


#: node spacing (px) of :func:`systematic_map`: the perturbed rigs' undistortion differs from the nominal one by a
#: field that varies over hundreds of pixels, which bilinear interpolation over 16 px follows to 1e-4 of itself (tested)
SYS_MAP_STEP_PX = 16


@dataclass(frozen=True)
class SystematicMap:
    """How every perturbed rig undistorts the pixels, relative to the nominal camera, on a grid of nodes over the image.

    Attributes
    ----------
    group : ndarray of int, shape (k,)
        Per perturbation: its row of ``delta``, or -1 where its intrinsics are the nominal ones (a pose, the sheet).
    u, v : ndarray of shape (nu,), (nv,)
        The nodes' pixel coordinates (px), every ``step`` px over the image.
    delta : ndarray of shape (g, nv, nu, 2)
        Normalized undistorted coordinates of each node by each distinct perturbed camera minus the nominal camera's.
    """

    group: np.ndarray
    u: np.ndarray
    v: np.ndarray
    delta: np.ndarray
    step: float

    def at(self, uv: np.ndarray) -> np.ndarray:
        """``delta`` bilinearly interpolated at pixels ``uv`` (n, 2): shape (g, n, 2)."""
        fu = np.clip((uv[:, 0] - self.u[0]) / self.step, 0.0, len(self.u) - 1.000001)
        fv = np.clip((uv[:, 1] - self.v[0]) / self.step, 0.0, len(self.v) - 1.000001)
        iu, iv = fu.astype(np.int64), fv.astype(np.int64)
        tu, tv = (fu - iu)[None, :, None], (fv - iv)[None, :, None]
        T = self.delta
        return ((1 - tv) * ((1 - tu) * T[:, iv, iu] + tu * T[:, iv, iu + 1])
                + tv * ((1 - tu) * T[:, iv + 1, iu] + tu * T[:, iv + 1, iu + 1]))


def systematic_map(camera: Camera, perturbations: list[Perturbation], *, step: float = SYS_MAP_STEP_PX) -> SystematicMap:
    """The :class:`SystematicMap` of a rig's perturbations (built once per rig: about 8 000 nodes per distinct camera).

    Parameters
    ----------
    camera : Camera
        The nominal camera.
    perturbations : list of Perturbation (:func:`calibration_perturbations`)
    step : float
        Node spacing, px.

    Returns
    -------
    SystematicMap
    """
    W, H = camera.image_size
    u = np.arange(0.0, W - 1 + step, step)
    v = np.arange(0.0, H - 1 + step, step)
    uu, vv = np.meshgrid(u, v)
    nodes = np.column_stack([uu.ravel(), vv.ravel()])
    nominal = _intrinsics_key(camera)
    keys: dict[bytes, int] = {}
    group = np.full(len(perturbations), -1, dtype=np.int64)
    cams = []
    for i, p in enumerate(perturbations):
        key = _intrinsics_key(p.camera)
        if key == nominal:
            continue
        if key not in keys:
            keys[key] = len(cams)
            cams.append(p.camera)
        group[i] = keys[key]
    delta = np.zeros((len(cams), len(v), len(u), 2))
    if cams:
        xy0 = pixels_to_normalized(camera, nodes)
        for g, cam in enumerate(cams):
            delta[g] = (pixels_to_normalized(cam, nodes) - xy0).reshape(len(v), len(u), 2)
    return SystematicMap(group, u, v, delta, float(step))


def height_std_sys_mapped(sys_map: SystematicMap, points: np.ndarray, uv: np.ndarray, xy: np.ndarray, x_grid: np.ndarray,
                          perturbations: list[Perturbation], *, max_points: int = 64, stacked: tuple | None = None) -> np.ndarray:
    """:func:`height_std_sys` from a :class:`SystematicMap`: the perturbed rigs' undistortion of the line's pixels is
    the nominal one plus the map's change there, so no pixel is undistorted again per frame.

    Parameters
    ----------
    sys_map : SystematicMap
        Of the nominal camera and ``perturbations`` (their sheets may be shifted: a traverse).
    points : ndarray of shape (n, 3)
        World points of the line (mm; NaN rows where none).
    uv : ndarray of shape (n, 2)
        Their pixels (px).
    xy : ndarray of shape (n, 2)
        Their nominal normalized undistorted coordinates (the rays they were triangulated on).
    x_grid : ndarray of shape (m,), mm
    perturbations : list of Perturbation
    stacked : tuple, optional
        :func:`stack_rigs` of ``perturbations`` (made once).

    Returns
    -------
    ndarray of shape (m,)
        As :func:`height_std_sys` (within 1e-3 of it, tested).
    """
    xg = np.asarray(x_grid, dtype=np.float64)
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    ok = np.isfinite(P).all(axis=1)
    if ok.sum() < 2:
        return np.full(len(xg), np.nan)
    P, uv, xy = P[ok], np.asarray(uv, np.float64)[ok], np.asarray(xy, np.float64)[ok]
    inside = (xg >= P[:, 0].min()) & (xg <= P[:, 0].max())
    keep = _subsample(P, max_points)
    P, uv, xy = P[keep], uv[keep], xy[keep]
    if not perturbations:
        return np.where(inside, 0.0, np.nan)
    moved = np.broadcast_to(xy, (len(perturbations), *xy.shape)).copy()
    g = sys_map.group
    if (g >= 0).any():
        moved[g >= 0] += sys_map.at(uv)[g[g >= 0]]
    return np.where(inside, np.sqrt(_perturbed_variance(P, moved, perturbations, xg, stacked)), np.nan)


def combine_std(*parts: np.ndarray) -> np.ndarray:
    """Root sum of squares of independent 1-sigma parts (NaN where any part is NaN)."""
    return np.sqrt(sum(np.asarray(p, dtype=np.float64) ** 2 for p in parts))
