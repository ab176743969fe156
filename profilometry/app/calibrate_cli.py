"""``profilometry calibrate``: the thin command-line layer over :func:`calibration.driver.calibrate`.

Three modes: calibrate (the default; writes ``-o rig.json``), ``--check RIG``
(fresh board images against a rig) and ``--plan`` (which laser poses are
still missing, from ``--rig RIG`` and/or the views shot so far).
"""

from __future__ import annotations

import argparse
import sys

from calibration.boards import parse_board
from calibration.driver import calibrate, check_rig, expand_paths, plan_calibration
from calibration.intrinsics import OUTLIER_FLOOR_PX
from calibration.sheet import DEFAULT_MARGIN_FRACTION
from profilometry.core.colours import LASER_COLOURS
from profilometry.core.errors import InputError
from profilometry.io.rig import load_rig, save_rig

__all__ = ["add_arguments", "run", "FLAGS"]

#: Parameters of calibration.driver whose option has another name (the others: see profilometry.app.cli).
FLAGS = {
    "origin_xy": "--origin",
    "margin_fraction": "--margin",
    "square_mm": "--square",
    "marker_mm": "--marker",
    "dictionary": "--board",
    "outlier_floor_px": "--outlier-floor",
    "height_range": "--heights",
    "target_mm": "--target",
}


def _pair(text: str, option: str, example: str = "30,175") -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"{option}: expected two numbers in mm such as {example}, got {text!r}") from None
    return a, b


