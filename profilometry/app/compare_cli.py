"""``profilometry compare``: an experiment's master curve and edge tracks against models and DEM."""

from __future__ import annotations

import argparse
from pathlib import Path

from profilometry.app.pipeline import compare_files
from profilometry.core.errors import InputError
from profilometry.core.files import require_file, write_json

PATHS = {"inputs": ["master", "perpendicular", "lateral", "lateral_model"], "outputs": ["output"], "output_folders": ["plot_dir"]}

__all__ = ["add_arguments", "run"]

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("master", help="master.h5 of the experiment")
    parser.add_argument("--perpendicular", help="perpendicular model CSV (x_mm,h_mm) from 'profilometry model perpendicular'")
    parser.add_argument("--lateral", help="lateral.h5 of the experiment")
    parser.add_argument("--lateral-model", help="lateral_model.h5 from 'profilometry model lateral'")
    parser.add_argument("--no-dem", action="store_true", help="leave out the bundled DEM master curves")
    parser.add_argument("--plot-dir", default=None, help="folder for compare_master.png / compare_lateral.png (default: beside -o)")
    parser.add_argument("-o", "--output", required=True, help="compare.json with the RMS gaps")


def run(args: argparse.Namespace) -> int:

    master = require_file(args.master, "master file")
    for opt in ("perpendicular", "lateral", "lateral_model"):
        if getattr(args, opt):
            require_file(getattr(args, opt), f"--{opt.replace('_', '-')} file")
    if bool(args.lateral) != bool(args.lateral_model):
        raise InputError("--lateral and --lateral-model: give both or neither")
    out = Path(args.output)
    plot_dir = Path(args.plot_dir) if args.plot_dir else (out.parent if str(out.parent) else Path("."))
    plot_dir.mkdir(parents=True, exist_ok=True)
    res = compare_files(master=master, perpendicular_csv=args.perpendicular, lateral=args.lateral,
                        lateral_model=args.lateral_model, with_dem=not args.no_dem, out_dir=plot_dir, name=master.stem)
    write_json(out, res.to_json())
    if not args.quiet:
        for label, v in res.curve_gaps.items():
            print(f"master curve vs {label}: RMS gap of h/H = {v:.4f}")
        if res.has_lateral:
            for track in ("y_minus", "y_plus", "y_max", "H_max"):
                print(f"lateral {track}: RMS gap = {getattr(res, f'gap_{track}_mm'):.3g} mm")
    return 0
