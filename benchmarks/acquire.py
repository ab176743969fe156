"""Issue 30: the sustained frame rate to disk of a machine-vision recording, with 0 frames dropped.

For each frame size (default 1024x1040 and 1600x1200) the virtual rig's laser
frames are rendered (a few, grey) and shown by Basler's emulated camera
(``pylon:emulation``, image-file mode, BMP so that the emulator reads them fast)
round and round.  Three figures per size and format:

- ``camera alone``: frames per second that the emulated camera delivers with
  nothing written (the source's own ceiling on this machine);
- ``writer alone``: frames per second that the lossless writer (FFV1 or PNG)
  stores from memory, without a camera (the plain baseline), and its CPU time
  a frame (what a free core would sustain: on a shared machine the wall-clock
  rates depend on the load, which is printed);
- ``acquire``: ``profilometry acquire`` through the SDK at each requested
  frame rate (``AcquisitionFrameRate``), with a writer queue of ``--buffer-mb``
  (much smaller than the recording, so that the queue cannot hide a writer
  slower than the camera): the measured rate, the frames dropped (gaps in the
  block ids) and those dropped because the writer's queue was full.

The sustained rate is the highest requested rate recorded with 0 dropped (and
at least 95 % of the requested rate measured); the sweep stops at the first
rate that drops.

Usage::

    python benchmarks/acquire.py [--sizes 1024x1040,1600x1200] [--formats ffv1,png] [--rates 5,8,10,12,15,20,30,40,60] [--frames 300]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

os.environ.setdefault("PYLON_CAMEMU", "1")

from profilometry.acquire.pylon_camera import open_pylon  # noqa: E402
from profilometry.acquire.recorder import acquire  # noqa: E402
from profilometry.acquire.writers import open_writer  # noqa: E402
from profilometry.synthetic.virtual_camera import DuneScene  # noqa: E402


def render(folder: Path, size: tuple[int, int], n: int) -> list[np.ndarray]:
    """``n`` grey laser frames of the virtual rig at ``size`` as BMP files in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    scene = DuneScene({"width": size[0], "height": size[1], "t_start_s": 3.0, "fps": 25.0})
    frames = []
    for k in range(n):
        grey = cv2.cvtColor(scene(k), cv2.COLOR_BGR2GRAY)
        cv2.imwrite(str(folder / f"{k:06d}.bmp"), grey)
        frames.append(grey)
    return frames


def features(size, folder) -> list[tuple[str, str]]:
    return [("Width", str(size[0])), ("Height", str(size[1])), ("PixelFormat", "Mono8"), ("TestImageSelector", "Off"),
            ("ImageFileMode", "On"), ("ImageFilename", str(folder))]


def camera_alone(size, folder, frames: int) -> float:
    dev = open_pylon("emulation", features=[*features(size, folder), ("AcquisitionFrameRateEnable", "0")])
    try:
        t0, n = None, 0
        for _ in dev.grab():
            t0 = time.perf_counter() if t0 is None else t0
            n += 1
            if n == frames:
                break
        return (n - 1) / (time.perf_counter() - t0)
    finally:
        dev.release()


def writer_alone(fmt: str, frames: list[np.ndarray], n: int, out: Path) -> tuple[float, float]:
    """Frames per second (wall clock) and CPU seconds per frame of the writer storing ``n`` frames from memory."""
    size = (frames[0].shape[1], frames[0].shape[0])
    writer, _ = open_writer(out, fmt, fps=25.0, size=size, is_color=False)
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(n):
        writer.write(k, frames[k % len(frames)])
    writer.close()
    return n / (time.perf_counter() - t0), (time.process_time() - c0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1024x1040,1600x1200")
    ap.add_argument("--formats", default="ffv1,png")
    ap.add_argument("--rates", default="5,8,10,12,15,20,30,40,60", help="requested frame rates, Hz, increasing")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--rendered", type=int, default=4, help="distinct rendered frames (the emulator shows them round and round)")
    ap.add_argument("--buffer-mb", type=float, default=64.0)
    ap.add_argument("--dir", default=None, help="where to write (default: a temporary folder)")
    ap.add_argument("--writer-only", action="store_true", help="only the camera's and the writer's own rates")
    args = ap.parse_args()
    root = Path(args.dir or tempfile.mkdtemp(prefix="bench-acquire-"))
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the start; writing to {root}", flush=True)
    for text in args.sizes.split(","):
        size = tuple(int(v) for v in text.lower().split("x"))
        src = root / f"src-{text}"
        frames = render(src, size, args.rendered)
        print(f"{text}: camera alone {camera_alone(size, src, args.frames):.1f} fps (emulated, image-file mode)", flush=True)
        for fmt in args.formats.split(","):
            w, cpu = writer_alone(fmt, frames, args.frames, root / f"writer-{text}-{fmt}")
            print(f"{text} {fmt}: writer alone {w:.1f} fps ({w * size[0] * size[1] / 1e6:.0f} MB/s of pixels); {1e3 * cpu:.0f} ms of CPU "
                  f"a frame, i.e. {1 / cpu:.0f} fps on one free core", flush=True)
            if args.writer_only:
                continue
            sustained = 0.0
            for rate in (float(r) for r in args.rates.split(",")):
                run = root / f"run-{text}-{fmt}-{rate:g}"
                res = acquire("pylon:emulation", run, max_frames=args.frames, fps=rate, fmt=fmt, buffer_mb=args.buffer_mb,
                              features=features(size, src), quiet=True)
                t = res.timing
                print(f"{text} {fmt}: acquire at {rate:g} fps: {t.frames} frames, measured {t.fps_measured:.1f} fps, "
                      f"{t.dropped} dropped ({res.record.writer_dropped} by the writer's queue)", flush=True)
                if t.dropped == 0 and t.frames == args.frames and t.fps_measured >= 0.95 * rate:
                    sustained = max(sustained, rate)
                else:
                    break  # a faster camera drops as many or more
            print(f"{text} {fmt}: sustained {sustained:g} fps to disk with 0 dropped over {args.frames} frames "
                  f"(queue {args.buffer_mb:g} MB)\n", flush=True)


if __name__ == "__main__":
    main()
