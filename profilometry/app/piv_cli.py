"""``profilometry piv``: surface velocity of the grains by PIV -> piv.h5 (SPEC.md section 8).

Scripts and the pipeline call :func:`piv_from_files` (one line); the command
line is a thin layer over it::

    profilometry piv SOURCE --rig rig.json [--fps F] [--t0 T] [--profiles P | --surface S]
        [--window PX] [--overlap PX] [--dt-frames N] [--passes N] [--no-reuse] [--every N] [--start K] [--count N]
        [--x-range X0,X1] [--y-range Y0,Y1] [--step MM] [--plot piv.png] -o piv.h5

Frames ``k`` and ``k + dt_frames`` make a pair, for ``k = start, start +
every, ...``; each pair gives one field of ``piv.h5`` at its mid time
(``index / fps - t0``, or the capture times of a frames log).  The first
pair is computed with ``--passes`` passes; every later one starts from the
previous pair's field and is refined by one deformed pass (computed afresh
when more than 10 % of its vectors then fail validation; ``--no-reuse``:
every pair afresh).  The laser stripe is masked: by its colour, or for a
white laser as what stays bright in the minimum of the last nine frames.  The surface
the image is mapped onto comes from ``--profiles`` (the profile nearest in
time; one laser line is taken as uniform along y) or ``--surface`` (the
sweep nearest in time), z = 0 without either, averaged over the windows'
footprint on it (``surface_averaged_mm``).  Give the same ``--t0`` as to
``profilometry extract`` so that the times match.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import math
import shlex
import sys
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from profilometry.analysis.piv import (
    HeightGrid,
    SurfaceVelocity,
    blade_mask,
    check_grid,
    default_world_grid,
    grey_for_piv,
    heights_from_profiles,
    laser_line_mask,
    piv_pair,
    window_footprint_mm,
    world_velocity,
)
from profilometry.core.errors import InputError, ParameterError, reword
from profilometry.core.files import progress, require_file, save_figure
from profilometry.io.piv import PivSet, read_surface_heights, write_piv
from profilometry.io.profiles import read_profiles
from profilometry.io.rig import load_rig, rig_json
from profilometry.io.sources import open_source, source_sha256
from profilometry.plots.piv import piv_figure

__all__ = ["add_arguments", "run", "piv_from_files", "compute_piv", "frame_pairs", "PairVelocity", "PivRun", "FLAGS", "piv_numbers"]

logger = logging.getLogger(__name__)

#: a pair refined from the previous pair's field is computed afresh when more of its vectors than this fail validation
REUSE_MAX_INVALID = 0.1

#: the measured surface is averaged over this many windows' footprints before the displacements are mapped onto it
SMOOTH_FOOTPRINTS = 1.0

#: frames whose minimum shows a white laser's stripe (the grains move, the stripe stays); renewed every as many frames
WHITE_MASK_FRAMES = 9

#: checked and locked by app.cli (an output that is an input, a device, a figure of an unknown format)
PATHS = {"inputs": ["source", "rig", "profiles", "surface"], "outputs": ["output", "plot"], "figures": ["plot"]}

#: Python parameter -> command-line flag (for error messages)
FLAGS = {
    "source": "SOURCE", "rig": "--rig", "profiles": "--profiles", "surface": "--surface", "window_px": "--window",
    "overlap_px": "--overlap", "dt_frames": "--dt-frames", "passes": "--passes", "fps": "--fps", "t0": "--t0",
    "every": "--every", "start": "--start", "count": "--count", "x_range": "--x-range", "y_range": "--y-range",
    "step_mm": "--step", "out": "--output", "plot": "--plot",
}


@dataclass
class PivRun:
    """What :func:`compute_piv` did: the output, its data, and the pairs left out."""

    path: Path
    piv: PivSet
    pairs: int
    skipped: list
    surface_from: str


def _sha256_file(path: Path, h=None):
    h = h or hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h


def _heights(profiles, surface) -> tuple[Callable[[float], HeightGrid], str, list[str]]:
    """``t -> HeightGrid`` from a profiles or surface file (or the flat layer), its description, the files."""
    if profiles is not None and surface is not None:
        raise ParameterError("surface", "give profiles or surface, not both")
    if profiles is not None:
        ps = read_profiles(profiles)
        if len(ps.time) == 0:
            raise ParameterError("profiles", f"{profiles}: no profiles in the file")
        single = float(np.nanmax(ps.y) - np.nanmin(ps.y)) <= 1e-6 if np.isfinite(ps.y).any() else True
        how = "uniform along y" if single else "nearest in time for every y"
        return (lambda t: heights_from_profiles(ps.x, ps.time, ps.h, ps.y, t=t)), f"{profiles} (the profile nearest in time, {how})", [str(profiles)]
    if surface is not None:
        x, y, time, h = read_surface_heights(surface)
        order = np.argsort(y)
        y, h = y[order], h[:, order, :]

        def at(t):
            k = int(np.nanargmin(np.abs(time - t))) if np.isfinite(time).any() else 0
            return HeightGrid(x, y, h[k])

        return at, f"{surface} (the sweep nearest in time)", [str(surface)]
    flat = HeightGrid.flat()
    return (lambda t: flat), "none (z = 0, the layer)", []


def _check(window_px, overlap_px, dt_frames, passes, every, start, count, fps, t0, x_range, y_range, step_mm):
    for name, v, lo in (("window_px", window_px, 8), ("dt_frames", dt_frames, 1), ("passes", passes, 1), ("every", every, 1), ("start", start, 0)):
        if int(v) != v or v < lo:
            raise ParameterError(name, f"must be an integer >= {lo}, got {v}")
    if int(overlap_px) != overlap_px or not 0 <= overlap_px < window_px:
        raise ParameterError("overlap_px", f"must be an integer with 0 <= overlap < window ({window_px}), got {overlap_px}")
    if count is not None and (int(count) != count or count < 1):
        raise ParameterError("count", f"must be an integer >= 1, got {count}")
    if fps is not None and not (fps > 0 and math.isfinite(fps)):
        raise ParameterError("fps", f"must be positive, got {fps}")
    if not math.isfinite(t0):
        raise ParameterError("t0", f"must be finite, got {t0}")
    for name, r in (("x_range", x_range), ("y_range", y_range)):
        if r is not None and not (len(r) == 2 and all(math.isfinite(v) for v in r) and r[1] > r[0]):
            raise ParameterError(name, f"need two numbers A < B, got {r}")
    if step_mm is not None and not (step_mm > 0 and math.isfinite(step_mm)):
        raise ParameterError("step_mm", f"must be positive, got {step_mm}")


def _first_white_mask(src, start: int, size: tuple[int, int]) -> np.ndarray:
    """A white laser's stripe from the minimum of the first WHITE_MASK_FRAMES frames (empty if none decode)."""
    W, H = size
    recent = []
    for fr in src.frames(start):
        img = fr.decoded()
        if img is not None and img.shape[:2] == (H, W):
            recent.append(grey_for_piv(img, "white"))
        if len(recent) == WHITE_MASK_FRAMES:
            break
    return laser_line_mask(recent, "white") if recent else np.zeros((H, W), dtype=bool)


