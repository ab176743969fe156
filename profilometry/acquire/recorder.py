"""Record an experiment: frames, timestamps, camera settings and metadata.

The recording folder (``RUN_DIR``) holds everything that the later steps need::

    RUN_DIR/
      frames/000000.png ...   lossless frames (``--format png``, the default), or
      video.mkv               one FFV1 (lossless) video (``--format ffv1``)
      frames.csv              frame, t_capture_s, dropped, t_host_s (one row per stored frame)
      camera.json             the source's reported settings (and the requested ones)
      rig.json                a copy of ``--rig`` (or the virtual camera's true rig)
      traverse.csv            frame, y_offset_mm (SPEC section 7), when a traverse log is given
      experiment.toml         what ``profilometry run`` reads (``profilometry.io.experiment``)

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
number of frames missing just before it (0 for none).

The pieces are separate: pure functions on timestamp arrays
(:func:`dropped_before`, :func:`analyse_timestamps`), the traverse join
(:func:`read_traverse_log`, :func:`join_traverse`), the lossless writers
(:class:`PngWriter`, :class:`Ffv1Writer`, :func:`open_writer`), the capture loop
(:func:`record`, which takes any object with ``read()`` and ``get(prop)``) and the
driver :func:`acquire` that the command line calls.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import itertools
import json
import math
import os
import queue
import re
import shutil
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from profilometry.acquire import serial_traverse
from profilometry.core.colours import laser_bgr
from profilometry.core.errors import InputError
from profilometry.core.files import atomic_path, progress, software_string, utc_now
from profilometry.core.geometry import project_points
from profilometry.extract.driver import LineExtractor
from profilometry.io.experiment import SCHEMA, experiment_from_dict, format_experiment_toml
from profilometry.io.rig import load_rig, save_rig
from profilometry.synthetic.virtual_camera import DEFAULTS, load_virtual_config, open_virtual, parse_virtual_options

__all__ = [
    "DROP_THRESHOLD",
    "TimingReport",
    "dropped_before",
    "analyse_timestamps",
    "read_traverse_log",
    "join_traverse",
    "write_traverse_csv",
    "parse_meta",
    "experiment_sections",
    "WriterUnavailable",
    "PngWriter",
    "Ffv1Writer",
    "open_writer",
    "FrameLog",
    "read_frames_csv",
    "open_source",
    "camera_settings",
    "RecordResult",
    "record",
    "saturation_fraction",
    "sparkline",
    "live_line",
    "visible_x_grid",
    "LiveView",
    "AcquireResult",
    "acquire",
]

#: A gap longer than this many expected periods marks frames as dropped.
DROP_THRESHOLD = 1.5
#: A gap longer than this many periods (but not a drop) marks a frame as late.
LATE_THRESHOLD = 1.2


# ---------------------------------------------------------------------------
# Timestamps: pure functions on arrays
# ---------------------------------------------------------------------------


def dropped_before(t_s, fps: float, *, threshold: float = DROP_THRESHOLD) -> np.ndarray:
    """Number of frames missing just before each stored frame.

    Parameters
    ----------
    t_s : array_like of shape (N,)
        Capture times of the stored frames, s, increasing.
    fps : float
        Expected frame rate, frames per second (period ``1 / fps``).
    threshold : float
        A gap longer than ``threshold`` periods marks frames as dropped; the
        number missing is ``round(gap / period) - 1`` (at least 1).

    Returns
    -------
    ndarray of int64, shape (N,)
        0 for the first frame and wherever no frame is missing.
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    if not fps > 0:
        raise ValueError(f"fps: must be positive, got {fps}")
    out = np.zeros(t.size, dtype=np.int64)
    if t.size < 2:
        return out
    gaps = np.diff(t) * fps
    missing = np.where(gaps > threshold, np.maximum(np.rint(gaps) - 1, 1), 0)
    out[1:] = missing.astype(np.int64)
    return out


@dataclass(frozen=True)
class TimingReport:
    """Summary of a recording's timestamps (see :func:`analyse_timestamps`).

    Attributes
    ----------
    frames : int
        Stored frames.
    dropped : int
        Frames missing in total (sum of :func:`dropped_before`).
    dropped_at : tuple of int
        Indices of the stored frames before which frames are missing.
    late : int
        Frames whose gap exceeds ``LATE_THRESHOLD`` periods without being a drop.
    fps_expected, fps_measured : float
        Nominal rate, and ``(frames - 1) / (t[-1] - t[0])`` (NaN with < 2 frames).
    max_gap_s, duration_s : float
        Longest gap between stored frames, and ``t[-1] - t[0]``.
    """

    frames: int
    dropped: int
    dropped_at: tuple[int, ...]
    late: int
    fps_expected: float
    fps_measured: float
    max_gap_s: float
    duration_s: float

    def summary(self) -> str:
        """One human-readable line."""
        if self.dropped:
            where = ", ".join(str(i) for i in self.dropped_at[:10]) + (" ..." if len(self.dropped_at) > 10 else "")
            drops = f"{self.dropped} dropped (before frames {where})"
        else:
            drops = "no dropped frames"
        return (
            f"{self.frames} frames in {self.duration_s:.2f} s at {self.fps_measured:.3f} fps "
            f"(expected {self.fps_expected:g}); {drops}; {self.late} late; longest gap {1e3 * self.max_gap_s:.1f} ms"
        )

    def to_dict(self) -> dict:
        """Plain numbers for the ``[acquisition]`` table (NaN left out)."""
        d = {
            "frames": self.frames,
            "dropped": self.dropped,
            "dropped_at": list(self.dropped_at),
            "late": self.late,
            "fps_expected": self.fps_expected,
            "fps_measured": round(self.fps_measured, 6) if math.isfinite(self.fps_measured) else self.fps_measured,
            "max_gap_ms": round(1e3 * self.max_gap_s, 3),
            "duration_s": round(self.duration_s, 6),
        }
        return {k: v for k, v in d.items() if not (isinstance(v, float) and not math.isfinite(v))}


