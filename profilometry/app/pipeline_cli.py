"""``profilometry run experiment.toml [more.toml | folder ...]``: the whole chain."""

from __future__ import annotations

import argparse
import sys

from profilometry.app.pipeline import expand_experiment_paths, run_experiment, run_many
from profilometry.core.errors import InputError

__all__ = ["add_arguments", "run"]

#: run_experiment(out_dir=...) is --out.
FLAGS = {"out_dir": "--out"}
PATHS = {"inputs": ["experiments"]}  # the files an experiment names are checked by the pipeline (--out)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiments", nargs="+", help="experiment.toml files, or folders of them")
    parser.add_argument("--out", help="output folder (one experiment) or campaign folder (several; one subfolder each)")
    parser.add_argument("--jobs", "-j", type=int, default=1, help="parallel processes for several experiments (default 1)")
    parser.add_argument("--scheduler", help="a dask.distributed scheduler address (tcp://host:8786), or 'local'")
    parser.add_argument("--force", action="store_true", help="re-run every step even if its inputs did not change")
    parser.add_argument("--no-dem", action="store_true", help="do not compare with the bundled DEM predictions")


def run(args: argparse.Namespace) -> int:

    if args.jobs < 1:
        raise InputError(f"--jobs: must be at least 1, got {args.jobs}")
    files = expand_experiment_paths(args.experiments)
    if len(files) == 1 and not args.scheduler:
        res = run_experiment(files[0], out_dir=args.out, quiet=args.quiet, force=args.force, with_dem=not args.no_dem)
        print(f"{res.name}: summary in {res.files['summary']}")
        return 0
    results, csv = run_many(files, out_root=args.out, jobs=args.jobs, scheduler=args.scheduler, quiet=args.quiet,
                            force=args.force, with_dem=not args.no_dem)
    failed = [r for r in results if r.error]
    for r in results:
        if r.error:
            print(f"profilometry run: error: {r.name}: {r.error.splitlines()[0]}", file=sys.stderr)
        else:
            print(f"{r.name}: summary in {r.files['summary']}")
    if csv is not None:
        print(f"campaign table: {csv}")
    if failed:
        print(f"profilometry run: {len(failed)} of {len(results)} experiments failed", file=sys.stderr)
        return 2
    return 0
