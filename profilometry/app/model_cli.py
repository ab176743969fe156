"""``profilometry model``: the depth-averaged continuum models of section 4.1-4.2.

Sub-commands::

    profilometry model perpendicular --H 50 --speed 12.5 [--material ballotini_1mm] [--b 15] [--d 1] \\
        [--mu1 21] [--mu2 30] [--I0 0.3] -o perp.csv
    profilometry model lateral --geometry rotating --mu 0.73 --omega 0.05 --delta 20 \\
        --initial limited-sandpile (--volume MM3 | --mass G --density G_CM3) --y0 250 \\
        --t-end 100 --snapshots 21 -o lateral_model.h5
    profilometry model fit-mu-i master1.h5 master2.h5 ... [--material M] [--b 15] [--d 1] [--fit-I0] [--hold-depth] \\
        -o fit.json [--figure fit.png]
    profilometry model figures --out DIR [--which 14,15,16,17] [--lateral lateral.h5] [--material aquarium_sand --mass 1000]

Physical units on the command line: mm, mm/s, s, rad/s, g, g/cm^3; angles in
degrees; ``--mu`` is a slope (tan theta_M; or give ``--theta-m`` in degrees).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from models import figures
from models.fit import fit_mu_i
from models.initial import SHAPES
from models.lateral import planar_model, rotating_model
from models.perpendicular import OverturningError, perpendicular_profile_for
from models.rheology import LAYER_MM, TABLE_RADIUS_MM, model_parameters
from profilometry.core.errors import InputError, ParameterError, reword
from profilometry.core.files import atomic_path, write_json
from profilometry.core.materials import get_material
from profilometry.core.scales import G_MM_S2
from profilometry.io.lateral import read_lateral, write_lateral
from profilometry.io.master import read_master

__all__ = ["add_arguments", "run", "FLAGS"]

#: Parameters of models.perpendicular / models.lateral whose option has another name
#: (the others are found by profilometry.app.cli: ``H_mm`` -> ``--H``, ``omega_rad_s`` -> ``--omega``, ...).
FLAGS = {"h_floor_mm": "--floor", "n": "--points", "n_snapshots": "--snapshots", "rho_g_cm3": "--density"}


def _sub(parser: argparse.ArgumentParser, name: str, help_text: str):
    sub = parser._model_subparsers.add_parser(name, help=help_text, description=help_text)  # type: ignore[attr-defined]
    sub.set_defaults(model_command=name)
    sub.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS, help="no chatter on stderr")
    return sub


PATHS = {"inputs": ["lateral", "masters"], "outputs": ["output", "figure"], "output_folders": ["out"], "figures": ["figure"]}
#: The result and its figures appear together, or none of them (app.cli, core.files.all_or_nothing).
ALL_OR_NOTHING = True


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``perpendicular``, ``lateral``, ``fit-mu-i`` and ``figures`` sub-commands."""
    # parser_class: one-line errors with exit status 2, as the dispatcher's own parser
    subs = parser.add_subparsers(dest="model_command", metavar="MODEL", required=True, parser_class=type(parser))
    parser._model_subparsers = subs  # type: ignore[attr-defined]

    p = _sub(parser, "perpendicular", "the mu(I) perpendicular profile h(x), eq. (B.10) -> CSV x_mm,h_mm")
    p.add_argument("--H", type=float, required=True, help="depth at the blade, mm")
    speed = p.add_mutually_exclusive_group(required=True)
    speed.add_argument("--speed", type=float, help="|U_b| = Omega y, mm/s")
    speed.add_argument("--froude", type=float, help="Froude number |U_b| / sqrt(g (H + b)), the paper's local one")
    p.add_argument("--material", default=None, help="a material of table 1: the defaults of --mu1, --mu2, --I0 and --d "
                   "(models.rheology; default: the paper's 1 mm ballotini)")
    p.add_argument("--b", "--layer", dest="b", type=float, default=None,
                   help=f"depth of the incoming layer, mm (default {LAYER_MM:g}: the paper's blade height; 0: no layer)")
    p.add_argument("--d", type=float, default=None, help="grain diameter, mm (default: table 1's, or 1)")
    p.add_argument("--mu1", type=float, default=None, help="friction angle at I = 0, degrees (default: the material's; 21)")
    p.add_argument("--mu2", type=float, default=None, help="friction angle at large I, degrees (default: the material's; 30)")
    p.add_argument("--I0", type=float, default=None, help="I0 of the mu(I) law (default: the material's; 0.3)")
    p.add_argument("--g", type=float, default=G_MM_S2, help="gravity, mm/s^2 (default 9810)")
    p.add_argument("--floor", type=float, default=None, help="b = 0: depth where the skirt is cut, mm (default min(d, H/10))")
    p.add_argument("--points", type=int, default=400, help="profile points minus one (default 400)")
    p.add_argument("--allow-overturn", action="store_true", help="write the profile down to where the front is vertical instead of failing")
    p.add_argument("-o", "--output", required=True, help="output CSV (columns x_mm,h_mm)")

    q = _sub(parser, "lateral", "lateral spreading H(y, t) along the blade, eqs. (pb)/(advectiondiffusion) -> lateral.h5")
    q.add_argument("--geometry", choices=("planar", "rotating"), required=True)
    mu = q.add_mutually_exclusive_group(required=True)
    mu.add_argument("--mu", type=float, help="perpendicular slope of the dune, tan(theta_M)")
    mu.add_argument("--theta-m", type=float, help="angle theta_M of the dune, degrees")
    q.add_argument("--ub", type=float, help="planar: blade speed |U_b|, mm/s")
    q.add_argument("--omega", type=float, help="rotating: rotation rate, rad/s")
    q.add_argument("--delta", type=float, default=None, help="rotating: offset of the axis in front of the blade, mm (default 0)")

    q.add_argument("--initial", choices=SHAPES, default="limited-sandpile", help="initial lateral profile (default limited-sandpile)")
    vol = q.add_mutually_exclusive_group(required=True)
    vol.add_argument("--volume", type=float, help="grain volume V, mm^3")
    vol.add_argument("--mass", type=float, help="grain mass, g (with --density)")
    q.add_argument("--density", type=float, help="apparent density, g/cm^3 (with --mass)")
    q.add_argument("--y0", type=float, default=None, help="centre of the initial pile along the blade, mm (rotating: required; planar: default 0)")
    q.add_argument("--width", type=float, default=None, help="gaussian/parabola half-width, mm")
    q.add_argument("--mu-s", type=float, default=None, help="slope of the initial sandpile cone (default --mu)")
    q.add_argument("--t-end", type=float, required=True, help="final time, s")
    q.add_argument("--snapshots", type=int, default=21, help="number of snapshots from 0 to --t-end (default 21)")
    q.add_argument("--cells-per-width", type=int, default=40, help="resolution: cells across the initial half-width (default 40)")
    q.add_argument("-o", "--output", required=True, help="output lateral file (.h5)")

    r = _sub(parser, "fit-mu-i", "fit mu1, mu2 (and I0) of the perpendicular model to master curves at several Froude numbers -> JSON")
    r.add_argument("masters", nargs="+", help="master.h5 files (each with its omega_rad_s, or its Froude number)")
    r.add_argument("--material", default=None, help="a material of table 1: the grain diameter and the starting values (models.rheology)")
    r.add_argument("--b", "--layer", dest="b", type=float, default=None, help=f"depth of the layer, mm (default {LAYER_MM:g})")
    r.add_argument("--d", type=float, default=None, help="grain diameter, mm (default: table 1's, or 1)")
    r.add_argument("--mu1", type=float, default=None, help="starting mu1, degrees (default: the material's)")
    r.add_argument("--mu2", type=float, default=None, help="starting mu2, degrees (default: the material's)")
    r.add_argument("--I0", type=float, default=None, help="I0: held (or the start with --fit-I0; default: the material's)")
    r.add_argument("--fit-I0", action="store_true", help="fit I0 too (poorly determined unless the curves reach I ~ I0)")
    r.add_argument("--hold-depth", action="store_true",
                   help="take each curve's depth at the blade as exact (default: fit it as a multiple of the measured one, "
                        "which is extrapolated beside the blade)")
    r.add_argument("-o", "--output", required=True, help="output JSON: the fitted values, their errors and covariance (null where the "
                                                          "curves do not determine a value, with the reason); with several curves, "
                                                          "from which Fr each value is determined as curves of higher Fr join")
    r.add_argument("--figure", default=None, help="PNG of the fitted model against every master curve")

    f = _sub(parser, "figures", "the model figures of the paper: 14 (perpendicular), 15 (planar), 16 (rotating, delta = 0), "
                                "17 (delta = 2 cm from three initial shapes, against edge tracks) (PNG)")
    f.add_argument("--out", default=".", help="output folder (default .)")
    f.add_argument("--which", default="14,15,16,17", help="comma-separated figure numbers, the paper's (default 14,15,16,17)")
    f.add_argument("--lateral", default=None, help="figure 17: an experiment's lateral.h5, its edge tracks drawn as dots")
    f.add_argument("--material", default="aquarium_sand", help="figure 17: the material (density, table 1; default aquarium_sand)")
    f.add_argument("--mass", type=float, default=1000.0, help="figure 17: mass of the pile, g (default 1000)")
    f.add_argument("--table-radius", type=float, default=TABLE_RADIUS_MM,
                   help=f"figure 17: radius of the table, mm; grains leave beyond it (default {TABLE_RADIUS_MM:g}, the paper's)")
    f.add_argument("--t-end", type=float, default=90.0, help="figure 17: last snapshot, s (default 90; one every 5 s)")


