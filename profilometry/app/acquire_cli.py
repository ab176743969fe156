"""``profilometry acquire``: record an experiment from a camera with timestamps and metadata."""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys

from profilometry.acquire.pylon_camera import features_from_toml, parse_feature
from profilometry.acquire.recorder import acquire
from profilometry.core.errors import ParameterError, reword
from profilometry.core.log import log_to_stderr
from profilometry.io.meta import parse_meta

__all__ = ["add_arguments", "run", "FLAGS"]

#: the library's parameter names -> this command's flags, for error messages
FLAGS = {
    "camera": "--camera", "run_dir": "-o", "duration_s": "--duration", "max_frames": "--frames", "fps": "--fps", "width": "--width",
    "height": "--height", "fmt": "--format", "meta": "--meta", "rig": "--rig", "traverse": "--traverse",
    "traverse_clock": "--traverse-clock", "traverse_zero_mm": "--traverse-zero", "live": "--live", "every": "--live",
    "timestamps": "--timestamps", "virtual_config": "--virtual-config", "buffer_mb": "--buffer-mb", "min_free_mb": "--min-free-mb",
    "feature": "--feature", "trigger": "--trigger",
}

EPILOG = """\
examples:
  profilometry acquire --camera 0 --fps 25 --duration 60 --rig rig.json \\
      --meta name=sand_m1000 material=aquarium_sand mass_g=1000 r0_mm=250 omega_rad_s=0.05 -o runs/sand_m1000
  profilometry acquire --camera virtual:fps=25 --duration 20 -o runs/virtual   # no hardware
  profilometry acquire --camera cam.avi --format ffv1 -o runs/copy            # re-record a file losslessly
  profilometry acquire --camera pylon:40012345 --format ffv1 --fps 100 --frames 6000 \
      --feature PixelFormat=BayerRG8 --feature ExposureTime=2000 --feature Gain=0 \
      --feature Width=1600 --feature Height=600 --feature OffsetY=300 --rig rig.json -o runs/basler
  profilometry acquire --camera pylon:40012345 --trigger Line1 --fps 50 --features-from runs/basler/experiment.toml -o runs/trig
  profilometry acquire --camera pylon:emulation --frames 100 -o runs/emu    # Basler's emulated camera, no hardware

A machine-vision camera (Basler, through pypylon: pip install 'profilometry[pylon]') is set
by its GenICam features, in the order given (Width before OffsetX); they are read back
into camera.json (with every feature the camera has) and into experiment.toml's
[camera.features], which --features-from reads for the next recording. Its frames.csv
adds block_id and device_timestamp (the camera's frame id and clock ticks); drops are
counted from the gaps in the ids.

RUN_DIR gets frames/ (or video.mkv), frames.csv (frame,t_capture_s,dropped,t_host_s[,block_id,device_timestamp]),
camera.json, rig.json, traverse.csv and experiment.toml (for 'profilometry run').
Exit status: 0 complete; 2 bad input; 1 stopped early (disk full, camera lost), with
everything recorded so far kept; 130 interrupted (Ctrl-C), the same.
"""


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


PATHS = {"inputs": ["camera", "rig", "traverse", "virtual_config", "features_from"], "output_folders": ["out"]}  # checked by app.cli


