"""The ``extract`` driver: a video, image folder or glob -> heights h(time, x) in ``profiles.h5``.

Scripts call :func:`extract`; the command line (``profilometry extract``) is a
thin layer over it.  It only composes the pieces::

    frames    = open_source(source)                      # profilometry.io.sources
    extractor = LineExtractor(rig, x_grid, **options)    # profilometry.extract.extractor: one frame -> one profile
    extractor.prepare(first_frame)                       # the stripe's width
    writer    = ProfileWriter(output, x_grid, ...)       # profilometry.io.profiles: the sink, resumable
    batch(frames, extractor, writer, clock=..., offsets=...)   # profilometry.extract.batch: workers, order

An MJPG video's frames are handed over still compressed and decoded by the
workers, only down to the search band's last row; rows are written in chunks
to a partial file that ``resume=True`` continues, renamed onto the output when
complete.  Frame times are ``index / fps - t0``, or a frames log's capture
times (:mod:`profilometry.io.sources`).

Validation errors are :class:`~profilometry.core.errors.ParameterError`
naming this function's parameters (the command line rewords them to its flags).
"""

from __future__ import annotations

import cProfile
import hashlib
import io
import json
import os
import pstats
import time as _time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import h5py
import numpy as np

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import check_allocation, progress, require_file
from profilometry.core.log import get_logger
from profilometry.core.rig import Rig
from profilometry.extract.batch import TraverseOffsets, batch, start_workers_early
from profilometry.extract.extractor import LineExtractor
from profilometry.io.frames import FrameClock, read_traverse
from profilometry.io.h5 import file_sha256
from profilometry.io.profiles import ProfileWriter
from profilometry.io.rig import load_rig, rig_json
from profilometry.io.sources import Frame, FrameSource, VideoSource, open_source, source_sha256

__all__ = ["extract", "ExtractResult", "x_grid_for", "profile_frame"]

logger = get_logger(__name__)

#: frames searched for the first decodable one (the stripe's width is estimated on it)
FIRST_FRAME_SEARCH = 50


@dataclass
class ExtractResult:
    """What :func:`extract` did."""

    path: Path
    frames: int
    failed: list = field(default_factory=list)
    resumed_from: int = 0
    seconds: float = 0.0
    line_sigma_px: float = float("nan")
    #: with ``profile=True``: the profile of one frame (:func:`profile_frame`), else ""
    profile: str = ""


def x_grid_for(x_range, dx: float) -> np.ndarray:
    """The uniform x grid (mm) from ``x_range = (x0, x1)`` (inclusive) in steps of ``dx``."""
    try:
        x0, x1 = float(x_range[0]), float(x_range[1])
    except (TypeError, ValueError, IndexError):
        raise ParameterError("x_range", f"expected two numbers, got {x_range!r}") from None
    if not (np.isfinite(x0) and np.isfinite(x1) and x1 > x0):
        raise ParameterError("x_range", f"need X0 < X1, got {x0},{x1}")
    if not dx > 0 or dx > (x1 - x0):
        raise ParameterError("dx", f"must be positive and below the x range, got {dx}")
    n = int(np.floor((x1 - x0) / dx + 1e-9)) + 1
    # a profile row is held per frame in float32 for h and amplitude, and float64 arrays per point in the extractor
    check_allocation(64.0 * n, "x_range", what=f"an x grid of {n:.3g} points")
    return x0 + dx * np.arange(int(np.floor((x1 - x0) / dx + 1e-9)) + 1)


