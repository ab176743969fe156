"""Issue 20 (any camera): the rendered set-ups of :mod:`profilometry.synthetic.setups` through the real chain.

For each set-up and seed: height RMS against the renderer's truth, coverage
(all of the visible line, and past the blade's corner zone), theta_M and
s_tip of the master curve against the dune's truth, the error of H, and the
NaN fraction of a 15 mm dropout.  Then mean and standard deviation of the
theta_M error over the seeds.

Usage::

    python benchmarks/any_camera.py [--setups webcam,low_angle,hires] [--seeds 0,1,2,3] [--frames 5]
"""

from __future__ import annotations

import argparse

import numpy as np

from profilometry.synthetic.setups import SETUPS, measure_setup


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setups", default=",".join(SETUPS))
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--frames", type=int, default=5)
    args = ap.parse_args()
    for name in args.setups.split(","):
        errs = []
        for seed in (int(s) for s in args.seeds.split(",")):
            r = measure_setup(name, frames=args.frames, seed=seed)
            errs.append(r.theta_error_deg)
            print(f"seed {seed}: {r.row()}", flush=True)
        print(f"{name}: theta_M error {np.mean(errs):+.2f} +- {np.std(errs):.2f} deg over {len(errs)} seeds\n", flush=True)


if __name__ == "__main__":
    main()
