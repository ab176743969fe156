"""Calibration from image files: ``calibrate`` writes nothing itself, ``check_rig`` and ``plan_calibration`` check.

The only module of the package that reads image files.
"""

from __future__ import annotations

import glob
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from calibration.boards import board_from_dict, board_to_dict, is_charuco
from calibration.corners import BoardView, check_corner0, find_board, orient_corner0
from calibration.figures import plot_corner_residuals, plot_intrinsics_crossval, plot_laser_points, plot_sensitivity, plot_sheet_crossval
from calibration.intrinsics import MIN_VIEWS, OUTLIER_FLOOR_PX, IntrinsicsCrossValidation, calibrate_intrinsics, crossvalidate_intrinsics
from calibration.plan import PoseLine, SheetPlan, plan_sheet_poses, pose_line
from calibration.quality import sensitivity, sensitivity_warnings, verdict
from calibration.sheet import (
    DEFAULT_MARGIN_FRACTION,
    SheetCrossValidation,
    SheetFit,
    TableLineCheck,
    board_region_mask,
    check_table_line,
    crossvalidate_sheet,
    fit_sheet,
    laser_points_on_board,
    laser_signal,
    line_centres,
    reject_outlier_poses,
    sheet_margins,
    table_line_points,
)
from calibration.world import board_pose, world_pose_from_table
from profilometry.core.colours import LASER_COLOURS
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import progress, require_file
from profilometry.core.geometry import Camera, Plane, project_points, rotation_matrix
from profilometry.core.rig import Board, Rig

__all__ = ["calibrate", "check_rig", "plan_calibration", "expand_paths", "read_image", "CalibrationReport", "board_of_rig"]

logger = logging.getLogger(__name__)


def expand_paths(patterns, param: str) -> list[Path]:
    """Expand files and quoted globs, sorted.

    ``param`` names the parameter the paths are for (``"intrinsics"``): a pattern
    that matches nothing is a :class:`ParameterError` under that name.
    """
    if isinstance(patterns, (str, os.PathLike)):
        patterns = [patterns]
    out: list[Path] = []
    for pat in patterns:
        pat = str(pat)
        hits = sorted(glob.glob(pat)) if any(ch in pat for ch in "*?[") else ([pat] if Path(pat).exists() else [])
        if not hits:
            raise ParameterError(param, f"no file matches {pat!r}")
        out.extend(Path(h) for h in hits)
    return out


def read_image(path, size: tuple[int, int] | None = None, what: str = "image") -> np.ndarray:
    """Read an 8-bit BGR image; InputError naming the file if unreadable or not ``size`` (W, H)."""
    p = require_file(path, what)
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{p}: cannot read as an image")
    if size is not None and (img.shape[1], img.shape[0]) != tuple(size):
        raise InputError(f"{p}: image is {img.shape[1]}x{img.shape[0]}, expected {size[0]}x{size[1]} like the first view")
    return img


def board_of_rig(rig: Rig) -> Board:
    """The board a rig was calibrated with (a ChArUco board is described in the rig's ``board_detail``)."""
    return board_from_dict(rig.extra.get("board_detail") or {}, rig.board)


def _board_name(board: Board) -> str:
    return f"{board.cols}x{board.rows} {'ChArUco board' if is_charuco(board) else 'chessboard'}"


def _not_found(board: Board, partial: bool = False) -> str:
    if is_charuco(board):
        return f"no {_board_name(board)} found (fewer than 8 corners over two rows and columns)"
    if partial:
        return f"no {_board_name(board)} found, whole or in part (fewer than 8 of its corners in a regular grid)"
    return f"no whole {_board_name(board)} found (missing, or partly out of view: only intrinsics views may show part of a chessboard)"


@dataclass
class LaserPose:
    """One laser pose as measured: its file(s), laser points, board, its corners' RMS (px) and the paper's margins (mm)."""

    file: str
    points_world: np.ndarray
    board_normal: np.ndarray
    uv_used: np.ndarray
    uv_rejected: np.ndarray
    corner_rms_px: float = 0.0
    margins_mm: np.ndarray | None = None
    off_file: str | None = None