def _digest(*arrays) -> str:
    return hashlib.sha1(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()


def _rig_digest(rig: Rig) -> str:
    """Digest of the rig's geometry (not of its creation time)."""
    cam = rig.camera
    parts = [cam.camera_matrix, cam.dist_coeffs, cam.rvec, cam.tvec, np.asarray(cam.image_size, float), rig.laser_plane.normal,
             np.asarray([rig.laser_plane.d])]
    h = hashlib.sha1(np.concatenate([np.ravel(p).astype(np.float64) for p in parts]).tobytes())
    h.update(rig.laser_colour.encode())
    return h.hexdigest()


def _open_frames(source, threads: int) -> FrameSource:
    """The source; an MJPG video hands out compressed frames when workers can decode them (decoding, the largest cost, then uses every core)."""
    src = source if isinstance(source, FrameSource) else open_source(source)
    if isinstance(src, VideoSource) and threads >= 2 and (os.cpu_count() or 1) >= 2:
        src.encoded = True
    return src


def _load_reference(reference) -> tuple[np.ndarray | None, str]:
    """The reference image (path or array) and a digest of it."""
    if reference is None:
        return None, ""
    if isinstance(reference, np.ndarray):
        return reference, _digest(reference)
    rp = require_file(reference, "reference image")
    img = cv2.imread(str(rp), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{rp}: reference image cannot be decoded")
    return img, file_sha256(rp)


def _load_traverse(traverse) -> tuple[TraverseOffsets | None, str]:
    """The traverse (a CSV path or ``(frames, offsets)``) and a digest of it."""
    if traverse is None:
        return None, ""
    if isinstance(traverse, (str, os.PathLike)):
        f, o = read_traverse(traverse)
    else:
        f, o = np.asarray(traverse[0]), np.asarray(traverse[1], dtype=np.float64)
    return TraverseOffsets(f, o), _digest(np.concatenate([f.astype(np.float64), o]))


def _prepare(ex: LineExtractor, src: FrameSource, offsets) -> None:
    """The stripe's width from the first decodable frame (always the same frame, so that a resumed run matches)."""
    first = src.frames(0)
    try:
        for fr in first:
            img = fr.decoded()
            if img is not None:
                ex.check_frame(img, f"{src.name} ({fr.name})")
                if ex.use_grey_if(img) and ex.rig.laser_colour != "white":
                    logger.warning("%s: the frames are greyscale: the laser line is found by its brightness, not by the rig's "
                                   "laser colour (%s)", src.name, ex.rig.laser_colour)
                ex.prepare(img, offsets(fr.index) if offsets is not None else 0.0)
                break
            if fr.index >= FIRST_FRAME_SEARCH:
                break
    finally:
        first.close()
    src.failed.clear()


def profile_frame(ex: LineExtractor, src: FrameSource, offsets=None, *, repeat: int = 20, top: int = 25) -> str:
    """A profile (:mod:`cProfile`, sorted by cumulative time, the ``top`` entries) of the first decodable frame of
    ``src`` processed ``repeat`` times in this thread as the workers do (decoding included, :meth:`LineExtractor.process_frame`),
    with its CPU time per frame; "" when no frame decodes."""
    frames = src.frames(0)
    try:
        fr = next((f for f in frames if f.image is not None or f.encoded is not None), None)
    finally:
        frames.close()
    src.failed.clear()
    if fr is None:
        return ""
    off = offsets(fr.index) if offsets is not None else 0.0
    if ex.process_frame(fr, off, source=src.name) is None:  # (and the per-offset caches filled)
        return ""
    prof = cProfile.Profile()
    cpu = _time.process_time()
    prof.enable()
    for _ in range(int(repeat)):
        ex.process_frame(fr, off, source=src.name)
    prof.disable()
    ms = 1000.0 * (_time.process_time() - cpu) / int(repeat)
    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats("cumulative").print_stats(int(top))
    return (f"profile of one frame ({fr.name} of {src.name}), processed {repeat} times in one thread, decoding included: "
            f"{ms:.2f} ms of CPU per frame under the profiler\n" + text.getvalue())


def _fingerprint(src: FrameSource, rig: Rig, x_grid, dx: float, clock: FrameClock, ex: LineExtractor, ref_digest: str,
                 trav_digest: str, options: dict) -> str:
    """What a partial file must have been made from to be resumed."""
    src_path = Path(src.name)
    opts = ex.options()
    return json.dumps({
        "source": str(src_path.resolve()) if src_path.exists() else src.name, "count": src.count, "source_files": src.identity(),
        "rig": _rig_digest(rig), "x": [float(x_grid[0]), float(x_grid[-1]), float(dx)], "z_range": opts["z_range"],
        "fps": clock.fps, "t0": clock.t0, "method": opts["method"], "smooth_mm": opts["smooth_mm"],
        "smooth_degree": ex.smooth_degree, "line_sigma_px": options.get("line_sigma_px"), "background": opts["background"],
        "reference": ref_digest, "traverse": trav_digest,
        "times": "" if src.times is None else _digest(np.asarray(src.times, np.float64)),
    }, sort_keys=True)


def _attributes(src: FrameSource, rig: Rig, ex: LineExtractor, clock: FrameClock, meta: dict | None, rig_sha256: str,
                rig_file: str) -> dict:
    """The root attributes of the profiles file (docs/spec.md §4) with the extraction's options and provenance (section 8)."""
    opts = ex.options()
    attrs = {"source": str(src.name), "source_sha256": source_sha256(src), "rig": rig_json(rig), "rig_sha256": rig_sha256,
             "rig_file": rig_file, "extract_method": opts["method"], "extract_smooth_mm": opts["smooth_mm"],
             "extract_smooth_degree": opts["smooth_degree"], "extract_line_sigma_px": float(ex.line_sigma_px or np.nan),
             "fps": clock.fps, "t0_s": clock.t0, "frame_times": src.times_from or "index / fps"}
    recorded = ("source", "source_sha256", "rig", "rig_sha256", "rig_file", "frame_times")
    attrs.update({k: v for k, v in (meta or {}).items() if k not in recorded})  # metadata never replaces the provenance
    return attrs


def _nothing_read(src: FrameSource, n: int) -> str:
    """Why no frame of ``src`` could be read (``n`` frames tried)."""
    if n == 0:
        return f"{src.name}: no frames to read (an empty or truncated video?): nothing measured"
    paths = getattr(src, "paths", None)
    if paths:
        return f"{src.name}: none of its {n} images could be decoded (the first, {Path(paths[0]).name}, is not an image?): nothing measured"
    return f"{src.name}: none of its {n} frames could be decoded (a damaged video?): nothing measured"


def _check_traverse(offsets: TraverseOffsets | None, traverse, src: FrameSource) -> None:
    """A traverse that names none of the source's frames is for another recording: :class:`InputError` naming its file."""
    if offsets is None or src.count is None or len(offsets.frames) == 0:
        return
    f0, f1 = int(np.min(offsets.frames)), int(np.max(offsets.frames))
    if f1 < 0 or f0 > src.count - 1:
        what = traverse if isinstance(traverse, (str, os.PathLike)) else "traverse"
        raise InputError(f"{what}: lists frames {f0} to {f1}, none of the {src.count} frames of {src.name} (0 to {src.count - 1})")


def _warn_precision(ex: LineExtractor, path) -> None:
    """Log :meth:`LineExtractor.precision_warning` of the heights written (a weak set-up for this dune)."""
    with h5py.File(path, "r") as f:
        text = ex.precision_warning(f["h"])
    if text:
        logger.warning(f"{Path(path).name}: {text}")


def _until(frames: Iterator[Frame], stop: int | None) -> Iterator[Frame]:
    """The frames before index ``stop`` (all when None)."""
    for fr in frames:
        if stop is not None and fr.index >= stop:
            return
        yield fr


def extract(source, rig, output, *, reference=None, fps: float | None = None, t0: float = 0.0, x_range=(0.0, 300.0), dx: float = 0.5,
            traverse=None, meta: dict | None = None, resume: bool = False, quiet: bool = False, chunk: int = 32, threads: int = 2,
            max_frames: int | None = None, profile: bool = False, **options) -> ExtractResult:
    """Extract height profiles from a video, image folder or glob into ``profiles.h5``.

    Parameters
    ----------
    source : str or path or FrameSource
        Video file, folder of images or glob pattern.
    rig : Rig or path
        The rig (or its ``rig.json``).
    output : path
        The profiles file (docs/spec.md §4).
    reference : path or ndarray, optional
        Reference frame: the flat layer before the dune arrives.
    fps : float, optional
        Frame rate (s^-1); the video's own rate when None (required for images,
        except a folder with a frames log, ``frames.csv`` of ``profilometry
        acquire``, whose ``t_capture_s`` then gives the frame times, with gaps
        where frames were dropped).
    t0 : float
        Time (s into the source) of t = 0.
    x_range : (float, float)
        x grid limits (mm), inclusive.
    dx : float
        x grid step (mm).
    traverse : path or (frames, offsets), optional
        Traverse CSV ``frame,y_offset_mm`` (docs/spec.md §7).
    meta : dict, optional
        Experiment metadata stored as root attributes.
    resume : bool
        Continue an interrupted run (its ``<output>.partial`` file).
    quiet : bool
        No progress bar.
    chunk : int
        Frames per write.
    threads : int
        Workers processing frames (:func:`~profilometry.extract.batch.batch`:
        threads, or worker processes for long sources where the cores they
        would get make them pay, measured on the first frames; the calling
        thread alone for 1).  With two or more an MJPG video's frames are
        decoded by the workers too.
    max_frames : int, optional
        Stop after this many frames.
    profile : bool
        Also profile one frame (:func:`profile_frame`, before the extraction): :attr:`ExtractResult.profile`.
    **options
        The per-frame options of :class:`~profilometry.extract.extractor.LineExtractor`:
        ``z_range``, ``method``, ``smooth_mm``, ``smooth_degree``, ``line_sigma_px``,
        ``background``, ``margin_px``.

    Returns
    -------
    ExtractResult

    Raises
    ------
    ParameterError
        A bad value, naming its parameter.
    InputError
        A missing or unreadable input, naming the file.
    """
    t_start = _time.perf_counter()
    if int(threads) < 1:
        raise ParameterError("threads", f"must be >= 1, got {threads}")
    rig_name = "the rig" if isinstance(rig, Rig) else str(rig)
    rig = rig if isinstance(rig, Rig) else load_rig(rig)
    # of the rig file's bytes (docs/spec.md §8); a Rig object given in code: of its JSON text
    rig_sha256 = hashlib.sha256(rig_json(rig).encode()).hexdigest() if rig_name == "the rig" else file_sha256(rig_name)
    src = _open_frames(source, int(threads))
    # the worker processes' server imports while the rig's map and the first frame are prepared here
    start_workers_early(int(threads), src.count if max_frames is None else min(src.count or int(max_frames), int(max_frames)))
    x_grid = x_grid_for(x_range, dx)
    clock = FrameClock.of(src, fps, t0)
    ref_img, ref_digest = _load_reference(reference)
    offsets, trav_digest = _load_traverse(traverse)
    _check_traverse(offsets, traverse, src)
    ex = LineExtractor(rig, x_grid, reference=ref_img, **options)
    fingerprint = _fingerprint(src, rig, x_grid, dx, clock, ex, ref_digest, trav_digest, options)
    _prepare(ex, src, offsets)
    profiled = profile_frame(ex, src, offsets) if profile else ""
    writer = ProfileWriter(output, x_grid, _attributes(src, rig, ex, clock, meta, rig_sha256, "" if rig_name == "the rig" else rig_name), resume=resume, fingerprint=fingerprint, chunk=chunk)
    start = writer.frames_done
    total = src.count if max_frames is None else min(src.count or int(max_frames), int(max_frames))
    if total is not None and start >= total:
        return ExtractResult(writer.finish(), start, [], start, _time.perf_counter() - t_start, ex.line_sigma_px, profiled)
    remaining = None if total is None else total - start
    frames = progress(_until(src.frames(start), max_frames), total=remaining, desc="extract", quiet=quiet, unit="frame")
    try:
        failed = batch(frames, ex, writer, clock=clock, offsets=offsets, workers=int(threads), n_frames=remaining, source=str(src.name))
        writer.flush()
    except BaseException:
        writer.close()  # the rows already done stay in the partial file, for resume
        raise
    n = writer.frames_done
    if n == 0 or len(failed) >= n:
        writer.discard()
        raise InputError(_nothing_read(src, n))
    if n > 0 and writer.heights_measured() == 0:
        writer.discard()
        raise InputError(f"{src.name}: the laser line was found in none of its {n} frames: nothing measured "
                         f"(check the laser sheet and the laser colour in {rig_name}, and the z range searched)")
    path = writer.finish({"failed_frames": [int(i) for i in failed] if failed else "none"})
    _warn_precision(ex, path)
    return ExtractResult(path, n, failed, start, _time.perf_counter() - t_start, ex.line_sigma_px, profiled)