@dataclass
class _Pair:
    """Two frames ``k`` and ``j = k + dt_frames`` ready for PIV: grey images, the laser mask, the first frame."""

    k: int
    j: int
    grey_a: np.ndarray | None
    grey_b: np.ndarray | None
    laser: np.ndarray | None
    image_a: np.ndarray | None

    @property
    def complete(self) -> bool:
        return self.grey_a is not None and self.grey_b is not None


def frame_pairs(src, *, start: int, dt_frames: int, every: int, laser_colour: str, size: tuple[int, int], quiet: bool = True):
    """The source's frame pairs ``(k, k + dt_frames)`` for ``k = start, start + every, ...``.

    Yields :class:`_Pair`; a pair with a frame that could not be decoded comes with
    ``complete`` False.  The laser mask of a pair is the union of its frames' colour
    masks, or for a white laser what stays bright in the minimum of the last
    WHITE_MASK_FRAMES frames (renewed every as many frames).
    """
    W, H = size
    white = laser_colour == "white"
    white_mask = _first_white_mask(src, start, size) if white else None
    recent: deque = deque(maxlen=WHITE_MASK_FRAMES)
    buffer: dict[int, tuple] = {}
    bar = progress(src.frames(start), total=src.count - start if src.count else None, desc="piv", quiet=quiet, unit="frame")
    for fr in bar:
        j = fr.index
        img = fr.decoded()
        if img is not None:
            if img.shape[:2] != (H, W):
                raise InputError(f"{src.name}: frame {j} is {img.shape[1]}x{img.shape[0]}, the rig's camera is {W}x{H}")
            grey = grey_for_piv(img, laser_colour)
            if white:
                recent.append(grey)
                if len(recent) == WHITE_MASK_FRAMES and (j - start) % WHITE_MASK_FRAMES == 0:
                    white_mask = laser_line_mask(list(recent), "white")
            buffer[j] = (grey, None if white else laser_line_mask(img, laser_colour), img)
        k = j - dt_frames
        if k >= start and (k - start) % every == 0:
            if k in buffer and j in buffer:
                (ga, la, ia), (gb, lb, _) = buffer[k], buffer[j]
                yield _Pair(k, j, ga, gb, white_mask if white else la | lb, ia)
            else:
                yield _Pair(k, j, None, None, None, None)
        for old in [i for i in buffer if i <= j - dt_frames]:
            del buffer[old]


