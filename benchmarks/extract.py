"""Throughput and accuracy of ``profilometry extract`` against the plain baseline of issue 4.

Renders 1600x1200 colour MJPG videos (JPEG quality 95) of a laser line on a
speckled granular dune (a few distinct frames, repeated, so that the video is
long without hours of rendering; decoding costs the same), one video per clip
length of ``--frames`` (e.g. ``300,1200``) and per renderer (``--renderer``):
the package's virtual rig (:mod:`profilometry.synthetic.laser`, a dropout and
the blade in view) and an independent simple renderer written here (a
Gaussian stripe per column along the projected line, speckle and a smooth
grain texture; no code of the package), with a rig whose calibration has
uncertainties (so that ``h_std_sys`` is computed as for a real rig), then
measures in one run:

- decode only: ``cv2.VideoCapture.read`` in a loop;
- for every clip length, ``--repeat`` pairs, each clip's baseline beside it:
  the plain baseline (decode, full-frame red excess, per-column centre of mass
  in +-6 px around the brightest pixel, the same triangulation, one thread), and
  ``profilometry.extract.driver.extract`` (search band, local background,
  detector, edge-preserving smoothing, HDF5 output; decoding included, in
  worker processes that also decode the MJPG frames down to the search band's
  last row) in a fresh Python process, so that it pays its workers' start-up
  as a command would; the ratio of each pair, their median and range, and how
  many cores the pair really got (other jobs share the machine);
- CPU time per frame of every stage, and from it the throughput on two idle cores;

and the height RMS error of both against the renderer's truth (distinct frames).

Usage::

    python benchmarks/extract.py [--frames 300,1200] [--distinct 8] [--out /tmp/profilometry-bench] [--table] [--repeat 3]
                                 [--renderer both|package|independent] [--quick] [--reuse] [--wait-idle S]

The last lines are a table of the pairs (frames/s of both, the ratio's median
and range), with the commit measured and the machine's load average.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from profilometry.core.geometry import Camera, Plane, look_at_pose, project_points
from profilometry.core.rig import Rig
from profilometry.extract.baseline import plain_baseline
from profilometry.extract.batch import PROCESS_MIN_FRAMES
from profilometry.extract.driver import extract
from profilometry.extract.extractor import LineExtractor
from profilometry.io.profiles import read_profiles
from profilometry.io.rig import save_rig
from profilometry.io.sources import _simplejpeg, decode_jpeg
from profilometry.synthetic.laser import GrainTexture, LaserRenderer, wedge_height, write_video

X_GRID = np.arange(0.0, 300.01, 0.5)
#: the videos' JPEG quality
JPEG_QUALITY = 95
#: the rig's calibration uncertainties (rig.json quality): every kind of perturbation of extract.uncertainty
QUALITY = {"intrinsics_std": {"fx": 0.8, "fy": 0.8, "cx": 0.6, "cy": 0.6, "k1": 0.004, "k2": 0.01, "p1": 2e-4, "p2": 2e-4, "k3": 0.008},
           "table_rms_px": 0.2, "laser_plane_error_mm": 0.1}
RENDERERS = ("package", "independent")


def bench_rig() -> Rig:
    """Camera 1600x1200 about 750 mm from the line, ~0.67 mm of height per pixel of line shift, calibrated with
    uncertainties (:data:`QUALITY`)."""
    rvec, tvec = look_at_pose([150.0, -400.0, 450.0], [150.0, 200.0, 0.0])
    cam = Camera([[1400.0, 0, 800.0], [0, 1400.0, 600.0], [0, 0, 1]], (-0.1, 0.05, 0.0, 0.0, 0.0), rvec, tvec, (1600, 1200))
    return Rig(cam, Plane([0.0, 1.0, 0.0], 200.0), "red", quality=QUALITY)


def render_independent(rig: Rig, n: int, seed: int = 1):
    """Frames of a simple renderer independent of the package: the dune ``h(x) = H (1 - x / L)^1.5`` on the sheet,
    projected with OpenCV; in every column a Gaussian stripe (sigma 1.7 px) across the projected line, its amplitude
    under speckle correlated over a few columns; a smooth grey grain texture, a blue-tinted ambient light, read noise.
    Returns the frames (BGR uint8) and the true heights on :data:`X_GRID`."""
    rng = np.random.default_rng(seed)
    cam = rig.camera
    W, H = cam.image_size
    n_y, d = rig.laser_plane.normal, rig.laser_plane.d
    v = np.arange(H, dtype=np.float32)[:, None]
    frames, truths = [], []
    for i in range(n):
        top, length = 50.0 + 1.5 * i, 150.0 + 2.0 * i
        x = np.linspace(-20.0, 330.0, 8000)
        z = np.where(x < length, top * np.clip(1.0 - x / length, 0.0, 1.0) ** 1.5, 0.0)
        pts = np.column_stack([x, (d - n_y[0] * x - n_y[2] * z) / n_y[1], z])
        uv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), cam.rvec, cam.tvec, cam.camera_matrix, cam.dist_coeffs)
        uv = uv.reshape(-1, 2)
        o = np.argsort(uv[:, 0])
        cols = np.arange(W, dtype=np.float64)
        line_v = np.interp(cols, uv[o, 0], uv[o, 1], left=np.nan, right=np.nan).astype(np.float32)
        speckle = cv2.GaussianBlur(rng.gamma(2.0, 0.5, (1, W)).astype(np.float32), (0, 0), 1.5).ravel()
        stripe = 170.0 * speckle[None, :] * np.exp(-0.5 * ((v - line_v[None, :]) / 1.7) ** 2)
        stripe = np.nan_to_num(stripe)
        grain = cv2.GaussianBlur(rng.normal(0.0, 1.0, (H, W)).astype(np.float32), (0, 0), 2.0) * 40.0 + 70.0
        img = np.empty((H, W, 3), np.float32)
        for c, (tint, leak) in enumerate(((1.15, 0.08), (1.0, 0.12), (0.9, 1.0))):  # B, G, R
            img[..., c] = tint * grain + leak * stripe + rng.normal(0.0, 1.5, (H, W))
        frames.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        truths.append(np.where(X_GRID < length, top * np.clip(1.0 - X_GRID / length, 0.0, 1.0) ** 1.5, 0.0))
    return frames, truths


def render(rig: Rig, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    r = LaserRenderer(rig.camera, colour="red", stripe_fwhm_px=4.0, power=180.0)
    tex = GrainTexture(rng, centre=(150.0, -300.0), contrast=0.3)
    dune = wedge_height(60.0, 0.6, front_radius=3.0)
    frames, truths = [], []
    for i in range(n):
        f, t = r.render(rig.laser_plane, dune, rng=rng, texture=tex, table_angle=0.01 * i, speckle_contrast=0.7, speckle_px=1.2,
                        ambient=40.0, ambient_bgr=(0.9, 1.0, 1.15), read_noise=1.5, shot_noise=0.3, jpeg_quality=None,
                        x_range=(0.0, 320.0), blade_height=80.0, dropouts=[(150.0, 170.0)])
        frames.append(f)
        truths.append(t.height_on_grid(X_GRID))
    return frames, truths


def _baseline_fps(video: Path, rig: Rig) -> float:
    """Frames per second of the plain baseline over the whole video, decoding included (one thread)."""
    cap = cv2.VideoCapture(str(video))
    t = time.perf_counter()
    n = 0
    while True:
        ok, f = cap.read()
        if not ok:
            break
        plain_baseline(f, rig, X_GRID)
        n += 1
    cap.release()
    return n / (time.perf_counter() - t)


def _extract_fps_fresh(video: Path, rig_path: Path, target: Path, threads: int) -> tuple[float, str]:
    """Frames per second of ``extract`` in a fresh Python process (its worker start-up included), and how the frames were shared."""
    code = ("import json, logging, time\n"
            "logging.basicConfig(level=logging.WARNING, format='%(message)s')\n"
            "logging.getLogger('profilometry.extract.batch').setLevel(logging.DEBUG)\n"
            "from profilometry.extract.driver import extract\n"
            "t = time.perf_counter()\n"
            f"r = extract({str(video)!r}, {str(rig_path)!r}, {str(target)!r}, quiet=True, threads={int(threads)}, "
            "x_range=(0, 300), dx=0.5)\n"
            "print(json.dumps({'fps': r.frames / (time.perf_counter() - t)}))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    ready = re.search(r"ready after ([0-9.]+) s", res.stderr)
    share = re.search(r"frames processed (.*)", res.stderr)
    how = share.group(1).strip() if share else ""
    how += f" (worker processes ready after {ready.group(1)} s)" if ready else ""
    return float(json.loads(res.stdout.strip().splitlines()[-1])["fps"]), how


def _effective_cores() -> float:
    """How many cores two threads get right now (other jobs share the machine): 2 on an idle 2-core machine."""
    a = np.random.default_rng(0).random((600, 800)).astype(np.float32)
    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        t = time.perf_counter()
        for _ in range(10):
            cv2.GaussianBlur(a, (0, 0), 5)
        one = time.perf_counter() - t
        ths = [threading.Thread(target=lambda: [cv2.GaussianBlur(a, (0, 0), 5) for _ in range(10)]) for _ in range(2)]
        t = time.perf_counter()
        [th.start() for th in ths]
        [th.join() for th in ths]
        two = time.perf_counter() - t
    finally:
        cv2.setNumThreads(cv_threads)
    return 2 * one / two


def _wait_for_cores(wait_s: float, cores: float = 1.7) -> float:
    """Wait up to ``wait_s`` for the machine to leave ``cores`` cores free (other jobs share it); the cores free then."""
    deadline = time.monotonic() + wait_s
    free = _effective_cores()
    while free < cores and time.monotonic() < deadline:
        time.sleep(2.0)
        free = _effective_cores()
    return free


def _pairs(videos: dict, rig: Rig, rig_path: Path, out: Path, *, repeat: int, threads: int, wait_s: float = 0.0) -> dict:
    """``repeat`` rounds over the clips (``(renderer, frames) -> video``); in each, every clip's baseline and its
    extract side by side.  Returns ``clip -> [(baseline fps, extract fps, load average), ...]``."""
    pairs: dict = {c: [] for c in videos}
    for k in range(repeat):
        for (renderer, n), video in videos.items():
            cores = _wait_for_cores(wait_s)
            fb = _baseline_fps(video, rig)
            fo, how = _extract_fps_fresh(video, rig_path, out / f"profiles_{renderer}_{n}_{k}.h5", threads)
            load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
            pairs[(renderer, n)].append((fb, fo, load))
            print(f"{renderer:11s} {n:5d} frames, pair {k + 1}: baseline {fb:5.1f}, extract {fo:6.1f} frames/s, ratio {fo / fb:.2f}x "
                  f"[load {load:.1f}, {cores:.2f} cores free; {how}]", flush=True)
    return pairs


def _commit() -> str:
    """The commit measured (with ``+`` when the working tree has changes), or ``?``."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here, capture_output=True, text=True,
                               check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"
    return rev + ("+" if dirty else "")


