"""``profilometry dem``: the DEM of the planar bulldozer on LAMMPS.

::

    profilometry dem slot --speed 1 [--no-layer] [--paper] [--particles N] [--passes P | --steps S] [--np 2]
                          [--workdir DIR] [--resume] [--start-from RESTART] [--settle-steps S]
                          [--restart-every S] [--analyse-only] -o dem.h5
    profilometry dem spread --from DIR_OF_SLOT_RUN [--speed U] [--copies K] [--steps S] [--np N] [--decorrelate-steps S]
                          [--workdir DIR] -o spread.h5
    profilometry dem passes --workdir DIR_OF_SLOT_RUN [--window-passes 0.5] [--no-order] -o evolution.h5 [--figure F.png]
    profilometry dem bundled [--plot DIR]

Lengths in particle radii, speeds in sqrt(g r), times in sqrt(r / g).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from models.dem.analysis import MEASURES, analyse_slot, analyse_spread, size_attrs, throughput_attrs
from models.dem.evolution import (
    FROZEN_MOVE,
    NEIGHBOUR_CUTOFF,
    SOLID_BOND,
    SOLID_BONDS_MIN,
    WINDOW_KEYS,
    creep_fraction,
    window_series,
)
from models.dem.figures import creep_figure, evolution_figure, flow_figure, profiles_figure, spread_figure, summary_figure
from models.dem.params import PAPER_NX, PAPER_PARTICLES, PAPER_SETTLE_STEPS, ContactParams, SlotParams
from models.dem.run import lammps_version, load_run_params, run_slot, run_spread
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import json_text
from profilometry.io.dem import bundled_spread_paths, load_bundled, read_slot, write_evolution, write_slot, write_spread

__all__ = ["add_arguments", "run", "FLAGS"]

#: Fields of models.dem.params whose option has another name (the others: see profilometry.app.cli).
FLAGS = {"style": "--pair-style", "from_dir": "--from"}


def _exponent(p) -> str:
    """A free power law's exponent as printed: NaN is a fit that identified none (``power_law_origin_fit``)."""
    return f"{float(p):.3f}" if math.isfinite(float(p)) else "none identified"


def _slot_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--speed", type=float, default=1.0, help="|U_b|, base speed in sqrt(g r) (default 1)")
    p.add_argument("--no-layer", action="store_true", help="no underlying layer: the blade reaches the plane")
    p.add_argument("--particles", type=int, help="mobile particles (default 6500 with a layer, 2500 without; "
                                                  "--paper: 20000, 10000)")
    p.add_argument("--paper", action="store_true", help="the paper's slot: --nx 150 and 20000 particles with the layer, "
                                                        "10000 without (unless given)")
    p.add_argument("--nx", type=int, help="slot length in DELTA = 3(2+sqrt3)/5 radii (default 60; paper: 150)")
    p.add_argument("--ny", type=int, default=5, help="slot width in DELTA (paper: 5)")
    p.add_argument("--gap", type=float, default=20.0, help="height of the blade's base above the plane with a layer (20)")
    p.add_argument("--blade-height", type=float, default=160.0, help="height of the blade's top (160 radii)")
    p.add_argument("--np", type=int, default=1, help="MPI ranks (mpirun -np N lmp)")
    p.add_argument("--workdir", help="folder of the LAMMPS run (default: OUTPUT.run/)")
    p.add_argument("--sample-every", type=int, default=2000, help="steps between samples and dumps")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--pair-style", choices=("gran/hooke", "granular", "gran/hooke/history"), default="gran/hooke",
                   help="LAMMPS kernel of the contact law: gran/hooke (default, 1.7x faster) or granular "
                        "(the same law, as in the bundled runs); gran/hooke/history: static friction (a tangential "
                        "spring capped at mu |F_n|, the paper's alternative)")


