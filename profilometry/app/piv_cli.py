"""``profilometry piv``: surface velocity of the grains by PIV -> piv.h5 (docs/spec.md §8).

The command line only parses and calls: the work is
:func:`profilometry.analysis.piv.driver.compute_piv` (frames -> pairs ->
:class:`~profilometry.analysis.piv.sequence.PairVelocity` -> ``piv.h5``), and
``--plot`` draws :func:`profilometry.plots.piv.piv_figure` of the result::

    profilometry piv SOURCE --rig rig.json [--fps F] [--t0 T] [--profiles P | --surface S]
        [--window PX] [--overlap PX] [--dt-frames N] [--passes N] [--no-reuse] [--every N] [--start K] [--count N]
        [--x-range X0,X1] [--y-range Y0,Y1] [--step MM] [--resume] [--plot piv.png] -o piv.h5
"""

from __future__ import annotations

import argparse
import shlex
import sys

from profilometry.analysis.piv.driver import FLAGS, PivRun, compute_piv, piv_numbers
from profilometry.core.errors import InputError, ParameterError, reword
from profilometry.core.files import save_figure
from profilometry.plots.piv import piv_figure

__all__ = ["add_arguments", "run", "save_piv_figure"]

#: checked and locked by app.cli (an output that is an input, a device, a figure of an unknown format)
PATHS = {"inputs": ["source", "rig", "profiles", "surface"], "outputs": ["output", "plot"], "figures": ["plot"]}


def save_piv_figure(res: PivRun, path) -> None:
    """``--plot``: the figure of a run (speed map with arrows over its first frame, U_x and U_y along x) saved to ``path``."""
    save_figure(piv_figure(res.piv, frame=res.first_frame), path)


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def _pair(text: str, option: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in str(text).split(","))
    except ValueError:
        raise InputError(f"{option}: expected two numbers A,B, got {text!r}") from None
    return a, b


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``piv`` (docs/spec.md §8)."""
    parser.add_argument("source", help="video file, folder of images, or a quoted glob such as 'frames/*.png'")
    parser.add_argument("--rig", required=True, help="rig.json from 'profilometry calibrate'")
    parser.add_argument("-o", "--output", required=True, metavar="piv.h5", help="output file")
    heights = parser.add_mutually_exclusive_group()
    heights.add_argument("--profiles", metavar="profiles.h5", help="surface heights from laser profiles (nearest in time)")
    heights.add_argument("--surface", metavar="surface.h5", help="surface heights from traverse sweeps (nearest sweep)")
    parser.add_argument("--fps", type=float, help="frame rate (default: the video's own; required for images)")
    parser.add_argument("--t0", type=float, default=0.0, help="time (s into the source) of t = 0 (default 0); as for extract")
    parser.add_argument("--window", type=int, default=32, metavar="PX", help="interrogation window, px (default 32)")
    parser.add_argument("--overlap", type=int, default=16, metavar="PX", help="overlap of neighbouring windows, px (default 16)")
    parser.add_argument("--dt-frames", type=int, default=1, metavar="N", help="frames between the two frames of a pair (default 1)")
    parser.add_argument("--passes", type=int, default=4, metavar="N",
                        help="correlation passes of a pair computed afresh: 1 plain FFT, N a predictor and N-1 deformed passes (default 4: windows of 4, 2, 1, 1 x --window)")
    parser.add_argument("--every", type=int, default=1, metavar="N", help="frames between the starts of successive pairs (default 1)")
    parser.add_argument("--start", type=int, default=0, metavar="K", help="first frame of the first pair (default 0)")
    parser.add_argument("--count", type=int, default=None, metavar="N", help="number of pairs (default: all)")
    parser.add_argument("--x-range", default=None, metavar="X0,X1", help="world grid x limits, mm (default: seen, from the blade)")
    parser.add_argument("--y-range", default=None, metavar="Y0,Y1", help="world grid y limits, mm (default: seen)")
    parser.add_argument("--step", type=float, default=None, metavar="MM", help="world grid step, mm (default: the windows' spacing)")
    parser.add_argument("--no-reuse", action="store_true",
                        help="compute every pair afresh (default: refine the previous pair's field by one deformed pass)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the partial file (piv.h5.partial) of an interrupted run with the same inputs and options")
    parser.add_argument("--plot", default=None, metavar="PNG", help="figure: speed map with arrows, U_x and U_y along x")


def _command_line(args: argparse.Namespace) -> str:
    parts = ["profilometry", "piv", str(args.source)]
    for name, flag in (("rig", "--rig"), ("profiles", "--profiles"), ("surface", "--surface"), ("fps", "--fps"), ("t0", "--t0"),
                       ("window", "--window"), ("overlap", "--overlap"), ("dt_frames", "--dt-frames"), ("passes", "--passes"),
                       ("every", "--every"), ("start", "--start"), ("count", "--count"), ("x_range", "--x-range"),
                       ("y_range", "--y-range"), ("step", "--step"), ("plot", "--plot"), ("output", "-o")):
        v = getattr(args, name, None)
        if v is not None:
            parts += [flag, str(v)]
    if getattr(args, "no_reuse", False):
        parts.append("--no-reuse")
    if getattr(args, "resume", False):
        parts.append("--resume")
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    """Run ``piv``; returns the exit status."""
    x_range = _pair(args.x_range, "--x-range") if args.x_range is not None else None
    y_range = _pair(args.y_range, "--y-range") if args.y_range is not None else None
    try:
        res = compute_piv(args.source, args.rig, profiles=args.profiles, surface=args.surface, window_px=args.window,
                          overlap_px=args.overlap, dt_frames=args.dt_frames, passes=args.passes, fps=args.fps, t0=args.t0,
                          start=args.start, count=args.count, every=args.every, x_range=x_range, y_range=y_range,
                          step_mm=args.step, reuse=not args.no_reuse, out=args.output, resume=args.resume, quiet=args.quiet,
                          command=_command_line(args))
    except ParameterError as exc:
        raise reword(exc, FLAGS) from None
    if args.plot is not None:
        save_piv_figure(res, args.plot)
    if not args.quiet:
        ps = res.piv
        nums = piv_numbers(ps)
        frac, spd = nums["piv_valid_fraction"], nums["piv_median_speed_mm_s"]
        bad = f", {len(res.skipped)} left out (undecodable frames)" if res.skipped else ""
        bad += f", {res.resumed} of them from the partial file resumed" if res.resumed else ""
        print(f"profilometry piv: {res.pairs} pairs{bad}, grid {len(ps.x)} x {len(ps.y)} at {ps.x[1] - ps.x[0] if len(ps.x) > 1 else 0:g} mm, "
              f"{100 * frac:.0f} % of nodes valid, median speed {spd:.3g} mm/s -> {res.path}", file=sys.stderr)
    return 0