def analyse_timestamps(t_s, fps: float, *, threshold: float = DROP_THRESHOLD, late_threshold: float = LATE_THRESHOLD) -> TimingReport:
    """Dropped and late frames of a recording from its capture times.

    Parameters
    ----------
    t_s : array_like of shape (N,)
        Capture times of the stored frames, s.
    fps : float
        Expected frame rate.
    threshold, late_threshold : float
        Gaps (in periods) above which frames count as dropped, resp. late.

    Returns
    -------
    TimingReport
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    drops = dropped_before(t, fps, threshold=threshold)
    gaps = np.diff(t) * fps if t.size > 1 else np.zeros(0)
    late = int(np.count_nonzero((gaps > late_threshold) & (gaps <= threshold)))
    duration = float(t[-1] - t[0]) if t.size > 1 else 0.0
    measured = (t.size - 1) / duration if duration > 0 else float("nan")
    return TimingReport(
        frames=int(t.size),
        dropped=int(drops.sum()),
        dropped_at=tuple(int(i) for i in np.flatnonzero(drops)),
        late=late,
        fps_expected=float(fps),
        fps_measured=float(measured),
        max_gap_s=float(gaps.max() / fps) if gaps.size else 0.0,
        duration_s=duration,
    )


# ---------------------------------------------------------------------------
# Traverse: position log joined to frames by time
# ---------------------------------------------------------------------------

_T_COLUMNS = ("t_s", "time_s", "t", "time", "timestamp", "timestamp_s")
_Y_COLUMNS = ("y_mm", "position_mm", "pos_mm", "y", "position", "y_offset_mm")


def read_traverse_log(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a traverse controller's position log.

    A CSV with a header naming a time column (``t_s``, ``time_s``, ``t``,
    ``time``, ``timestamp``) in seconds and a position column (``y_mm``,
    ``position_mm``, ``pos_mm``, ``y``, ``position``) in mm.  Rows are sorted by
    time; repeated times keep their last position.

    Returns
    -------
    t_s, y_mm : ndarray of shape (M,)

    Raises
    ------
    InputError
        Naming the file: missing, no such columns, non-numbers, no rows.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: traverse log not found")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read the traverse log ({exc})") from None
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise InputError(f"{p}: traverse log is empty")
    header = [h.strip().lower() for h in rows[0]]
    it = next((header.index(c) for c in _T_COLUMNS if c in header), None)
    iy = next((header.index(c) for c in _Y_COLUMNS if c in header), None)
    if it is None or iy is None:
        raise InputError(f"{p}: traverse log needs a header with a time column ({', '.join(_T_COLUMNS[:4])}) and a position column ({', '.join(_Y_COLUMNS[:4])}), got {', '.join(header)}")
    t, y = [], []
    for n, r in enumerate(rows[1:], start=2):
        try:
            t.append(float(r[it]))
            y.append(float(r[iy]))
        except (ValueError, IndexError):
            raise InputError(f"{p}: line {n}: expected numbers in columns {header[it]} and {header[iy]}, got {','.join(r)!r}") from None
    if not t:
        raise InputError(f"{p}: traverse log has no rows")
    t_arr, y_arr = np.asarray(t), np.asarray(y)
    if not (np.all(np.isfinite(t_arr)) and np.all(np.isfinite(y_arr))):
        raise InputError(f"{p}: traverse log has non-finite times or positions")
    order = np.argsort(t_arr, kind="stable")
    t_arr, y_arr = t_arr[order], y_arr[order]
    keep = np.append(np.diff(t_arr) > 0, True)  # last of equal times
    return t_arr[keep], y_arr[keep]


def join_traverse(frame_t_s, log_t_s, log_y_mm, *, zero_mm: float = 0.0, tolerance_s: float = 0.0) -> np.ndarray:
    """Traverse offset of each frame by linear interpolation of the log in time.

    Parameters
    ----------
    frame_t_s : array_like of shape (N,)
        Frame capture times, s, on the same clock as ``log_t_s``.
    log_t_s, log_y_mm : array_like of shape (M,)
        The traverse log: increasing times, s, and positions, mm.
    zero_mm : float
        Traverse position at which the rig's laser sheet was calibrated; the
        offset is ``y - zero_mm`` (SPEC section 7: the sheet translated along
        world y by that offset).
    tolerance_s : float
        Frames up to this long before the first or after the last log entry
        take the end position; beyond it they get NaN (position unknown).

    Returns
    -------
    ndarray of shape (N,)
        ``y_offset_mm`` per frame, NaN where the log does not cover the frame.
    """
    ft = np.asarray(frame_t_s, dtype=np.float64).ravel()
    lt = np.asarray(log_t_s, dtype=np.float64).ravel()
    ly = np.asarray(log_y_mm, dtype=np.float64).ravel()
    if lt.size != ly.size or lt.size == 0:
        raise ValueError("log_t_s, log_y_mm: need the same, non-zero length")
    if lt.size > 1 and np.any(np.diff(lt) <= 0):
        raise ValueError("log_t_s: must be strictly increasing")
    y = np.interp(ft, lt, ly) - zero_mm
    outside = (ft < lt[0] - tolerance_s) | (ft > lt[-1] + tolerance_s)
    y[outside] = np.nan
    return y


def write_traverse_csv(path: str | os.PathLike, frames: Sequence[int], y_offset_mm) -> Path:
    """Write ``traverse.csv`` (``frame,y_offset_mm``) atomically.

    Frames whose offset is unknown (NaN: not covered by the log) get no row
    (``profilometry extract`` holds the nearest listed offset for them).
    """
    y = np.asarray(y_offset_mm, dtype=np.float64).ravel()
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            fh.write("frame,y_offset_mm\n")
            for f, v in zip(frames, y):
                if math.isfinite(v):
                    fh.write(f"{int(f)},{float(v)!r}\n")
    return Path(path)


# ---------------------------------------------------------------------------
# Metadata -> experiment.toml sections
# ---------------------------------------------------------------------------


def parse_meta(items: Iterable[str], *, toml_path: str | os.PathLike = "experiment.toml") -> dict:
    """``--meta key=value`` pairs to a validated ``[experiment]`` table.

    Values are converted by the schema of :mod:`profilometry.io.experiment`
    (numbers for ``mass_g``, ``r0_mm``, ...; strings otherwise).  An unknown
    key or a bad value raises the same :class:`~profilometry.core.errors.ConfigError` that the TOML file
    would give.

    Parameters
    ----------
    items : iterable of str
        ``"key=value"`` strings.
    toml_path : path-like
        The experiment file the table goes to (named in error messages).
    """

    keys = SCHEMA["experiment"]
    out: dict = {}
    for item in items:
        if "=" not in item:
            raise InputError(f"--meta: expected key=value, got {item!r}")
        key, value = (s.strip() for s in item.split("=", 1))
        if not key:
            raise InputError(f"--meta: empty key in {item!r}")
        kind = keys.get(key)
        if kind is not None and kind is not str:
            try:
                num = float(value)
            except ValueError:
                num = None
            if num is not None and math.isfinite(num):
                value = int(num) if kind is int else num
        out[key] = value
    # validate exactly as the file would be validated
    experiment_from_dict({"experiment": out, "calibration": {"rig": "rig.json"}, "video": {"source": "frames"}}, toml_path)
    return out


def experiment_sections(*, meta: dict, source: str, rig: str | None, traverse: str | None, camera: dict, acquisition: dict) -> dict:
    """The sections of ``experiment.toml`` for a recording (paths relative to RUN_DIR)."""
    sections: dict = {"experiment": dict(meta)}
    if rig:
        sections["calibration"] = {"rig": rig}
    video = {"source": source}
    if traverse:
        video["traverse"] = traverse
    sections["video"] = video
    sections["camera"] = {k: v for k, v in camera.items() if isinstance(v, (str, int, float, bool))}
    sections["acquisition"] = dict(acquisition)
    return sections


# ---------------------------------------------------------------------------
# Lossless writers
# ---------------------------------------------------------------------------


class WriterUnavailable(RuntimeError):
    """The requested video writer cannot be opened here (e.g. no FFV1 encoder)."""


def _check_frame(frame) -> np.ndarray:
    a = np.asarray(frame)
    if a.dtype != np.uint8 or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (1, 3)):
        raise InputError(f"frame: expected uint8 (H, W) or (H, W, 3), got {a.dtype} {a.shape}")
    return a


class PngWriter:
    """Frames as ``folder/000000.png ...``, each written to a temporary name and renamed.

    Parameters
    ----------
    folder : path-like
        Created if missing.
    compression : int
        PNG compression level 0-9 (lossless at every level; 1 is fast).
    """

    kind = "png"

    def __init__(self, folder: str | os.PathLike, *, compression: int = 1):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.params = [int(cv2.IMWRITE_PNG_COMPRESSION), int(compression)]

    def path_of(self, index: int) -> Path:
        return self.folder / f"{int(index):06d}.png"

    def write(self, index: int, frame: np.ndarray) -> None:
        """Encode and store frame ``index``; OSError (e.g. disk full) leaves no partial file."""
        ok, buf = cv2.imencode(".png", _check_frame(frame), self.params)
        if not ok:  # pragma: no cover - cv2 encodes any uint8 image
            raise RuntimeError("PNG encoding failed")
        final = self.path_of(index)
        tmp = final.with_name(f".{final.name}.part")
        try:
            with open(tmp, "wb") as fh:
                fh.write(buf.tobytes())
            os.replace(tmp, final)
        except BaseException:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise

    def close(self) -> None:
        pass


class Ffv1Writer:
    """Frames into one lossless FFV1 video in a Matroska file (``cv2.VideoWriter``).

    Parameters
    ----------
    path : path-like
        The ``.mkv`` file.
    fps : float
        Frame rate written into the stream.
    size : tuple of int
        ``(width, height)`` in pixels.
    is_color : bool
        Colour (BGR) or grey frames.

    Raises
    ------
    WriterUnavailable
        If OpenCV cannot open an FFV1 writer (no FFmpeg backend or encoder).
    """

    kind = "ffv1"

    def __init__(self, path: str | os.PathLike, *, fps: float, size: tuple[int, int], is_color: bool = True):
        self.path = Path(path)
        self.size = (int(size[0]), int(size[1]))
        self.is_color = bool(is_color)
        self._vw = None
        try:
            vw = cv2.VideoWriter(str(self.path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), float(fps), self.size, self.is_color)
        except cv2.error as exc:  # pragma: no cover - depends on the OpenCV build
            raise WriterUnavailable(f"cannot open an FFV1 writer ({exc})") from None
        if not vw.isOpened():
            with contextlib.suppress(OSError):
                self.path.unlink()
            raise WriterUnavailable("OpenCV cannot open an FFV1 video writer here (no FFmpeg backend or FFV1 encoder)")
        self._vw = vw

    def write(self, index: int, frame: np.ndarray) -> None:
        a = _check_frame(frame)
        if (a.shape[1], a.shape[0]) != self.size:
            raise InputError(f"frame {index}: size {a.shape[1]}x{a.shape[0]} differs from the video's {self.size[0]}x{self.size[1]}")
        if self.is_color and a.ndim == 2:
            a = cv2.cvtColor(a, cv2.COLOR_GRAY2BGR)
        elif not self.is_color and a.ndim == 3:
            a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)
        self._vw.write(a)

    def close(self) -> None:
        if self._vw is not None:
            self._vw.release()
            self._vw = None


def open_writer(run_dir: str | os.PathLike, fmt: str, *, fps: float, size: tuple[int, int], is_color: bool = True, warn: Callable[[str], None] | None = None):
    """Open the lossless writer of a recording; returns ``(writer, source)``.

    ``fmt`` is ``"png"`` (``RUN_DIR/frames/``) or ``"ffv1"`` (``RUN_DIR/video.mkv``).
    If FFV1 is not available the writer falls back to PNG frames and says so
    through ``warn``.  ``source`` is the path of the frames relative to RUN_DIR.
    """
    run_dir = Path(run_dir)
    if fmt not in ("png", "ffv1"):
        raise InputError(f"--format: must be png or ffv1, got {fmt!r}")
    run_dir.mkdir(parents=True, exist_ok=True)
    if fmt == "ffv1":
        try:
            return Ffv1Writer(run_dir / "video.mkv", fps=fps, size=size, is_color=is_color), "video.mkv"
        except WriterUnavailable as exc:
            if warn is not None:
                warn(f"--format ffv1: {exc}; writing PNG frames to {run_dir / 'frames'} instead")
    return PngWriter(run_dir / "frames"), "frames"


# ---------------------------------------------------------------------------
# frames.csv
# ---------------------------------------------------------------------------

FRAMES_HEADER = "frame,t_capture_s,dropped,t_host_s"


class FrameLog:
    """``frames.csv``, appended and flushed row by row (a crash keeps every row written)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "w", newline="")
        self._fh.write(FRAMES_HEADER + "\n")
        self._fh.flush()

    def append(self, frame: int, t_capture_s: float, dropped: int, t_host_s: float) -> None:
        self._fh.write(f"{int(frame)},{t_capture_s:.6f},{int(dropped)},{t_host_s:.6f}\n")
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


