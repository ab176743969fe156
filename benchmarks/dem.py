"""Benchmark of the DEM slot on LAMMPS: atom-steps/s per core, analysis overhead, 1 vs 2 MPI ranks.

Usage::

    python benchmarks/dem.py [--restart RESTART] [--steps 4000] [--workdir /tmp/dem-bench]

Without ``--restart`` a reduced slot (60 x 5 DELTA, 6 500 grains, the bundled set-up) is
settled for ``--settle`` steps first, so that the timings are on a dense packing.  Timings:

1. one rank, no dumps or series (LAMMPS' own ``Performance`` line), with the package's
   contact kernel (``gran/hooke``) and, as the baseline, the same law in ``pair_style granular``;
2. one rank with outputs (series and dumps every 1 000 steps, twice the bundled rate), and
   the Python analysis of those outputs: overhead = (LAMMPS Output time + analysis time) /
   loop time;
3. two ranks (``comm_style tiled`` + ``fix balance rcb``): speed-up over (1).

With ``--paper`` the paper-size slot instead (150 x 5 DELTA, 20 000 grains, blade 20 radii up:
``models.dem.params.PAPER_NX``, ``PAPER_PARTICLES``): a short throughput measurement (``--steps``, e.g. 200)
on one rank (and two unless ``--no-mpi``), with the other kernel on one rank as the baseline, from ``--restart`` (a restart file of a paper-size run, e.g.
``/work/dem_runs/paper_layer_U1/restart.slot.a``) or from a packing settled for ``--settle`` steps::

    python benchmarks/dem.py --paper --steps 200 [--restart RESTART] [--no-mpi]

The machine is shared: numbers vary with the load; run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.dem import inputs as I  # noqa: E402
from models.dem.analysis import analyse_slot  # noqa: E402
from models.dem.params import PAPER_NX, PAPER_PARTICLES, ContactParams, SlotParams  # noqa: E402
from models.dem.parse import parse_loop_time, parse_performance, parse_section_times  # noqa: E402
from models.dem.run import run_lammps, run_slot, settle_slot  # noqa: E402


def _timed(p, wd: Path, restart: Path, *, np_: int, dump: bool, sample_every: int) -> dict:
    q = p.replace(sample_every=sample_every)
    text = I.slot_input_text(q, restart_file=str(restart), reset_time=True, dump=dump, tiled=np_ > 1,
                             balance_every=1000 if np_ > 1 else 0, dump_file="dump.0.slot", series_file="series.0.txt",
                             restart_prefix="bench", restart_every=10 ** 9)
    if not dump:
        text = text.replace(f"fix series all ave/time 1 {sample_every} {sample_every}", "fix series all ave/time 1 1 1000000000")
    wd.mkdir(parents=True, exist_ok=True)
    for f in wd.glob("*"):
        f.unlink()
    t0 = time.perf_counter()
    log = run_lammps(text, wd, np=np_, quiet=True)
    wall = time.perf_counter() - t0
    txt = log.read_text()
    perf, loop = parse_performance(txt)[-1], parse_loop_time(txt)[-1]
    return {"ranks": np_, "outputs": dump, "loop_s": loop["seconds"], "output_s": parse_section_times(txt).get("Output"), "wall_s": wall, "atoms": loop["atoms"],
            "steps": loop["steps"], "atom_steps_per_s": perf.get("atom_steps_per_s"),
            "atom_steps_per_s_per_core": perf.get("atom_steps_per_s", float("nan")) / np_}


def _paper(a, wd: Path) -> int:
    """Throughput of the paper-size slot over ``a.steps`` steps (no outputs), 1 (and 2) ranks."""
    p = SlotParams(speed=1.0, layer=True, particles=PAPER_PARTICLES[0], nx=PAPER_NX, ny=5, steps=a.steps,
                   contact=ContactParams(style=a.pair_style))
    restart = Path(a.restart).resolve() if a.restart else settle_slot(p, wd / "paper_settle", steps=a.settle, quiet=True)
    out = {"host_cpus": os.cpu_count(), "load_avg": os.getloadavg(), "pair_style": a.pair_style,
           "slot": f"{p.nx} x {p.ny} DELTA, {p.particles} grains, blade {p.gap:g} radii up", "from": str(restart),
           "steps_per_pass_U1": p.length / p.contact.dt}
    out["one_rank"] = _timed(p, wd / "paper_r1", restart, np_=1, dump=False, sample_every=max(1, a.steps // 2))
    # the plain baseline in the same run: the same contact law in LAMMPS' general pair_style granular
    other = "granular" if a.pair_style == "gran/hooke" else "gran/hooke"
    q = p.replace(contact=ContactParams(style=other))
    out[f"one_rank_{other}"] = _timed(q, wd / "paper_r1_other", restart, np_=1, dump=False, sample_every=max(1, a.steps // 2))
    out[f"speed_ratio_{a.pair_style}_over_{other}"] = (out["one_rank"]["atom_steps_per_s"]
                                                       / out[f"one_rank_{other}"]["atom_steps_per_s"])
    if not a.no_mpi:
        out["two_ranks"] = _timed(p, wd / "paper_r2", restart, np_=2, dump=False, sample_every=max(1, a.steps // 2))
        out["speedup_2_ranks"] = out["one_rank"]["loop_s"] / out["two_ranks"]["loop_s"]
    r = out["one_rank"]
    out["hours_per_pass_U1_one_rank"] = out["steps_per_pass_U1"] / (r["steps"] / r["loop_s"]) / 3600
    out["load_avg_after"] = os.getloadavg()
    print(json.dumps(out, indent=1))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--restart", help="restart file of an evolved slot (the bundled layer_U1 run, say)")
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--settle", type=int, default=20000)
    ap.add_argument("--workdir", default="/tmp/dem-bench")
    ap.add_argument("--no-mpi", action="store_true", help="skip the 2-rank run")
    ap.add_argument("--pair-style", choices=("granular", "gran/hooke"), default="gran/hooke",
                    help="kernel of the contact law timed (default gran/hooke, the package's); the other one is "
                         "timed on one rank too, as the baseline (the same law: models.dem.params.ContactParams)")
    ap.add_argument("--paper", action="store_true", help="the paper-size slot (150 x 5 DELTA, 20 000 grains): "
                                                        "throughput only")
    a = ap.parse_args(argv)
    wd = Path(a.workdir)
    if a.paper:
        return _paper(a, wd)
    p = SlotParams(speed=1.0, layer=True, particles=6500, nx=60, ny=5, steps=a.steps,
                   contact=ContactParams(style=a.pair_style))
    if a.restart:
        restart = Path(a.restart).resolve()
    else:
        run_slot(p.replace(steps=a.settle, sample_every=a.settle // 2), wd / "settle", quiet=True)
        restart = (wd / "settle" / "restart.slot.final").resolve()
    out = {"host_cpus": os.cpu_count(), "load_avg": os.getloadavg(), "pair_style": a.pair_style}
    out["one_rank"] = _timed(p, wd / "r1", restart, np_=1, dump=False, sample_every=2000)
    other = "granular" if a.pair_style == "gran/hooke" else "gran/hooke"
    q = p.replace(contact=ContactParams(style=other))
    out[f"one_rank_{other}"] = _timed(q, wd / "r1_other", restart, np_=1, dump=False, sample_every=2000)
    out[f"speed_ratio_{a.pair_style}_over_{other}"] = (out["one_rank"]["atom_steps_per_s"]
                                                       / out[f"one_rank_{other}"]["atom_steps_per_s"])
    prod = _timed(p, wd / "r1_out", restart, np_=1, dump=True, sample_every=1000)
    t0 = time.perf_counter()
    analyse_slot(wd / "r1_out", p.replace(sample_every=1000), steady_fraction=1.0)
    prod["analysis_s"] = time.perf_counter() - t0
    out["one_rank_with_outputs"] = prod
    base = out["one_rank"]["loop_s"]
    # LAMMPS' own Output time (dumps, series) plus the Python analysis, over the loop time; the raw
    # difference of the two loop times is also given but is mostly noise on a shared machine
    out["analysis_overhead"] = (prod["output_s"] + prod["analysis_s"]) / prod["loop_s"]
    out["loop_time_ratio_with_outputs"] = prod["loop_s"] / base
    if not a.no_mpi:
        out["two_ranks"] = _timed(p, wd / "r2", restart, np_=2, dump=False, sample_every=2000)
        out["speedup_2_ranks"] = base / out["two_ranks"]["loop_s"]
    out["load_avg_after"] = os.getloadavg()
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