def _table(pairs: dict, threads: int) -> None:
    """The pairs as a markdown table: frames/s of both (medians), the ratio's median and range, the load."""
    print(f"\ncommit {_commit()}, {os.cpu_count()} cores, extract --threads {threads}, 1600x1200 MJPG (quality {JPEG_QUALITY})")
    print("| video | frames | plain extractor (frames/s) | profilometry extract (frames/s) | ratio, median (range) | load average |")
    print("|---|---|---|---|---|---|")
    for (renderer, n), runs in pairs.items():
        fb, fo, load = (np.array(v) for v in zip(*runs))
        r = fo / fb
        print(f"| {renderer} | {n} | {np.median(fb):.0f} | {np.median(fo):.0f} | {np.median(r):.2f}x ({r.min():.2f}-{r.max():.2f}) "
              f"| {load.min():.1f}-{load.max():.1f} |")


def _machine_busy_s() -> float | None:
    """CPU seconds the whole machine has been busy (Linux /proc/stat), or None."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (sum(v[:3]) + sum(v[5:8])) / os.sysconf("SC_CLK_TCK")


def rms(hs, truths, keep):
    e = np.concatenate([(h - t)[np.isfinite(t) & keep] for h, t in zip(hs, truths)])
    cov = np.mean([np.isfinite(h[np.isfinite(t) & keep]).mean() for h, t in zip(hs, truths)])
    return float(np.sqrt(np.nanmean(e**2))), float(cov)


def _clips(rig: Rig, out: Path, lengths: list[int], distinct: int, threads: int, reuse: bool = False, renderer: str = "package"):
    """The truths of the distinct rendered frames, and one MJPG video per clip length (those of an earlier run with ``reuse``)."""
    cached = out / f"truths_{renderer}_{distinct}.npy"
    videos = {n: out / f"bench_{renderer}_{distinct}_{n}.avi" for n in lengths}
    if reuse and cached.is_file() and all(v.is_file() for v in videos.values()):
        truths = list(np.load(cached))
        print(f"reusing the {renderer} videos and truths of {out}")
    else:
        t = time.perf_counter()
        frames, truths = (render if renderer == "package" else render_independent)(rig, distinct)
        print(f"rendered {distinct} distinct 1600x1200 frames ({renderer} renderer) in {time.perf_counter() - t:.1f} s")
        np.save(cached, np.asarray(truths))
        for n in lengths:
            write_video(videos[n], (frames[i % len(frames)] for i in range(n)), fps=30.0, quality=JPEG_QUALITY)
    for n, v in videos.items():
        print(f"video: {v} ({n} frames, MJPG quality {JPEG_QUALITY}, {v.stat().st_size / 1e6:.1f} MB; "
              f"extract uses {'processes' if threads >= 2 and n >= PROCESS_MIN_FRAMES else 'threads'})")
    return truths, videos


def _decode_only(video: Path, keep: int) -> list:
    """``cv2.VideoCapture.read`` over the whole video; the first ``keep`` frames decoded."""
    cap = cv2.VideoCapture(str(video))
    t = time.perf_counter()
    n = 0
    decoded = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        if n < keep:
            decoded.append(f)
        n += 1
    dt = time.perf_counter() - t
    cap.release()
    print(f"decode only:        {n / dt:7.1f} frames/s ({n} frames)")
    return decoded


def _machine_cpu(video: Path, rig: Rig, rig_path: Path, out: Path, threads: int) -> None:
    """One more extract in this process: the CPU the whole machine spent on it."""
    busy0 = _machine_busy_s()
    t = time.perf_counter()
    res = extract(video, rig_path, out / "profiles_cpu.h5", quiet=True, threads=threads, x_range=(0, 300), dx=0.5)
    wall = time.perf_counter() - t
    busy1 = _machine_busy_s()
    if busy0 is not None and busy1 is not None:
        print(f"extract ({res.frames} frames, in this process): {busy1 - busy0:.1f} s of CPU on the whole machine over {wall:.2f} s "
              f"of wall time, {1000 * (busy1 - busy0) / res.frames:.1f} ms per frame (all processes; other jobs included)")
    band = LineExtractor(rig, X_GRID).band()
    print(f"search band: rows {band.start}..{band.stop} of {rig.camera.height} ({100 * band.fraction(rig.camera.image_size):.0f} % of the frame)")


def _cpu_per_stage(video: Path, rig: Rig, first: np.ndarray) -> None:
    """CPU time per frame of every stage (independent of other load on the machine), one thread each (OpenCV's own
    threads off, as in extract's workers), and from it the throughput on two idle cores."""
    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)

    def cpu_ms(fn, n=30):
        fn()
        t = time.process_time()
        for _ in range(n):
            fn()
        return (time.process_time() - t) / n * 1000

    cap = cv2.VideoCapture(str(video))
    dec = cpu_ms(lambda: cap.read())
    cap.release()
    cap = cv2.VideoCapture(str(video))
    cap.set(cv2.CAP_PROP_FORMAT, -1)
    raw = cpu_ms(lambda: cap.read())
    ok, pkt = cap.read()
    cap.release()
    imdec_cv = cpu_ms(lambda: cv2.imdecode(pkt, cv2.IMREAD_COLOR))
    imdec = cpu_ms(lambda: decode_jpeg(pkt))  # what extract's workers use
    exq = LineExtractor(rig, X_GRID)
    exq.prepare(first)
    imdec_band = cpu_ms(lambda: exq.decode(pkt))  # down to the search band's last row, as the workers do
    proc = cpu_ms(lambda: exq.measure(first))  # heights and their 1-sigma, as extract's workers
    base_proc = cpu_ms(lambda: plain_baseline(first, rig, X_GRID))
    cv2.setNumThreads(cv_threads)
    print(f"CPU ms per frame: decode (FFmpeg) {dec:.1f}, packet read {raw:.2f} + decode in the workers "
          f"{imdec_band:.1f} down to the band's last row (row {exq.rows_needed()} of {rig.camera.height}; whole frame "
          f"{imdec:.1f}, {'simplejpeg, fast' if _simplejpeg is not None else 'cv2.imdecode'}; cv2.imdecode {imdec_cv:.1f}), "
          f"extract processing {proc:.1f} (heights and their 1-sigma), baseline processing {base_proc:.1f}")
    fb = 1000 / (dec + base_proc)
    fo = 2000 / (raw + imdec_band + proc)  # both cores decode and process
    ff = 1000 / max(dec, proc)  # one decoding thread, processing on the other core
    print(f"CPU-bound estimate on 2 idle cores: baseline {fb:.0f} frames/s (1 thread); extract {fo:.0f} frames/s "
          f"(decoding and processing on both cores; {ff:.0f} with one FFmpeg decoding thread), ratio {fo / fb:.2f}x; "
          f"decode limit {1000 / dec:.0f} frames/s on one core (FFmpeg, whole frames), {2000 / (raw + imdec_band):.0f} on two "
          f"(band rows)")
    print(f"effective cores for two threads now: {_effective_cores():.2f} (of {os.cpu_count()})")