def _feature(text: str) -> tuple[str, str]:
    try:
        return parse_feature(text)
    except Exception as exc:  # noqa: BLE001 - argparse reports it against --feature
        raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[-1]) from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EPILOG
    parser.add_argument("--camera", required=True, metavar="SRC", help="device index (0), video file, stream URL, virtual:[key=value,...] for the virtual rig, "
                        "or pylon:SERIAL / pylon:emulation for a Basler machine-vision camera")
    parser.add_argument("-o", "--out", required=True, metavar="RUN_DIR", help="new (or empty) folder for the recording; an older recording is never overwritten")
    parser.add_argument("--duration", type=_float, metavar="S", help="seconds to record (default: until the source ends or Ctrl-C)")
    parser.add_argument("--frames", type=_int, metavar="N", help="frames to record (instead of or with --duration)")
    parser.add_argument("--fps", type=_float, metavar="F", help="frame rate to request and to judge drops against (default: the camera's)")
    parser.add_argument("--width", type=_int, metavar="PX", help="frame width to request from the camera")
    parser.add_argument("--height", type=_int, metavar="PX", help="frame height to request from the camera")
    parser.add_argument("--format", choices=("png", "ffv1"), default="png", help="lossless PNG frames (default) or one FFV1 video (video.mkv)")
    parser.add_argument("--rig", metavar="RIG_JSON", help="the rig to record with (copied into RUN_DIR; used by --live)")
    parser.add_argument("--meta", nargs="+", action="extend", default=[], metavar="KEY=VALUE", help="experiment metadata for experiment.toml: name, material, mass_g, r0_mm, omega_rad_s, delta_mm, t0_s, fps, ...")
    parser.add_argument("--traverse", metavar="LOG", help="traverse position log (CSV with t_s,y_mm, read at the end) or serial:PORT[@BAUD][,poll=CMD]")
    parser.add_argument("--traverse-clock", choices=("epoch", "run"), default="epoch", help="times in the traverse CSV: Unix seconds (default) or seconds since the first frame")
    parser.add_argument("--traverse-zero", type=_float, default=0.0, metavar="MM", help="traverse position at which the rig's laser sheet was calibrated (default 0)")
    parser.add_argument("--live", type=_int, metavar="N", help="live view: heights of every Nth frame on stderr with a line-quality indicator")
    parser.add_argument("--timestamps", choices=("auto", "camera", "host"), default="auto", help="clock of t_capture_s (default: the camera's when it reports one)")
    parser.add_argument("--virtual-config", metavar="JSON", help="options of the virtual camera (see profilometry.synthetic.virtual_camera.DEFAULTS)")
    parser.add_argument("--buffer-mb", type=_float, default=512.0, metavar="MB", help="memory for frames waiting to be written (default 512)")
    parser.add_argument("--min-free-mb", type=_float, default=100.0, metavar="MB", help="stop cleanly when less disk space is left (default 100)")
    parser.add_argument("--feature", type=_feature, action="append", default=[], metavar="NAME=VALUE",
                        help="a GenICam feature of a machine-vision camera, e.g. ExposureTime=2000 (us), Gain=0, PixelFormat=Mono8, "
                             "AcquisitionFrameRate=100, Width/Height/OffsetX/OffsetY (the ROI); repeat it, set in order")
    parser.add_argument("--features-from", metavar="TOML", help="GenICam features from the [camera.features] table of a TOML file "
                        "(an earlier recording's experiment.toml); --feature wins")
    parser.add_argument("--trigger", default="free", metavar="MODE", help="machine-vision cameras: free (default, the camera's own rate), "
                        "Line1 (a hardware trigger on input line 1; Line2 ...) or software (fired at --fps)")


def run(args: argparse.Namespace) -> int:
    """Run ``acquire`` from parsed arguments; returns the exit status.

    The recorder's notes, warnings, live view and summary are shown on stderr
    (also with ``--quiet``, which only hides the progress bar).
    """
    quiet = bool(getattr(args, "quiet", False))
    with _sigterm_stops(), log_to_stderr("profilometry acquire", level=logging.INFO):
        try:
            res = _acquire(args, quiet)
        except ParameterError as exc:
            raise reword(exc, FLAGS) from None
    if res.record.complete:
        return 0
    n = len(res.record.frames)
    print(f"profilometry acquire: stopped early ({res.record.stopped}); the {n} frames recorded so far are kept in {res.run_dir}", file=sys.stderr)
    return 130 if res.record.interrupted else 1


@contextlib.contextmanager
def _sigterm_stops():
    """While recording, SIGTERM (``kill PID``) stops cleanly like Ctrl-C."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _acquire(args: argparse.Namespace, quiet: bool):
    return acquire(
        args.camera,
        args.out,
        duration_s=args.duration,
        max_frames=args.frames,
        fps=args.fps,
        width=args.width,
        height=args.height,
        fmt=args.format,
        meta=parse_meta(args.meta),
        rig=args.rig,
        traverse=args.traverse,
        traverse_clock=args.traverse_clock,
        traverse_zero_mm=args.traverse_zero,
        virtual_config=args.virtual_config,
        live=args.live,
        timestamps=args.timestamps,
        buffer_mb=args.buffer_mb,
        min_free_mb=args.min_free_mb,
        features=_features(args),
        trigger=args.trigger,
        quiet=quiet,
    )


def _features(args: argparse.Namespace) -> list[tuple[str, str]]:
    """``--features-from`` then ``--feature`` (a feature given on both is set once, to ``--feature``'s value, in the file's place)."""
    pairs = dict(features_from_toml(args.features_from)) if getattr(args, "features_from", None) else {}
    for name, value in getattr(args, "feature", None) or []:
        pairs[name] = value
    return list(pairs.items())