class PairVelocity:
    """PIV of successive pairs on one camera, mapped onto the surface: the state a sequence carries.

    The previous pair's field is the predictor of the next (one deformed pass; afresh
    with ``passes`` passes when more than REUSE_MAX_INVALID of its vectors fail); the
    blade mask is kept while the surface does not change by more than 1 mm; the world
    grid and the windows' footprint on the surface are found on the first pair, and the
    displacements are mapped onto the surface averaged over that footprint (:meth:`mean_surface`).
    """

    def __init__(self, camera, *, window_px: int, overlap_px: int, passes: int, reuse: bool, step_mm=None,
                 x_range=None, y_range=None):
        self.camera, self.window_px, self.overlap_px, self.passes = camera, window_px, overlap_px, passes
        self.reuse, self.step_mm, self.x_range, self.y_range = reuse, step_mm, x_range, y_range
        self.previous = None
        self.afresh = 0
        self.grid: tuple[np.ndarray, np.ndarray] | None = None
        self.footprint_mm: float | None = None
        self._blade: tuple[HeightGrid | None, np.ndarray | None] = (None, None)

    def blade(self, hg: HeightGrid) -> np.ndarray:
        """The blade's mask for the surface ``hg`` (recomputed when the surface moved)."""
        old, mask = self._blade
        if old is None or old.h.shape != hg.h.shape or not np.allclose(old.h, hg.h, atol=1.0) or not (
                np.array_equal(old.x, hg.x) and np.array_equal(old.y, hg.y)):
            mask = blade_mask(self.camera, hg)
            self._blade = (hg, mask)
        return mask

    def field(self, pair: _Pair, mask: np.ndarray):
        """The image-side field of a pair (from the previous pair's field where that works)."""
        field = None
        if self.reuse and self.previous is not None and self.passes >= 2:
            field = piv_pair(pair.grey_a, pair.grey_b, window_px=self.window_px, overlap_px=self.overlap_px, passes=2,
                             mask=mask, predictor=self.previous)
            unmasked = ~field.masked
            if unmasked.any() and field.valid[unmasked].mean() < 1.0 - REUSE_MAX_INVALID:
                logger.info("pair %d-%d: %.0f %% of the vectors failed from the previous field; computed afresh",
                            pair.k, pair.j, 100 * (1 - field.valid[unmasked].mean()))
                field = None
                self.afresh += 1
        if field is None:
            field = piv_pair(pair.grey_a, pair.grey_b, window_px=self.window_px, overlap_px=self.overlap_px,
                             passes=self.passes, mask=mask)
        self.previous = field
        return field

    def world(self, field, hg: HeightGrid, dt_s: float) -> SurfaceVelocity:
        """The field on the world grid (chosen from the first field, or by x_range, y_range)."""
        if self.grid is None:
            dx, dy = default_world_grid(field, self.camera, hg, step_mm=self.step_mm)
            step = float(dx[1] - dx[0]) if len(dx) > 1 else float(self.step_mm or 5.0)
            xr = self.x_range if self.x_range is not None else (dx[0], dx[-1])
            yr = self.y_range if self.y_range is not None else (dy[0], dy[-1])
            check_grid(xr, yr, step, "x_range" if self.x_range is not None else "y_range")
            if self.x_range is not None:
                dx = np.arange(self.x_range[0], self.x_range[1] + 1e-9, step)
            if self.y_range is not None:
                dy = np.arange(self.y_range[0], self.y_range[1] + 1e-9, step)
            self.grid = (dx, dy)
        return world_velocity(field, self.camera, hg, dt_s=dt_s, x_mm=self.grid[0], y_mm=self.grid[1])

    def mean_surface(self, field, hg: HeightGrid) -> HeightGrid:
        """The measured surface averaged over SMOOTH_FOOTPRINTS windows' footprint (found on the first pair).

        What a window sees: its displacement is the mean over its footprint.  On heights
        measured by the laser line over black-and-white grains (0.3 mm RMS), the
        rotating table's speed error falls from 4.7 % to 2.2 % (1.3 % to 1.5 % on the true heights).
        """
        if self.footprint_mm is None:
            self.footprint_mm = window_footprint_mm(field, self.camera, hg)
        return hg.smoothed(SMOOTH_FOOTPRINTS * self.footprint_mm) if math.isfinite(self.footprint_mm) else hg

    def __call__(self, pair: _Pair, hg: HeightGrid, dt_s: float) -> SurfaceVelocity:
        mask = self.blade(hg) | pair.laser
        field = self.field(pair, mask)
        sv = self.world(field, self.mean_surface(field, hg), dt_s)
        sv.h = hg(*np.meshgrid(sv.x, sv.y))  # the file keeps the surface as measured
        return sv


