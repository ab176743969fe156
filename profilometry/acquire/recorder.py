"""Record an experiment: frames, timestamps, camera settings and metadata.

The recording folder (``RUN_DIR``) holds everything that the later steps need::

    RUN_DIR/
      frames/000000.png ...   lossless frames (``--format png``, the default), or
      video.mkv               one FFV1 (lossless) video (``--format ffv1``)
      frames.csv              frame, t_capture_s, dropped, t_host_s (one row per stored frame);
                              a machine-vision camera adds block_id, device_timestamp
      camera.json             the source's reported settings, the requested ones and every
                              feature of a machine-vision camera
      rig.json                a copy of ``--rig`` (or the virtual camera's true rig)
      traverse.csv            frame, y_offset_mm (docs/spec.md §7), when a traverse log is given
      experiment.toml         what ``profilometry run`` reads (``profilometry.io.experiment``)

A recording is a pipeline, frames -> sink::

    frames = camera.frames()                     # cameras: image, host and camera time (and frame ids)
    record(camera, WriterSink(...))              # this module: clock, drops, limits -> sink.put(index, frame, row)
    sink = WriterSink(PngWriter(...), FrameLog)  # writers: stores the frame, then its frames.csv row

with the live preview (:mod:`~profilometry.acquire.live`) watching the stored
frames, and the metadata (:mod:`~profilometry.acquire.metadata`) and the
traverse join (:mod:`~profilometry.acquire.traverse`) around it.  :func:`acquire`
is the driver that the command line calls.

Crash safety: every PNG is written under a temporary name and renamed, and its
row is appended to ``frames.csv`` (flushed) only once the frame is on disk, so a
crash, a full disk or a lost camera leaves a folder whose ``frames.csv`` lists
exactly the frames that are there.  ``experiment.toml`` and ``camera.json`` are
written (atomically) before the first frame and rewritten at the end with the
acquisition summary.  An FFV1 video is a Matroska stream: a clean stop closes it;
after a hard crash (power cut, ``kill -9``) it is still readable up to the last
few frames that the encoder had buffered.

Timestamps (``t_capture_s``, seconds since the first stored frame) come from the
source's own clock (``CAP_PROP_POS_MSEC``: the driver's buffer time of a camera,
the stream time of a file or URL, the exposure schedule of the virtual camera)
when it reports increasing values, else from the host's monotonic clock at the
moment ``read()`` returned.  Frames are *dropped* where the gap between two
stored frames exceeds 1.5 expected periods (1/fps); ``dropped`` on a row is the
number of frames missing just before it (0 for none).  A machine-vision camera
numbers its frames: there the gaps in its frame (block) ids count the missing
frames, and so do gaps in its own clock when it runs free; the host clock (the
emulated camera's, whose device timestamps are 0) is then too jittery to judge
drops by.

Sustained recording: the writer (PNG or FFV1) runs in its own thread behind a
bounded queue (``buffer_mb``).  When the disk cannot keep up and the queue is
full, a camera that numbers its frames keeps being drained and the frames that
find no room are dropped (a warning says so; the next stored frame's
``dropped`` counts them and ``[acquisition] writer_dropped`` totals them); for
other sources the loop waits, so the driver drops them (the timestamps show it).

Messages go to this package's loggers (the command line shows them).
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import math
import os
import shutil
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from profilometry.acquire import serial_traverse
from profilometry.acquire.cameras import Camera, Captured, as_camera, camera_settings, open_camera, virtual_fps
from profilometry.acquire.live import LiveView
from profilometry.acquire.metadata import check_run_dir, experiment_sections, write_experiment_toml
from profilometry.acquire.timestamps import FrameLog, TimingReport, analyse_timestamps, dropped_before, ids_missing_before
from profilometry.acquire.traverse import traverse_for_recording, write_traverse_csv
from profilometry.acquire.writers import FORMATS, WriterSink, describe_write_error, open_writer
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import atomic_path, progress, software_string, utc_now, write_json
from profilometry.core.log import get_logger
from profilometry.io.meta import check_experiment_meta, parse_meta
from profilometry.io.rig import load_rig, save_rig

__all__ = ["RecordResult", "record", "AcquireResult", "acquire", "TIMESTAMPS"]

logger = get_logger(__name__)

#: the clocks of ``t_capture_s``
TIMESTAMPS = ("auto", "camera", "host")


# ---------------------------------------------------------------------------
# The capture loop: frames -> sink
# ---------------------------------------------------------------------------


@dataclass
class RecordResult:
    """What :func:`record` did.

    Attributes
    ----------
    frames : list of int
        Indices of the stored frames (0 .. N-1).
    t_capture_s, t_host_s : ndarray of shape (N,)
        Capture time since the first stored frame (the chosen clock) and host
        monotonic time since the first stored frame, s.
    host_start : float
        Host ``time.time()`` (Unix epoch, s) at the first stored frame.
    clock : str
        ``"camera"`` or ``"host"``: where ``t_capture_s`` came from.
    stopped : str
        Why the loop ended.
    complete : bool
        False when it stopped early (disk full, write error, camera lost, interrupted).
    size : tuple or None
        ``(width, height)`` of the frames.
    interrupted : bool
        Stopped by Ctrl-C (or SIGTERM through the command line).
    host_monotonic_start : float
        Host monotonic time (s) at the first stored frame.
    dropped : ndarray of int, shape (N,)
        Frames missing just before each stored frame (the ``dropped`` column).
    writer_dropped : int
        Frames dropped because the writer's queue was full (the disk could not keep up).
    """

    frames: list = field(default_factory=list)
    t_capture_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    t_host_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    host_start: float = float("nan")
    clock: str = "host"
    stopped: str = ""
    complete: bool = True
    size: tuple | None = None
    interrupted: bool = False
    host_monotonic_start: float = float("nan")
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    writer_dropped: int = 0


class _Clock:
    """The recording's times: which clock gives ``t_capture_s`` (decided at the second frame for ``auto``), and the rows."""

    def __init__(self, fps: float, mode: str, *, frame_ids: bool = False, free_running: bool = True):
        self.fps = fps
        self.mode = mode
        self.frame_ids = frame_ids
        self.free_running = free_running
        self.cam0 = self.host0 = float("nan")
        self.t_cap: list[float] = []
        self.t_host: list[float] = []
        self.drops: list[int] = []
        self.last_id: int | None = None

    def _dropped(self, tc: float, c: Captured) -> int:
        """Frames missing before this one: from the gap in time (a free-running source; with frame ids, only on the
        camera's clock) and from the gap in the frame ids."""
        by_time = bool(self.t_cap) and self.free_running and not (self.frame_ids and self.mode != "camera")
        dropped = int(dropped_before([self.t_cap[-1], tc], self.fps)[1]) if by_time else 0
        if self.frame_ids and self.last_id is not None and c.block_id >= 0:
            try:
                dropped = max(dropped, int(ids_missing_before([self.last_id, c.block_id])[1]))
            except ParameterError as exc:
                logger.warning("%s; no drops counted there", exc)
        return dropped

    def row(self, index: int, c: Captured) -> tuple:
        """``(frame, t_capture_s, dropped, t_host_s)`` of frame ``index`` (and ``block_id, device_timestamp`` with frame ids)."""
        if index == 0:
            self.cam0, self.host0 = c.t_camera, c.t_host
        elif index == 1 and self.mode == "auto":
            ok = math.isfinite(c.t_camera) and math.isfinite(self.cam0) and c.t_camera > self.cam0
            self.mode = "camera" if ok else "host"
        th = c.t_host - self.host0
        tc = th
        if self.mode == "camera":
            tc = c.t_camera - self.cam0
            if not math.isfinite(tc):
                raise ParameterError("timestamps", "camera: the source reports no timestamps (CAP_PROP_POS_MSEC, or a device timestamp)")
        dropped = self._dropped(tc, c)
        if self.frame_ids:
            return index, tc, dropped, th, int(c.block_id), int(c.device_timestamp)
        return index, tc, dropped, th

    def stored(self, row: tuple) -> None:
        self.t_cap.append(row[1])
        self.t_host.append(row[3])
        self.drops.append(row[2])
        if self.frame_ids:
            self.last_id = row[4]