@dataclass
class CalibrationReport:
    """Everything :func:`calibrate` measured, besides the rig itself.

    ``skipped`` lists the files not used; ``skip_reasons`` says why, file by
    file.  ``intrinsics_cv``, ``sheet_cv`` and ``table_line`` are the checks
    without ground truth (None where they could not be made), and
    ``verdict``/``verdict_reason`` the judgement (also in ``rig.quality``).
    """

    rig: Rig
    intrinsics: object
    intrinsics_files: list
    skipped: list
    table_rms_px: float
    sheet: object
    laser_uv: list
    laser_files: list
    laser_points_world: list
    skip_reasons: dict = field(default_factory=dict)
    intrinsics_cv: IntrinsicsCrossValidation | None = None
    sheet_cv: SheetCrossValidation | None = None
    table_line: TableLineCheck | None = None
    verdict: str = ""
    verdict_reason: str = ""
    laser_normals: list = field(default_factory=list)


class _Skips:
    """Files not used, and why (logged as warnings)."""

    def __init__(self):
        self.files: list[str] = []
        self.reasons: dict[str, str] = {}

    def add(self, path, reason: str, what: str = "skipped"):
        logger.warning(f"{path}: {reason}; {what}")
        self.files.append(str(path))
        self.reasons[str(path)] = reason


def _finite_or_none(v):
    """JSON has no NaN: a float that is not finite is None (docs/spec.md §8), in lists too."""
    if isinstance(v, (float, np.floating)):
        return float(v) if np.isfinite(v) else None
    if isinstance(v, list):
        return [_finite_or_none(x) for x in v]
    return v


def _board_pose_in(path, what: str, size, board: Board, K, D, corner0: str | None = None, table: bool = False):
    """The pose (rvec, tvec, corner RMS px) of the board in one image; its absence is an error.

    ``table``: the board defines the world frame, so its corner 0 must be
    unique (by the board, or ``corner0``: :func:`calibration.corners.orient_corner0`).
    """
    path = Path(path)
    view = find_board(read_image(path, size, what), board)
    if view is None:
        raise InputError(f"{path}: {_not_found(board)} in the {what}")
    if table:
        view = orient_corner0(view, board, corner0)
    return board_pose(view.corners, board, K, D, ids=view.ids)


def _intrinsics_views(board: Board, files: list[Path], quiet: bool, skips: _Skips):
    first = read_image(files[0], what="intrinsics image")
    size = (first.shape[1], first.shape[0])
    views: list[BoardView] = []
    used: list[Path] = []
    for p in progress(files, desc="corners", quiet=quiet, unit="view"):
        im = first if p == files[0] else read_image(p, size, "intrinsics image")
        v = find_board(im, board, partial=True)
        if v is None:
            skips.add(p, _not_found(board, partial=True))
            continue
        views.append(v)
        used.append(p)
    return size, views, used


def _laser_poses(cam: Camera, board: Board, laser_on, laser_off, size, colour: str, margin, quiet: bool, skips: _Skips):
    """Laser points of every pose, world mm; ``margin`` (mm beyond the outer squares) None: the paper found in each image."""
    K, D = cam.camera_matrix, cam.dist_coeffs
    R_wc = cam.R
    poses: list[LaserPose] = []
    first_image = None
    for k, p_on in enumerate(progress(laser_on, desc="laser", quiet=quiet, unit="pose")):
        on = read_image(p_on, size, "laser-on image")
        off = read_image(laser_off[k], size, "laser-off image") if laser_off is not None else None
        src = off if off is not None else on
        view = find_board(src, board)
        if view is None:
            skips.add(p_on, _not_found(board) + (f" in {laser_off[k]}" if off is not None else ""), "laser pose skipped")
            continue
        rb, tb, crms = board_pose(view.corners, board, K, D, ids=view.ids)
        # the raw laser-on minus laser-off difference; cross-sections where a square's
        # edge runs through the stripe are rejected using the laser-off image
        sig = laser_signal(on, off, colour=colour, normalize=False)
        grey_src = cv2.cvtColor(src, cv2.COLOR_BGR2GRAY)
        found = margin is None
        m = sheet_margins(grey_src, cam, board, rb, tb) if found else np.full(4, float(margin))
        mask = board_region_mask(cam, board, rb, tb, margin_mm=m)
        albedo = grey_src if off is not None else None
        uv = line_centres(sig, mask, albedo=albedo)
        Xc, keep = laser_points_on_board(uv, cam, board, rb, tb, margin_mm=m)
        if len(Xc) < 10:
            where = (f"the board's sheet (its squares and the paper found beyond them, {', '.join(f'{v:.0f}' for v in m)} mm on its "
                     "x-, x+, y-, y+ sides)" if found else f"the board's squares and {float(margin):g} mm of margin (--margin)")
            full = line_centres(sig, np.ones(sig.shape[:2], bool))
            if len(full) < 10:
                why = (f"no {colour} laser line found in the image (check the laser colour, --laser-colour or laser_colour; "
                       "give the laser-off images, --laser-off or laser_off)")
            else:
                why = (f"the {colour} laser line misses {where}: only {len(Xc)} usable points there (move the board into the line"
                       + (", or pass --margin SQUARES if the paper reaches farther)" if found else ", or widen --margin)"))
            skips.add(p_on, why, "laser pose skipped")
            continue
        poses.append(LaserPose(str(p_on), (Xc - cam.tvec) @ R_wc, R_wc.T @ rotation_matrix(rb)[:, 2], uv[keep], uv[~keep], float(crms), m,
                               str(laser_off[k]) if laser_off is not None else None))
        if first_image is None:
            first_image = on
    return poses, first_image