def compute_piv(source, rig, *, profiles=None, surface=None, window_px: int = 32, overlap_px: int = 16, dt_frames: int = 1,
                passes: int = 3, fps: float | None = None, t0: float = 0.0, start: int = 0, count: int | None = None, every: int = 1,
                x_range=None, y_range=None, step_mm: float | None = None, reuse: bool = True, out="piv.h5", plot=None,
                quiet: bool = False, command: str | None = None) -> PivRun:
    """:func:`piv_from_files`, returning what it did (:class:`PivRun`): pairs -> :class:`PairVelocity` -> ``piv.h5``."""
    _check(window_px, overlap_px, dt_frames, passes, every, start, count, fps, t0, x_range, y_range, step_mm)
    rig_path = require_file(rig, "rig file")
    rig_obj = load_rig(rig_path)
    heights_at, surface_from, height_files = _heights(profiles, surface)
    src = open_source(source)
    rate = fps if fps is not None else src.fps
    if src.times is None and rate is None:
        raise ParameterError("fps", f"{src.name}: an image folder or glob has no frame rate; give it")

    def time_of(index: int) -> float:
        if src.times is not None and index < len(src.times):
            return float(src.times[index]) - t0
        return index / rate - t0

    window_px, overlap_px, dt_frames, passes = int(window_px), int(overlap_px), int(dt_frames), int(passes)
    velocity = PairVelocity(rig_obj.camera, window_px=window_px, overlap_px=overlap_px, passes=passes, reuse=reuse,
                            step_mm=step_mm, x_range=x_range, y_range=y_range)
    fields, times, frames_used, skipped, first_frame = [], [], [], [], None
    for pair in frame_pairs(src, start=start, dt_frames=dt_frames, every=int(every), laser_colour=rig_obj.laser_colour,
                            size=rig_obj.camera.image_size, quiet=quiet):
        if pair.complete:
            ta, tb = time_of(pair.k), time_of(pair.j)
            fields.append(velocity(pair, heights_at(0.5 * (ta + tb)), tb - ta))
            times.append(0.5 * (ta + tb))
            frames_used.append(pair.k)
            first_frame = pair.image_a if first_frame is None else first_frame
            logger.info("pair %d-%d at t = %.3f s: %d of %d nodes valid", pair.k, pair.j, times[-1],
                        int(fields[-1].valid.sum()), fields[-1].valid.size)
        else:
            skipped.append(pair.k)
            logger.warning("%s: pair %d-%d left out (a frame could not be decoded)", src.name, pair.k, pair.j)
        if count is not None and len(fields) + len(skipped) >= count:
            break
    if not fields:
        raise InputError(f"{src.name}: no frame pair (frames {start} and {start + dt_frames} onwards) could be read")
    attrs = _piv_attrs(src, rig_obj, rig_path, surface_from, window_px=window_px, overlap_px=overlap_px, dt_frames=dt_frames,
                       passes=passes, every=every, rate=rate, t0=t0, skipped=len(skipped), afresh=velocity.afresh,
                       reuse=reuse, command=command)
    attrs["surface_averaged_mm"] = SMOOTH_FOOTPRINTS * velocity.footprint_mm if velocity.footprint_mm is not None else math.nan
    for f in height_files:
        attrs[("profiles" if profiles is not None else "surface") + "_sha256"] = _sha256_file(Path(f)).hexdigest()
    st = {name: np.stack([getattr(f, name) for f in fields]) for name in
          ("U_x", "U_y", "U_z", "speed", "U_x_surface", "U_y_surface", "h", "s2n", "valid")}
    grid = velocity.grid
    ps = PivSet(grid[0], grid[1], times, [f.dt_s for f in fields], frames_used, st["U_x"], st["U_y"], st["U_z"], st["speed"],
                st["U_x_surface"], st["U_y_surface"], st["h"], st["s2n"], st["valid"], attrs=attrs)
    path = write_piv(out, ps)
    if plot is not None:
        save_figure(piv_figure(ps, frame=first_frame), plot)
    return PivRun(Path(path), ps, len(fields), skipped, surface_from)


