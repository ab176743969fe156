"""Issue 20 (any camera): the rendered set-ups of :mod:`profilometry.synthetic.setups` through the real chain.

For each set-up and seed: height RMS against the renderer's truth, coverage
(all of the visible line, and past the blade's corner zone), theta_M and
s_tip of the master curve against the dune's truth, the error of H, and the
NaN fraction of a 15 mm dropout.  Then mean and standard deviation of the
theta_M error over the seeds.

Usage::

    python benchmarks/any_camera.py [--setups webcam,low_angle,hires] [--seeds 0,1,2,3] [--frames 5] [--every 10]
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
    ap.add_argument("--every", type=float, default=10.0, help="time between the frames, s")
    args = ap.parse_args()
    for name in args.setups.split(","):
        rs = []
        for seed in (int(s) for s in args.seeds.split(",")):
            r = measure_setup(name, frames=args.frames, seed=seed, every_s=args.every)
            rs.append(r)
            print(f"seed {seed}: {r.row()}", flush=True)
        errs = np.array([r.theta_error_deg for r in rs])
        line = np.array([r.theta_line_error_deg for r in rs])
        cov = np.array([r.coverage for r in rs])
        print(f"{name}: theta_M error {errs.mean():+.2f} +- {errs.std():.2f} deg (worst {errs[np.argmax(np.abs(errs))]:+.2f}), "
              f"against the true line's {line.mean():+.2f} +- {line.std():.2f} (worst {line[np.argmax(np.abs(line))]:+.2f}); "
              f"rms {np.mean([r.height_rms_mm for r in rs]):.3f} mm; coverage {100 * cov.mean():.1f} % ({100 * cov.min():.1f}-{100 * cov.max():.1f}); "
              f"dropout NaN {100 * np.mean([r.dropout_nan for r in rs]):.0f} % over {len(rs)} seeds\n", flush=True)


if __name__ == "__main__":
    main()