def _reference_line(cam: Camera, reference, reference_off, size, colour: str) -> tuple[np.ndarray, np.ndarray]:
    on = read_image(reference, size, "reference image")
    off = read_image(reference_off, size, "reference laser-off image") if reference_off is not None else None
    sig = laser_signal(on, off, colour=colour, normalize=False)
    albedo = cv2.cvtColor(off, cv2.COLOR_BGR2GRAY) if off is not None else None
    uv, P = table_line_points(sig, cam, albedo=albedo)
    if len(P) < 10:
        raise InputError(f"{reference}: no laser line found on the table (fewer than 10 points)")
    return uv, P


def _line_record(pose: LaserPose) -> dict:
    P = pose.points_world
    c = P.mean(axis=0)
    _, _, vt = np.linalg.svd(P - c, full_matrices=False)
    t = (P - c) @ vt[0]
    lo, hi = np.percentile(t, [1, 99])
    return {
        "file": pose.file,
        "points": int(len(P)),
        "sheet_margins_mm": None if pose.margins_mm is None else [float(v) for v in pose.margins_mm],
        "line_world_mm": [(c + lo * vt[0]).tolist(), (c + hi * vt[0]).tolist()],
        "board_normal": (pose.board_normal / np.linalg.norm(pose.board_normal)).tolist(),
    }


def _drop_bad_views(poses: list[LaserPose], intr, used_files, outlier_floor_px: float) -> tuple[list[LaserPose], dict]:
    """Laser poses whose board is an outlier view, like the intrinsics': the same file dropped there, or corners as far off."""
    dropped_views = {str(used_files[i]): intr.drop_reasons[i] for i in intr.dropped}
    med = float(np.median(intr.per_view_rms)) if len(intr.per_view_rms) else 0.0
    limit = max(3.0 * med, outlier_floor_px)
    kept, dropped = [], {}
    for p in poses:
        same = [f for f in (p.file, p.off_file) if f is not None and f in dropped_views]
        if same:
            dropped[p.file] = f"its view {same[0]} was dropped from the intrinsics ({dropped_views[same[0]]})"
        elif p.corner_rms_px > limit:
            dropped[p.file] = (f"its board's corners reproject to {p.corner_rms_px:.3f} px RMS, above the intrinsics views' outlier limit "
                               f"max(3 x median {med:.3f} px, {outlier_floor_px:g} px) = {limit:.3f} px")
        else:
            kept.append(p)
    return kept, dropped