PATHS = {"inputs": ["start_from", "from_dir"], "outputs": ["output", "figure"], "figures": ["figure"]}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="dem_command", metavar="{slot,spread,passes,bundled}")
    sub.required = True
    s = sub.add_parser("slot", help="narrow slot: steady wedge, master curve, blade force -> HDF5")
    _slot_options(s)
    g = s.add_mutually_exclusive_group()
    g.add_argument("--passes", type=float, help="passes of the base through the domain (default 3)")
    g.add_argument("--steps", type=int, help="time steps")
    s.add_argument("--resume", action="store_true", help="continue from the newest restart file in --workdir")
    s.add_argument("--start-from", help="restart file of an evolved run (another speed) to start from")
    s.add_argument("--settle-steps", type=int,
                   help="a fresh run first settles its packing this many steps with the base at rest, then starts "
                        "from the settled state (default 0: none; --paper: 20000)")
    s.add_argument("--restart-every", type=int, help="steps between restart files (default a tenth of the run)")
    s.add_argument("--analyse-only", action="store_true",
                   help="no LAMMPS: analyse what the run in --workdir has written so far (a long run still going)")
    s.add_argument("--steady-fraction", type=float, default=0.5, help="last fraction of the run averaged (0.5)")
    s.add_argument("-o", "--output", required=True, help="output HDF5 file")
    s.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    e = sub.add_parser("passes", help="theta, s_tip, H, M_w and order by the blade window by window over a slot run -> HDF5")
    e.add_argument("--workdir", required=True, help="folder of a slot run (finished or still going)")
    e.add_argument("--window-passes", type=float, default=0.5, help="window length in passes of the base (0.5)")
    e.add_argument("--no-order", action="store_true", help="skip the crystalline and frozen grains by the blade")
    e.add_argument("-o", "--output", required=True, help="output HDF5 file")
    e.add_argument("--figure", help="also a PNG of the series")
    e.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    r = sub.add_parser("spread", help="lateral spreading of a half-cone mound cut from an evolved slot run")
    r.add_argument("--from", dest="from_dir", required=True, help="folder of an evolved slot run (its --workdir)")
    r.add_argument("--speed", type=float, help="|U_b| (default: that of the slot run)")
    r.add_argument("--copies", type=int, default=8, help="side-by-side copies of the slot (paper: ~1.2 M particles)")
    r.add_argument("--steps", type=int, default=50_000)
    r.add_argument("--sample-every", type=int, default=2500, help="steps between dumps")
    r.add_argument("--blade-height", type=float, help="blade top above the plane, radii (default: the slot's)")
    r.add_argument("--decorrelate-steps", type=int, default=0,
                   help="first evolve the side-by-side copies this many steps (velocities perturbed) so that they "
                        "stop being identical, then cut the half-cone (the paper's stage; default 0: none)")
    r.add_argument("--decorrelate-copies", type=int,
                   help="evolve only this many copies (the middle of the domain, where the half-cone is cut; "
                        "default all --copies): cheaper at the paper's size")
    r.add_argument("--restart-every", type=int, help="steps between restart files (default a tenth of the run)")
    r.add_argument("--resume", action="store_true", help="continue from the newest restart file in --workdir")
    r.add_argument("--analyse-only", action="store_true",
                   help="only analyse the run in --workdir (as far as it ran: the file says whether it finished)")
    r.add_argument("--np", type=int, default=1, help="MPI ranks")
    r.add_argument("--workdir", help="folder of the LAMMPS run (default: OUTPUT.run/)")
    r.add_argument("--t-min", type=float, default=0.0, help="fit power laws over t > T_MIN")
    r.add_argument("--edge-level", type=float, default=2.0, help="edges y-, y+ where H(0, y) falls below this (radii; 2)")
    r.add_argument("--figure", help="also write the spreading figure (PNG) here")
    r.add_argument("-o", "--output", required=True, help="output HDF5 file")
    r.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    b = sub.add_parser("bundled", help="list the bundled predictions (no LAMMPS needed); --plot writes figures")
    b.add_argument("--plot", help="folder for summary.png and profiles.png")
    b.add_argument("--json", action="store_true", help="print the summaries as JSON")
    b.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)


def _params(args, **extra):

    layer = not args.no_layer
    paper = getattr(args, "paper", False)
    default_n = (PAPER_PARTICLES if paper else (6500, 2500))[0 if layer else 1]
    n = args.particles if args.particles is not None else default_n
    nx = args.nx if args.nx is not None else (PAPER_NX if paper else 60)
    p = SlotParams(speed=args.speed, layer=layer, particles=n, nx=nx, ny=args.ny, gap=args.gap,
                   blade_height=args.blade_height, sample_every=args.sample_every, seed=args.seed,
                   contact=ContactParams(style=args.pair_style), **extra)
    try:
        p.validate()
    except ParameterError:
        raise  # the dispatcher names the option
    except ValueError as exc:
        raise InputError(f"--{str(exc).split()[0].replace('_', '-')}: {exc}") from None
    return p


