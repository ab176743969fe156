"""``calibrate``: images in, a :class:`~profilometry.core.rig.Rig` out; and ``check_rig``.

The only module of the package that reads image files.
"""

from __future__ import annotations

import glob
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calibration.corners import find_corners
from calibration.figures import plot_corner_residuals, plot_laser_points
from calibration.intrinsics import MIN_VIEWS, calibrate_intrinsics
from calibration.sheet import SheetFit, board_region_mask, fit_sheet, laser_points_on_board, laser_signal, line_centres
from calibration.world import board_pose, world_pose_from_table
from profilometry.core.colours import LASER_COLOURS
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import progress, require_file
from profilometry.core.geometry import Camera, Plane, project_points, rotation_matrix
from profilometry.core.rig import Board, Rig

__all__ = ["calibrate", "check_rig", "expand_paths", "read_image", "CalibrationReport"]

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


@dataclass
class CalibrationReport:
    """Everything :func:`calibrate` measured, besides the rig itself."""

    rig: Rig
    intrinsics: object
    intrinsics_files: list
    skipped: list
    table_rms_px: float
    sheet: object
    laser_uv: list
    laser_files: list
    laser_points_world: list


def _corners_or_warn(img, board, path, skipped) -> np.ndarray | None:
    c = find_corners(img, board)
    if c is None:
        logger.warning(f"{path}: no whole {board.cols}x{board.rows} board found (missing or partly out of view); skipped")
        skipped.append(str(path))
    return c