def _piv_attrs(src, rig_obj, rig_path, surface_from, *, window_px, overlap_px, dt_frames, passes, every, rate, t0, skipped,
               afresh, reuse, command) -> dict:
    """Root attributes of ``piv.h5``: the options, the provenance, how each pair was computed."""
    return {
        "window_px": window_px, "overlap_px": overlap_px, "dt_frames": dt_frames, "passes": passes, "every": int(every),
        "source": str(src.name), "source_sha256": source_sha256(src), "rig": rig_json(rig_obj),
        "rig_sha256": _sha256_file(rig_path).hexdigest(), "surface_from": surface_from,
        "fps": float(rate) if rate else math.nan, "t0_s": float(t0), "frame_times": src.times_from or "index / fps - t0",
        "laser_colour": rig_obj.laser_colour, "pairs_skipped": skipped,
        "predictor": (f"the previous pair's field, refined by one deformed pass (afresh with {passes} passes when more than "
                      f"{100 * REUSE_MAX_INVALID:.0f} % of the vectors fail: {afresh} pairs)") if reuse and passes >= 2
        else f"each pair afresh ({passes} passes)",
        "command": command or "piv_from_files",
    }


def piv_numbers(ps: PivSet) -> dict:
    """The key numbers of a PIV run: what ``profilometry piv`` prints and ``summary.md`` reports.

    Parameters
    ----------
    ps : PivSet
        A read or computed ``piv.h5`` (fields of shape (time, y, x)).

    Returns
    -------
    dict
        ``piv_pairs``; ``piv_valid_fraction``, the fraction of all grid nodes of
        all pairs that passed validation; ``piv_mean_speed_mm_s`` and
        ``piv_median_speed_mm_s``, the mean and median speed over those valid
        nodes, mm/s (NaN when none is valid).
    """
    valid = np.asarray(ps.valid, dtype=bool)
    speed = np.asarray(ps.speed, dtype=np.float64)[valid]
    speed = speed[np.isfinite(speed)]
    return {"piv_pairs": int(len(ps.time)), "piv_valid_fraction": float(valid.mean()) if valid.size else 0.0,
            "piv_mean_speed_mm_s": float(speed.mean()) if speed.size else math.nan,
            "piv_median_speed_mm_s": float(np.median(speed)) if speed.size else math.nan}