def _positive(name: str, value, *, allow_zero: bool = False):
    if value is None or not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise InputError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {value}")


def _run_perpendicular(args) -> int:

    for opt in ("b", "d", "mu1", "mu2", "I0"):
        v = getattr(args, opt)
        if v is not None and not math.isfinite(v):
            raise InputError(f"--{opt} must be a finite number, got {v}")
    flags = {"layer_mm": "--b", "mu1_deg": "--mu1", "mu2_deg": "--mu2", "I0": "--I0", "d_mm": "--d"}
    given = {"layer_mm": args.b, "mu1_deg": args.mu1, "mu2_deg": args.mu2, "I0": args.I0, "d_mm": args.d}
    try:
        mp = model_parameters(material=args.material, given_by={k: f"option {f}" for k, f in flags.items()}, **given)
    except InputError as exc:
        raise InputError(f"--material: {str(exc).split(': ', 1)[-1]}") from None
    args.b, args.mu1, args.mu2, args.I0, args.d = mp.b_mm, mp.mu1_deg, mp.mu2_deg, mp.I0, mp.d_mm
    _positive("--H", args.H)
    _positive("--d", args.d)
    _positive("--b", args.b, allow_zero=True)
    _positive("--I0", args.I0)
    _positive("--g", args.g)
    if args.speed is not None and not math.isfinite(args.speed):
        raise InputError(f"--speed must be a finite number, got {args.speed}")
    if args.froude is not None:
        _positive("--froude", args.froude, allow_zero=True)
    for opt in ("mu1", "mu2"):
        v = getattr(args, opt)
        if not (0 < v < 90):
            raise InputError(f"--{opt} must be an angle in (0, 90) degrees, got {v}")
    if args.mu2 < args.mu1:
        raise InputError(f"--mu2 ({args.mu2}) must be >= --mu1 ({args.mu1})")
    if args.points < 2:
        raise InputError(f"--points must be >= 2, got {args.points}")
    if args.floor is not None and not (0 < args.floor < args.H):
        raise InputError(f"--floor must lie in (0, --H), got {args.floor}")

    try:
        x, h = perpendicular_profile_for(
            H_mm=args.H, speed_mm_s=args.speed, froude=args.froude, mu1_deg=args.mu1, mu2_deg=args.mu2, I0=args.I0,
            d_mm=args.d, b_mm=args.b, g_mm_s2=args.g, h_floor_mm=args.floor, n=args.points, allow_overturn=args.allow_overturn,
        )
    except OverturningError as exc:
        raise InputError(f"{exc} (use --allow-overturn to write the profile down to the vertical front)") from None
    with atomic_path(args.output) as tmp:
        np.savetxt(tmp, np.column_stack([x, h]), delimiter=",", header="x_mm,h_mm", comments="", fmt="%.9g")
    if not args.quiet:
        print(f"perpendicular profile: {len(x)} points, front at x = {x[-1]:.4g} mm -> {args.output}", file=sys.stderr)
        for key, flag in flags.items():
            print(f"  {flag} = {given[key] if given[key] is not None else getattr(mp, 'b_mm' if key == 'layer_mm' else key):g}: "
                  f"{mp.origin[key]}", file=sys.stderr)
    return 0