def _accuracy(rig: Rig, decoded: list, truths: list, target: Path, table: bool, renderer: str = "package") -> None:
    """Height RMS error of extract (as it ran, its own decoding) and of the baseline on the distinct frames, and the
    stated 1-sigma (h_std, its systematic part)."""
    print(f"accuracy on the {renderer} renderer's frames:")
    keep = ~((X_GRID > 145) & (X_GRID < 175)) if renderer == "package" else np.ones(len(X_GRID), bool)
    ours = list(read_profiles(target).h[: len(decoded)])
    base = [plain_baseline(f, rig, X_GRID)[0] for f in decoded]
    for name, hs in (("extract", ours), ("baseline", base)):
        r_all, c_all = rms(hs, truths, keep)
        r_in, _ = rms(hs, truths, keep & (X_GRID >= 5))
        print(f"{name:9s} height RMS error {r_all:.3f} mm over the visible line ({r_in:.3f} mm for x >= 5 mm), coverage {100 * c_all:.1f} %")
    if table:
        ex = LineExtractor(rig, X_GRID)
        ex.prepare(decoded[0])
        print("height RMS error (mm) over the visible line by detector and smoothing (FFmpeg-decoded frames):")
        settings = (("none", 0.0, 1), ("lines 10 mm", 10.0, 1), ("lines 14 mm", 14.0, 1), ("parabolas 32 mm", 32.0, 2))
        print("  method  " + "".join(f"{s[0]:>17s}" for s in settings))
        for method in ("com", "gauss", "steger"):
            row = []
            for _, w, deg in settings:
                e = LineExtractor(rig, X_GRID, method=method, smooth_mm=w, smooth_degree=deg, line_sigma_px=ex.line_sigma_px)
                row.append(rms([e.process(f)[0] for f in decoded], truths, keep)[0])
            print(f"  {method:7s} " + "".join(f"{r:17.3f}" for r in row))
    prof = read_profiles(target)
    std = np.sqrt(np.asarray(prof.h_std_stat[: len(decoded)], np.float64) ** 2 + np.asarray(prof.h_std_sys[: len(decoded)], np.float64) ** 2)
    print(f"stated 1-sigma (extract): h_std median {np.nanmedian(std):.4f} mm, of which h_std_sys median "
          f"{np.nanmedian(prof.h_std_sys[: len(decoded)]):.4f} mm")
    if renderer == "package":
        drop = (X_GRID > 152) & (X_GRID < 168)
        print(f"dropout NaN fraction (extract): {np.mean([np.isnan(h[drop]).mean() for h in ours]):.3f}")
    uv = project_points(rig.camera, [[150.0, 200.0, 0.0], [150.0, 200.0, 1.0]])
    print(f"geometry: {1 / np.linalg.norm(uv[1] - uv[0]):.2f} mm of height per pixel of line shift; cores: {os.cpu_count()}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", default="300,1200", help="clip lengths, comma-separated (default 300,1200)")
    ap.add_argument("--distinct", type=int, default=8)
    ap.add_argument("--out", default="/tmp/profilometry-bench")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--table", action="store_true", help="also the error table of every detector and smoothing")
    ap.add_argument("--repeat", type=int, default=3, help="pairs of (baseline, extract) runs per clip; the median ratio is printed")
    ap.add_argument("--quick", action="store_true", help="only the pairs (no CPU breakdown, no accuracy)")
    ap.add_argument("--reuse", action="store_true", help="reuse the videos of an earlier run in --out (no rendering)")
    ap.add_argument("--renderer", choices=("both", *RENDERERS), default="both",
                    help="the package's virtual rig, the independent renderer of this file, or both (default)")
    ap.add_argument("--wait-idle", type=float, default=0.0, metavar="S",
                    help="before each pair, wait up to S seconds for 1.7 cores to be free (a shared machine)")
    args = ap.parse_args()
    lengths = [int(v) for v in str(args.frames).split(",")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rig = bench_rig()
    rig_path = save_rig(rig, out / "rig.json")
    print(f"load average at the start: {', '.join(f'{v:.1f}' for v in os.getloadavg())}" if hasattr(os, "getloadavg") else "")
    renderers = RENDERERS if args.renderer == "both" else (args.renderer,)
    clips = {r: _clips(rig, out, lengths, args.distinct, args.threads, args.reuse, r) for r in renderers}
    videos = {(r, n): v for r, (_, vs) in clips.items() for n, v in vs.items()}
    decoded = {r: _decode_only(vs[lengths[-1]], len(truths)) for r, (truths, vs) in clips.items()}
    # the pairs: each clip's baseline beside it, extract in a fresh process (its start-up included, as a command)
    pairs = _pairs(videos, rig, rig_path, out, repeat=args.repeat, threads=args.threads, wait_s=args.wait_idle)
    if not args.quick:
        last = renderers[-1]
        _machine_cpu(clips[last][1][lengths[-1]], rig, rig_path, out, args.threads)
        _cpu_per_stage(clips[last][1][lengths[-1]], rig, decoded[last][0])
        for r in renderers:
            _accuracy(rig, decoded[r], clips[r][0], out / f"profiles_{r}_{lengths[-1]}_0.h5", args.table, r)
    _table(pairs, args.threads)

if __name__ == "__main__":
    main()
