"""Timestamps of a recording: dropped and late frames, and the frames log ``frames.csv``.

Pure functions on arrays of capture times (:func:`dropped_before`,
:func:`analyse_timestamps`), and :class:`FrameLog`, the writer of
``frames.csv`` (columns :data:`~profilometry.io.frames.FRAME_LOG_COLUMNS`,
read back by :func:`profilometry.io.frames.read_frames_csv`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from profilometry.core.errors import ParameterError
from profilometry.io.frames import FRAME_LOG_COLUMNS, FRAME_LOG_DEVICE_COLUMNS

__all__ = ["DROP_THRESHOLD", "LATE_THRESHOLD", "BLOCK_ID_WRAP", "TimingReport", "dropped_before", "ids_missing_before", "analyse_timestamps",
           "FrameLog", "FRAMES_HEADER"]

#: A gap longer than this many expected periods marks frames as dropped.
DROP_THRESHOLD = 1.5
#: A gap longer than this many periods (but not a drop) marks a frame as late.
LATE_THRESHOLD = 1.2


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
        raise ParameterError("fps", f"must be positive, got {fps}")
    out = np.zeros(t.size, dtype=np.int64)
    if t.size < 2:
        return out
    gaps = np.diff(t) * fps
    missing = np.where(gaps > threshold, np.maximum(np.rint(gaps) - 1, 1), 0)
    out[1:] = missing.astype(np.int64)
    return out


#: GigE Vision 1.x block ids are 16 bits and skip 0: after 65535 comes 1
BLOCK_ID_WRAP = 65535


def ids_missing_before(ids, *, wrap: int = BLOCK_ID_WRAP) -> np.ndarray:
    """Number of frames missing just before each stored frame, from the camera's frame (block) ids.

    Parameters
    ----------
    ids : array_like of int, shape (N,)
        The frame ids of the stored frames, in the order stored (each one more
        than the last when nothing is lost).
    wrap : int
        The largest id of a counter that wraps (16-bit GigE Vision ids run
        1..65535): an id lower than the one before it is taken as a wrap when
        the one before it lies in the top half of the counter.

    Returns
    -------
    ndarray of int64, shape (N,)
        0 for the first frame and wherever the ids follow on.

    Raises
    ------
    ParameterError
        ``ids``: an id repeats or goes back (the camera restarted its counter).
    """
    a = np.asarray(ids, dtype=np.int64).ravel()
    out = np.zeros(a.size, dtype=np.int64)
    if a.size < 2:
        return out
    step = np.diff(a)
    wrapped = (step <= 0) & (a[:-1] > wrap // 2) & (a[:-1] <= wrap)
    step = np.where(wrapped, step + wrap, step)
    if np.any(step <= 0):
        k = int(np.flatnonzero(step <= 0)[0]) + 1
        raise ParameterError("ids", f"the camera's frame id went from {a[k - 1]} to {a[k]} at stored frame {k} (counter restarted?)")
    out[1:] = step - 1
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


def analyse_timestamps(t_s, fps: float, *, threshold: float = DROP_THRESHOLD, late_threshold: float = LATE_THRESHOLD,
                       dropped=None) -> TimingReport:
    """Dropped and late frames of a recording from its capture times (or the drops it counted).

    Parameters
    ----------
    t_s : array_like of shape (N,)
        Capture times of the stored frames, s.
    fps : float
        Expected frame rate.
    threshold, late_threshold : float
        Gaps (in periods) above which frames count as dropped, resp. late.
    dropped : array_like of int, shape (N,), optional
        Frames missing before each stored frame as the recording counted them
        (the ``dropped`` column of ``frames.csv``, e.g. from the camera's frame
        ids); default: from the gaps in ``t_s``.

    Returns
    -------
    TimingReport
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    drops = dropped_before(t, fps, threshold=threshold) if dropped is None else np.asarray(dropped, dtype=np.int64).ravel()
    if drops.size != t.size:
        raise ParameterError("dropped", f"has {drops.size} values for {t.size} frames")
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


#: the header line of ``frames.csv``
FRAMES_HEADER = ",".join(FRAME_LOG_COLUMNS)


class FrameLog:
    """``frames.csv``, appended and flushed row by row (a crash keeps every row written).

    With ``device=True`` (a camera that numbers its frames) the rows carry two
    more columns, :data:`~profilometry.io.frames.FRAME_LOG_DEVICE_COLUMNS`: the
    camera's frame (block) id and its timestamp in device ticks.
    """

    def __init__(self, path: str | os.PathLike, *, device: bool = False):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.device = bool(device)
        self._fh = open(self.path, "w", newline="")
        self._fh.write(FRAMES_HEADER + ("," + ",".join(FRAME_LOG_DEVICE_COLUMNS) if self.device else "") + "\n")
        self._fh.flush()

    def append(self, frame: int, t_capture_s: float, dropped: int, t_host_s: float, block_id: int = -1, device_timestamp: int = -1) -> None:
        """One row; ``block_id`` and ``device_timestamp`` are written only by a ``device`` log."""
        extra = f",{int(block_id)},{int(device_timestamp)}" if self.device else ""
        self._fh.write(f"{int(frame)},{t_capture_s:.6f},{int(dropped)},{t_host_s:.6f}{extra}\n")
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