class _Overflow:
    """Frames dropped because the writer's queue was full, and the warnings about them (the first at once, then every 5 s)."""

    def __init__(self, clock: Callable[[], float]):
        self.clock = clock
        self.count = 0
        self._said = -math.inf

    def __call__(self, sink) -> None:
        self.count += 1
        now = self.clock()
        if now - self._said >= 5.0:
            self._said = now
            q = getattr(sink, "q", None)
            size = f" ({q.maxsize} frames)" if q is not None else ""
            logger.warning("the disk cannot keep up with the camera: the writer's queue%s is full and %d frame(s) were dropped so far "
                           "(counted in frames.csv's dropped column); lower the frame rate or the ROI, or record to a faster disk",
                           size, self.count)


def _started(frames: Iterator[Captured], *, total: int | None, quiet: bool) -> Iterable[Captured]:
    """The frames, behind a progress bar opened only once the first frame is in (a camera warming up, a virtual camera
    prerendering may take a while)."""
    first = next(frames, None)
    if first is None:
        return ()
    return progress(itertools.chain([first], frames), total=total, desc="recording", quiet=quiet, unit="frame")


def _end_of_source(res: RecordResult, got_frames: bool, end_is_normal: bool) -> None:
    """Why the recording ended when the source did."""
    if not got_frames:
        res.stopped, res.complete = "the source gave no frame", False
    elif end_is_normal:
        res.stopped = "end of the source"
    else:
        res.stopped, res.complete = "the camera stopped delivering frames (disconnected?)", False