def _run_lateral(args) -> int:


    if args.mu is not None:
        _positive("--mu", args.mu)
        mu = args.mu
    else:
        if not (0 < args.theta_m < 90):
            raise InputError(f"--theta-m must be an angle in (0, 90) degrees, got {args.theta_m}")
        mu = math.tan(math.radians(args.theta_m))
    if args.volume is not None:
        _positive("--volume", args.volume)
        if args.density is not None:
            raise InputError("--density goes with --mass, not --volume")
        volume = args.volume
    else:
        _positive("--mass", args.mass)
        if args.density is None:
            raise InputError("--mass needs --density (g/cm^3)")
        _positive("--density", args.density)
        volume = args.mass / args.density * 1000.0  # cm^3 -> mm^3
    _positive("--t-end", args.t_end)
    if args.snapshots < 2:
        raise InputError(f"--snapshots must be >= 2, got {args.snapshots}")
    if args.cells_per_width < 4:
        raise InputError(f"--cells-per-width must be >= 4, got {args.cells_per_width}")
    if args.width is not None:
        _positive("--width", args.width)
    if args.mu_s is not None:
        _positive("--mu-s", args.mu_s)
    if args.initial in ("gaussian", "parabola") and args.width is None and args.geometry == "planar":
        raise InputError(f"--initial {args.initial} needs --width (mm)")
    common = dict(volume_mm3=volume, t_end_s=args.t_end, n_snapshots=args.snapshots, initial=args.initial,
                  width_mm=args.width, mu_s=args.mu_s, cells_per_width=args.cells_per_width, progress=not args.quiet)
    if args.geometry == "planar":
        if args.ub is None:
            raise InputError("--geometry planar needs --ub (blade speed, mm/s)")
        if args.omega is not None or args.delta is not None:
            raise InputError("--omega and --delta belong to --geometry rotating")
        _positive("--ub", abs(args.ub))
        lat = planar_model(mu=mu, ub_mm_s=args.ub, y0_mm=0.0 if args.y0 is None else args.y0, **common)
    else:
        if args.omega is None:
            raise InputError("--geometry rotating needs --omega (rad/s)")
        if args.ub is not None:
            raise InputError("--ub belongs to --geometry planar")
        _positive("--omega", abs(args.omega))
        delta = 0.0 if args.delta is None else args.delta
        _positive("--delta", delta, allow_zero=True)
        if args.y0 is None:
            raise InputError("--geometry rotating needs --y0 (initial centre along the blade, mm)")
        _positive("--y0", args.y0)
        lat = rotating_model(mu=mu, omega_rad_s=args.omega, delta_mm=delta, y0_mm=args.y0, **common)
    out = Path(args.output)
    write_lateral(out, lat)
    if not args.quiet:
        print(f"lateral model ({args.geometry}): {len(lat.time)} snapshots, {len(lat.y)} cells -> {out}", file=sys.stderr)
    return 0