def _run_slot(args) -> int:

    p = _params(args)
    if args.steps is not None:
        steps = args.steps
    else:
        passes = 3.0 if args.passes is None else args.passes
        if not passes > 0:
            raise InputError(f"--passes must be > 0, got {passes}")
        steps = int(round(passes * p.length / (p.speed * p.contact.dt)))
        if steps < 2 * p.sample_every:  # the steps follow from the speed and the passes: name what the user gave
            raise InputError(f"--speed: {p.speed:g} crosses the slot {passes:g} times in {steps} time steps, fewer than "
                             f"2 * --sample-every ({2 * p.sample_every}); give a lower --speed, more --passes or --steps")
    if steps < 2 * p.sample_every:
        raise InputError(f"--steps: at least 2 * --sample-every ({2 * p.sample_every}) steps needed, got {steps}")
    p = p.replace(steps=steps)
    wd = Path(args.workdir) if args.workdir else Path(str(args.output) + ".run")
    if args.start_from and args.resume:
        raise InputError("--resume and --start-from exclude each other")
    settle = args.settle_steps if args.settle_steps is not None else (PAPER_SETTLE_STEPS if args.paper else 0)
    if settle < 0:
        raise InputError(f"--settle-steps must be >= 0, got {settle}")
    if args.restart_every is not None and args.restart_every < 1:
        raise InputError(f"--restart-every must be >= 1, got {args.restart_every}")
    if args.analyse_only:
        if not (wd / "params.json").is_file() or not list(wd.glob("series.*.txt")):
            raise InputError(f"--analyse-only: {wd} holds no slot run (params.json and series)")
        p = load_run_params(wd)
    else:
        run_slot(p, wd, np=args.np, resume=args.resume, start_from=args.start_from, quiet=args.quiet,
                 settle_steps=settle, restart_every=args.restart_every)
    res = analyse_slot(wd, p, steady_fraction=args.steady_fraction)
    write_slot(args.output, res)
    if not args.quiet:
        a = res.attrs
        print(f"H = {a['H']:.1f}, Fr = {a['froude']:.3f}, theta = {a['theta_deg']:.1f} deg, M_w = {a['M_w']:.0f}, "
              f"mu_x = {a['mu_x']:.3f}, mu_z = {a['mu_z']:.3f} -> {args.output}", file=sys.stderr)
    return 0