def piv_from_files(source, rig, *, profiles=None, surface=None, window_px: int = 32, overlap_px: int = 16, dt_frames: int = 1,
                   passes: int = 3, fps: float | None = None, t0: float = 0.0, start: int = 0, count: int | None = None,
                   every: int = 1, x_range=None, y_range=None, step_mm: float | None = None, reuse: bool = True, out="piv.h5",
                   plot=None, quiet: bool = False, command: str | None = None) -> Path:
    """Surface velocity of a video or image folder by PIV, written to ``piv.h5`` (and a figure).

    Parameters
    ----------
    source : str or path
        Video file, folder of images or quoted glob (SPEC.md section 7).
    rig : str or path
        ``rig.json`` (camera and laser colour).
    profiles, surface : str or path, optional
        ``profiles.h5`` or ``surface.h5`` giving the surface heights (one of them; z = 0 without).
    window_px, overlap_px : int
        Interrogation window and overlap, px.
    dt_frames : int
        Frames between the two frames of a pair.
    passes : int
        Correlation passes of a pair computed afresh (1: plain FFT; n: a predictor pass and n - 1 deformed passes).
    fps : float, optional
        Frame rate (default: the video's own; needed for images without a frames log).
    t0 : float
        Time (s into the source) of t = 0.
    start, count, every : int
        First frame of the first pair, number of pairs (default all), frames between the pairs' starts.
    x_range, y_range : (float, float), optional
        World grid limits, mm (default: what the camera sees, x from the blade).
    step_mm : float, optional
        World grid step (default: about the windows' spacing on the surface).
    reuse : bool
        Start every pair after the first from the previous pair's field and
        refine it by one deformed pass (half the cost; as accurate in a steady
        or slowly changing flow); a pair where more than 10 % of the vectors
        then fail validation is computed afresh.
    out : str or path
        Output ``piv.h5`` (written atomically).
    plot : str or path, optional
        Figure of the mean field (PNG, ...).
    quiet : bool
        No progress bar.
    command : str, optional
        The command line or experiment file recorded in the output.

    Returns
    -------
    pathlib.Path
        The output file.

    Raises
    ------
    ParameterError
        A bad option, named by its Python parameter (see :data:`FLAGS` for the flags).
    InputError
        A missing or unreadable input file.
    """
    return compute_piv(source, rig, profiles=profiles, surface=surface, window_px=window_px, overlap_px=overlap_px,
                       dt_frames=dt_frames, passes=passes, fps=fps, t0=t0, start=start, count=count, every=every, x_range=x_range,
                       y_range=y_range, step_mm=step_mm, reuse=reuse, out=out, plot=plot, quiet=quiet, command=command).path


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def _pair(text: str, option: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in str(text).split(","))
    except ValueError:
        raise InputError(f"{option}: expected two numbers A,B, got {text!r}") from None
    return a, b


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``piv`` (SPEC.md section 8)."""
    parser.add_argument("source", help="video file, folder of images, or a quoted glob such as 'frames/*.png'")
    parser.add_argument("--rig", required=True, help="rig.json from 'profilometry calibrate'")
    parser.add_argument("-o", "--output", required=True, metavar="piv.h5", help="output file")
    heights = parser.add_mutually_exclusive_group()
    heights.add_argument("--profiles", metavar="profiles.h5", help="surface heights from laser profiles (nearest in time)")
    heights.add_argument("--surface", metavar="surface.h5", help="surface heights from traverse sweeps (nearest sweep)")
    parser.add_argument("--fps", type=float, help="frame rate (default: the video's own; required for images)")
    parser.add_argument("--t0", type=float, default=0.0, help="time (s into the source) of t = 0 (default 0); as for extract")
    parser.add_argument("--window", type=int, default=32, metavar="PX", help="interrogation window, px (default 32)")
    parser.add_argument("--overlap", type=int, default=16, metavar="PX", help="overlap of neighbouring windows, px (default 16)")
    parser.add_argument("--dt-frames", type=int, default=1, metavar="N", help="frames between the two frames of a pair (default 1)")
    parser.add_argument("--passes", type=int, default=3, metavar="N",
                        help="correlation passes: 1 plain FFT, N a predictor and N-1 deformed passes (default 3)")
    parser.add_argument("--every", type=int, default=1, metavar="N", help="frames between the starts of successive pairs (default 1)")
    parser.add_argument("--start", type=int, default=0, metavar="K", help="first frame of the first pair (default 0)")
    parser.add_argument("--count", type=int, default=None, metavar="N", help="number of pairs (default: all)")
    parser.add_argument("--x-range", default=None, metavar="X0,X1", help="world grid x limits, mm (default: seen, from the blade)")
    parser.add_argument("--y-range", default=None, metavar="Y0,Y1", help="world grid y limits, mm (default: seen)")
    parser.add_argument("--step", type=float, default=None, metavar="MM", help="world grid step, mm (default: the windows' spacing)")
    parser.add_argument("--no-reuse", action="store_true",
                        help="compute every pair afresh (default: refine the previous pair's field by one deformed pass)")
    parser.add_argument("--plot", default=None, metavar="PNG", help="figure: speed map with arrows, U_x and U_y along x")


def _command_line(args: argparse.Namespace) -> str:
    parts = ["profilometry", "piv", str(args.source)]
    for name, flag in (("rig", "--rig"), ("profiles", "--profiles"), ("surface", "--surface"), ("fps", "--fps"), ("t0", "--t0"),
                       ("window", "--window"), ("overlap", "--overlap"), ("dt_frames", "--dt-frames"), ("passes", "--passes"),
                       ("every", "--every"), ("start", "--start"), ("count", "--count"), ("x_range", "--x-range"),
                       ("y_range", "--y-range"), ("step", "--step"), ("plot", "--plot"), ("output", "-o")):
        v = getattr(args, name, None)
        if v is not None:
            parts += [flag, str(v)]
    if getattr(args, "no_reuse", False):
        parts.append("--no-reuse")
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    """Run ``piv``; returns the exit status."""
    x_range = _pair(args.x_range, "--x-range") if args.x_range is not None else None
    y_range = _pair(args.y_range, "--y-range") if args.y_range is not None else None
    try:
        res = compute_piv(args.source, args.rig, profiles=args.profiles, surface=args.surface, window_px=args.window,
                          overlap_px=args.overlap, dt_frames=args.dt_frames, passes=args.passes, fps=args.fps, t0=args.t0,
                          start=args.start, count=args.count, every=args.every, x_range=x_range, y_range=y_range,
                          step_mm=args.step, reuse=not args.no_reuse, out=args.output, plot=args.plot, quiet=args.quiet,
                          command=_command_line(args))
    except ParameterError as exc:
        raise reword(exc, FLAGS) from None
    if not args.quiet:
        ps = res.piv
        nums = piv_numbers(ps)
        frac, spd = nums["piv_valid_fraction"], nums["piv_median_speed_mm_s"]
        bad = f", {len(res.skipped)} left out (undecodable frames)" if res.skipped else ""
        print(f"profilometry piv: {res.pairs} pairs{bad}, grid {len(ps.x)} x {len(ps.y)} at {ps.x[1] - ps.x[0] if len(ps.x) > 1 else 0:g} mm, "
              f"{100 * frac:.0f} % of nodes valid, median speed {spd:.3g} mm/s -> {res.path}", file=sys.stderr)
    return 0
