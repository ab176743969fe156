"""Speed and accuracy of ``profilometry.analysis.piv.pair.piv_pair`` against a plain ``cv2.matchTemplate`` baseline (issue 19).

The scene (``--scene dune``, the default): black-and-white sand carried by the
rotating table in rigid rotation (0.2 rad/s, axis 20 mm behind the blade), a
50 mm dune at rest in it, filmed by a 640 x 480 camera at 25 frames/s (about
4 px of motion per frame), supersampled 2 x 2, read noise 1 grey level
(:func:`profilometry.synthetic.flow.rotating_table_scene`).  ``--scene table``:
large displacements (issue 29), a flat table of 2 mm grains (about 10 px)
turning at 0.35 rad/s under a 1024 x 768 camera looking down, 6-24 px per
frame (the scene of ``tests/profilometry/test_piv.py``), matchTemplate
searching +-28 px.  Every method
works on the same pairs of consecutive frames, the same 32 px windows on the
same grid (16 px overlap), the same blade mask (windows more than a quarter
masked are left out of every statistic), one thread (``cv2.setNumThreads(1)``):

- ``profilometry (N passes)``: :func:`profilometry.analysis.piv.pair.piv_pair`
  (OpenPIV's FFT correlation, a predictor pass on 64 px windows, N - 1 passes
  on symmetrically deformed frames, validation and replacement), every pair
  afresh;
- ``profilometry (sequence)``: what ``profilometry piv`` does through a
  video: the first pair with 4 passes, every later one from the previous
  pair's field refined by one deformed pass;
- ``matchTemplate``: for every window of the first frame,
  ``cv2.matchTemplate(TM_CCORR_NORMED)`` in the second frame over +-8 px, the
  integer peak, then a three-point parabola in x and y (and the integer peak
  alone, ``matchTemplate int``); no validation;
- ``phaseCorrelate 128 px``: the plain large-window baseline of issue 29,
  ``cv2.phaseCorrelate`` (Hann-windowed) of a 128 px window of both frames
  around every window centre of the grid; no validation;
- ``openpiv esa`` (with ``--openpiv``): OpenPIV's own single-pass
  ``pyprocess.extended_search_area_piv`` (its per-window Python loops), for
  reference.

Errors against the truth, over the windows every method measured: in the
image (px, RMS of the vector difference from the true displacement of the
window's centre: centred in time for the deformed passes, forward from the
first frame for the single passes), and on the world grid after
:func:`profilometry.analysis.piv.world.world_velocity` (RMS of the vector error in %
of the table's speed at the dune, valid nodes).  Times: CPU milliseconds per pair
(``time.process_time``, the least and the median of ``--repeat`` runs over
the pairs; the methods take turns in every repeat), the pairs per second of
the least, and the speed relative to ``matchTemplate`` (the median over the
repeats of the ratio of the two runs of the same repeat, so that a shared
machine's changing load falls on both).

Usage::

    python benchmarks/piv.py [--scene dune|table] [--pairs 6] [--repeat 5] [--supersample 2] [--openpiv] [--before OLD_PIV_PY]
        [--json out.json]

``--before`` times another version of ``profilometry/analysis/piv/pair.py`` in the
video mode beside this one, in the same run (the before/after ratio).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time

import cv2
import numpy as np
from openpiv import pyprocess

from profilometry.analysis.piv import pair as pair_module
from profilometry.analysis.piv.correlation import masked_windows, window_centres, window_grid
from profilometry.analysis.piv.heights import HeightGrid, pixels_to_world_on_surface
from profilometry.analysis.piv.images import blade_mask, grey_for_piv
from profilometry.analysis.piv.pair import PivField, piv_pair
from profilometry.analysis.piv.world import default_world_grid, world_velocity
from profilometry.core.geometry import project_points
from profilometry.synthetic.flow import rotating_table_scene

WINDOW, OVERLAP, MARGIN = 32, 16, 8


def match_template(a: np.ndarray, b: np.ndarray, *, window: int = WINDOW, step: int = WINDOW - OVERLAP, margin: int = MARGIN,
                   subpixel: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The plain baseline: per window, TM_CCORR_NORMED over +-margin, integer peak (+ 3-point parabola)."""
    ny, nx, oy, ox = window_grid(a.shape, window, step)
    H, W = a.shape
    u = np.full((ny, nx), np.nan)
    v = np.full((ny, nx), np.nan)
    for i in range(ny):
        r0 = oy + i * step
        for j in range(nx):
            c0 = ox + j * step
            t = a[r0:r0 + window, c0:c0 + window]
            rs, cs = max(r0 - margin, 0), max(c0 - margin, 0)
            re, ce = min(r0 + window + margin, H), min(c0 + window + margin, W)
            res = cv2.matchTemplate(b[rs:re, cs:ce], t, cv2.TM_CCORR_NORMED)
            _, _, _, (px, py) = cv2.minMaxLoc(res)
            du, dv = float(px), float(py)
            if subpixel:
                if 0 < px < res.shape[1] - 1:
                    l, c, r = res[py, px - 1], res[py, px], res[py, px + 1]
                    den = l - 2 * c + r
                    du += 0.5 * (l - r) / den if den < 0 else 0.0
                if 0 < py < res.shape[0] - 1:
                    l, c, r = res[py - 1, px], res[py, px], res[py + 1, px]
                    den = l - 2 * c + r
                    dv += 0.5 * (l - r) / den if den < 0 else 0.0
            u[i, j] = du + cs - c0
            v[i, j] = dv + rs - r0
    return u, v