def read_frames_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read ``frames.csv``: ``{"frame", "t_capture_s", "dropped", "t_host_s"}`` arrays."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: frames log not found")
    lines = p.read_text().splitlines()
    if not lines or lines[0].strip().split(",")[:3] != ["frame", "t_capture_s", "dropped"]:
        raise InputError(f"{p}: not a frames log (header must start frame,t_capture_s,dropped)")
    cols = lines[0].strip().split(",")
    data = [ln.split(",") for ln in lines[1:] if ln.strip()]
    out = {}
    for j, c in enumerate(cols):
        vals = [r[j] if j < len(r) else "nan" for r in data]
        out[c] = np.asarray(vals, dtype=np.int64 if c in ("frame", "dropped") else np.float64)
    return out


# ---------------------------------------------------------------------------
# Sources
# ---------------------------------------------------------------------------

_PROPS = {
    "width": "CAP_PROP_FRAME_WIDTH",
    "height": "CAP_PROP_FRAME_HEIGHT",
    "fps": "CAP_PROP_FPS",
    "fourcc": "CAP_PROP_FOURCC",
    "format": "CAP_PROP_FORMAT",
    "frame_count": "CAP_PROP_FRAME_COUNT",
    "brightness": "CAP_PROP_BRIGHTNESS",
    "contrast": "CAP_PROP_CONTRAST",
    "saturation": "CAP_PROP_SATURATION",
    "hue": "CAP_PROP_HUE",
    "gain": "CAP_PROP_GAIN",
    "exposure": "CAP_PROP_EXPOSURE",
    "auto_exposure": "CAP_PROP_AUTO_EXPOSURE",
    "gamma": "CAP_PROP_GAMMA",
    "white_balance_blue_u": "CAP_PROP_WHITE_BALANCE_BLUE_U",
    "white_balance_red_v": "CAP_PROP_WHITE_BALANCE_RED_V",
    "auto_wb": "CAP_PROP_AUTO_WB",
    "sharpness": "CAP_PROP_SHARPNESS",
    "focus": "CAP_PROP_FOCUS",
    "autofocus": "CAP_PROP_AUTOFOCUS",
    "zoom": "CAP_PROP_ZOOM",
    "buffer_size": "CAP_PROP_BUFFERSIZE",
    "convert_rgb": "CAP_PROP_CONVERT_RGB",
}