def record(
    source,
    open_sink: Callable[[np.ndarray], WriterSink],
    *,
    fps: float,
    duration_s: float | None = None,
    max_frames: int | None = None,
    timestamps: str = "auto",
    end_is_normal: bool = False,
    free_bytes: Callable[[], int] | None = None,
    min_free_bytes: int = 0,
    on_frame: Callable[[int, float, np.ndarray], None] | None = None,
    clock: Callable[[], float] = time.monotonic,
    quiet: bool = True,
) -> RecordResult:
    """Read frames from ``source`` and hand them to a sink until a limit is reached.

    Parameters
    ----------
    source : Camera or object
        A :class:`~profilometry.acquire.cameras.Camera`, or anything with ``read() -> (ok, frame)``
        and ``get(prop)`` (cv2.VideoCapture, the virtual camera; :func:`~profilometry.acquire.cameras.as_camera`).
    open_sink : callable
        ``open_sink(first_frame) -> sink`` with ``put(index, frame, row)``,
        ``close() -> error or None`` and ``written`` (the indices stored), opened
        at the first frame, once its size is known (:class:`~profilometry.acquire.writers.WriterSink`).
    fps : float
        Expected frame rate (drop detection).
    duration_s, max_frames : optional
        Stop once a frame's time reaches ``duration_s - period / 2`` (so 20 s at
        25 fps is 500 frames) or after ``max_frames`` frames.
    timestamps : {"auto", "camera", "host"}
        Clock of ``t_capture_s``; ``auto`` takes the source's ``CAP_PROP_POS_MSEC``
        when it increases between the first two frames, else the host clock.
    end_is_normal : bool
        True for files and finite virtual sources: ``read()`` failing ends the
        recording normally; for cameras and streams it means the camera was lost.
    free_bytes, min_free_bytes
        Disk-space guard: stop cleanly before the disk is full.
    on_frame : callable, optional
        ``on_frame(index, t_capture_s, frame)`` after each stored frame (live view).
    clock : callable
        Host monotonic clock, s.
    quiet : bool
        No progress bar.

    Returns
    -------
    RecordResult
    """
    if timestamps not in TIMESTAMPS:
        raise ParameterError("timestamps", f"must be auto, camera or host, got {timestamps!r}")
    period = 1.0 / fps
    camera: Camera = as_camera(source)
    res = RecordResult()
    times = _Clock(fps, timestamps, frame_ids=camera.frame_ids, free_running=camera.free_running)
    overflow = _Overflow(clock)
    total = max_frames if max_frames else (int(round(duration_s * fps)) if duration_s else None)
    sink = None
    err: BaseException | None = None
    index = 0
    try:
        for c in _started(camera.frames(clock=clock), total=total, quiet=quiet):
            if index == 0:
                res.host_monotonic_start, res.host_start = c.t_host, time.time()
                res.size = (int(c.image.shape[1]), int(c.image.shape[0]))
                sink = open_sink(c.image)
            row = times.row(index, c)
            if duration_s is not None and row[1] >= duration_s - 0.5 * period:
                res.stopped = f"duration {duration_s:g} s reached"
                break
            if free_bytes is not None and min_free_bytes and free_bytes() < min_free_bytes:
                res.stopped, res.complete = f"disk nearly full (less than {min_free_bytes / 1e6:.0f} MB free)", False
                break
            if camera.frame_ids:
                if not sink.put(index, c.image, row, block=False):
                    overflow(sink)
                    continue
            else:
                sink.put(index, c.image, row)
            times.stored(row)
            if on_frame is not None:
                on_frame(index, row[1], c.image)
            index += 1
            if max_frames is not None and index >= max_frames:
                res.stopped = f"{max_frames} frames recorded"
                break
        else:
            _end_of_source(res, sink is not None, end_is_normal)
    except KeyboardInterrupt:
        res.stopped, res.complete, res.interrupted = "interrupted", False, True
    except OSError as exc:
        err = exc
    finally:
        if sink is not None:
            err = sink.close() or err
    if err is not None:
        res.stopped, res.complete = describe_write_error(err), False
    n = len(sink.written) if sink is not None else 0
    res.frames = list(range(n))
    res.t_capture_s = np.asarray(times.t_cap[:n], dtype=np.float64)
    res.t_host_s = np.asarray(times.t_host[:n], dtype=np.float64)
    res.dropped = np.asarray(times.drops[:n], dtype=np.int64)
    res.writer_dropped = overflow.count
    res.clock = "camera" if times.mode == "camera" and not (timestamps == "auto" and n < 2) else "host"
    return res


