"""Issues 20 and 26 (any camera): the rendered set-ups of :mod:`profilometry.synthetic.setups` through the real chain.

For each set-up and seed: height RMS against the renderer's truth, coverage
(all of the visible line, and past the blade's corner zone), theta_M and
s_tip of the master curve against the dune's truth and against the true
line's, the error of H, and the NaN fraction of a 15 mm dropout.  Then mean
and standard deviation of the theta_M error over the seeds.

With ``--plain`` the plain extractor of issue 26 runs on the same frames
(:func:`~profilometry.synthetic.setups.plain_heights`: per-column centre of
mass in +-6 px on red - (green + blue) / 2, triangulated with the *true* rig,
median-filtered over 9 points) and the package's height RMS is given as a
multiple of it.  With ``--calibrate`` the package extracts with the rig it
calibrates itself from rendered boards of each set-up's camera and sheet
(:func:`~profilometry.synthetic.setups.calibrated_rig`), not the true rig.

Usage::

    python benchmarks/any_camera.py [--setups webcam,low_angle,hires] [--seeds 0,1,2,3] [--frames 5] [--every 10]
    python benchmarks/any_camera.py --coarse --plain --calibrate --seeds 0 --frames 3   # issue 26's family

Measured (issue 26; 5 frames 10 s apart + 1 dropout frame, seed 0, each rig calibrated by the package from its
rendered boards; theta_M against the dune's master shape and against the true line's, see the README)::

    python benchmarks/any_camera.py --coarse --plain --calibrate --seeds 0 --frames 5

    set-up                 RMS package  plain     ratio  theta_M - dune  - true line  H error
    speckle_webcam         0.371 mm     0.659 mm  0.56   -0.37 deg       +0.07 deg    -0.3 %
    speckle_steep_wide     0.845 mm     1.623 mm  0.52   +0.28 deg       +0.72 deg    +2.3 %
    speckle_shallow_thin   0.243 mm     0.597 mm  0.41   -0.25 deg       -0.05 deg    -0.3 %
    speckle_low_angle      0.560 mm     0.992 mm  0.56   -0.64 deg       -0.20 deg    -0.7 %
    speckle_low_angle_hd   0.403 mm     0.800 mm  0.50   -0.24 deg       +0.20 deg    +0.3 %

Over seeds 1-3 (5 frames, the true rig) theta_M scatters by 0.4-0.9 deg per seed on the coarse cameras (the depth at
the blade, extrapolated over the blade's corner zone: 1-4 % rms per frame), so one seed's 0.5 deg is not a bias.
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from profilometry.synthetic.setups import COARSE, SETUPS, calibrated_rig, measure_setup


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setups", default=None, help=f"comma-separated names (default {','.join(SETUPS)}; with --coarse {','.join(COARSE)})")
    ap.add_argument("--coarse", action="store_true", help="issue 26's coarse set-ups under strong speckle")
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--every", type=float, default=10.0, help="time between the frames, s")
    ap.add_argument("--plain", action="store_true", help="also run the plain extractor on the same frames")
    ap.add_argument("--calibrate", action="store_true", help="extract with the rig the package calibrates from rendered boards")
    args = ap.parse_args()
    names = args.setups.split(",") if args.setups else list(COARSE if args.coarse else SETUPS)
    table = []
    for name in names:
        rig = None
        if args.calibrate:
            with tempfile.TemporaryDirectory() as folder:
                rig = calibrated_rig(name, folder)
        rs = []
        for seed in (int(s) for s in args.seeds.split(",")):
            r = measure_setup(name, frames=args.frames, seed=seed, every_s=args.every, rig=rig, plain=args.plain)
            rs.append(r)
            print(f"seed {seed}: {r.row()}", flush=True)
        errs = np.array([r.theta_error_deg for r in rs])
        line = np.array([r.theta_line_error_deg for r in rs])
        cov = np.array([r.coverage for r in rs])
        rms = float(np.mean([r.height_rms_mm for r in rs]))
        plain = float(np.mean([r.plain_rms_mm for r in rs]))
        print(f"{name}: theta_M error {errs.mean():+.2f} +- {errs.std():.2f} deg (worst {errs[np.argmax(np.abs(errs))]:+.2f}), "
              f"against the true line's {line.mean():+.2f} +- {line.std():.2f} (worst {line[np.argmax(np.abs(line))]:+.2f}); "
              f"rms {rms:.3f} mm; coverage {100 * cov.mean():.1f} % ({100 * cov.min():.1f}-{100 * cov.max():.1f}); "
              f"dropout NaN {100 * np.mean([r.dropout_nan for r in rs]):.0f} % over {len(rs)} seeds\n", flush=True)
        table.append((name, rs[0].rig_used, rms, plain, errs.mean(), line.mean(), float(np.mean([r.H_error for r in rs]))))
    print("| set-up | rig | height RMS, package | plain | ratio | theta_M - dune | theta_M - true line | H error |")
    print("|---|---|---|---|---|---|---|---|")
    for name, used, rms, plain, e, el, herr in table:
        ratio = f"{rms / plain:.2f}" if np.isfinite(plain) else "-"
        print(f"| {name} | {used} | {rms:.3f} mm | {plain:.3f} mm | {ratio} | {e:+.2f} deg | {el:+.2f} deg | {100 * herr:+.1f} % |")


if __name__ == "__main__":
    main()
