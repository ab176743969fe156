"""``profilometry demo [--out DIR]``: the whole chain on the bundled sample data."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from profilometry.app.pipeline import run_experiment
from profilometry.core.errors import InputError

__all__ = ["sample_data_dir", "add_arguments", "run"]

def sample_data_dir() -> Path:
    """The ``sample_data/`` folder of the source tree (an editable install keeps it)."""
    here = Path(__file__).resolve().parents[2] / "sample_data"
    if not (here / "experiment.toml").is_file():
        raise InputError(f"{here}: sample data not found (the demo needs the source tree: python -m pip install -e .)")
    return here


#: run_experiment(out_dir=...) is --out.
FLAGS = {"out_dir": "--out"}
PATHS = {"output_folders": ["out"]}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="demo_out", help="output folder (default ./demo_out)")
    parser.add_argument("--force", action="store_true", help="re-run every step")


def run(args: argparse.Namespace) -> int:

    t = time.perf_counter()
    data = sample_data_dir()
    res = run_experiment(data / "experiment.toml", out_dir=Path(args.out), quiet=args.quiet, force=args.force)
    m = res.numbers.master
    truth = None
    tp = data / "truth.json"
    if tp.is_file():

        truth = json.loads(tp.read_text()).get("dune", {}).get("theta_M_deg")
    print(f"demo: {res.name} in {time.perf_counter() - t:.1f} s")
    if m is not None and m.theta_M_deg is not None:
        nan = float("nan")
        extra = f" (truth {truth:.2f}°)" if truth is not None else ""
        print(f"  theta_M = {m.theta_M_deg:.2f}°{extra}, s_tip = {m.s_tip if m.s_tip is not None else nan:.3f}, "
              f"Fr = {m.froude if m.froude is not None else nan:.3g}")
    print(f"  summary: {Path(res.files['summary']).resolve()}")
    return 0