#: The model figures, by the paper's numbers: number -> (file name, function).
FIGURES = {"14": ("figure14_perpendicular.png", figures.figure_perpendicular),
           "15": ("figure15_planar.png", figures.figure_planar),
           "16": ("figure16_rotating.png", figures.figure_rotating),
           "17": ("figure17_three_shapes.png", figures.figure_three_shapes)}


def _run_figures(args) -> int:

    wanted = [w.strip() for w in args.which.split(",") if w.strip()]
    bad = [w for w in wanted if w not in FIGURES]
    if bad or not wanted:
        raise InputError(f"--which: unknown figure {', '.join(bad) or '(none)'} (choose from {', '.join(FIGURES)}, the paper's numbers)")
    measured = None
    if "17" in wanted:
        _positive("--mass", args.mass)
        _positive("--t-end", args.t_end)
        _positive("--table-radius", args.table_radius)
        try:
            material = get_material(args.material)
        except InputError as exc:
            raise InputError(f"--material: {str(exc).split(': ', 1)[-1]}") from None
        if args.lateral is not None:
            measured = read_lateral(args.lateral)
    out = Path(args.out)
    for w in wanted:
        name, fn = FIGURES[w]
        if w == "17":
            path = fn(out / name, volume_mm3=material.volume_mm3(args.mass), measured=measured, t_end_s=args.t_end,
                      table_radius_mm=args.table_radius)
        else:
            path = fn(out / name)
        if not args.quiet:
            print(f"figure {w} -> {path}", file=sys.stderr)
    return 0


