"""``profilometry surface``: the dune's surface h(x, y) per traverse sweep, its volume and the mass check -> surface.h5."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from profilometry.analysis.surface import surface_from_profiles
from profilometry.core.errors import InputError
from profilometry.io.profiles import read_profiles
from profilometry.io.surface import write_surface
from profilometry.plots.surface import plot_surface

__all__ = ["add_arguments", "run"]


PATHS = {"inputs": ["profiles"], "outputs": ["output", "plot"], "figures": ["plot"]}
#: The result and its figures appear together, or none of them (app.cli, core.files.all_or_nothing).
ALL_OR_NOTHING = True
#: ``ps`` (the profile set) is read from the file given as ``profiles``: its errors name that file.
FILES = {"ps": "profiles"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``surface`` (docs/spec.md §8)."""
    parser.add_argument("profiles", help="profiles.h5 whose frames sweep along y (a traverse)")
    parser.add_argument("--edge", type=float, default=1.0, metavar="MM", help="edge threshold deciding whether a sweep crossed the dune, mm (default 1.0)")
    parser.add_argument("--dy", type=float, default=None, metavar="MM", help="step of the y grid, mm (default: the traverse's median step)")
    parser.add_argument("--plot", default=None, metavar="PNG", help="shaded relief of the surface (first, middle and last sweeps)")
    parser.add_argument("-o", "--output", required=True, metavar="surface.h5", help="output file")


def run(args: argparse.Namespace) -> int:
    """Run ``surface``; returns the exit status."""
    ps = read_profiles(args.profiles)
    surf = surface_from_profiles(ps, edge_mm=args.edge, dy=args.dy)
    surf.attrs["source"] = str(args.profiles)
    if not np.isfinite(surf.volume_mm3).any():
        raise InputError(f"{args.profiles}: no sweep saw the surface (every height NaN)")
    write_surface(args.output, surf)
    if args.plot:
        plot_surface(surf, args.plot)
    if not args.quiet:
        n_done = int(surf.complete.sum())
        vol = surf.volume_mm3[surf.complete]
        vtxt = f", V {np.nanmin(vol) / 1000:.4g}-{np.nanmax(vol) / 1000:.4g} cm³" if n_done else ""
        print(f"{len(surf.time)} sweeps ({n_done} complete){vtxt} -> {args.output}", file=sys.stderr)
    return 0