def camera_settings(cap) -> dict:
    """What a VideoCapture-like source reports about itself (unsupported properties left out)."""
    out: dict = {}
    with contextlib.suppress(Exception):
        out["backend"] = str(cap.getBackendName())
    for name, prop in _PROPS.items():
        pid = getattr(cv2, prop, None)
        if pid is None:
            continue
        try:
            v = float(cap.get(pid))
        except Exception:  # noqa: BLE001 - a backend that throws on a property just lacks it
            continue
        if not math.isfinite(v) or v == -1:
            continue
        if name == "fourcc":
            code = int(v)
            text = "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4))
            out[name] = text if code and text.isprintable() else code
        elif name in ("width", "height", "frame_count", "format", "buffer_size") or v == int(v):
            out[name] = int(v) if name != "fps" else v
        else:
            out[name] = v
    extra = getattr(cap, "settings", None)
    if callable(extra):
        out.update(extra())
    return out


def _source_kind(spec: str) -> str:
    s = spec.strip()
    if s.startswith("virtual:") or s == "virtual":
        return "virtual"
    if re.fullmatch(r"\d+", s):
        return "device"
    if "://" in s:
        return "url"
    return "file"


def open_source(
    spec: str,
    *,
    fps: float | None = None,
    width: int | None = None,
    height: int | None = None,
    virtual_config: str | os.PathLike | None = None,
    virtual_frames: int | None = None,
    quiet: bool = True,
):
    """Open ``--camera SPEC``; returns ``(capture, kind)``.

    ``SPEC`` is a device index (``"0"``), a video file, a stream URL, or
    ``virtual:[key=value,...]`` for :class:`~profilometry.synthetic.virtual_camera.VirtualCamera`
    (options merged over ``virtual_config``, a JSON file).  ``kind`` is one of
    ``device, file, url, virtual``.  Requested ``fps``/``width``/``height`` are
    set on devices and the virtual camera (a camera may ignore them: its
    reported settings are what :func:`camera_settings` records).
    ``virtual_frames`` is the virtual camera's stream length when its options
    do not give ``frames`` (the recorder's limit, so that it can prerender).

    Raises
    ------
    InputError
        Naming ``--camera`` if the source cannot be opened.
    """
    kind = _source_kind(spec)
    if kind == "virtual":

        opts = spec.split(":", 1)[1] if ":" in spec else ""
        overrides = {}
        if fps is not None:
            overrides["fps"] = fps
        if width is not None:
            overrides["width"] = width
        if height is not None:
            overrides["height"] = height
        if virtual_frames is not None and "frames=" not in opts:

            if virtual_config is None or load_virtual_config(virtual_config).get("frames") is None:
                overrides["frames"] = int(virtual_frames)
        return open_virtual(opts, config=virtual_config, overrides=overrides, quiet=quiet), kind
    if kind == "file" and not Path(spec).exists():
        raise InputError(f"--camera {spec}: no such file, and not a device index, URL or virtual:")
    cap = cv2.VideoCapture(int(spec) if kind == "device" else spec)
    if not cap.isOpened():
        cap.release()
        what = {"device": "camera device", "url": "stream", "file": "video file"}[kind]
        raise InputError(f"--camera {spec}: cannot open the {what}")
    if kind == "device":
        if width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(width))
        if height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(height))
        if fps:
            cap.set(cv2.CAP_PROP_FPS, float(fps))
    return cap, kind