def _run_fit_mu_i(args) -> int:

    for opt in ("b", "d", "mu1", "mu2", "I0"):
        v = getattr(args, opt)
        if v is not None and not (math.isfinite(v) and v >= 0 and (opt == "b" or v > 0)):
            raise InputError(f"--{opt} must be a {'number >= 0' if opt == 'b' else 'positive number'}, got {v}")
    try:
        mp = model_parameters(material=args.material, layer_mm=args.b, mu1_deg=args.mu1, mu2_deg=args.mu2, I0=args.I0, d_mm=args.d)
    except InputError as exc:
        raise InputError(f"--material: {str(exc).split(': ', 1)[-1]}") from None
    if not 0 < mp.mu1_deg <= mp.mu2_deg < 90:
        raise InputError(f"--mu1/--mu2: the starting angles need 0 < mu1 <= mu2 < 90 degrees, got {mp.mu1_deg:g}, {mp.mu2_deg:g}")
    curves = [read_master(p) for p in args.masters]
    try:
        fit = fit_mu_i(curves, d_mm=mp.d_mm, b_mm=mp.b_mm, mu1_start_deg=mp.mu1_deg, mu2_start_deg=mp.mu2_deg, I0=mp.I0,
                       fit_I0=args.fit_I0, fit_depth=not args.hold_depth, scan_froude=len(curves) > 1)
    except InputError as exc:
        k = str(exc).split("]", 1)[0].removeprefix("curves[")
        raise InputError(f"{args.masters[int(k)]}: {str(exc).split(': ', 1)[-1]}" if k.isdigit() else str(exc)) from None
    write_json(args.output, {**fit.as_dict(), "masters": [str(p) for p in args.masters],
                             "origin": {k: mp.origin[k] for k in ("layer_mm", "d_mm")}})
    if args.figure:
        figures.figure_mu_i_fit(args.figure, curves, fit, compare={"mu1_deg": mp.mu1_deg, "mu2_deg": mp.mu2_deg, "I0": mp.I0},
                                labels=[f"{Path(p).name}: Fr = {fr:.2f}" for p, fr in zip(args.masters, fit.froude)])
    if not args.quiet:
        print(f"{fit.text()} "
              f"(b = {fit.b_mm:g} mm, {len(curves)} curves, depths {'held' if fit.depth_scale is None else 'fitted'}, "
              f"chi2/dof = {fit.chi2_reduced:.2f}, residuals correlated over {fit.correlation_points:.2g} points) -> {args.output}",
              file=sys.stderr)
        since = {k: v for k, v in fit.determined_from_froude.items() if fit.parameters[k].determined}
        if since:
            print("pooling the curves from the lowest Fr: " + ", ".join(f"{k} determined from Fr = {v:.3g}" for k, v in since.items()),
                  file=sys.stderr)
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the chosen model sub-command; returns the exit status."""
    if not hasattr(args, "quiet"):
        args.quiet = False
    try:
        return {"perpendicular": _run_perpendicular, "lateral": _run_lateral, "fit-mu-i": _run_fit_mu_i,
                "figures": _run_figures}[args.model_command](args)
    except ParameterError as exc:
        named = _given_as(args, exc.param)
        if named is None:
            raise
        if exc.param == "volume_mm3":
            raise InputError(f"{named}: the volume it gives (mm^3, at the density) {exc.problem.removeprefix('volume_mm3: ')}") from None
        raise reword(exc, {exc.param: named}) from None


def _given_as(args: argparse.Namespace, param: str) -> str | None:
    """The option a derived parameter came from: the volume from ``--mass`` (over the density), figure 17's snapshots
    from ``--t-end`` (its snapshot count is not an option there); None where :data:`FLAGS` names it."""
    if param == "volume_mm3" and getattr(args, "mass", None) is not None:
        return "--mass"
    if param in ("n_snapshots", "t_end_s") and args.model_command == "figures":
        return "--t-end"
    return None