def _sheet_from_poses(cam, board, size, sheet_board, poses, n_given: int, reasons: dict):
    """The laser sheet (fit, outlier poses dropped, leave-one-pose-out cross-validation), or the plane of a board placed in it.

    ``reasons``: why each laser pose given but not among ``poses`` was left out (for the error when too few are left).

    Returns
    -------
    sheet : SheetFit
    scv : SheetCrossValidation or None
    poses : list of LaserPose
        Those kept.
    dropped : dict
        ``{file: reason}`` of the poses dropped as outliers of the sheet.
    """
    K, D, tvec, R_wc = cam.camera_matrix, cam.dist_coeffs, cam.tvec, cam.R
    if sheet_board is not None:
        rb, tb, _ = _board_pose_in(sheet_board, "sheet-board image", size, board, K, D)
        Rb_w = R_wc.T @ rotation_matrix(rb)
        centre_w = R_wc.T @ (tb - tvec)
        plane = Plane.from_point_normal(centre_w, Rb_w[:, 2]).oriented(1)
        return SheetFit(plane, 0.0, 0, 0, np.zeros(0, bool), 0.0), None, poses, {}
    if len(poses) < 2:
        shown = "; ".join(f"{Path(f).name}: {why}" for f, why in list(reasons.items())[:2])
        more = f" (and {len(reasons) - 2} more, in the log)" if len(reasons) > 2 else ""
        raise ParameterError("laser_on", f"laser points on only {len(poses)} of {n_given} laser pose(s), need 2: {shown}{more}")
    try:
        rej = reject_outlier_poses([p.points_world for p in poses], [p.board_normal for p in poses])
    except ParameterError as exc:  # the points came from the laser-on images
        raise ParameterError("laser_on", exc.problem) from None
    dropped = {poses[k].file: why for k, why in rej.dropped.items()}
    for f, why in dropped.items():
        logger.warning(f"{f}: {why}; laser pose dropped")
    kept = [poses[k] for k in rej.kept]
    if rej.cv is not None:
        for k in rej.cv.failed_folds:
            logger.warning(f"{kept[k].file}: without this pose the others fit no plane; the sheet rests on it alone")
    return rej.fit, rej.cv, kept, dropped


def _quality(intr, icv, views, board, used_files, skips, table_rms, sheet, sheet_board, pts_world, scv, poses, tline, dropped) -> dict:
    """``rig.json``'s quality: the fits' residuals, the cross-validations, the table-line check, what was skipped."""
    return {
        "intrinsics_rms_px": intr.rms,
        "intrinsics_views": len(intr.used),
        "intrinsics_dropped": [str(used_files[i]) for i in intr.dropped],
        "intrinsics_dropped_reasons": {str(used_files[i]): intr.drop_reasons[i] for i in intr.dropped},
        "intrinsics_std": intr.std,
        # the full covariance (fx fy cx cy k1 k2 p1 p2 k3): extract's systematic sigma moves the intrinsics along its axes
        "intrinsics_cov": intr.cov.tolist() if intr.cov is not None else None,
        "intrinsics_partial_views": int(sum(not views[i].complete(board) for i in intr.used)),
        "intrinsics_cv_median_px": icv.median_px if icv else None,
        "intrinsics_cv_p90_px": icv.p90_px if icv else None,
        "intrinsics_cv_max_px": icv.max_px if icv else None,
        "intrinsics_coverage": icv.covered_fraction if icv else None,
        "skipped": dict(skips.reasons),
        "table_rms_px": table_rms,
        "laser_plane_rms_mm": sheet.rms_mm if sheet_board is None else None,
        "laser_plane_method": "laser-line fit" if sheet_board is None else "board in the sheet",
        "laser_points": sheet.n_points,
        "laser_poses": len(pts_world),
        "laser_poses_dropped": dict(dropped),
        "laser_max_board_angle_deg": sheet.max_board_angle_deg,
        "laser_plane_cv_mm": scv.loo_rms_mm if scv else None,
        "laser_plane_error_mm": scv.error_mm if scv else None,
        "laser_plane_error_max_mm": scv.error_max_mm if scv else None,
        "laser_plane_cv_per_pose_mm": [None if not np.isfinite(v) else float(v) for v in scv.per_pose_rms_mm] if scv else None,
        "laser_plane_pose_sigma_mm": float(np.sqrt(np.nanmean(scv.per_pose_bias_mm**2))) if scv and scv.n_folds else None,
        "laser_plane_critical_poses": [poses[k].file for k in scv.failed_folds] if scv else [],
        "table_line_offset_mm": tline.offset_mm if tline else None,
        "table_line_rms_mm": tline.rms_mm if tline else None,
        "table_line_points": tline.n_points if tline else None,
    }