# ---------------------------------------------------------------------------
# The capture loop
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


class _Sink:
    """The writer and the frames log in a background thread, behind a bounded queue.

    ``put`` blocks when the queue is full (the camera then drops frames, which the
    timestamps show) and raises the writer's error once it has failed.  A frame's
    row reaches ``frames.csv`` only after the frame is stored.
    """

    def __init__(self, writer, log: FrameLog, maxsize: int):
        self.writer = writer
        self.log = log
        self.q: queue.Queue = queue.Queue(maxsize=max(1, int(maxsize)))
        self.error: BaseException | None = None
        self.written: list[int] = []
        self._thread = threading.Thread(target=self._work, name="acquire-writer", daemon=True)
        self._thread.start()

    def _work(self):
        while True:
            item = self.q.get()
            if item is None:
                return
            if self.error is not None:
                continue  # drain: nothing more is stored after a failure
            index, frame, row = item
            try:
                self.writer.write(index, frame)
                self.log.append(*row)
                self.written.append(index)
            except BaseException as exc:  # noqa: BLE001 - reported to the capture loop
                self.error = exc

    def put(self, index: int, frame: np.ndarray, row: tuple) -> None:
        if self.error is not None:
            raise self.error
        while True:
            try:
                self.q.put((index, frame, row), timeout=0.5)
                return
            except queue.Full:
                if self.error is not None:
                    raise self.error from None

    def close(self) -> BaseException | None:
        self.q.put(None)
        self._thread.join()
        return self.error