# ---------------------------------------------------------------------------
# The driver
# ---------------------------------------------------------------------------


@dataclass
class AcquireResult:
    """What :func:`acquire` wrote: the folder, the timing report and the capture record."""

    run_dir: Path
    timing: TimingReport
    record: RecordResult
    source: str
    traverse: str | None = None


class _SinkOpener:
    """``open_sink`` of :func:`record`: the writer, chosen once the first frame's size is known, behind a :class:`WriterSink`."""

    def __init__(self, run_dir: Path, fmt: str, *, fps: float, log: FrameLog, buffer_mb: float, rig=None, hook: Callable | None = None):
        self.run_dir, self.fmt, self.fps, self.log, self.buffer_mb, self.rig, self.hook = run_dir, fmt, fps, log, buffer_mb, rig, hook
        #: the frames' path relative to RUN_DIR, and the writer's kind, once opened
        self.source = "video.mkv" if fmt == "ffv1" else "frames"
        self.kind = fmt

    def __call__(self, first: np.ndarray):
        size = (int(first.shape[1]), int(first.shape[0]))
        if self.rig is not None and tuple(self.rig.camera.image_size) != size:
            logger.warning("frames are %dx%d but the rig was calibrated at %dx%d", *size, self.rig.camera.width, self.rig.camera.height)
        writer, self.source = open_writer(self.run_dir, self.fmt, fps=self.fps, size=size, is_color=first.ndim == 3)
        self.kind = writer.kind
        sink = WriterSink(writer, self.log, max(4, int(self.buffer_mb * 1e6 / max(first.nbytes, 1))))
        return self.hook(sink) if self.hook is not None else sink


def _check_options(*, duration_s, max_frames, fps, fmt, traverse_clock, live, buffer_mb=512.0) -> None:
    if duration_s is not None and not duration_s > 0:
        raise ParameterError("duration_s", f"must be positive, got {duration_s}")
    if max_frames is not None and max_frames < 1:
        raise ParameterError("max_frames", f"must be positive, got {max_frames}")
    if fps is not None and not fps > 0:
        raise ParameterError("fps", f"must be positive, got {fps}")
    if fmt not in FORMATS:
        raise ParameterError("fmt", f"must be png or ffv1, got {fmt!r}")
    if traverse_clock not in ("epoch", "run"):
        raise ParameterError("traverse_clock", f"must be epoch or run, got {traverse_clock!r}")
    if live is not None and live < 1:
        raise ParameterError("live", f"must be a positive frame count, got {live}")
    if not buffer_mb > 0:
        raise ParameterError("buffer_mb", f"must be positive, got {buffer_mb}")


def _meta_table(meta, toml_path: Path) -> dict:
    """The ``[experiment]`` table from ``key=value`` strings or a mapping, checked as ``toml_path`` would be."""
    if isinstance(meta, Mapping):
        table = dict(meta)
        check_experiment_meta(table, toml_path)
        return table
    return parse_meta(meta or (), toml_path=toml_path)