def _board_pose_in(path, what: str, size, board: Board, K, D):
    """The pose (rvec, tvec, corner RMS px) of the whole board in one image; its absence is an error."""
    path = Path(path)
    corners = find_corners(read_image(path, size, what), board)
    if corners is None:
        raise InputError(f"{path}: no whole {board.cols}x{board.rows} board found in the {what}")
    return board_pose(corners, board, K, D)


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
    margin_fraction: float = 0.25,
    figures: str | os.PathLike | None = None,
    quiet: bool = True,
) -> CalibrationReport:
    """Calibrate camera, world frame and laser sheet from image files.

    Parameters
    ----------
    board : Board
    intrinsics : list of path
        Views of the board for the intrinsics (at least 6 usable).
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
    margin_fraction : float
        Part of the paper beyond the outer squares, in squares, trusted to be
        on the board plane (keep it below the real margin).
    figures : path, optional
        Folder for ``corners_worst.png`` and ``laser_points.png``.
    quiet : bool
        No progress bars.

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
    if not intrinsics:
        raise ParameterError("intrinsics", "no images given")
    first = read_image(intrinsics[0], what="intrinsics image")
    size = (first.shape[1], first.shape[0])
    skipped: list[str] = []
    obj, img_pts, used_files = [], [], []
    for p in progress(intrinsics, desc="corners", quiet=quiet, unit="view"):
        im = first if p == intrinsics[0] else read_image(p, size, "intrinsics image")
        c = _corners_or_warn(im, board, p, skipped)
        if c is not None:
            obj.append(board.object_points())
            img_pts.append(c)
            used_files.append(p)
    if len(img_pts) < MIN_VIEWS:
        raise ParameterError("intrinsics", f"found a usable {board.cols}x{board.rows} board in only {len(img_pts)} of {len(intrinsics)} image(s); need at least {MIN_VIEWS}")
    intr = calibrate_intrinsics(obj, img_pts, size)
    for i in intr.dropped:
        logger.warning(f"{used_files[i]}: reprojection error far above the median; view dropped from the intrinsics")
    K, D = intr.camera_matrix, intr.dist_coeffs
    # world frame
    r_bc, t_bc, table_rms = _board_pose_in(table, "table image", size, board, K, D)
    rvec, tvec = world_pose_from_table(r_bc, t_bc, origin_xy=origin_xy, yaw_deg=yaw_deg)
    cam = Camera(K, D, rvec, tvec, size)
    R_wc = cam.R
    # laser sheet
    pts_world, normals, laser_uv, laser_used_files = [], [], [], []
    margin = margin_fraction * board.square_mm
    fig_pose = None
    for k, p_on in enumerate(progress(laser_on, desc="laser", quiet=quiet, unit="pose")):
        on = read_image(p_on, size, "laser-on image")
        off = read_image(laser_off[k], size, "laser-off image") if laser_off is not None else None
        src = off if off is not None else on
        c = find_corners(src, board)
        if c is None:
            logger.warning(f"{laser_off[k] if off is not None else p_on}: no whole board found; laser pose skipped")
            skipped.append(str(p_on))
            continue
        rb, tb, _ = board_pose(c, board, K, D)
        # the raw laser-on minus laser-off difference; cross-sections where a square's
        # edge runs through the stripe are rejected using the laser-off image
        sig = laser_signal(on, off, colour=laser_colour, normalize=False)
        mask = board_region_mask(cam, board, rb, tb, margin_mm=margin)
        albedo = cv2.cvtColor(off, cv2.COLOR_BGR2GRAY) if off is not None else None
        uv = line_centres(sig, mask, albedo=albedo)
        Xc, keep = laser_points_on_board(uv, cam, board, rb, tb, margin_mm=margin)
        if len(Xc) < 10:
            logger.warning(f"{p_on}: fewer than 10 usable laser-line points on the board (no line, or it runs along square edges); laser pose skipped")
            skipped.append(str(p_on))
            continue
        pts_world.append((Xc - tvec) @ R_wc)
        normals.append(R_wc.T @ rotation_matrix(rb)[:, 2])
        laser_uv.append(uv[keep])
        laser_used_files.append(p_on)
        if fig_pose is None:
            fig_pose = (on, uv[keep], uv[~keep])
    if sheet_board is not None:
        rb, tb, _ = _board_pose_in(sheet_board, "sheet-board image", size, board, K, D)
        Rb_w = R_wc.T @ rotation_matrix(rb)
        centre_w = R_wc.T @ (tb - tvec)
        plane = Plane.from_point_normal(centre_w, Rb_w[:, 2]).oriented(1)
        sheet = SheetFit(plane, 0.0, 0, 0, np.zeros(0, bool), 0.0)
    else:
        try:
            sheet = fit_sheet(pts_world, normals)
        except ParameterError as exc:  # the points came from the laser-on images
            raise ParameterError("laser_on", exc.problem) from None
    quality = {
        "intrinsics_rms_px": intr.rms,
        "intrinsics_views": len(intr.used),
        "intrinsics_dropped": [str(used_files[i]) for i in intr.dropped],
        "intrinsics_std": intr.std,
        "table_rms_px": table_rms,
        "laser_plane_rms_mm": sheet.rms_mm if sheet_board is None else None,
        "laser_plane_method": "laser-line fit" if sheet_board is None else "board in the sheet",
        "laser_points": sheet.n_points,
        "laser_poses": len(pts_world),
        "laser_max_board_angle_deg": sheet.max_board_angle_deg,
    }
    extra = {"world_frame": {"origin_xy": [float(origin_xy[0]), float(origin_xy[1])], "yaw_deg": float(yaw_deg)}}
    rig = Rig(cam, sheet.plane, laser_colour, board, quality, extra)
    if figures is not None:

        fdir = Path(figures)
        worst = int(np.argmax(intr.per_view_rms))
        wi = intr.used[worst]
        wimg = read_image(used_files[wi], size)
        rep, _ = cv2.projectPoints(board.object_points(), intr.rvecs[worst], intr.tvecs[worst], K, D)
        plot_corner_residuals(wimg, img_pts[wi], rep.reshape(-1, 2), fdir / "corners_worst.png", title=f"{used_files[wi].name}: {intr.per_view_rms[worst]:.3f} px RMS")
        if fig_pose is not None:
            plot_laser_points(fig_pose[0], fig_pose[1], fdir / "laser_points.png", uv_rejected=fig_pose[2], title=f"laser points, sheet RMS {sheet.rms_mm:.3f} mm")
    return CalibrationReport(rig, intr, [str(p) for p in used_files], skipped, table_rms, sheet, laser_uv, [str(p) for p in laser_used_files], pts_world)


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
    board = rig.board
    cam = rig.camera
    wf = rig.extra.get("world_frame", {})
    ox = origin_xy if origin_xy is not None else wf.get("origin_xy", (0.0, 0.0))
    yw = yaw_deg if yaw_deg is not None else wf.get("yaw_deg", 0.0)
    out = []
    items = [(Path(p), False) for p in images] + ([(Path(table), True)] if table is not None else [])
    for p, is_table in items:
        img = read_image(p, cam.image_size)
        c = find_corners(img, board)
        row: dict = {"file": str(p), "found": c is not None}
        if c is not None:
            _, _, rms = board_pose(c, board, cam.camera_matrix, cam.dist_coeffs)
            row["pose_rms_px"] = rms
            if is_table:
                a = np.deg2rad(yw)
                Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
                Xw = board.object_points() @ Rz.T + np.array([ox[0], ox[1], 0.0])
                uv = project_points(cam, Xw)
                row["world_rms_px"] = float(np.sqrt(np.mean(np.sum((uv - c) ** 2, axis=1))))
        else:
            logger.warning(f"{p}: no whole board found")
        out.append(row)
    return out