def _figures(fdir: Path, intr, used_files, size, obj, img_pts, fig_image, poses, sheet, icv, scv, pts_world, tline, verdict_text: str):
    """The calibration figures: the worst view's corner residuals, the laser points, both cross-validations."""
    K, D = intr.camera_matrix, intr.dist_coeffs
    worst = int(np.argmax(intr.per_view_rms))
    wi = intr.used[worst]
    wimg = read_image(used_files[wi], size)
    rep, _ = cv2.projectPoints(obj[wi], intr.rvecs[worst], intr.tvecs[worst], K, D)
    plot_corner_residuals(wimg, img_pts[wi], rep.reshape(-1, 2), fdir / "corners_worst.png", title=f"{used_files[wi].name}: {intr.per_view_rms[worst]:.3f} px RMS")
    if fig_image is not None:
        plot_laser_points(fig_image, poses[0].uv_used, fdir / "laser_points.png", uv_rejected=poses[0].uv_rejected,
                          title=f"laser points, sheet RMS {sheet.rms_mm:.3f} mm")
    if icv is not None:
        plot_intrinsics_crossval(icv, size, fdir / "intrinsics_crossval.png", verdict=verdict_text)
    if scv is not None:
        plot_sheet_crossval(scv, sheet.plane, pts_world, fdir / "sheet_crossval.png", table_line=tline, labels=[Path(p.file).name for p in poses],
                            verdict=verdict_text)