def _camera_fps(camera: str, kind: str, reported: dict, fps: float | None) -> float:
    """The frame rate to judge drops against: the requested one, else the camera's."""
    cam_fps = float(reported.get("fps") or 0.0)
    if fps is None:
        if not cam_fps > 0:
            raise ParameterError("fps", f"the camera {camera} reports no frame rate; give one")
        return cam_fps
    if kind in ("device", "pylon") and reported.get("trigger", "free") == "free" and cam_fps > 0 and abs(cam_fps - fps) > 1e-3 * fps:
        logger.warning("a frame rate of %g fps was requested but the camera reports %g fps; drops are judged against %g", fps, cam_fps, fps)
    return float(fps)


def _store_rig(run_dir: Path, rig_path, rig_obj) -> str | None:
    """``rig.json`` in the recording (a copy of the given file, or the virtual camera's rig); its relative path."""
    if rig_obj is None:
        return None
    if rig_path is not None:
        with atomic_path(run_dir / "rig.json") as tmp:
            shutil.copyfile(rig_path, tmp)
    else:
        save_rig(rig_obj, run_dir / "rig.json")
    return "rig.json"


def _traverse_csv(run_dir: Path, traverse: str, res: RecordResult, *, fps: float, clock: str, zero_mm: float, serial_source) -> str | None:
    """``traverse.csv`` of the recording (None, with a warning, when the log does not give one)."""
    try:
        y = traverse_for_recording(traverse, t_capture_s=res.t_capture_s, t_host_s=res.t_host_s, host_start=res.host_start,
                                   host_monotonic_start=res.host_monotonic_start, fps=fps, clock=clock, zero_mm=zero_mm,
                                   serial_source=serial_source)
    except InputError as exc:
        logger.warning("no traverse.csv: %s", exc)
        return None
    write_traverse_csv(run_dir / "traverse.csv", res.frames, y)
    missing = int(np.count_nonzero(~np.isfinite(y)))
    if missing:
        logger.warning("the traverse log does not cover %d of %d frames (no traverse.csv rows for them)", missing, len(y))
    return "traverse.csv"


def _acquisition_summary(started: str, res: RecordResult, timing: TimingReport, writer_kind: str, cap: Camera) -> dict:
    """The final ``[acquisition]`` table."""
    acq = {"started": started, "stopped": res.stopped, "complete": bool(res.complete), "software": software_string(),
           "format": writer_kind, "timestamps": res.clock, **timing.to_dict()}
    if cap.frame_ids:
        acq["drops_from"] = "frame ids" + (" and the camera clock" if res.clock == "camera" and cap.free_running else "")
        acq["writer_dropped"] = int(res.writer_dropped)
    acq.update(cap.stats())
    if len(acq.get("dropped_at", [])) > 1000:
        acq["dropped_at"] = acq["dropped_at"][:1000]
        acq["dropped_at_truncated"] = True
    if np.isfinite(res.host_start):
        acq["start_unix_s"] = float(res.host_start)
    return acq


@dataclass
class _Session:
    """What a recording needs once its camera is open (set up by :func:`_begin`)."""

    run_dir: Path
    cap: Camera
    kind: str
    fps: float
    meta: dict
    rig: object
    rig_rel: str | None
    camera_info: dict
    started: str
    camera_features: dict = field(default_factory=dict)


