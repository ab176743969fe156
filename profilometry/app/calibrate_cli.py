"""``profilometry calibrate``: the thin command-line layer over :func:`calibration.driver.calibrate`."""

from __future__ import annotations

import argparse
import sys

from calibration.driver import calibrate, check_rig, expand_paths
from profilometry.core.colours import LASER_COLOURS
from profilometry.core.errors import InputError
from profilometry.core.rig import Board
from profilometry.io.rig import load_rig, save_rig

__all__ = ["add_arguments", "run", "FLAGS"]

#: Parameters of calibration.driver whose option has another name (the others: see profilometry.app.cli).
FLAGS = {"origin_xy": "--origin", "margin_fraction": "--margin", "square_mm": "--square"}


def _pair(text: str, option: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"{option}: expected X,Y in mm such as 30,175, got {text!r}") from None
    return a, b


PATHS = {"inputs": ["intrinsics", "table", "laser_on", "laser_off", "sheet_board", "check", "images"], "outputs": ["output"],
         "output_folders": ["figures"]}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``profilometry calibrate`` (SPEC.md section 7)."""
    parser.add_argument("--board", default="9x6", help="inner corners COLSxROWS (default 9x6)")
    parser.add_argument("--square", type=float, default=25.0, help="square size, mm (default 25)")
    parser.add_argument("--intrinsics", nargs="+", metavar="GLOB", help="views of the board for the intrinsics (files or quoted globs)")
    parser.add_argument("--table", metavar="IMAGE", help="the table board lying on z = 0 (world frame)")
    parser.add_argument("--origin", default="0,0", metavar="X,Y", help="world x,y in mm of the table board's corner 0")
    parser.add_argument("--yaw", type=float, default=0.0, metavar="DEG", help="table board x axis from world x, degrees")
    parser.add_argument("--laser-on", nargs="+", metavar="GLOB", help="boards crossed by the laser line")
    parser.add_argument("--laser-off", nargs="+", metavar="GLOB", help="the same poses with the laser off (paired in sorted order)")
    parser.add_argument("--sheet-board", metavar="IMAGE", help="instead of --laser-on: a board placed in the laser sheet itself")
    parser.add_argument("--laser-colour", "--laser-color", default="red", choices=LASER_COLOURS)
    parser.add_argument("--margin", type=float, default=0.25, metavar="SQUARES", help="paper beyond the outer squares trusted as board plane, in squares (default 0.25)")
    parser.add_argument("--figures", metavar="DIR", help="write corners_worst.png and laser_points.png here")
    parser.add_argument("-o", "--output", metavar="RIG", help="rig.json to write")
    parser.add_argument("--check", metavar="RIG", help="check an existing rig.json against fresh board images instead")
    parser.add_argument("images", nargs="*", help="with --check: board images to check")


def run(args: argparse.Namespace) -> int:
    """Run ``profilometry calibrate``; returns the exit status."""
    if args.check:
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
    if args.images:
        raise InputError(f"unexpected argument {args.images[0]!r} (images go with --check)")
    for opt, val in (("--intrinsics", args.intrinsics), ("--table", args.table), ("--laser-on", args.laser_on or args.sheet_board), ("-o", args.output)):
        if not val:
            raise InputError(f"{opt}: required")
    board = Board.parse(args.board, args.square)
    rep = calibrate(
        board=board,
        intrinsics=expand_paths(args.intrinsics, "intrinsics"),
        table=expand_paths([args.table], "table")[0],
        origin_xy=_pair(args.origin, "--origin"),
        yaw_deg=args.yaw,
        laser_on=expand_paths(args.laser_on, "laser_on") if args.laser_on else None,
        sheet_board=expand_paths([args.sheet_board], "sheet_board")[0] if args.sheet_board else None,
        laser_off=expand_paths(args.laser_off, "laser_off") if args.laser_off else None,
        laser_colour=args.laser_colour,
        margin_fraction=args.margin,
        figures=args.figures,
        quiet=args.quiet,
    )
    save_rig(rep.rig, args.output)
    if not args.quiet:
        q = rep.rig.quality
        print(
            f"{args.output}: intrinsics {q['intrinsics_rms_px']:.3f} px RMS over {q['intrinsics_views']} views; "
            f"table {q['table_rms_px']:.3f} px; laser sheet "
            + (f"{q['laser_plane_rms_mm']:.3f} mm RMS over {q['laser_points']} points" if q["laser_plane_rms_mm"] is not None else "from the board in the sheet"),
            file=sys.stderr,
        )
    return 0
