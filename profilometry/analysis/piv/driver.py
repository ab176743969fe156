"""The ``piv`` driver: a video, image folder or glob -> surface velocities in ``piv.h5`` (docs/spec.md §8).

Scripts and the pipeline call :func:`piv_from_files` (one line); the command
line (:mod:`profilometry.app.piv_cli`) is a thin layer over it that also draws the figure::

    profilometry piv SOURCE --rig rig.json [--fps F] [--t0 T] [--profiles P | --surface S]
        [--window PX] [--overlap PX] [--dt-frames N] [--passes N] [--no-reuse] [--every N] [--start K] [--count N]
        [--x-range X0,X1] [--y-range Y0,Y1] [--step MM] [--resume] [--plot piv.png] -o piv.h5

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

import functools
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from profilometry.analysis.piv.heights import HeightGrid, heights_from_profiles
from profilometry.analysis.piv.sequence import REUSE_MAX_INVALID, SMOOTH_FOOTPRINTS, PairVelocity, frame_pairs
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import require_file
from profilometry.io.frames import FrameClock
from profilometry.io.h5 import file_sha256
from profilometry.io.piv import PivSet, PivWriter, read_piv, read_surface_heights
from profilometry.io.profiles import read_profiles
from profilometry.io.rig import load_rig, rig_json
from profilometry.io.sources import open_source, source_sha256

__all__ = ["piv_from_files", "compute_piv", "PivRun", "FLAGS", "piv_numbers"]

logger = logging.getLogger(__name__)

#: Python parameter -> command-line flag (for error messages)
FLAGS = {
    "source": "SOURCE", "rig": "--rig", "profiles": "--profiles", "surface": "--surface", "window_px": "--window",
    "overlap_px": "--overlap", "dt_frames": "--dt-frames", "passes": "--passes", "fps": "--fps", "t0": "--t0",
    "every": "--every", "start": "--start", "count": "--count", "x_range": "--x-range", "y_range": "--y-range",
    "step_mm": "--step", "out": "--output", "resume": "--resume",
}


@dataclass
class PivRun:
    """What :func:`compute_piv` did: the output, the pairs in it, the pairs left out (undecodable frames) in this run,
    where the heights came from, the first frame computed (BGR, for a figure), the pairs found in a resumed partial file."""

    path: Path
    pairs: int
    skipped: list
    surface_from: str
    first_frame: np.ndarray | None = None
    resumed: int = 0

    @functools.cached_property
    def piv(self) -> PivSet:
        """The fields written (read back from :attr:`path`)."""
        return read_piv(self.path)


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


def compute_piv(source, rig, *, profiles=None, surface=None, window_px: int = 32, overlap_px: int = 16, dt_frames: int = 1,
                passes: int = 4, fps: float | None = None, t0: float = 0.0, start: int = 0, count: int | None = None, every: int = 1,
                x_range=None, y_range=None, step_mm: float | None = None, reuse: bool = True, out="piv.h5", resume: bool = False,
                quiet: bool = False, command: str | None = None) -> PivRun:
    """:func:`piv_from_files`, returning what it did (:class:`PivRun`).

    Composes, like ``extract``::

        frames   = open_source(source)                        # profilometry.io.sources
        clock    = FrameClock.of(frames, fps, t0)             # profilometry.io.frames: index -> time
        velocity = PairVelocity(camera, ...)                  # one pair -> SurfaceVelocity, the state a sequence carries
        writer   = PivWriter(out, ..., resume=resume)         # profilometry.io.piv: the sink, resumable
        for pair in frame_pairs(frames, ...): writer.put(velocity(pair, heights(t), dt))

    Every field is written as it comes (in chunks to ``out.partial``, renamed
    onto ``out`` when complete); ``resume=True`` continues a partial file made
    from the same inputs and options after its last pair, on its world grid
    (the first pair after the resume is computed afresh).
    """
    _check(window_px, overlap_px, dt_frames, passes, every, start, count, fps, t0, x_range, y_range, step_mm)
    rig_path = require_file(rig, "rig file")
    rig_obj = load_rig(rig_path)
    heights_at, surface_from, height_files = _heights(profiles, surface)
    src = open_source(source)
    clock = FrameClock.of(src, fps, t0)
    window_px, overlap_px, dt_frames, passes, every = int(window_px), int(overlap_px), int(dt_frames), int(passes), int(every)
    options = {"window_px": window_px, "overlap_px": overlap_px, "dt_frames": dt_frames, "passes": passes, "every": every,
               "start": int(start), "count": count, "x_range": x_range, "y_range": y_range, "step_mm": step_mm, "reuse": bool(reuse)}
    attrs = _piv_attrs(src, rig_obj, rig_path, surface_from, rate=clock.fps, t0=t0, command=command, **options)
    for f in height_files:
        attrs[("profiles" if profiles is not None else "surface") + "_sha256"] = file_sha256(f)
    fingerprint = _fingerprint(src, clock, attrs, options)
    velocity = PairVelocity(rig_obj.camera, window_px=window_px, overlap_px=overlap_px, passes=passes, reuse=reuse,
                            step_mm=step_mm, x_range=x_range, y_range=y_range)
    writer = PivWriter(out, attrs, resume=resume, fingerprint=fingerprint)
    done = writer.frames
    before = writer.resumed_attrs
    skipped_before, afresh_before = int(before.get("pairs_skipped", 0)), int(before.get("pairs_afresh", 0))
    if writer.grid is not None:
        velocity.grid = writer.grid
        fp = float(before.get("footprint_mm", math.nan))
        velocity.footprint_mm = fp if math.isfinite(fp) else None
    first = int(done.max()) + every if len(done) else int(start)
    left = None if count is None else int(count) - len(done) - skipped_before
    written, skipped, first_frame = 0, [], None
    try:
        pairs = frame_pairs(src, start=first, dt_frames=dt_frames, every=every, laser_colour=rig_obj.laser_colour,
                            size=rig_obj.camera.image_size, quiet=quiet) if left is None or left > 0 else ()
        for pair in pairs:
            if pair.complete:
                ta, tb = clock(pair.k), clock(pair.j)
                sv = velocity(pair, heights_at(0.5 * (ta + tb)), tb - ta)
                writer.start(*velocity.grid)
                writer.set_attrs(footprint_mm=velocity.footprint_mm if velocity.footprint_mm is not None else math.nan,
                                 pairs_afresh=afresh_before + velocity.afresh)
                writer.put(sv, time=0.5 * (ta + tb), frame=pair.k)
                written += 1
                first_frame = pair.image_a if first_frame is None else first_frame
                logger.info("pair %d-%d at t = %.3f s: %d of %d nodes valid", pair.k, pair.j, 0.5 * (ta + tb),
                            int(sv.valid.sum()), sv.valid.size)
            else:
                skipped.append(pair.k)
                writer.set_attrs(pairs_skipped=skipped_before + len(skipped))
                logger.warning("%s: pair %d-%d left out (a frame could not be decoded)", src.name, pair.k, pair.j)
            if left is not None and written + len(skipped) >= left:
                break
    except BaseException:
        writer.close()  # the pairs already written stay in the partial file, for resume
        raise
    if written + len(done) == 0:
        writer.discard()
        raise InputError(f"{src.name}: no frame pair (frames {start} and {start + dt_frames} onwards) could be read")
    afresh = afresh_before + velocity.afresh
    path = writer.finish({
        "pairs_skipped": skipped_before + len(skipped), "pairs_afresh": afresh,
        "surface_averaged_mm": SMOOTH_FOOTPRINTS * velocity.footprint_mm if velocity.footprint_mm is not None else math.nan,
        "predictor": (f"the previous pair's field, refined by one deformed pass (afresh with {passes} passes when more than "
                      f"{100 * REUSE_MAX_INVALID:.0f} % of the vectors fail: {afresh} pairs)") if reuse and passes >= 2
        else f"each pair afresh ({passes} passes)"})
    return PivRun(Path(path), written + len(done), skipped, surface_from, first_frame, resumed=len(done))


def _fingerprint(src, clock: FrameClock, attrs: dict, options: dict) -> str:
    """What a partial file must have been made from to be resumed: the source, the rig, the heights, the clock, the options."""
    src_path = Path(src.name)
    return json.dumps({
        "source": str(src_path.resolve()) if src_path.exists() else src.name, "count": src.count, "source_files": src.identity(),
        "rig": attrs["rig_sha256"], "heights": attrs.get("profiles_sha256", attrs.get("surface_sha256", "")),
        "fps": clock.fps, "t0": clock.t0, "times": src.times_from or "", **options}, sort_keys=True, default=str)


def _piv_attrs(src, rig_obj, rig_path, surface_from, *, rate, t0, command, window_px, overlap_px, dt_frames, passes, every,
               **_) -> dict:
    """Root attributes of ``piv.h5``: the options and the provenance (how each pair was computed: added by :func:`compute_piv`)."""
    return {
        "window_px": window_px, "overlap_px": overlap_px, "dt_frames": dt_frames, "passes": passes, "every": int(every),
        "source": str(src.name), "source_sha256": source_sha256(src), "rig": rig_json(rig_obj),
        "rig_sha256": file_sha256(rig_path), "surface_from": surface_from,
        "fps": float(rate), "t0_s": float(t0), "frame_times": src.times_from or "index / fps - t0",
        "laser_colour": rig_obj.laser_colour, "command": command or "piv_from_files",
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
                   passes: int = 4, fps: float | None = None, t0: float = 0.0, start: int = 0, count: int | None = None,
                   every: int = 1, x_range=None, y_range=None, step_mm: float | None = None, reuse: bool = True, out="piv.h5",
                   resume: bool = False, quiet: bool = False, command: str | None = None) -> Path:
    """Surface velocity of a video or image folder by PIV, written to ``piv.h5``.

    Parameters
    ----------
    source : str or path
        Video file, folder of images or quoted glob (docs/spec.md §7).
    rig : str or path
        ``rig.json`` (camera and laser colour).
    profiles, surface : str or path, optional
        ``profiles.h5`` or ``surface.h5`` giving the surface heights (one of them; z = 0 without).
    window_px, overlap_px : int
        Interrogation window and overlap, px.
    dt_frames : int
        Frames between the two frames of a pair.
    passes : int
        Correlation passes of a pair computed afresh (1: plain FFT; n: a predictor pass and n - 1 deformed passes;
        4: windows of 4, 2, 1 and 1 times ``window_px``).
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
        Output ``piv.h5``: written pair by pair to ``out.partial``, renamed onto ``out`` when complete.
    resume : bool
        Continue the partial file of an interrupted run with the same inputs and options.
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
                       y_range=y_range, step_mm=step_mm, reuse=reuse, out=out, resume=resume, quiet=quiet,
                       command=command).path