def calibrate(
    *,
    board: Board,
    intrinsics: list,
    table,
    origin_xy=(0.0, 0.0),
    yaw_deg: float = 0.0,
    laser_on: list | None = None,
    laser_off: list | None = None,
    sheet_board=None,
    laser_colour: str = "red",
    margin_fraction: float | None = DEFAULT_MARGIN_FRACTION,
    figures: str | os.PathLike | None = None,
    quiet: bool = True,
    reference=None,
    reference_off=None,
    outlier_floor_px: float = OUTLIER_FLOOR_PX,
    limits: dict | None = None,
    corner0: str | None = None,
) -> CalibrationReport:
    """Calibrate camera, world frame and laser sheet from image files, and judge the result.

    Parameters
    ----------
    board : Board or calibration.boards.CharucoBoard
    intrinsics : list of path
        Views of the board for the intrinsics (at least 6 usable; 8 or more
        to cross-check them).  ChArUco views may show part of the board.
    table : path
        The table board lying on z = 0.
    origin_xy : (float, float)
        World (x, y), mm, of the table board's corner 0.
    yaw_deg : float
        The table board's x axis from world x, degrees.
    laser_on : list of path
        Boards crossed by the laser line.
    laser_off : list of path, optional
        Laser-off images paired in sorted order with ``laser_on``.
    sheet_board : path, optional
        Instead of ``laser_on``: an image of a board placed in the sheet itself
        (its printed face aligned with the laser light); the sheet is then that
        board's plane, i.e. the direct image-to-sheet map some labs use.
    laser_colour : str
    margin_fraction : float, optional
        Where laser points are taken, relative to the outline of the board's
        outer squares, in squares.  Default None: the whole sheet of paper,
        squares and white margin, as far as it is found to reach in each
        image (:func:`calibration.sheet.sheet_margins`); a number overrides
        it (negative insets the outline: -0.1 keeps to the squares).
    figures : path, optional
        Folder for ``corners_worst.png``, ``laser_points.png``,
        ``intrinsics_crossval.png`` and ``sheet_crossval.png``.
    quiet : bool
        No progress bars.
    reference, reference_off : path, optional
        A frame of the bare table with the laser on (and off): the line seen
        there must lie where the fitted sheet meets z = 0 (``table_line_*``
        in the quality).
    outlier_floor_px : float
        An intrinsics view is dropped only above this RMS (and 3x the median).
    limits : dict, optional
        Overrides of :data:`calibration.quality.LIMITS` for the verdict.
    corner0 : str, optional
        Where the table board's corner 0 lies in the table image (``top-left``,
        ``top-right``, ``bottom-left``, ``bottom-right``): needed for a
        symmetric chessboard (odd x odd or even x even squares), checked
        against the pattern of any other.

    Notes
    -----
    Laser poses are dropped like intrinsics views (``laser_poses_dropped``
    in the quality, with the reasons): a pose whose image was dropped from
    the intrinsics, whose board's corners are as far off as such a view's,
    or that, held out, lies off the sheet of the others
    (:func:`calibration.sheet.reject_outlier_poses`); the verdict comes after.

    Returns
    -------
    CalibrationReport
    """
    if laser_colour not in LASER_COLOURS:
        raise ParameterError("laser_colour", f"must be one of {', '.join(LASER_COLOURS)}, got {laser_colour!r}")
    intrinsics = [Path(p) for p in intrinsics]
    if not laser_on and sheet_board is None:
        raise ParameterError("laser_on", "no laser images given (nor a board in the sheet)")
    laser_on = [Path(p) for p in (laser_on or [])]
    if laser_off is not None:
        laser_off = [Path(p) for p in laser_off]
        if len(laser_off) != len(laser_on):
            raise ParameterError("laser_off", f"{len(laser_off)} files but {len(laser_on)} laser-on files; they pair in sorted order")
    if reference_off is not None and reference is None:
        raise ParameterError("reference_off", "given without reference (the laser-on frame of the bare table)")
    if not intrinsics:
        raise ParameterError("intrinsics", "no images given")
    corner0 = check_corner0(board, corner0)
    skips = _Skips()
    size, views, used_files = _intrinsics_views(board, intrinsics, quiet, skips)
    if len(views) < MIN_VIEWS:
        raise ParameterError("intrinsics", f"found a usable {_board_name(board)} in only {len(views)} of {len(intrinsics)} image(s); need at least {MIN_VIEWS}")
    obj = [v.object_points(board) for v in views]
    img_pts = [v.corners for v in views]
    intr = calibrate_intrinsics(obj, img_pts, size, outlier_floor_px=outlier_floor_px)
    for i in intr.dropped:
        logger.warning(f"{used_files[i]}: {intr.drop_reasons[i]}; view dropped from the intrinsics")
    K, D = intr.camera_matrix, intr.dist_coeffs
    kept_obj = [obj[i] for i in intr.used]
    kept_img = [img_pts[i] for i in intr.used]
    try:
        icv = crossvalidate_intrinsics(kept_obj, kept_img, size)
    except ParameterError as exc:
        logger.info(f"intrinsics not cross-validated: {exc.problem}")
        icv = None
    # world frame
    r_bc, t_bc, table_rms = _board_pose_in(table, "table image", size, board, K, D, corner0=corner0, table=True)
    rvec, tvec = world_pose_from_table(r_bc, t_bc, origin_xy=origin_xy, yaw_deg=yaw_deg)
    cam = Camera(K, D, rvec, tvec, size)
    # laser sheet
    margin = None if margin_fraction is None else margin_fraction * board.square_mm
    poses, fig_image = _laser_poses(cam, board, laser_on, laser_off, size, laser_colour, margin, quiet, skips)
    poses, dropped = _drop_bad_views(poses, intr, used_files, outlier_floor_px)
    for f, why in dropped.items():
        logger.warning(f"{f}: {why}; laser pose dropped")
    reasons = {f: why for f, why in skips.reasons.items() if f in {str(p) for p in laser_on}} | dropped
    sheet, scv, poses, dropped_sheet = _sheet_from_poses(cam, board, size, sheet_board, poses, len(laser_on), reasons)
    dropped.update(dropped_sheet)
    pts_world = [p.points_world for p in poses]
    normals = [p.board_normal for p in poses]
    fig_image = read_image(poses[0].file, size) if poses and figures is not None else None
    tline = None
    if reference is not None:
        _, ref_pts = _reference_line(cam, reference, reference_off, size, laser_colour)
        tline = check_table_line(sheet.plane, ref_pts)
        if abs(tline.offset_mm) > 0.3:
            logger.warning(f"{reference}: the laser line on the table lies {tline.offset_mm:+.2f} mm from where the sheet meets z = 0")
    quality = _quality(intr, icv, views, board, used_files, skips, table_rms, sheet, sheet_board, pts_world, scv, poses, tline, dropped)
    quality.update(sensitivity(cam, sheet.plane))  # the set-up's, not the calibration's: mm of height per pixel, ray angle
    quality = {k: _finite_or_none(v) for k, v in quality.items()}
    quality["sensitivity_warnings"] = sensitivity_warnings(quality)
    for text in quality["sensitivity_warnings"]:
        logger.warning(f"set-up sensitivity: {text}")
    level, reason, _ = verdict(quality, limits=limits)
    quality["verdict"] = level
    quality["verdict_reason"] = reason
    (logger.warning if level == "redo" else logger.info)(f"calibration verdict: {level} ({reason})")
    extra = {
        "world_frame": {"origin_xy": [float(origin_xy[0]), float(origin_xy[1])], "yaw_deg": float(yaw_deg),
                        **({"corner0": str(corner0)} if corner0 is not None else {})},
        "board_detail": board_to_dict(board),
        "laser_pose_lines": [_line_record(p) for p in poses],
    }
    rig = Rig(cam, sheet.plane, laser_colour, board, quality, extra)
    if figures is not None:
        _figures(Path(figures), intr, used_files, size, obj, img_pts, fig_image, poses, sheet, icv, scv, pts_world, tline,
                 f"{level}: {reason}")
        hpx, ang = quality.get("height_mm_per_px_median"), quality.get("ray_sheet_angle_deg_min")
        plot_sensitivity(cam, sheet.plane, Path(figures) / "sensitivity.png",
                         title=None if hpx is None else f"sensitivity: {hpx:.2f} mm of height per pixel (median), rays at {ang:.0f}° or more to the sheet")
    return CalibrationReport(
        rig, intr, [str(p) for p in used_files], skips.files, table_rms, sheet, [p.uv_used for p in poses], [p.file for p in poses], pts_world,
        skip_reasons=dict(skips.reasons), intrinsics_cv=icv, sheet_cv=scv, table_line=tline, verdict=level, verdict_reason=reason, laser_normals=normals,
    )