def _begin(camera: str, run_dir: Path, cap: Camera, kind: str, *, fps, width, height, fmt, meta: dict, rig_path, rig_obj,
           features=(), trigger: str = "free") -> _Session:
    """The camera's settings, the frame rate, the rig and metadata, and the files written before the first frame."""
    if kind == "virtual" and cap.n_frames is None:
        logger.warning("an endless virtual camera renders slower than real time and will drop frames; "
                       "give a duration or a number of frames so that it renders them all first")
    reported = camera_settings(cap)
    rate = _camera_fps(camera, kind, reported, fps)
    if rig_obj is None and kind == "virtual" and cap.rig is not None:
        rig_obj = cap.rig
        logger.info("no rig given; using the virtual camera's true rig")
    if kind == "virtual" and cap.metadata:
        meta = {**{k: v for k, v in cap.metadata.items() if v is not None}, **meta}
    meta = {"fps": rate, **meta} if "fps" not in meta else meta
    run_dir.mkdir(parents=True, exist_ok=True)
    rig_rel = _store_rig(run_dir, rig_path, rig_obj)
    if kind == "virtual" and cap.truth:
        write_json(run_dir / "virtual_truth.json", cap.truth)
    s = _Session(run_dir, cap, kind, rate, meta, rig_obj, rig_rel, {"source": camera, "kind": kind, **reported}, utc_now())
    requested = {"fps": fps, "width": width, "height": height}
    doc = {"source": camera, "kind": kind, "reported": reported, "requested": requested, "started": s.started}
    if kind == "pylon":
        requested.update(trigger=trigger, features=dict(features))
        doc["read_back"] = cap.requested_features()
        doc["features"] = cap.features()
        s.camera_features = doc["read_back"]
        logger.info("%s %s (%s): %dx%d %s, %s fps, trigger %s", reported.get("vendor", ""), reported.get("model", ""),
                    reported.get("serial", ""), reported.get("width", 0), reported.get("height", 0), reported.get("pixel_format", ""),
                    reported.get("fps", "?"), trigger)
    write_json(run_dir / "camera.json", doc)
    acq = {"started": s.started, "complete": False, "software": software_string(), "format": fmt, "fps_expected": rate}
    write_experiment_toml(run_dir / "experiment.toml", experiment_sections(meta=meta, source="video.mkv" if fmt == "ffv1" else "frames",
                                                                           rig=rig_rel, traverse=None, camera=s.camera_info,
                                                                           acquisition=acq, camera_features=s.camera_features))
    if rig_rel is None:
        logger.info("no rig given; add a [calibration] section to %s before 'profilometry run'", run_dir / "experiment.toml")
    return s


def _free_bytes(folder: Path) -> int:
    return shutil.disk_usage(folder).free


def _capture(s: _Session, opener: _SinkOpener, *, duration_s, max_frames, timestamps, live, min_free_mb, serial_source,
             quiet) -> RecordResult:
    """The capture loop with its live view and serial traverse running."""
    viewer = LiveView(live, rig=s.rig) if live else None
    if serial_source is not None:
        serial_source.start()
    try:
        return record(s.cap, opener, fps=s.fps, duration_s=duration_s, max_frames=max_frames, timestamps=timestamps,
                      end_is_normal=s.cap.end_is_normal, free_bytes=functools.partial(_free_bytes, s.run_dir),
                      min_free_bytes=int(min_free_mb * 1e6), on_frame=viewer, quiet=quiet)
    finally:
        opener.log.close()
        if viewer is not None:
            viewer.close()
        if serial_source is not None:
            serial_source.stop()