def phase_correlate(a: np.ndarray, b: np.ndarray, *, size: int = 128, window: int = WINDOW, step: int = WINDOW - OVERLAP
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The plain large-window baseline: ``cv2.phaseCorrelate`` of a ``size`` px window around every window centre of the grid."""
    ny, nx, oy, ox = window_grid(a.shape, window, step)
    H, W = a.shape
    hann = cv2.createHanningWindow((size, size), cv2.CV_32F)
    u = np.full((ny, nx), np.nan)
    v = np.full((ny, nx), np.nan)
    for i in range(ny):
        r0 = min(max(oy + i * step + window // 2 - size // 2, 0), H - size)
        for j in range(nx):
            c0 = min(max(ox + j * step + window // 2 - size // 2, 0), W - size)
            (du, dv), _ = cv2.phaseCorrelate(np.ascontiguousarray(a[r0:r0 + size, c0:c0 + size]),
                                             np.ascontiguousarray(b[r0:r0 + size, c0:c0 + size]), hann)
            u[i, j], v[i, j] = du, dv
    return u, v


def table_scene(seed: int, supersample: int):
    """``--scene table``: the turning table of issue 29, 6-24 px per frame (as ``tests/profilometry/test_piv.py``)."""
    return rotating_table_scene(H_mm=0.0, omega_rad_s=0.35, width=1024, height=768, focal_px=2400.0,
                                camera_centre=[110.0, 160.0, 500.0], camera_target=[130.0, 160.0, 0.0], grain_mm=2.0,
                                supersample=supersample, seed=seed)


def openpiv_esa(a, b):
    u, v, s2n = pyprocess.extended_search_area_piv(a, b, window_size=WINDOW, overlap=OVERLAP, search_area_size=WINDOW,
                                                   sig2noise_method="peak2peak")
    return u, v


def true_displacements(scene, xc, yc, *, centred: bool) -> np.ndarray:
    """True image displacement (ny, nx, 2) over one frame period of the material at each window centre.

    Centred: the material there half-way between the frames, from half a
    period before to half a period after; forward: the material there in the
    first frame, to the second.
    """
    X, Y = np.meshgrid(xc, yc)
    uv = np.column_stack([X.ravel(), Y.ravel()])
    P = pixels_to_world_on_surface(scene.camera, uv, scene.height, z_max_mm=60.0)
    dt = 1.0 / scene.fps

    def at(t):  # where the material at P (time 0) is at time t
        x, y = scene.flow.backtrace(P[:, 0], P[:, 1], -t)
        return np.column_stack([x, y, scene.height(x, y)])

    if centred:
        d = project_points(scene.camera, at(0.5 * dt)) - project_points(scene.camera, at(-0.5 * dt))
    else:
        d = project_points(scene.camera, at(dt)) - uv
    return d.reshape(X.shape + (2,))


class Sequence:
    """The driver's way through a series: the first pair afresh (3 passes), each later one from the previous field (1 pass).

    ``module``: the module of ``piv_pair`` to time, :mod:`profilometry.analysis.piv.pair` (``--before`` loads another version of it).
    """

    def __init__(self, mask, module=pair_module):
        self.mask = mask
        self.prev = None
        self.piv = module

    def reset(self):
        self.prev = None

    def __call__(self, a, b):
        if self.prev is None:
            f = self.piv.piv_pair(a, b, window_px=WINDOW, overlap_px=OVERLAP, passes=4, mask=self.mask)
        else:
            f = self.piv.piv_pair(a, b, window_px=WINDOW, overlap_px=OVERLAP, passes=2, mask=self.mask, predictor=self.prev)
        self.prev = f
        return f


def cpu_per_pair(fn, pairs) -> float:
    """CPU seconds per pair of one run through the pairs."""
    if hasattr(fn, "reset"):
        fn.reset()
    t = time.process_time()
    for a, b in pairs:
        fn(a, b)
    return (time.process_time() - t) / len(pairs)


def timings(methods: dict, pairs, repeat: int) -> dict:
    """Per method: CPU seconds per pair of every run; the methods take turns in every repeat (a shared machine's load falls on all)."""
    runs = {name: [] for name in methods}
    for fn, _ in methods.values():
        fn(*pairs[0])  # warm up
    for _ in range(repeat):
        for name, (fn, _) in methods.items():
            runs[name].append(cpu_per_pair(fn, pairs))
    return runs


def _load_module(path: str):
    """Another version of ``piv_pair``'s module (``profilometry/analysis/piv/pair.py``, or the single ``piv.py`` of before) from its file."""
    spec = importlib.util.spec_from_file_location("piv_before", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["piv_before"] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=("dune", "table"), default="dune",
                    help="dune: 4 px per frame on a dune (default); table: 6-24 px per frame on a turning table")
    ap.add_argument("--pairs", type=int, default=6, help="distinct frame pairs (default 6)")
    ap.add_argument("--repeat", type=int, default=5, help="timing runs over the pairs; the median is reported (default 5)")
    ap.add_argument("--supersample", type=int, default=2, help="renderer samples per pixel side (default 2)")
    ap.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    ap.add_argument("--openpiv", action="store_true", help="also time OpenPIV's extended_search_area_piv (slow)")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    ap.add_argument("--before", default=None, metavar="PIV_PY",
                    help="also time the video mode of another version of profilometry/analysis/piv/pair.py in the same run "
                         "(e.g. git show main:profilometry/analysis/piv/pair.py > /tmp/piv_before.py)")
    args = ap.parse_args()
    cv2.setNumThreads(1)

    t = time.perf_counter()
    sc = rotating_table_scene(supersample=args.supersample, seed=args.seed) if args.scene == "dune" else table_scene(args.seed, args.supersample)
    margin = MARGIN if args.scene == "dune" else 28
    frames = [grey_for_piv(sc.frame(k), sc.rig.laser_colour) for k in range(args.pairs + 1)]
    pairs = list(zip(frames[:-1], frames[1:]))
    print(f"scene {args.scene}: {sc.camera.width}x{sc.camera.height}, {args.pairs} pairs, table speed at the dune {sc.table_speed_mm_s:.1f} mm/s, "
          f"rendered in {time.perf_counter() - t:.1f} s")
    xs, ys = np.arange(-10.0, 320.0, 1.0), np.arange(0.0, 620.0, 1.0)
    heights = HeightGrid(xs, ys, sc.height_grid(xs, ys))
    bm = blade_mask(sc.camera, heights)
    step = WINDOW - OVERLAP
    xc, yc = window_centres(bm.shape, WINDOW, step)
    off = masked_windows(bm, bm.shape, WINDOW, step, 0.25)
    d_centred = true_displacements(sc, xc, yc, centred=True)
    d_forward = true_displacements(sc, xc, yc, centred=False)
    typical = float(np.median(np.hypot(*d_centred[~off].T)))
    print(f"windows {WINDOW} px, overlap {OVERLAP} px: {off.size} windows, {int((~off).sum())} unmasked; median displacement {typical:.2f} px/frame")

    seq = Sequence(bm)
    methods = {
        "profilometry (sequence)": (seq, True),
        "profilometry (4 passes)": (lambda a, b: piv_pair(a, b, window_px=WINDOW, overlap_px=OVERLAP, passes=4, mask=bm), True),
        "profilometry (3 passes)": (lambda a, b: piv_pair(a, b, window_px=WINDOW, overlap_px=OVERLAP, passes=3, mask=bm), True),
        "profilometry (2 passes)": (lambda a, b: piv_pair(a, b, window_px=WINDOW, overlap_px=OVERLAP, passes=2, mask=bm), True),
        "profilometry (1 pass)": (lambda a, b: piv_pair(a, b, window_px=WINDOW, overlap_px=OVERLAP, passes=1, mask=bm), False),
        "matchTemplate": (lambda a, b: match_template(a, b, margin=margin), False),
        "matchTemplate int": (lambda a, b: match_template(a, b, margin=margin, subpixel=False), False),
        "phaseCorrelate 128 px": (lambda a, b: phase_correlate(a, b), False),
    }
    if args.before:
        methods["before (sequence)"] = (Sequence(bm, _load_module(args.before)), True)
    if args.openpiv:
        methods["openpiv esa"] = (openpiv_esa, False)
    results = {}
    runs = timings(methods, pairs, args.repeat)
    base_runs = np.asarray(runs["matchTemplate"])
    for name, (fn, centred) in methods.items():
        cpu, cpu_med = float(np.min(runs[name])), float(np.median(runs[name]))
        ratio = float(np.median(base_runs / np.asarray(runs[name])))  # same repeat, same load
        px_err, world_err, valid, valid_nodes = [], [], [], []
        if hasattr(fn, "reset"):
            fn.reset()
        for a, b in pairs:
            out = fn(a, b)
            if not isinstance(out, tuple):  # a PivField (of this module or of --before's)
                field = out
            else:
                u, v = out
                if u.shape != off.shape:  # OpenPIV's own grid (its windows start at the image corner)
                    u = v = np.full(off.shape, np.nan)
                field = PivField(xc, yc, np.where(off, np.nan, u), np.where(off, np.nan, v), np.full(off.shape, np.inf),
                                     ~off & np.isfinite(u), off, WINDOW, OVERLAP)
            truth = d_centred if centred else d_forward
            e = np.hypot(field.u - truth[..., 0], field.v - truth[..., 1])[~off]
            px_err.append(e[np.isfinite(e)])
            x, y = default_world_grid(field, sc.camera, heights, step_mm=9.0)
            sv = world_velocity(field, sc.camera, heights, dt_s=1.0 / sc.fps, x_mm=x, y_mm=y)
            X, Y = np.meshgrid(x, y)
            Ut, Vt = sc.velocity(X, Y)
            ok = sv.valid if not isinstance(out, tuple) else np.isfinite(sv.U_x)
            world_err.append(np.hypot(sv.U_x - Ut, sv.U_y - Vt)[ok] / sc.table_speed_mm_s)
            valid.append(float(field.valid[~off].mean()))
            valid_nodes.append(float(ok[np.isfinite(sv.U_x)].mean()))
        px = np.concatenate(px_err)
        we = np.concatenate(world_err)
        results[name] = {
            "cpu_ms_per_pair": 1e3 * cpu, "cpu_ms_per_pair_median": 1e3 * cpu_med, "pairs_per_s": 1.0 / cpu,
            "speed_vs_matchtemplate": ratio,
            "rms_px": float(np.sqrt(np.mean(px**2))), "p95_px": float(np.percentile(px, 95)),
            "rms_world_pct": 100 * float(np.sqrt(np.mean(we**2))), "p95_world_pct": 100 * float(np.percentile(we, 95)),
            "valid_windows": float(np.mean(valid)), "valid_nodes": float(np.mean(valid_nodes)),
            "median_world_pct": 100 * float(np.median(we)),
        }
    print(f"{'method':24s} {'CPU ms/pair':>11s} {'(median)':>8s} {'pairs/s':>8s} {'vs mT':>6s} {'RMS px':>7s} {'p95 px':>7s} "
          f"{'RMS %U':>7s} {'p95 %U':>7s} {'med %U':>7s} {'valid':>6s} {'nodes':>6s}")
    for name, r in results.items():
        print(f"{name:24s} {r['cpu_ms_per_pair']:11.1f} {r['cpu_ms_per_pair_median']:8.1f} {r['pairs_per_s']:8.1f} "
              f"{r['speed_vs_matchtemplate']:5.2f}x {r['rms_px']:7.3f} "
              f"{r['p95_px']:7.3f} {r['rms_world_pct']:7.2f} {r['p95_world_pct']:7.2f} {r['median_world_pct']:7.2f} "
              f"{100 * r['valid_windows']:5.1f}% {100 * r['valid_nodes']:5.1f}%")
    if args.before:
        gain = float(np.median(np.asarray(runs["before (sequence)"]) / np.asarray(runs["profilometry (sequence)"])))
        print(f"video mode against {args.before}: {gain:.2f}x its speed (median over the repeats of the ratio of the same repeat)")
    t = time.process_time()
    field = piv_pair(*pairs[0], window_px=WINDOW, overlap_px=OVERLAP, mask=bm)
    t_piv = time.process_time() - t
    t = time.process_time()
    x, y = default_world_grid(field, sc.camera, heights)
    world_velocity(field, sc.camera, heights, dt_s=1.0 / sc.fps, x_mm=x, y_mm=y)
    print(f"world mapping of one pair ({len(x)} x {len(y)} nodes): {1e3 * (time.process_time() - t):.0f} ms CPU "
          f"(image side {1e3 * t_piv:.0f} ms); cores: {os.cpu_count()}, OpenCV threads: {cv2.getNumThreads()}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"scene": {"width": sc.camera.width, "height": sc.camera.height, "pairs": args.pairs,
                                 "table_speed_mm_s": sc.table_speed_mm_s, "median_displacement_px": typical}, "results": results}, fh, indent=1)


if __name__ == "__main__":
    main()