PATHS = {"inputs": ["intrinsics", "table", "laser_on", "laser_off", "sheet_board", "check", "images"], "outputs": ["output"],
         "output_folders": ["figures"]}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``profilometry calibrate`` (docs/spec.md §7)."""
    parser.add_argument(
        "--board", default="9x6",
        help="inner corners COLSxROWS of a chessboard (default 9x6), or charuco:COLSxROWS[:DICT] for a ChArUco board "
             "(OpenCV's CharucoBoard((COLS+1, ROWS+1), ...), default dictionary DICT_5X5_100)",
    )
    parser.add_argument("--square", type=float, default=25.0, help="square size, mm (default 25)")
    parser.add_argument("--marker", type=float, metavar="MM", help="ChArUco marker side, mm (default 0.75 squares)")
    parser.add_argument("--intrinsics", nargs="+", metavar="GLOB", help="views of the board for the intrinsics (files or quoted globs)")
    parser.add_argument("--table", metavar="IMAGE", help="the table board lying on z = 0 (world frame)")
    parser.add_argument("--origin", default="0,0", metavar="X,Y", help="world x,y in mm of the table board's corner 0")
    parser.add_argument("--corner0", metavar="CORNER",
                        help="where the table board's corner 0 lies in the table image: top-left, top-right, bottom-left or bottom-right "
                             "(needed for a chessboard with odd x odd or even x even squares, which has no unique corner 0)")
    parser.add_argument("--yaw", type=float, default=0.0, metavar="DEG", help="table board x axis from world x, degrees")
    parser.add_argument("--laser-on", nargs="+", metavar="GLOB", help="boards crossed by the laser line")
    parser.add_argument("--laser-off", nargs="+", metavar="GLOB", help="the same poses with the laser off (paired in sorted order)")
    parser.add_argument("--sheet-board", metavar="IMAGE", help="instead of --laser-on: a board placed in the laser sheet itself")
    parser.add_argument("--reference", metavar="IMAGE", help="the bare table with the laser on: the sheet must meet z = 0 on the line seen there")
    parser.add_argument("--reference-off", metavar="IMAGE", help="the same frame with the laser off (optional)")
    parser.add_argument("--laser-colour", "--laser-color", default=None, choices=LASER_COLOURS, help="default red (with --plan --rig: the rig's)")
    parser.add_argument(
        "--margin", type=float, default=DEFAULT_MARGIN_FRACTION, metavar="SQUARES",
        help="where laser points are taken, from the outline of the outer squares, in squares (default: the whole sheet, squares "
             "and white margin, as far as the paper is found to reach in each image); negative insets (-0.1: the squares only), "
             "positive trusts that much printed margin",
    )
    parser.add_argument("--outlier-floor", type=float, default=OUTLIER_FLOOR_PX, metavar="PX",
                        help=f"drop an intrinsics view only above this RMS as well as 3x the median (default {OUTLIER_FLOOR_PX:g})")
    parser.add_argument("--figures", metavar="DIR", help="write corners_worst.png, laser_points.png, intrinsics_crossval.png, sheet_crossval.png here")
    parser.add_argument("-o", "--output", metavar="RIG", help="rig.json to write")
    parser.add_argument("--check", metavar="RIG", help="check an existing rig.json against fresh board images instead")
    parser.add_argument("--plan", action="store_true", help="print which laser poses are still missing (from --rig and/or the views so far) instead")
    parser.add_argument("--rig", metavar="RIG", help="with --plan: the camera, sheet and poses of an existing calibration")
    parser.add_argument("--heights", default="0,100", metavar="Z0,Z1", help="with --plan: heights in mm the sheet must measure (default 0,100)")
    parser.add_argument("--target", type=float, default=0.05, metavar="MM", help="with --plan: predicted sheet error to reach, mm (default 0.05)")
    parser.add_argument("images", nargs="*", help="with --check: board images to check")


def _board(args):
    return parse_board(args.board, args.square, args.marker)


def _run_check(args) -> int:
    rig = load_rig(args.check)
    images = expand_paths(args.images, "images") if args.images else []
    table = expand_paths([args.table], "table")[0] if args.table else None
    if not images and table is None:
        raise InputError("--check: give board images to check (and/or --table IMAGE)")
    origin = _pair(args.origin, "--origin") if args.origin != "0,0" else None
    rows = check_rig(rig, images, table=table, origin_xy=origin, yaw_deg=args.yaw if args.yaw else None)
    for r in rows:
        if not r["found"]:
            print(f"{r['file']}: no board found")
            continue
        line = f"{r['file']}: pose reprojection RMS {r['pose_rms_px']:.3f} px"
        if "world_rms_px" in r:
            line += f"; against the rig's world frame {r['world_rms_px']:.3f} px"
            if r["world_rms_px"] > 1.0:
                line += " (the camera or the board has moved: recalibrate the world frame)"
        print(line)
    return 0


def _run_plan(args) -> int:
    rig = load_rig(args.rig) if args.rig else None
    if rig is None and not (args.intrinsics and args.table):
        raise InputError("--plan: give --rig RIG, or --intrinsics and --table (and the --laser-on views shot so far)")
    plan, notes = plan_calibration(
        board=_board(args) if (rig is None or args.board != "9x6" or args.marker is not None) else None,
        rig=rig,
        intrinsics=expand_paths(args.intrinsics, "intrinsics") if args.intrinsics and rig is None else None,
        table=expand_paths([args.table], "table")[0] if args.table and rig is None else None,
        origin_xy=_pair(args.origin, "--origin"),
        yaw_deg=args.yaw,
        laser_on=expand_paths(args.laser_on, "laser_on") if args.laser_on else None,
        laser_off=expand_paths(args.laser_off, "laser_off") if args.laser_off else None,
        laser_colour=args.laser_colour,
        margin_fraction=args.margin,
        height_range=_pair(args.heights, "--heights", "0,100"),
        target_mm=args.target,
        quiet=args.quiet,
        corner0=args.corner0,
    )
    for n in notes:
        print(f"# {n}")
    print(plan.report())
    return 0


def run(args: argparse.Namespace) -> int:
    """Run ``profilometry calibrate``; returns the exit status."""
    if args.check:
        return _run_check(args)
    if args.images:
        raise InputError(f"unexpected argument {args.images[0]!r} (images go with --check)")
    if args.plan:
        return _run_plan(args)
    if args.rig:
        raise InputError("--rig: goes with --plan (use --check RIG to check a rig)")
    for opt, val in (("--intrinsics", args.intrinsics), ("--table", args.table), ("--laser-on", args.laser_on or args.sheet_board), ("-o", args.output)):
        if not val:
            raise InputError(f"{opt}: required")
    board = _board(args)
    rep = calibrate(
        board=board,
        intrinsics=expand_paths(args.intrinsics, "intrinsics"),
        table=expand_paths([args.table], "table")[0],
        origin_xy=_pair(args.origin, "--origin"),
        yaw_deg=args.yaw,
        laser_on=expand_paths(args.laser_on, "laser_on") if args.laser_on else None,
        sheet_board=expand_paths([args.sheet_board], "sheet_board")[0] if args.sheet_board else None,
        laser_off=expand_paths(args.laser_off, "laser_off") if args.laser_off else None,
        laser_colour=args.laser_colour or "red",
        margin_fraction=args.margin,
        figures=args.figures,
        quiet=args.quiet,
        reference=expand_paths([args.reference], "reference")[0] if args.reference else None,
        reference_off=expand_paths([args.reference_off], "reference_off")[0] if args.reference_off else None,
        outlier_floor_px=args.outlier_floor,
        corner0=args.corner0,
    )
    save_rig(rep.rig, args.output)
    if not args.quiet:
        q = rep.rig.quality
        sheet = (f"{q['laser_plane_rms_mm']:.3f} mm RMS over {q['laser_points']} points" if q["laser_plane_rms_mm"] is not None else "from the board in the sheet")
        if q.get("laser_plane_error_mm") is not None:
            sheet += f", cross-validated error {q['laser_plane_error_mm']:.3f} mm"
        print(
            f"{args.output}: intrinsics {q['intrinsics_rms_px']:.3f} px RMS over {q['intrinsics_views']} views"
            + (f" (halves agree to {q['intrinsics_cv_p90_px']:.3f} px, {100 * q['intrinsics_coverage']:.0f}% covered)" if q.get("intrinsics_cv_p90_px") is not None else "")
            + f"; table {q['table_rms_px']:.3f} px; laser sheet {sheet}"
            + (f"; {q['height_mm_per_px_median']:.2f} mm of height per pixel, camera rays at {q['ray_sheet_angle_deg_min']:.0f} deg or more "
               "to the sheet" if q.get("height_mm_per_px_median") is not None and q.get("ray_sheet_angle_deg_min") is not None else ""),
            file=sys.stderr,
        )  # the verdict line comes from calibration.driver's log
    return 0