def check_rig(rig: Rig, images: list, *, table=None, origin_xy=None, yaw_deg=None) -> list[dict]:
    """Reprojection errors of fresh board images under an existing rig.

    For every image the board's pose is solved with the rig's intrinsics and
    the RMS reported (``pose_rms_px``: a changed focus or lens shows up).  For
    ``table`` (an image of the table board at the rig's world origin), the
    board is projected through the stored world frame (``world_rms_px``): a
    bumped camera shows up there.

    Returns
    -------
    list of dict
        One per image: ``file``, ``found``, ``pose_rms_px`` and for the table ``world_rms_px``.
    """
    board = board_of_rig(rig)
    cam = rig.camera
    wf = rig.extra.get("world_frame", {})
    ox = origin_xy if origin_xy is not None else wf.get("origin_xy", (0.0, 0.0))
    yw = yaw_deg if yaw_deg is not None else wf.get("yaw_deg", 0.0)
    out = []
    items = [(Path(p), False) for p in images] + ([(Path(table), True)] if table is not None else [])
    for p, is_table in items:
        img = read_image(p, cam.image_size)
        v = find_board(img, board)
        row: dict = {"file": str(p), "found": v is not None}
        if v is not None:
            _, _, rms = board_pose(v.corners, board, cam.camera_matrix, cam.dist_coeffs, ids=v.ids)
            row["pose_rms_px"] = rms
            if is_table:
                v = orient_corner0(v, board, wf.get("corner0"))
                a = np.deg2rad(yw)
                Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
                Xw = v.object_points(board) @ Rz.T + np.array([ox[0], ox[1], 0.0])
                uv = project_points(cam, Xw)
                row["world_rms_px"] = float(np.sqrt(np.mean(np.sum((uv - v.corners) ** 2, axis=1))))
        else:
            logger.warning(f"{p}: {_not_found(board)}")
        out.append(row)
    return out