def _run_spread(args) -> int:

    src = Path(args.from_dir)
    if not src.is_dir():
        raise InputError(f"--from: {src} is not a folder")
    slot = load_run_params(src)
    if args.copies < 2:
        raise InputError(f"--copies must be >= 2, got {args.copies}")
    if args.speed is not None and not args.speed > 0:
        raise InputError(f"--speed must be > 0, got {args.speed}")
    if args.steps < 1 or args.sample_every < 1:
        raise InputError("--steps and --sample-every must be >= 1")
    if args.decorrelate_steps < 0:
        raise InputError(f"--decorrelate-steps must be >= 0, got {args.decorrelate_steps}")
    if args.restart_every is not None and args.restart_every < 1:
        raise InputError(f"--restart-every must be >= 1, got {args.restart_every}")
    if not args.edge_level > 0:
        raise InputError(f"--edge-level must be > 0, got {args.edge_level}")
    wd = Path(args.workdir) if args.workdir else Path(str(args.output) + ".run")
    if args.blade_height is not None and not args.blade_height > (slot.gap if slot.layer else 0.0) + 4:
        raise InputError(f"--blade-height must exceed the blade's base by 4 radii, got {args.blade_height}")
    if args.analyse_only:
        if not (wd / "params.json").is_file() or not list(wd.glob("dump.*.slot")):
            raise InputError(f"--analyse-only: {wd} holds no spreading run (params.json and dumps)")
        params = load_run_params(wd)
        h_layer = analyse_slot(src, slot).attrs["h_layer"] if slot.layer else 0.0
        yc, version = params.width / 2.0, lammps_version()
        copies = params.ny // slot.ny
    else:
        run, res, yc = run_spread(src, slot, wd, copies=args.copies, steps=args.steps, sample_every=args.sample_every,
                                  speed=args.speed, np=args.np, quiet=args.quiet, resume=args.resume,
                                  blade_height=args.blade_height, decorrelate_steps=args.decorrelate_steps,
                                  decorrelate_copies_n=args.decorrelate_copies, restart_every=args.restart_every)
        params, h_layer, version, copies = run.params, res.attrs["h_layer"] if slot.layer else 0.0, run.lammps, args.copies
    ser, fits = analyse_spread(wd, params, y_centre=yc, h_layer=h_layer, t_min=args.t_min, edge_level=args.edge_level)
    attrs = {"speed": params.speed, "layer": params.layer, "particles": params.particles,
             "copies": copies, "params": params.as_dict(), "y_centre": yc, **fits,
             "lammps_inputs": {f.name: f.read_text() for f in sorted(wd.glob("in.*.slot"))},
             "lammps_version": version, "source_run": src.resolve().name,
             # how far it ran: a run stopped early is analysed up to its last complete dump (throughput_attrs: run_finished)
             "steps_planned": int(params.steps),
             "steps_run": int(round(float(ser["time"][-1]) / params.contact.dt)) if len(ser["time"]) else 0,
             "time_run": float(ser["time"][-1]) if len(ser["time"]) else 0.0}
    dec = wd / "decorrelate.json"
    attrs.update(json.loads(dec.read_text()) if dec.exists() else {"decorrelate_steps": 0})
    attrs.update(throughput_attrs(wd))
    write_spread(args.output, ser, attrs)
    if args.figure:

        spread_figure(read_slot(args.output), args.figure)
    if not args.quiet:
        print(f"p_H = {_exponent(fits['p_H'])}, p_X = {_exponent(fits['p_X'])}, p_Y = {_exponent(fits['p_Y'])} "
              f"(zeros of the fitted quadratic: p_X = {_exponent(fits['p_X_quad'])}, p_Y = {_exponent(fits['p_Y_quad'])}) "
              "(similarity: -0.2, -0.2, 0.4); "
              f"domain {'clear' if fits['domain_ok'] else 'REACHED'} (edges at most {fits['domain_ratio_max']:.2f} of the "
              f"periodic half-width, last frame {fits['domain_ratio_last']:.2f}); "
              f"joint fit p1 = {fits['joint_p1']:.3f}, p2 = {fits['joint_p2']:.3f} (paper without a layer 0.34, -0.19); "
              f"M_w: p = {fits.get('p_M', float('nan')):.3f} (paper with a layer -0.14); "
              f"Y / similarity {fits['Y_ratio']:.2f}, H / similarity {fits['H_ratio']:.2f} -> {args.output}",
              file=sys.stderr)
    return 0


def _run_passes(args) -> int:

    wd = Path(args.workdir)
    if not (wd / "params.json").is_file() or not list(wd.glob("dump.*.slot")) or not list(wd.glob("series.*.txt")):
        raise InputError(f"--workdir: {wd} holds no slot run (params.json, dumps and series)")
    if not (args.window_passes > 0):
        raise InputError(f"--window-passes must be > 0, got {args.window_passes}")
    p = load_run_params(wd)
    ser = window_series(wd, p, window_passes=args.window_passes, order=not args.no_order)
    if len(ser["passes"]) == 0:
        raise InputError(f"--workdir: {wd} has no complete window of {args.window_passes:g} passes yet")
    rules = {"NEIGHBOUR_CUTOFF": NEIGHBOUR_CUTOFF, "SOLID_BOND": SOLID_BOND, "SOLID_BONDS_MIN": SOLID_BONDS_MIN,
             "FROZEN_MOVE": FROZEN_MOVE}
    attrs = {"speed": p.speed, "layer": p.layer, "particles": p.particles, "params": p.as_dict(), **size_attrs(p),
             "window_passes": args.window_passes, "source_run": str(wd.resolve()), "measures": MEASURES,
             "order_rules": json_text(rules), "lammps_version": lammps_version()}
    write_evolution(args.output, ser, attrs)
    if args.figure:

        evolution_figure(read_slot(args.output), args.figure)
    if not args.quiet:
        last = {k: float(ser[k][-1]) for k in WINDOW_KEYS}
        print(f"{len(ser['passes'])} windows to {last['passes'] + args.window_passes / 2:.2f} passes; last: theta = "
              f"{last['theta_deg']:.1f} deg, s_tip = {last['s_tip']:.2f}, H = {last['H']:.1f}, h_layer = {last['h_layer']:.2f}, "
              f"crystalline by the blade {last['crystal_blade']:.2f}, frozen {last['frozen_blade']:.2f} -> {args.output}",
              file=sys.stderr)
    return 0