def acquire(
    camera: str,
    run_dir: str | os.PathLike,
    *,
    duration_s: float | None = None,
    max_frames: int | None = None,
    fps: float | None = None,
    width: int | None = None,
    height: int | None = None,
    fmt: str = "png",
    meta: Mapping | Sequence[str] | None = None,
    rig: str | os.PathLike | None = None,
    traverse: str | None = None,
    traverse_clock: str = "epoch",
    traverse_zero_mm: float = 0.0,
    virtual_config: str | os.PathLike | None = None,
    live: int | None = None,
    timestamps: str = "auto",
    buffer_mb: float = 512.0,
    min_free_mb: float = 100.0,
    features: Sequence[tuple[str, str]] = (),
    trigger: str = "free",
    quiet: bool = False,
    _open_sink_hook: Callable | None = None,
) -> AcquireResult:
    """Record ``camera`` into ``run_dir`` (see the module docstring for the layout).

    Parameters
    ----------
    camera : str
        Device index, video file, URL, ``virtual:...`` or ``pylon:emulation`` / ``pylon:SERIAL``
        (:func:`~profilometry.acquire.cameras.open_camera`).
    run_dir : path-like
        New or empty folder (an older recording is never overwritten).
    duration_s, max_frames : optional
        Limits; without either the recording runs until the source ends or Ctrl-C.
    fps : float, optional
        Requested and expected frame rate (default: what the source reports).
    width, height : int, optional
        Requested frame size (devices and the virtual camera).
    fmt : {"png", "ffv1"}
        Lossless frames or one lossless video.
    meta : mapping or sequence of str, optional
        The ``[experiment]`` table, or its ``key=value`` strings
        (:func:`profilometry.io.meta.parse_meta`), checked by the file's schema.
    rig : path-like, optional
        ``rig.json`` copied into the recording (``[calibration] rig``); the
        virtual camera supplies its true rig when none is given.
    traverse : str, optional
        A traverse log CSV (read at the end of the recording) or
        ``serial:PORT[@BAUD]`` (positions read during it, pyserial needed).
    traverse_clock : {"epoch", "run"}
        Times in a traverse CSV are Unix times (s) or seconds since the first frame.
    traverse_zero_mm : float
        Traverse position at which the rig's sheet was calibrated.
    virtual_config : path-like, optional
        JSON options of the virtual camera.
    live : int, optional
        Live view of every ``live``-th frame (:class:`~profilometry.acquire.live.LiveView`, through logging).
    timestamps : {"auto", "camera", "host"}
        Clock of the timestamps (see :func:`record`).
    buffer_mb : float
        Memory for frames waiting to be written.
    min_free_mb : float
        Stop cleanly when less disk space than this is left.
    features : sequence of (str, str)
        GenICam features of a machine-vision camera, ``(name, value)``, set in
        order (:func:`~profilometry.acquire.pylon_camera.apply_features`).
    trigger : str
        ``free`` (the camera's own rate), ``software`` or a trigger line
        (``Line1``) of a machine-vision camera.
    quiet : bool
        No progress bar.

    Returns
    -------
    AcquireResult

    Raises
    ------
    ParameterError
        A bad option, naming its parameter; nothing is written then.
    """
    run_dir = Path(run_dir)
    _check_options(duration_s=duration_s, max_frames=max_frames, fps=fps, fmt=fmt, traverse_clock=traverse_clock, live=live,
                   buffer_mb=buffer_mb)
    check_run_dir(run_dir)
    meta_table = _meta_table(meta, run_dir / "experiment.toml")
    rig_obj = load_rig(rig) if rig is not None else None
    serial_source = None
    if traverse is not None and traverse.startswith("serial:"):
        serial_source = serial_traverse.open_serial_traverse(traverse[len("serial:"):])
    n_virtual = max_frames if max_frames is not None else (
        int(round(duration_s * (fps or virtual_fps(camera, virtual_config)))) + 1 if duration_s is not None else None)
    try:
        cap, kind = open_camera(camera, fps=fps, width=width, height=height, virtual_config=virtual_config, virtual_frames=n_virtual,
                                features=features, trigger=trigger, quiet=quiet)
        try:
            s = _begin(camera, run_dir, cap, kind, fps=fps, width=width, height=height, fmt=fmt, meta=meta_table, rig_path=rig,
                       rig_obj=rig_obj, features=features, trigger=trigger)
            opener = _SinkOpener(run_dir, fmt, fps=s.fps, log=FrameLog(run_dir / "frames.csv", device=cap.frame_ids), buffer_mb=buffer_mb,
                                 rig=s.rig, hook=_open_sink_hook)
            res = _capture(s, opener, duration_s=duration_s, max_frames=max_frames, timestamps=timestamps, live=live,
                           min_free_mb=min_free_mb, serial_source=serial_source, quiet=quiet)
        finally:
            with contextlib.suppress(Exception):
                cap.release()
    finally:
        if serial_source is not None:
            serial_source.stop()  # (already stopped after a recording; this is for a failed start)
    timing = analyse_timestamps(res.t_capture_s, s.fps, dropped=res.dropped)
    trav_rel = None
    if traverse is not None and res.frames:
        trav_rel = _traverse_csv(run_dir, traverse, res, fps=s.fps, clock=traverse_clock, zero_mm=traverse_zero_mm,
                                 serial_source=serial_source)
    acq = _acquisition_summary(s.started, res, timing, opener.kind, cap)
    write_experiment_toml(run_dir / "experiment.toml", experiment_sections(meta=s.meta, source=opener.source, rig=s.rig_rel,
                                                                           traverse=trav_rel, camera=s.camera_info, acquisition=acq,
                                                                           camera_features=s.camera_features))
    logger.info("recorded %s: %s; stopped: %s", run_dir, timing.summary(), res.stopped)
    return AcquireResult(run_dir, timing, res, opener.source, trav_rel)