def _describe_error(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return f"disk full ({exc.strerror})"
    if isinstance(exc, OSError):
        return f"write error ({exc.strerror or exc})"
    return f"write error ({exc})"


def record(
    source,
    open_sink: Callable[[np.ndarray], _Sink],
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
    source : object
        Anything with ``read() -> (ok, frame)`` and ``get(prop)`` (cv2.VideoCapture,
        the virtual camera).
    open_sink : callable
        ``open_sink(first_frame) -> sink`` with ``put(index, frame, row)`` and
        ``close() -> error or None`` (opened at the first frame, once its size is known).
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
    if timestamps not in ("auto", "camera", "host"):
        raise InputError(f"--timestamps: must be auto, camera or host, got {timestamps!r}")
    period = 1.0 / fps
    res = RecordResult()
    t_cap: list[float] = []
    t_host: list[float] = []
    mode = timestamps
    sink = None
    cam0 = host0 = None
    total = max_frames if max_frames else (int(round(duration_s * fps)) if duration_s else None)

    def frames():
        while True:
            ok, frame = source.read()
            now = clock()
            if not ok or frame is None:
                return
            yield frame, now

    def started():
        # the first read may block (a camera warming up, a virtual camera prerendering):
        # open the progress bar only once the first frame is in
        it = frames()
        first = next(it, None)
        if first is None:
            return iter(())

        return progress(itertools.chain([first], it), total=total, desc="recording", quiet=quiet, unit="frame")

    err: BaseException | None = None
    index = 0
    try:
        for frame, now in started():
            try:
                cam = float(source.get(cv2.CAP_PROP_POS_MSEC)) / 1e3
            except Exception:  # noqa: BLE001
                cam = float("nan")
            if index == 0:
                cam0, host0 = cam, now
                res.host_monotonic_start = now
                res.host_start = time.time()
                res.size = (int(frame.shape[1]), int(frame.shape[0]))
                sink = open_sink(frame)
            elif index == 1 and mode == "auto":
                mode = "camera" if (math.isfinite(cam) and math.isfinite(cam0) and cam > cam0) else "host"
            th = now - host0
            if mode == "camera":
                tc = cam - cam0
                if not math.isfinite(tc):
                    raise InputError("--timestamps camera: the source reports no timestamps (CAP_PROP_POS_MSEC)")
            else:
                tc = th
            if duration_s is not None and tc >= duration_s - 0.5 * period:
                res.stopped = f"duration {duration_s:g} s reached"
                break
            if free_bytes is not None and min_free_bytes and free_bytes() < min_free_bytes:
                res.stopped = f"disk nearly full (less than {min_free_bytes / 1e6:.0f} MB free)"
                res.complete = False
                break
            dropped = int(dropped_before([t_cap[-1], tc], fps)[1]) if t_cap else 0
            sink.put(index, frame, (index, tc, dropped, th))
            t_cap.append(tc)
            t_host.append(th)
            if on_frame is not None:
                on_frame(index, tc, frame)
            index += 1
            if max_frames is not None and index >= max_frames:
                res.stopped = f"{max_frames} frames recorded"
                break
        else:
            if index == 0:
                res.stopped = "the source gave no frame"
                res.complete = False
            elif end_is_normal:
                res.stopped = "end of the source"
            else:
                res.stopped = "the camera stopped delivering frames (disconnected?)"
                res.complete = False
    except KeyboardInterrupt:
        res.stopped = "interrupted"
        res.complete = False
        res.interrupted = True
    except OSError as exc:
        err = exc
    finally:
        if sink is not None:
            err = sink.close() or err
    if err is not None:
        res.stopped = _describe_error(err)
        res.complete = False
    written = sink.written if sink is not None else []
    n = len(written)
    res.frames = list(range(n))
    res.t_capture_s = np.asarray(t_cap[:n], dtype=np.float64)
    res.t_host_s = np.asarray(t_host[:n], dtype=np.float64)
    res.clock = "camera" if mode == "camera" else "host"
    if timestamps == "auto" and n < 2:
        res.clock = "host"
    return res


# ---------------------------------------------------------------------------
# Live view
# ---------------------------------------------------------------------------

_BLOCKS = " ▁▂▃▄▅▆▇█"
_ASCII = " .:-=+*#%@"


def saturation_fraction(frame: np.ndarray, laser_colour: str = "red", *, min_contrast: float = 30.0) -> tuple[float, float]:
    """Laser-line quality from one frame without a rig.

    For each image column, the peak of the laser's dominant channel counts as a
    line pixel if it stands ``min_contrast`` grey levels above the column's
    median.

    Returns
    -------
    found : float
        Fraction of columns where a line pixel was found.
    saturated : float
        Fraction of those peaks at 255 (flat-topped, saturated line).
    """

    a = np.asarray(frame)
    chan = a if a.ndim == 2 else a[..., int(np.argmax(laser_bgr(laser_colour)))]
    peak = chan.max(axis=0).astype(np.float64)
    base = np.median(chan, axis=0)
    line = peak - base >= min_contrast
    if not line.any():
        return 0.0, 0.0
    return float(line.mean()), float(np.mean(peak[line] >= 255))


def sparkline(values, *, width: int = 60, ascii_only: bool = False) -> str:
    """A one-line text plot of ``values`` (NaN shown as ``·`` or ``_``), resampled to ``width``."""
    v = np.asarray(values, dtype=np.float64).ravel()
    chars = _ASCII if ascii_only else _BLOCKS
    gap = "_" if ascii_only else "·"
    if v.size == 0:
        return ""
    edges = np.linspace(0, v.size, min(width, v.size) + 1).astype(int)
    bins = []
    for a, b in zip(edges[:-1], edges[1:]):
        seg = v[a:max(b, a + 1)]
        seg = seg[np.isfinite(seg)]
        bins.append(seg.mean() if seg.size else np.nan)
    bins = np.asarray(bins)
    fin = np.isfinite(bins)
    if not fin.any():
        return gap * len(bins)
    lo, hi = min(0.0, np.nanmin(bins)), np.nanmax(bins)
    span = hi - lo if hi > lo else 1.0
    idx = np.where(fin, np.clip(np.rint((bins - lo) / span * (len(chars) - 1)), 0, len(chars) - 1), 0).astype(int)
    return "".join(chars[i] if f else gap for i, f in zip(idx, fin))


def live_line(index: int, t_s: float, x_mm, h_mm, *, found: float, saturated: float, width: int = 50, ascii_only: bool = False) -> str:
    """The live-view line: sparkline of h(x), its maximum, line found and saturation."""
    x = np.asarray(x_mm, dtype=np.float64)
    h = np.asarray(h_mm, dtype=np.float64)
    fin = np.isfinite(h)
    if fin.any():
        k = int(np.nanargmax(np.where(fin, h, -np.inf)))
        peak = f"max {h[k]:6.1f} mm at x={x[k]:.0f} mm"
    else:
        peak = "no line"
    flag = ""
    if found < 0.5:
        flag = "  <- little line found"
    elif saturated > 0.2:
        flag = "  <- saturated: lower the laser power or the exposure"
    return f"live {index:6d} t={t_s:7.2f}s |{sparkline(h, width=width, ascii_only=ascii_only)}| {peak}  line {100 * found:3.0f}%  sat {100 * saturated:4.1f}%{flag}"


def visible_x_grid(rig, *, x_range_mm=(0.0, 300.0), dx_mm: float = 1.0) -> np.ndarray:
    """The part of an x grid (mm) where the rig's sheet meets the layer z = 0 inside the image."""

    x = np.arange(float(x_range_mm[0]), float(x_range_mm[1]) + 0.5 * dx_mm, dx_mm)
    n = rig.laser_plane.normal
    y = (rig.laser_plane.d - n[0] * x) / n[1]
    uv = project_points(rig.camera, np.column_stack([x, y, np.zeros_like(x)]))
    W, H = rig.camera.image_size
    inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
    if inside.sum() < 2:
        return x
    i = np.flatnonzero(inside)
    return x[i[0] : i[-1] + 1]


class LiveView:
    """Every ``every``-th frame extracted with the rig in a background thread; one line on stderr each.

    The capture loop never waits for it: a frame arriving while the previous
    one is still being processed is skipped.  Without a rig (or extraction
    modules) the line shows only the quality indicators.
    """

    def __init__(self, every: int, *, rig=None, laser_colour: str = "red", x_range_mm=(0.0, 300.0), dx_mm: float = 1.0, stream=None, extract: Callable | None = None):
        if every < 1:
            raise InputError(f"--live: must be a positive frame count, got {every}")
        self.every = int(every)
        self.rig = rig
        self.colour = rig.laser_colour if rig is not None else laser_colour
        self.x_range = x_range_mm
        self.dx = dx_mm
        self.stream = stream if stream is not None else sys.stderr
        enc = (getattr(self.stream, "encoding", None) or "").lower()
        self.ascii_only = "utf" not in enc
        self._extract = extract
        self._lx = None
        self._slot: queue.Queue = queue.Queue(maxsize=1)
        self.lines: list[str] = []
        self._error_said = False
        self._thread = threading.Thread(target=self._work, name="acquire-live", daemon=True)
        self._thread.start()

    def __call__(self, index: int, t_s: float, frame: np.ndarray) -> None:
        if index % self.every:
            return
        with contextlib.suppress(queue.Full):
            self._slot.put_nowait((index, t_s, frame))

    def _heights(self, frame):
        if self._extract is not None:
            return self._extract(frame, self.rig)
        if self.rig is None:
            return None
        if self._lx is None:

            lx = LineExtractor(self.rig, visible_x_grid(self.rig, x_range_mm=self.x_range, dx_mm=self.dx))
            lx.check_frame(frame, "live view")
            lx.prepare(frame)
            self._lx = lx
        h, _amp, _y = self._lx.process(frame)
        return self._lx.x_grid, h

    def _work(self):
        while True:
            item = self._slot.get()
            if item is None:
                return
            index, t_s, frame = item
            found, sat = saturation_fraction(frame, self.colour)
            xh = None
            try:
                xh = self._heights(frame)
            except Exception as exc:  # noqa: BLE001 - the live view must never stop a recording
                if not self._error_said:
                    self._say(f"live view: no heights ({exc}); showing line quality only")
                    self._error_said = True
            if xh is not None:
                x, h = xh
                found = float(np.mean(np.isfinite(h))) if np.size(h) else 0.0
                text = live_line(index, t_s, x, h, found=found, saturated=sat, ascii_only=self.ascii_only)
            else:
                text = f"live {index:6d} t={t_s:7.2f}s  line in {100 * found:3.0f}% of columns  sat {100 * sat:4.1f}%"
            self._say(text)

    def _say(self, text: str):
        self.lines.append(text)
        with contextlib.suppress(Exception):
            if self.stream is sys.stderr:

                tqdm.write(text, file=self.stream)  # above the progress bar, not through it
            else:
                print(text, file=self.stream, flush=True)

    def close(self):
        with contextlib.suppress(queue.Full):
            self._slot.put(None, timeout=30)
        self._thread.join(timeout=30)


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
    messages: list = field(default_factory=list)


def _virtual_fps(camera: str, virtual_config) -> float:
    """The frame rate a ``virtual:`` source will run at (for its stream length)."""

    if _source_kind(camera) != "virtual":
        return 1.0
    opts = parse_virtual_options(camera.split(":", 1)[1] if ":" in camera else "")
    base = load_virtual_config(virtual_config) if virtual_config is not None else {}
    return float(opts.get("fps", base.get("fps", DEFAULTS["fps"])))


def _check_run_dir(run_dir: Path) -> None:
    if run_dir.exists():
        if not run_dir.is_dir():
            raise InputError(f"-o {run_dir}: exists and is not a folder")
        if any(run_dir.iterdir()):
            raise InputError(f"-o {run_dir}: exists and is not empty (an older recording is never overwritten; choose a new folder)")


def _write_json(path: Path, data: dict) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)) + "\n")