def _run_bundled(args) -> int:

    runs = load_bundled()
    if not runs:
        raise InputError("no bundled DEM predictions found in models/dem/data")
    if args.json:
        keys = ("name", "speed", "froude", "layer", "H", "theta_deg", "M_w", "mu_x", "mu_z", "particles", "passes_run",
                "slot_nx")
        print(json_text([{k: r[k] for k in keys} | {"steady_window_time": [float(v) for v in r["attrs"]["steady_window_time"]],
                                                     "steady_window_passes": float(r["attrs"]["steady_window_passes"])}
                         for r in runs]))  # valid JSON: null for a number not measured
    else:
        print(f"{'name':<16} {'|U_b|':>6} {'Fr':>6} {'layer':>5} {'H':>6} {'theta':>6} {'M_w':>7} {'mu_x':>6} {'mu_z':>6} "
              f"{'N':>6} {'nx':>4} {'passes':>6} {'steady':>8}")
        for r in runs:
            a = r["attrs"]
            steady = f"{float(a['steady_window_passes']):.2f}" if a.get("steady_from_data") else "none"
            print(f"{r['name']:<16} {r['speed']:6.2f} {r['froude']:6.3f} {str(r['layer']):>5} {r['H']:6.1f} "
                  f"{r['theta_deg']:6.1f} {r['M_w']:7.0f} {r['mu_x']:6.3f} {r['mu_z']:6.3f} {r['particles']:6d} "
                  f"{r['slot_nx']:4d} {r['passes_run']:6.2f} {steady:>8}")
        print("steady: passes of the steady window found from M_w(t) (none: the run never stopped trending)")
    spread_paths = bundled_spread_paths()
    spreads = [read_slot(p) for p in spread_paths]
    for ds in spreads:
        a = ds.attrs
        far = "" if a.get("run_finished", True) else f" (unfinished: {int(a['steps_run'])} of {int(a['steps_planned'])} steps)"
        print(f"spreading {'layer' if a['layer'] else 'no layer'}, |U_b| = {float(a['speed']):g}: "
              f"{int(a['particles'])} particles, t = 0..{float(ds['time'][-1]):.0f}{far}; p_Y = {_exponent(a['p_Y'])}, "
              f"p_H = {_exponent(a['p_H'])} (similarity 0.4, -0.2); Y / similarity {float(a['Y_ratio']):.2f}, "
              f"H / similarity {float(a['H_ratio']):.2f}; joint fit Y0(1 + t/t0)^p (t > {float(a.get('joint_t_min', 50)):g}): "
              f"p_Y = {float(a.get('joint_p1', float('nan'))):.3f}, p_X = {float(a.get('joint_p2', float('nan'))):.3f}, "
              f"mu = {float(a.get('joint_mu', float('nan'))):.2f} (paper without a layer 0.34, -0.19, 0.41)",
              file=sys.stderr if args.json else sys.stdout)
    if args.plot:

        d = Path(args.plot)
        written = [summary_figure(runs, d / "summary.png"), profiles_figure(runs, d / "profiles.png")]
        for r in runs:
            a, ds = r["attrs"], read_slot(r["path"])
            r["creep"] = creep_fraction(ds["x"], ds["z"], ds["u"], ds["w"], ds["h"], h_layer=float(a["h_layer"]),
                                        x_tip=float(a["s_tip"]) * float(a["H"]), contact=SlotParams.from_dict(a["params"]).contact)
        written.append(creep_figure(runs, d / "creep.png"))
        at_one = [read_slot(r["path"]) for r in runs if r["speed"] == 1.0]
        if at_one:
            written.append(flow_figure(at_one, d / "flow.png"))
        for path, ds in zip(spread_paths, spreads):
            written.append(spread_figure(ds, d / f"{path.stem}.png"))
        if not args.quiet:
            print("figures -> " + ", ".join(str(p) for p in written), file=sys.stderr)
    return 0


def run(args: argparse.Namespace) -> int:
    """Dispatch ``profilometry dem SUBCOMMAND``."""
    if not hasattr(args, "quiet"):
        args.quiet = False
    return {"slot": _run_slot, "spread": _run_spread, "passes": _run_passes, "bundled": _run_bundled}[args.dem_command](args)