def _provisional_sheet(points: np.ndarray) -> Plane:
    """A vertical plane through one pose's line (the usual sheet), until two poses give the real one."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    n = np.cross(vt[0], [0.0, 0.0, 1.0])
    if np.linalg.norm(n) < 1e-6:
        n = np.array([0.0, 1.0, 0.0])
    return Plane.from_point_normal(c, n).oriented(1)


def plan_calibration(
    *,
    board: Board | None = None,
    rig: Rig | None = None,
    intrinsics: list | None = None,
    table=None,
    origin_xy=(0.0, 0.0),
    yaw_deg: float = 0.0,
    laser_on: list | None = None,
    laser_off: list | None = None,
    laser_colour: str | None = None,
    margin_fraction: float | None = DEFAULT_MARGIN_FRACTION,
    height_range: tuple[float, float] = (0.0, 100.0),
    target_mm: float = 0.05,
    quiet: bool = True,
    corner0: str | None = None,
) -> tuple[SheetPlan, list[str]]:
    """Which laser poses are still missing: from a rig (camera and sheet) and/or the current views.

    Parameters
    ----------
    board : Board, optional
        Default: the rig's.
    rig : Rig, optional
        Camera, sheet, and the poses it was calibrated from (``laser_pose_lines``).
    intrinsics, table, origin_xy, yaw_deg :
        Without a rig: the camera and world frame from these views (as :func:`calibrate`).
    laser_on, laser_off : list of path, optional
        The laser poses shot so far (added to the rig's).
    height_range : (float, float)
        Heights, mm, the sheet must measure.
    target_mm : float
        Predicted sheet error to reach.

    Returns
    -------
    plan : SheetPlan
    notes : list of str
        How the camera and the sheet were obtained.
    """
    notes: list[str] = []
    skips = _Skips()
    lines: list[PoseLine] = []
    if rig is not None:
        board = board or board_of_rig(rig)
        cam = rig.camera
        sheet = rig.laser_plane
        colour = laser_colour or rig.laser_colour
        notes.append("camera and sheet from the rig")
        recorded = rig.extra.get("laser_pose_lines") or []
        for k, rec in enumerate(recorded):
            ends = np.asarray(rec["line_world_mm"], float)
            lines.append(pose_line(ends, rec["board_normal"], sheet, cam.centre, label=Path(rec.get("file", f"pose {k + 1}")).name))
        sigma = rig.quality.get("laser_plane_pose_sigma_mm")
    else:
        if board is None or not intrinsics or table is None:
            raise ParameterError("rig", "give a rig, or the intrinsics views, the table image and the board")
        size, views, _ = _intrinsics_views(board, [Path(p) for p in intrinsics], quiet, skips)
        if len(views) < MIN_VIEWS:
            raise ParameterError("intrinsics", f"found a usable {_board_name(board)} in only {len(views)} of {len(intrinsics)} image(s); need at least {MIN_VIEWS}")
        intr = calibrate_intrinsics([v.object_points(board) for v in views], [v.corners for v in views], size)
        r_bc, t_bc, _ = _board_pose_in(table, "table image", size, board, intr.camera_matrix, intr.dist_coeffs, corner0=corner0, table=True)
        rvec, tvec = world_pose_from_table(r_bc, t_bc, origin_xy=origin_xy, yaw_deg=yaw_deg)
        cam = Camera(intr.camera_matrix, intr.dist_coeffs, rvec, tvec, size)
        sheet = None
        colour = laser_colour or "red"
        sigma = None
        notes.append(f"camera from {len(views)} views")
    new: list[LaserPose] = []
    if laser_on:
        laser_on = [Path(p) for p in laser_on]
        laser_off = [Path(p) for p in laser_off] if laser_off else None
        if laser_off is not None and len(laser_off) != len(laser_on):
            raise ParameterError("laser_off", f"{len(laser_off)} files but {len(laser_on)} laser-on files; they pair in sorted order")
        margin = None if margin_fraction is None else margin_fraction * board.square_mm
        new, _ = _laser_poses(cam, board, laser_on, laser_off, cam.image_size, colour, margin, quiet, skips)
    if sheet is None:
        if len(new) >= 2:
            try:
                fit = fit_sheet([p.points_world for p in new], [p.board_normal for p in new])
                sheet = fit.plane
                notes.append(f"sheet fitted to the {len(new)} poses so far")
                if len(new) >= 3:
                    scv = crossvalidate_sheet([p.points_world for p in new], [p.board_normal for p in new], fit=fit)
                    if scv.n_folds >= 2:
                        sigma = float(np.sqrt(np.nanmean(scv.per_pose_bias_mm**2)))
            except ParameterError as exc:
                notes.append(f"no sheet from the poses so far ({exc.problem})")
        if sheet is None and new:
            sheet = _provisional_sheet(new[0].points_world)
            notes.append("sheet provisional: a vertical plane through the first pose's line")
        if sheet is None:
            raise ParameterError("laser_on", "no laser pose found: shoot at least one board crossed by the laser, or give a rig")
    for p in new:
        lines.append(pose_line(p.points_world, p.board_normal, sheet, cam.centre, label=Path(p.file).name))
    for f, why in skips.reasons.items():
        notes.append(f"{f}: {why}")
    plan = plan_sheet_poses(sheet, lines, height_range=height_range, sigma_mm=sigma, target_mm=target_mm)
    return plan, notes