def _write_toml(path: Path, sections: dict) -> None:

    text = format_experiment_toml(sections, header=f"recorded by profilometry acquire ({software_string()})")

    parsed = tomllib.loads(text)
    if "calibration" not in parsed:  # to be added by the user (told so); everything else must load
        parsed["calibration"] = {"rig": "rig.json"}
    experiment_from_dict(parsed, path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)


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
    meta: Sequence[str] = (),
    rig: str | os.PathLike | None = None,
    traverse: str | None = None,
    traverse_clock: str = "epoch",
    traverse_zero_mm: float = 0.0,
    virtual_config: str | os.PathLike | None = None,
    live: int | None = None,
    timestamps: str = "auto",
    buffer_mb: float = 512.0,
    min_free_mb: float = 100.0,
    quiet: bool = False,
    say: Callable[[str], None] | None = None,
    _open_sink_hook: Callable | None = None,
) -> AcquireResult:
    """Record ``camera`` into ``run_dir`` (see the module docstring for the layout).

    Parameters
    ----------
    camera : str
        ``--camera``: device index, video file, URL or ``virtual:...``.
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
    meta : sequence of str
        ``key=value`` for the ``[experiment]`` table (validated by its schema).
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
    live : int, optional
        Live view of every ``live``-th frame on stderr.
    timestamps : {"auto", "camera", "host"}
        Clock of the timestamps (see :func:`record`).
    buffer_mb : float
        Memory for frames waiting to be written.
    min_free_mb : float
        Stop cleanly when less disk space than this is left.
    quiet : bool
        No progress bar.
    say : callable, optional
        Where messages go (default: stderr).

    Returns
    -------
    AcquireResult
    """
    say = say or (lambda m: print(m, file=sys.stderr, flush=True))
    run_dir = Path(run_dir)
    messages: list[str] = []

    def tell(m: str):
        messages.append(m)
        say(m)

    if duration_s is not None and not duration_s > 0:
        raise InputError(f"--duration: must be positive, got {duration_s}")
    if max_frames is not None and max_frames < 1:
        raise InputError(f"--frames: must be positive, got {max_frames}")
    if fps is not None and not fps > 0:
        raise InputError(f"--fps: must be positive, got {fps}")
    if fmt not in ("png", "ffv1"):
        raise InputError(f"--format: must be png or ffv1, got {fmt!r}")
    if traverse_clock not in ("epoch", "run"):
        raise InputError(f"--traverse-clock: must be epoch or run, got {traverse_clock!r}")
    if live is not None and live < 1:
        raise InputError(f"--live: must be a positive frame count, got {live}")
    _check_run_dir(run_dir)
    meta_table = parse_meta(meta, toml_path=run_dir / "experiment.toml")
    rig_obj = None
    if rig is not None:

        rig_obj = load_rig(rig)
    serial_source = None
    if traverse is not None and traverse.startswith("serial:"):

        serial_source = serial_traverse.open_serial_traverse(traverse[len("serial:"):])

    vframes = None
    if max_frames is not None:
        vframes = max_frames
    elif duration_s is not None:
        vframes = int(round(duration_s * (fps or _virtual_fps(camera, virtual_config)))) + 1
    try:
        cap, kind = open_source(camera, fps=fps, width=width, height=height, virtual_config=virtual_config, virtual_frames=vframes, quiet=quiet)
    except BaseException:
        if serial_source is not None:
            serial_source.stop()
        raise
    if kind == "virtual" and getattr(cap, "n_frames", 0) is None:
        tell("note: an endless virtual camera renders slower than real time and will drop frames; give --duration or --frames so that it renders them all first")
    try:
        reported = camera_settings(cap)
        cam_fps = float(reported.get("fps") or 0.0)
        if fps is None:
            if not cam_fps > 0:
                raise InputError(f"--camera {camera}: reports no frame rate; give --fps")
            fps = cam_fps
        elif kind == "device" and cam_fps > 0 and abs(cam_fps - fps) > 1e-3 * fps:
            tell(f"warning: --fps {fps:g} requested but the camera reports {cam_fps:g} fps; drops are judged against {fps:g}")
        if rig_obj is None and kind == "virtual" and getattr(cap, "rig", None) is not None:
            rig_obj = cap.rig
            tell("note: no --rig given; using the virtual camera's true rig")
        if kind == "virtual" and getattr(cap, "metadata", None):
            meta_table = {**{k: v for k, v in cap.metadata.items() if v is not None}, **meta_table}
        run_dir.mkdir(parents=True, exist_ok=True)
        rig_rel = None
        if rig_obj is not None:
            if rig is not None:
                with atomic_path(run_dir / "rig.json") as tmp:
                    shutil.copyfile(rig, tmp)
            else:

                save_rig(rig_obj, run_dir / "rig.json")
            rig_rel = "rig.json"
        if kind == "virtual" and getattr(cap, "truth", None):
            _write_json(run_dir / "virtual_truth.json", cap.truth)
        camera_info = {"source": camera, "kind": kind, **reported}
        started = utc_now()
        source_guess = "video.mkv" if fmt == "ffv1" else "frames"
        acq = {"started": started, "complete": False, "software": software_string(), "format": fmt, "fps_expected": float(fps)}
        if "fps" not in meta_table:
            meta_table = {**meta_table, "fps": float(fps)}
        _write_json(run_dir / "camera.json", {"source": camera, "kind": kind, "reported": reported, "requested": {"fps": fps, "width": width, "height": height}, "started": started})
        _write_toml(run_dir / "experiment.toml", experiment_sections(meta=meta_table, source=source_guess, rig=rig_rel, traverse=None, camera=camera_info, acquisition=acq))
        if rig_rel is None:
            tell(f"note: no --rig given; add a [calibration] section to {run_dir / 'experiment.toml'} before 'profilometry run'")

        chosen = {"source": source_guess}
        log = FrameLog(run_dir / "frames.csv")

        def open_sink(first: np.ndarray):
            size = (int(first.shape[1]), int(first.shape[0]))
            if rig_obj is not None and tuple(rig_obj.camera.image_size) != size:
                tell(f"warning: frames are {size[0]}x{size[1]} but the rig was calibrated at {rig_obj.camera.width}x{rig_obj.camera.height}")
            writer, src = open_writer(run_dir, fmt, fps=fps, size=size, is_color=first.ndim == 3, warn=tell)
            chosen["source"] = src
            chosen["writer"] = writer.kind
            maxsize = max(4, int(buffer_mb * 1e6 / max(first.nbytes, 1)))
            sink = _Sink(writer, log, maxsize)
            return _open_sink_hook(sink) if _open_sink_hook is not None else sink

        viewer = LiveView(live, rig=rig_obj) if live else None
        if serial_source is not None:
            serial_source.start()
        try:
            res = record(
                cap,
                open_sink,
                fps=fps,
                duration_s=duration_s,
                max_frames=max_frames,
                timestamps=timestamps,
                end_is_normal=kind in ("file", "virtual"),
                free_bytes=lambda: shutil.disk_usage(run_dir).free,
                min_free_bytes=int(min_free_mb * 1e6),
                on_frame=viewer,
                quiet=quiet,
            )
        finally:
            log.close()
            if viewer is not None:
                viewer.close()
            if serial_source is not None:
                serial_source.stop()
    finally:
        with contextlib.suppress(Exception):
            cap.release()

    timing = analyse_timestamps(res.t_capture_s, fps)
    trav_rel = None
    if traverse is not None and res.frames:
        try:
            if serial_source is not None:
                lt, ly = serial_source.samples()  # host monotonic clock
                if lt.size == 0:
                    raise InputError(f"--traverse {traverse}: no position was read from the serial port")
                lt = lt - res.host_monotonic_start
                ft = res.t_host_s
            else:
                lt, ly = read_traverse_log(traverse)
                if traverse_clock == "epoch":
                    lt = lt - res.host_start
                ft = res.t_capture_s
            y = join_traverse(ft, lt, ly, zero_mm=traverse_zero_mm, tolerance_s=1.0 / fps)
            if not np.isfinite(y).any():
                raise InputError(f"--traverse {traverse}: the log's times do not overlap the recording (check --traverse-clock)")
            write_traverse_csv(run_dir / "traverse.csv", res.frames, y)
            trav_rel = "traverse.csv"
            missing = int(np.count_nonzero(~np.isfinite(y)))
            if missing:
                tell(f"warning: the traverse log does not cover {missing} of {len(y)} frames (no traverse.csv rows for them)")
        except InputError as exc:
            tell(f"warning: no traverse.csv: {exc}")
    acq = {
        "started": started,
        "stopped": res.stopped,
        "complete": bool(res.complete),
        "software": software_string(),
        "format": chosen.get("writer", fmt),
        "timestamps": res.clock,
        **timing.to_dict(),
    }
    stats = getattr(cap, "stats", None)
    if callable(stats):
        acq.update(stats())
    if len(acq.get("dropped_at", [])) > 1000:
        acq["dropped_at"] = acq["dropped_at"][:1000]
        acq["dropped_at_truncated"] = True
    if np.isfinite(res.host_start):
        acq["start_unix_s"] = float(res.host_start)
    _write_toml(run_dir / "experiment.toml", experiment_sections(meta=meta_table, source=chosen["source"], rig=rig_rel, traverse=trav_rel, camera=camera_info, acquisition=acq))
    tell(f"recorded {run_dir}: {timing.summary()}; stopped: {res.stopped}")
    return AcquireResult(run_dir, timing, res, chosen["source"], trav_rel, messages)
