"""The script that produced the bundled DEM predictions (``models/dem/data/*.h5``).

Run it as::

    python -m profilometry.app.dem_bundle run   WORKDIR     # the LAMMPS runs (~30 min of slots on one rank, then
                                                  # ~21 min of lateral spreading on two)
    python -m profilometry.app.dem_bundle write WORKDIR     # analysis -> models/dem/data/slot_*.h5, spread_*.h5
    python -m profilometry.app.dem_bundle remeasure         # re-derive the bundled files' measures (no LAMMPS runs)
    python -m profilometry.app.dem_bundle run WORKDIR --only paper_layer_U1   # a paper-size run (hours on one
                                                  # rank; resumes from its restart files when run again)

The paper-size runs (``PAPER_RUNS``: 150 x 5 DELTA, 20 000 grains with the layer, 10 000 without) settle
first with the base at rest, then run 4 passes (|U_b| = 0.5, which settles longest, 6) writing restart files
every 10 000 steps; a finished run planned longer since is continued from its end; ``write`` bundles
them as far as they ran (``run_finished``, ``passes_run`` and the steady window say how far).

The runs are reduced from the paper's (20 000 particles in 150 x 5 DELTA, hundreds of passes):
a slot of 60 x 5 DELTA with 6 500 particles (layer; blade base 20 radii above the plane) or
2 500 (no layer), a few passes each; each file records exactly what was run.  Run ``A``
(|U_b| = 1 with the layer) starts from a loose wedge; the other speeds with the layer start
from its final state (as in the paper, from an evolved solution at another speed).

The lateral-spreading run is reduced too: 60 side-by-side copies of the evolved no-layer slot
(a domain 672 radii wide), decorrelated for 15 000 steps (velocities perturbed; the copies' RMS
offset 0 -> 1.79 radii), cut to a half-cone mound of 19 257 grains (the paper: 180 000 without a
layer, 1.2 million with one), run for t = 597 (380 000 steps) on one rank: Y grows 2.9-fold.

``remeasure`` recomputes, in place, what the files derive from their stored profiles with the
experiment's rules (:mod:`profilometry.core.measures`, through :func:`models.dem.analysis.steady_measures`
and :func:`models.dem.analysis.spread_edges`): in a slot file the master curve ``master`` from ``h``
and ``h_layer``, and the attributes ``H``, ``froude``, ``s_tip``, ``theta_deg``, ``slope_blade``,
``slope_front``; in a spread file ``y_minus``, ``y_plus``, ``Y``, ``X`` from ``H_lateral`` and
``h_centre``, and the fits of :func:`models.dem.analysis.spread_fits` that use them (those of X and
Y, and the Y similarity ratio).  The stored fields and every
other attribute are kept; ``measures``, ``remeasured`` and ``remeasured_by`` say what recomputed
them and when.  It is what ``write`` would give from the same runs, without the runs (which are not
bundled).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from models.dem import DATA_DIR
from models.dem.analysis import (
    MEASURES,
    STEADY_TOL,
    STEADY_WINDOW_PASSES,
    analyse_slot,
    size_attrs,
    spread_edges,
    spread_extra_fits,
    spread_fits,
    steady_attrs,
    steady_measures,
    steady_window,
)
from models.dem.params import PAPER_NX, PAPER_PARTICLES, PAPER_SETTLE_STEPS, ContactParams, SlotParams
from models.dem.run import load_run_params, newest_restart, run_slot, settled_restart
from profilometry.app.cli import main as cli
from profilometry.core.errors import InputError
from profilometry.core.files import software_string, utc_now
from profilometry.io.dem import describe_dem, read_slot, write_slot
from profilometry.io.h5 import write_dataset

__all__ = ["RUNS", "PAPER_RUNS", "SPREADS", "run_all", "write_all", "remeasure_slot", "remeasure_spread", "remeasure_all",
           "window_attrs"]

# the bundled runs were made with pair_style granular (the same law as the default gran/hooke kernel)
_C = ContactParams(style="granular")
_LAYER = SlotParams(speed=1.0, layer=True, particles=6500, nx=60, ny=5, steps=210_000, sample_every=2000, seed=1,
                    contact=_C)
_NOLAYER = SlotParams(speed=1.0, layer=False, particles=2500, nx=60, ny=5, steps=100_000, sample_every=2000, seed=2,
                      contact=_C)

#: name -> (params, name of the run whose final state it starts from, or None); in run order
RUNS: dict[str, tuple[SlotParams, str | None]] = {
    "layer_U1": (_LAYER, None),
    "nolayer_U1": (_NOLAYER, None),
    "layer_U2": (_LAYER.replace(speed=2.0, steps=60_000), "layer_U1"),
    "layer_U3.5": (_LAYER.replace(speed=3.5, steps=50_000), "layer_U1"),
    "layer_U0.5": (_LAYER.replace(speed=0.5, steps=70_000), "layer_U1"),
}


#: The paper's narrow slot (150 x 5 DELTA; 20 000 grains with the layer, blade 20 radii up; 10 000 without, blade
#: at the plane), settled first (base at rest, PAPER_SETTLE_STEPS), then 4 passes, restart files every 10 000 steps.
#: name -> (params, settle steps, restart interval).  Each is the same as
#: ``profilometry dem slot --paper --speed U [--no-layer] --passes 4 --restart-every 10000 --workdir WORKDIR/NAME``.
_PAPER = SlotParams(speed=1.0, layer=True, particles=PAPER_PARTICLES[0], nx=PAPER_NX, ny=5, sample_every=2000, seed=1)


def _paper(speed: float, layer: bool, passes: float = 4.0) -> SlotParams:
    p = _PAPER.replace(speed=speed, layer=layer, particles=PAPER_PARTICLES[0 if layer else 1])
    return p.replace(steps=int(round(passes * p.length / (p.speed * p.contact.dt))))


#: The slowest run settles longest (steady only from 2.4 passes): it runs 6 passes, so that at least 3 follow settling
#: (it was run to 4 and then continued from its restart file: ``run`` continues a finished run planned longer).
PAPER_RUNS: dict[str, tuple[SlotParams, int, int]] = {
    f"paper_{'layer' if layer else 'nolayer'}_U{u:g}": (_paper(u, layer, passes), PAPER_SETTLE_STEPS, 10_000)
    for layer, u, passes in ((True, 1.0, 4.0), (True, 0.5, 6.0), (True, 2.0, 4.0), (True, 3.5, 4.0), (False, 1.0, 4.0),
                             (False, 2.0, 4.0))
}


#: name -> options of ``profilometry dem spread`` (``--from`` the named slot run)
SPREADS: dict[str, dict] = {
    "nolayer_U1": {"from": "nolayer_U1", "copies": 60, "steps": 380_000, "sample_every": 5000, "blade_height": 70.0,
                   "np": 1, "decorrelate_steps": 15_000},
    # the paper's size: the half-cone (radius X = 163 radii, about 170 000 grains; the paper's 180 000) cut from 72 copies
    # of the paper-size no-layer slot (806 radii wide), of which the 31 under the cone are decorrelated; hours on two
    # ranks (24 steps/s here, 1.9x one rank's 13), restart files every 5000 steps (``run`` resumes; ``write``
    # bundles it as far as it ran)
    "paper_nolayer_U1": {"from": "paper_nolayer_U1", "copies": 72, "steps": 760_000, "sample_every": 2500,
                         "blade_height": 130.0, "np": 2, "decorrelate_steps": 15_000, "decorrelate_copies": 31,
                         "restart_every": 5000, "when_named": True},
}


def _spread_args(wd: Path, name: str, out: Path, *, analyse_only: bool, quiet: bool) -> list[str]:
    o = SPREADS[name]
    args = ["dem", "spread", "--from", str(wd / o["from"]), "--workdir", str(wd / f"spread_{name}"),
            "--copies", str(o["copies"]), "--steps", str(o["steps"]), "--sample-every", str(o["sample_every"]),
            "--blade-height", str(o["blade_height"]), "--np", str(o["np"]),
            "--decorrelate-steps", str(o.get("decorrelate_steps", 0)), "-o", str(out)]
    for key in ("decorrelate_copies", "restart_every"):
        if key in o:
            args += [f"--{key.replace('_', '-')}", str(o[key])]
    if not analyse_only and (wd / f"spread_{name}" / "params.json").exists() and list((wd / f"spread_{name}").glob("restart.slot.[ab]")):
        args.append("--resume")
    return args + (["--analyse-only"] if analyse_only else []) + (["-q"] if quiet else [])


def run_all(workdir: str | Path, *, names: list[str] | None = None, quiet: bool = False) -> None:
    """Run the bundled simulations into ``workdir/NAME`` (skipping finished ones)."""

    wd = Path(workdir)
    for name, (p, parent) in RUNS.items():
        if names and name not in names:
            continue
        out = wd / name
        if (out / "restart.slot.final").exists():
            continue

        start = wd / parent / "restart.slot.final" if parent else None
        resume = newest_restart(out) is not None
        run_slot(p, out, start_from=None if resume else start, resume=resume, quiet=quiet)
        print(f"{name}: done", file=sys.stderr)

    for name, (p, settle, every) in PAPER_RUNS.items():
        if names is None or name not in names:  # hours each on one rank: only when named
            continue
        out = wd / name
        if (out / "restart.slot.final").exists() and load_run_params(out).steps >= p.steps:
            continue  # finished as planned (a finished run planned longer since is continued from its end)
        resume = newest_restart(out) is not None or settled_restart(out) is not None
        run_slot(p, out, resume=resume, settle_steps=settle, restart_every=every, quiet=quiet)
        print(f"{name}: done", file=sys.stderr)

    for name, o in SPREADS.items():
        if names and f"spread_{name}" not in names or o.get("when_named") and not names:
            continue
        if (wd / f"spread_{name}" / "restart.slot.final").exists():
            continue
        cli(_spread_args(wd, name, wd / f"spread_{name}.h5", analyse_only=False, quiet=quiet))


def write_all(workdir: str | Path, *, dest: str | Path | None = None, names: list[str] | None = None) -> list[Path]:
    """Analyse the finished runs and write ``dest/slot_NAME.h5`` (default: the package's data folder)."""

    wd = Path(workdir)
    dest = Path(dest) if dest else DATA_DIR
    out = []
    for name, (p, parent) in RUNS.items():
        if names and name not in names:
            continue
        if not (wd / name / "restart.slot.final").exists():
            print(f"{name}: not finished, skipped", file=sys.stderr)
            continue
        res = analyse_slot(wd / name, p)
        res.attrs["run_name"] = name
        res.attrs["started_from"] = parent or "loose wedge (initial_positions)"
        out.append(write_slot(dest / f"slot_{name}.h5", res, compact=True))

    for name in PAPER_RUNS:
        if names and name not in names or not (wd / name / "params.json").exists():
            continue
        # bundled as far as it ran: the file states the steps, passes, steady window and whether it finished
        res = analyse_slot(wd / name, load_run_params(wd / name))
        res.attrs["run_name"] = name
        res.attrs["started_from"] = "settled packing (settle/restart.settle.final: base at rest)"
        if not res.attrs["run_finished"]:
            print(f"{name}: unfinished ({res.attrs['passes_run']:.2f} passes), bundled as far as it ran", file=sys.stderr)
        out.append(write_slot(dest / f"slot_{name}.h5", res, compact=True))

    for name, o in SPREADS.items():
        if names and f"spread_{name}" not in names or o.get("when_named") and not names:
            continue
        run_dir = wd / f"spread_{name}"
        if not (run_dir / "restart.slot.final").exists():
            if not o.get("when_named") or not list(run_dir.glob("dump.*.slot")):
                print(f"spread_{name}: not finished, skipped", file=sys.stderr)
                continue
            # a run of hours: bundled as far as it ran (the file's run_finished, steps_run and time_run say how far)
            print(f"spread_{name}: unfinished, bundled as far as it ran", file=sys.stderr)
        if cli(_spread_args(wd, name, dest / f"spread_{name}.h5", analyse_only=True, quiet=True)) == 0:
            out.append(dest / f"spread_{name}.h5")
    return out


#: The attributes of a spread file that derive from its edges (y_minus, y_plus, Y, X).
_EDGE_FITS = ("A_X", "p_X", "t_v_X", "A_Y", "p_Y", "t_v_Y", "A_X_quad", "p_X_quad", "t_v_X_quad", "A_Y_quad", "p_Y_quad",
              "t_v_Y_quad", "Y_ratio", "t_v_Y_sim", "r2_Y", "h_layer", "measures", "domain_ok", "domain_ratio_last",
              "domain_ratio_max", "domain_first_failed_time", "domain_half_width", "domain_fraction", "domain_rule",
              "domain_reach_time_joint", "domain_reach_time_joint_quad")


def _provenance() -> dict:
    return {"remeasured": utc_now(), "remeasured_by": f"python -m profilometry.app.dem_bundle remeasure ({software_string()})"}


def remeasure_slot(path: str | Path, dest: str | Path | None = None) -> Path:
    """Recompute a slot file's master curve and its measures from its stored ``h`` (module docstring)."""
    ds = read_slot(path)
    a = ds.attrs
    if a.get("kind") != "slot":
        raise InputError(f"{path}: not a slot file (kind {a.get('kind')!r})")
    s, hs, measured = steady_measures(ds["x"], ds["h"], h_layer=float(a["h_layer"]), speed=float(a["speed"]), s_grid=ds["s"])
    ds.data_vars["master"] = (("s",), hs)
    a.update(measured)
    a.update(window_attrs(ds))
    if "atom_steps_per_s" not in a:  # runs bundled before their throughput was recorded: their logs were not kept
        a.update({"atom_steps_per_s": float("nan"), "ranks": 1, "run_steps": int(a["steps_run"]),
                  "throughput_note": "not recorded (the run's logs were not kept); one rank"})
    a.update({"measures": MEASURES, **_provenance()})
    return write_dataset(path if dest is None else dest, describe_dem(ds))


def window_attrs(ds) -> dict:
    """The steady window of a slot file found from its stored M_w(t) (:func:`models.dem.analysis.steady_window`),
    with its size (:func:`models.dem.analysis.size_attrs`) and the window its stored fields were averaged over."""
    a = ds.attrs
    p = SlotParams.from_dict(a["params"])
    t0, t1 = steady_window(ds["time"], ds["m_w"], window=STEADY_WINDOW_PASSES * p.length / p.speed, tol=STEADY_TOL)
    return {**steady_attrs(t0, t1, speed=p.speed, length=p.length), **size_attrs(p),
            "averaged_over_time": [float(a["steady_from_time"]), float(a["time_run"])]}


def remeasure_spread(path: str | Path, dest: str | Path | None = None) -> Path:
    """Recompute a spread file's edges, run-out and fits from its stored ``H_lateral`` and ``h_centre``."""
    ds = read_slot(path)
    a = ds.attrs
    if a.get("kind") != "spread":
        raise InputError(f"{path}: not a spread file (kind {a.get('kind')!r})")
    if "h_layer" in a:
        h_layer = float(a["h_layer"])
    elif not a.get("layer"):
        h_layer = 0.0
    else:
        raise InputError(f"{path}: a spreading run with a layer but no h_layer attribute; re-run 'write'")
    edge_level, t_min = float(a["edge_level"]), float(a["t_min"])
    edges = spread_edges(ds["y"], ds["H_lateral"], ds["x"], ds["h_centre"], edge_level=edge_level, h_layer=h_layer)
    for k, v in edges.items():
        ds.data_vars[k] = (("time",), v)
    series = {k: ds[k] for k in ("time", "H", "V", "mu_eff")} | edges
    fits = spread_fits(series, speed=float(a["speed"]), t_min=t_min, edge_level=edge_level, h_layer=h_layer,
                       half_width=float(a["y_centre"]))
    # only what the edges feed: the fits of H, V and mu_eff do not depend on them and keep their stored values
    a.update({k: fits[k] for k in _EDGE_FITS})
    a.update(spread_extra_fits(series | ({"M_w": ds["M_w"]} if "M_w" in ds else {}), speed=float(a["speed"]), t_min=t_min))
    a.update(_provenance())
    return write_dataset(path if dest is None else dest, describe_dem(ds))


def remeasure_all(*, source: str | Path | None = None, dest: str | Path | None = None) -> list[Path]:
    """:func:`remeasure_slot` and :func:`remeasure_spread` on every file of ``source`` (default the package's data folder)."""
    src = Path(source) if source else DATA_DIR
    out_dir = Path(dest) if dest else src
    out = [remeasure_slot(p, out_dir / p.name) for p in sorted(src.glob("slot_*.h5"))]
    out += [remeasure_spread(p, out_dir / p.name) for p in sorted(src.glob("spread_*.h5"))]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m profilometry.app.dem_bundle", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", choices=["run", "write", "remeasure"])
    ap.add_argument("workdir", nargs="?", help="folder of the runs ('run', 'write'); of the files to remeasure "
                                                "('remeasure', default the package's data folder)")
    ap.add_argument("--only", nargs="*", help="run names")
    ap.add_argument("--dest", help="output folder of 'write' and 'remeasure' (default: the package's data folder; "
                                   "for 'remeasure' the files are rewritten in place)")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    if a.stage == "remeasure":
        for path in remeasure_all(source=a.workdir, dest=a.dest):
            print(path)
        return 0
    if a.workdir is None:
        ap.error(f"{a.stage}: WORKDIR is required")
    if a.stage == "run":
        run_all(a.workdir, names=a.only, quiet=a.quiet)
    else:
        for path in write_all(a.workdir, dest=a.dest, names=a.only):
            print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
