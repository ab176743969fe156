"""``profilometry master-curve``: scaled perpendicular profiles, mean and std band, theta_M -> master.h5."""

from __future__ import annotations

import argparse
import sys

from profilometry.analysis.master import depth_series, master_curve
from profilometry.core.errors import InputError
from profilometry.io.master import write_master
from profilometry.io.profiles import read_profiles
from profilometry.plots.figures import plot_depth_series, plot_master_curve

__all__ = ["add_arguments", "run"]


PATHS = {"inputs": ["profiles"], "outputs": ["output", "plot", "series_plot"], "figures": ["plot", "series_plot"]}
#: The result and its figures appear together, or none of them (app.cli, core.files.all_or_nothing).
ALL_OR_NOTHING = True
#: ``ps`` (the profile set) is read from the file given as ``profiles``: its errors name that file.
FILES = {"ps": "profiles"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``master-curve`` (docs/spec.md §7)."""
    parser.add_argument("profiles", help="profiles.h5 written by 'profilometry extract'")
    parser.add_argument("--start", type=float, default=None, metavar="T",
                        help="time of the first profile, s (default: the automatic quasi-steady window)")
    parser.add_argument("--count", type=int, default=None, metavar="N", help="number of profiles (default: all, or 15 with the automatic window)")
    parser.add_argument("--every", type=float, default=None, metavar="DT",
                        help="spacing of the profiles, s (default: every frame, or 0.2/Omega with the automatic window)")
    parser.add_argument("--y", type=float, default=None, metavar="Y", dest="y0",
                        help="lateral position of the profiles to use, mm (default: where the laser was held longest)")
    parser.add_argument("--ds", type=float, default=0.005, help="step of the x/H grid (default 0.005)")
    parser.add_argument("--plot", default=None, metavar="PNG", help="figure of the scaled profiles and master curve")
    parser.add_argument("--series-plot", default=None, metavar="PNG", help="figure of H(y0, t) with the switch RA -> SLS")
    parser.add_argument("-o", "--output", required=True, metavar="master.h5", help="output file")


def run(args: argparse.Namespace) -> int:
    """Run ``master-curve``; returns the exit status."""

    if args.start is not None and not (args.start == args.start):
        raise InputError("--start: not a number")
    ps = read_profiles(args.profiles)
    if len(ps.time) == 0:
        raise InputError(f"{args.profiles}: no profiles in the file")
    if args.start is not None and args.start > float(ps.time.max()):
        raise InputError(f"--start: {args.start:g} s is beyond the last profile in {args.profiles} (t = {ps.time.max():g} s)")
    mc = master_curve(ps, start=args.start, count=args.count, every=args.every, y0=args.y0, ds=args.ds)
    mc.attrs["source"] = str(args.profiles)
    write_master(args.output, mc)
    if args.plot:

        plot_master_curve(mc, args.plot)
    if args.series_plot:

        plot_depth_series(depth_series(ps, y0=args.y0), args.series_plot)
    if not args.quiet:
        a = mc.attrs
        fr = f", Fr = {a['froude']:.3g}" if "froude" in a else ""
        print(
            f"master curve of {len(mc.H)} profiles ({a['selection']} window {a['window_start_s']:g}-{a['window_end_s']:g} s):"
            f" theta_M = {a['theta_M_deg']:.2f} deg, s_tip = {a['s_tip']:.3f}{fr} -> {args.output}",
            file=sys.stderr,
        )
    return 0
