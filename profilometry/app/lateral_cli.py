"""``profilometry lateral``: lateral profiles H(y, t) from traverse sweeps and edge tracks -> lateral.h5."""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from profilometry.analysis.lateral import lateral_profiles
from profilometry.core.errors import InputError
from profilometry.io.lateral import write_lateral
from profilometry.io.master import read_master
from profilometry.io.profiles import read_profiles
from profilometry.plots.figures import plot_edge_tracks, plot_lateral

__all__ = ["add_arguments", "run"]


PATHS = {"inputs": ["profiles", "master"], "outputs": ["output", "plot", "tracks"], "figures": ["plot", "tracks"]}
#: The result and its figures appear together, or none of them (app.cli, core.files.all_or_nothing).
ALL_OR_NOTHING = True
#: ``ps`` (the profile set) is read from the file given as ``profiles``: its errors name that file.
FILES = {"ps": "profiles"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``lateral`` (docs/spec.md §7)."""
    parser.add_argument("profiles", help="profiles.h5 whose frames sweep along y (a traverse)")
    parser.add_argument("--edge", type=float, default=1.0, metavar="MM", help="edge threshold on H, mm (default 1.0)")
    parser.add_argument("--dy", type=float, default=None, metavar="MM", help="step of the y grid, mm (default: the traverse's median step)")
    parser.add_argument("--mu", type=float, default=None, help="perpendicular slope for H0, t0, C (default tan(theta_M) of --master or of table 1)")
    parser.add_argument("--master", default=None, metavar="master.h5", help="take mu = tan(theta_M) from this master curve")
    parser.add_argument("--y0", type=float, default=None, metavar="MM", help="where the pile hit the blade, mm (default: y0_mm or r0_mm of the file)")
    parser.add_argument("--plot", default=None, metavar="PNG", help="figure of the lateral profiles")
    parser.add_argument("--tracks", default=None, metavar="PNG", help="figure of the edge tracks against Omega t and t/t0")
    parser.add_argument("-o", "--output", required=True, metavar="lateral.h5", help="output file")


def run(args: argparse.Namespace) -> int:
    """Run ``lateral``; returns the exit status."""

    if not (args.edge > 0):
        raise InputError(f"--edge: must be positive, got {args.edge:g}")
    mu = args.mu
    if mu is not None and not (mu > 0):
        raise InputError(f"--mu: must be positive, got {mu:g}")
    if args.master:
        if mu is not None:
            raise InputError("--mu and --master: give one of them")

        theta = float(read_master(args.master).attrs.get("theta_M_deg", math.nan))
        if not (theta == theta and 0 < theta < 90):
            raise InputError(f"{args.master}: no valid theta_M_deg")
        mu = math.tan(math.radians(theta))
    ps = read_profiles(args.profiles)
    lat = lateral_profiles(ps, edge_mm=args.edge, dy=args.dy, mu=mu, y0=args.y0)
    lat.attrs["source"] = str(args.profiles)
    if args.master:
        lat.attrs["mu_source"] = f"tan(theta_M) of {args.master}"
    write_lateral(args.output, lat)
    if args.plot:

        plot_lateral(lat, args.plot)
    if args.tracks:

        plot_edge_tracks(lat, args.tracks)
    if not args.quiet:

        fin = np.isfinite(lat.H_max)
        hm = f", H_max {np.min(lat.H_max[fin]):.1f}-{np.max(lat.H_max[fin]):.1f} mm" if fin.any() else ""
        print(f"{len(lat.time)} sweeps from t = {np.nanmin(lat.time):g} to {np.nanmax(lat.time):g} s{hm} -> {args.output}", file=sys.stderr)
    return 0
