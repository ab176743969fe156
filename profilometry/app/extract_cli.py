"""``profilometry extract``: a laser line in a video or image folder -> heights h(x, t) in profiles.h5."""

from __future__ import annotations

import argparse
import logging
import sys

import lazy_loader as lazy

from profilometry.core.errors import InputError, ParameterError, reword
from profilometry.core.log import log_to_stderr
from profilometry.extract.defaults import DEFAULT_METHOD, DEFAULT_SMOOTH_DEGREE, DEFAULT_SMOOTH_MM, METHODS

# loaded when the command runs, not for its --help (OpenCV, SciPy, h5py: most of the start-up)
driver = lazy.load("profilometry.extract.driver", suppress_warning=True)
meta = lazy.load("profilometry.io.meta", suppress_warning=True)

__all__ = ["add_arguments", "run", "parse_meta", "FLAGS"]

#: the library's parameter names -> this command's flags, for error messages
FLAGS = {
    "reference": "--reference", "fps": "--fps", "t0": "--t0", "x_range": "--x-range", "dx": "--dx", "z_range": "--z-range",
    "traverse": "--traverse", "meta": "--meta", "method": "--method", "smooth_mm": "--smooth-mm", "smooth_degree": "--smooth-degree",
    "line_sigma_px": "--line-sigma", "background": "--background", "threads": "--threads", "resume": "--resume",
}


def _pair(text: str, option: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in str(text).split(","))
    except ValueError:
        raise InputError(f"{option}: expected two numbers A,B, got {text!r}") from None
    return a, b


def _smooth(text: str):
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or a number of mm, got {text!r}") from None


PATHS = {"inputs": ["source", "rig", "reference", "traverse"], "outputs": ["output"]}  # checked and locked by app.cli


def parse_meta(items) -> dict:
    """``--meta KEY=VALUE ...`` -> a dict (:func:`profilometry.io.meta.parse_meta`), errors naming ``--meta``."""
    try:
        return meta.parse_meta(items)
    except ParameterError as exc:
        raise reword(exc, FLAGS) from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the ``extract`` subcommand."""
    parser.add_argument("source", help="video file, folder of images, or a quoted glob such as 'frames/*.png'")
    parser.add_argument("--rig", required=True, help="rig.json from 'profilometry calibrate'")
    parser.add_argument("-o", "--output", required=True, help="output profiles.h5")
    parser.add_argument("--reference", help="image of the flat layer before the dune arrives (background removal)")
    parser.add_argument("--fps", type=float, help="frame rate (default: the video's own; required for images)")
    parser.add_argument("--t0", type=float, default=0.0, help="time (s into the source) of t = 0, when the pile touches the blade (default 0)")
    parser.add_argument("--x-range", default="0,300", help="x grid limits in mm, X0,X1 (default 0,300)")
    parser.add_argument("--dx", type=float, default=0.5, help="x grid step in mm (default 0.5)")
    parser.add_argument("--z-range", default="-5,150", help="expected heights in mm, Z0,Z1: sets the image search band (default -5,150)")
    parser.add_argument("--traverse", help="CSV with columns frame,y_offset_mm: the sheet shifted along y per frame")
    parser.add_argument("--meta", nargs="*", default=[], metavar="KEY=VALUE", help="experiment metadata stored in the file (numbers parsed)")
    parser.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD, help=f"sub-pixel line detector (default {DEFAULT_METHOD})")
    parser.add_argument("--smooth-mm", type=_smooth, default=DEFAULT_SMOOTH_MM,
                        help="speckle-smoothing window along the line in mm, edge-preserving; 0 = off; "
                             "auto = 0.3 of the dune's visible extent, 4 to 32 mm (default auto)")
    parser.add_argument("--smooth-degree", type=int, choices=(1, 2), default=DEFAULT_SMOOTH_DEGREE,
                        help="degree of the smoothing's local polynomials: 2 parabolas (curved fronts kept; use about 32 mm), "
                             "1 straight lines (about 10 mm) (default: 2 for windows of 12 mm or more, else 1)")
    parser.add_argument("--line-sigma", type=float, help="stripe sigma across the line in px (default: estimated from the first frame)")
    parser.add_argument("--background", choices=("local", "none"), default="local", help="remove each profile's lower envelope (default local)")
    parser.add_argument("--resume", action="store_true", help="continue an interrupted run from OUTPUT.partial")
    parser.add_argument("--threads", type=int, default=2, help="workers (processes for long sources, threads for short ones; default 2)")
    parser.add_argument("--profile", action="store_true",
                        help="also print a profile of one frame (cProfile, one thread, the top entries) on stderr")


def run(args: argparse.Namespace) -> int:
    """Run ``extract`` from parsed arguments; returns the exit status."""
    with log_to_stderr("profilometry extract", level=logging.WARNING if args.quiet else logging.INFO):
        try:
            res = _extract(args)
        except ParameterError as exc:
            raise reword(exc, FLAGS) from None
    if not args.quiet:
        extra = f", resumed after {res.resumed_from}" if res.resumed_from else ""
        bad = f", {len(res.failed)} undecodable (NaN)" if res.failed else ""
        print(f"profilometry extract: {res.frames} frames{extra}{bad} -> {res.path} ({res.seconds:.1f} s)", file=sys.stderr)
    if res.profile:
        print(res.profile, file=sys.stderr, end="")
    return 0


def _extract(args: argparse.Namespace):
    return driver.extract(
        args.source,
        args.rig,
        args.output,
        reference=args.reference,
        fps=args.fps,
        t0=args.t0,
        x_range=_pair(args.x_range, "--x-range"),
        dx=args.dx,
        z_range=_pair(args.z_range, "--z-range"),
        traverse=args.traverse,
        meta=meta.parse_meta(args.meta),
        method=args.method,
        smooth_mm=args.smooth_mm,
        smooth_degree=args.smooth_degree,
        line_sigma_px=args.line_sigma,
        background=args.background,
        resume=args.resume,
        quiet=args.quiet,
        threads=args.threads,
        profile=args.profile,
    )
