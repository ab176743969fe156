"""Frame-indexed CSV files: ``frames.csv`` (capture times), ``traverse.csv`` (sheet offsets); the frame clock.

One reader, :func:`read_frame_csv`, reads both (and any CSV file with a
``frame`` column); :func:`read_frames_csv` and :func:`read_traverse` add what
each file must satisfy.  :class:`FrameClock` turns a frame index into its time
(the one rule of ``extract`` and ``piv``).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import read_text

__all__ = ["FrameClock", "read_frame_csv", "read_frames_csv", "read_traverse", "FRAME_LOG", "FRAME_LOG_COLUMNS",
           "FRAME_LOG_DEVICE_COLUMNS"]

#: Largest frame CSV read (bytes): a day's frames at 1000 fps is about 3 GB; a log of a few hours is MB.
MAX_CSV_BYTES = 1 << 30

#: name of the frames log written by ``profilometry acquire``
FRAME_LOG = "frames.csv"
#: its columns, in order: frame number, capture time (s since the first frame), frames missing just before, host time (s)
FRAME_LOG_COLUMNS = ("frame", "t_capture_s", "dropped", "t_host_s")
#: the columns a machine-vision camera adds: its frame (block) id and its own timestamp (device ticks, as it reports them)
FRAME_LOG_DEVICE_COLUMNS = ("block_id", "device_timestamp")


@dataclass(frozen=True)
class FrameClock:
    """Frame index -> time (s since t = 0): ``times[index] - t0`` where a frames log gives capture times, else ``index / fps - t0``.

    Attributes
    ----------
    fps : float
        Frame rate, frames/s.
    t0 : float
        Time (s into the source) of t = 0.
    times : ndarray of shape (n,), optional
        Capture times of the frames (s since the first), from a frames log.
    """

    fps: float
    t0: float = 0.0
    times: np.ndarray | None = None

    @classmethod
    def of(cls, src, fps: float | None = None, t0: float = 0.0) -> FrameClock:
        """The clock of a frame source (its ``fps`` and ``times``); ``fps`` given overrides the source's rate.

        A source with capture times (a frames log) needs no rate: its clock's
        ``fps`` is then NaN (and so is the time of a frame beyond the log).

        Raises
        ------
        ParameterError
            ``fps``: none given and the source has neither a rate nor capture times (an image folder or glob), or not positive.
        """
        rate = fps if fps is not None else src.fps
        if rate is None and src.times is None:
            raise ParameterError("fps", getattr(src, "fps_problem", None) or f"{src.name}: an image folder or glob has no frame rate; give one")
        if rate is not None and not rate > 0:
            raise ParameterError("fps", f"must be positive, got {rate}")
        if not math.isfinite(float(t0)):
            raise ParameterError("t0", f"must be finite, got {t0}")
        return cls(float(rate) if rate is not None else math.nan, float(t0), src.times)

    def __call__(self, index: int) -> float:
        if self.times is not None and index < len(self.times):
            return float(self.times[index]) - self.t0
        return index / self.fps - self.t0


def read_frame_csv(path: str | os.PathLike, columns: Sequence[str], *, what: str, optional: Sequence[str] = (),
                   integer: Sequence[str] = ("frame",)) -> dict[str, np.ndarray]:
    """Read the ``frame`` column and some others of a CSV file with a header, in file order.

    Headers and cells may carry spaces; other columns are ignored.  A last
    line without its newline that has fewer cells than the header (a row cut
    short by a crash) is left out.

    Parameters
    ----------
    path : path-like
    columns : sequence of str
        Columns that must be there besides ``frame``.
    what : str
        What the file is, for messages ("a traverse file").
    optional : sequence of str
        Columns read when present.
    integer : sequence of str
        Columns of integers (int64); the others are float64.

    Returns
    -------
    dict of str to ndarray of shape (n,)
        ``frame`` and every column of ``columns`` and of ``optional`` found.

    Raises
    ------
    InputError
        Naming the file: missing, a required column missing, or a bad cell (with its line).
    """
    p = Path(path)
    # a byte-order mark (Excel's "CSV UTF-8") dropped; UTF-16, Latin-1 and binary files named
    text = read_text(p, what.removeprefix("a ").removeprefix("an "), max_bytes=MAX_CSV_BYTES)
    try:
        rows = list(csv.reader(text.splitlines()))
    except csv.Error as exc:
        raise InputError(f"{p}: not a CSV file ({what}: {exc})") from None
    header = [c.strip() for c in rows[0]] if rows else []
    wanted = ["frame", *columns]
    if any(c not in header for c in wanted):
        raise InputError(f"{p}: {what} needs the columns {','.join(wanted)}, got {','.join(header) or 'none'}")
    names = wanted + [c for c in optional if c in header]
    where = {c: header.index(c) for c in names}
    if len(rows) > 1 and not text.endswith(("\n", "\r")) and len(rows[-1]) < len(header):
        rows = rows[:-1]  # a row cut short by a crash
    out: dict[str, list] = {c: [] for c in names}
    for k, row in enumerate(rows[1:], start=2):
        if not row or not "".join(row).strip():
            continue
        for c in names:
            try:
                cell = row[where[c]].strip()
                out[c].append(int(cell) if c in integer else float(cell))
            except (IndexError, ValueError):
                raise InputError(f"{p}: line {k}: {c} must be {'an integer' if c in integer else 'a number'}") from None
    return {c: np.asarray(v, dtype=np.int64 if c in integer else np.float64) for c, v in out.items()}


def read_frames_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a frames log (``frames.csv`` of ``profilometry acquire``).

    Returns
    -------
    dict of str to ndarray of shape (n,)
        ``frame`` (int64), ``t_capture_s`` (s), and where present ``dropped`` (int64), ``t_host_s`` (s),
        ``block_id`` and ``device_timestamp`` (int64, a machine-vision camera's frame id and clock ticks).

    Raises
    ------
    InputError
        If the file lacks the columns ``frame`` and ``t_capture_s``, has a bad
        row, lists a frame twice, has a time that is not finite, or a time that
        repeats or goes back from one frame to the next.
    """
    p = Path(path)
    log = read_frame_csv(p, FRAME_LOG_COLUMNS[1:2], optional=FRAME_LOG_COLUMNS[2:] + FRAME_LOG_DEVICE_COLUMNS, what="a frames log",
                         integer=("frame", "dropped", *FRAME_LOG_DEVICE_COLUMNS))
    f, t = log["frame"], log["t_capture_s"]
    if len(f) and (len(np.unique(f)) != len(f) or not np.all(np.isfinite(t))):
        raise InputError(f"{p}: a frame is listed twice or a time is not finite")
    order = np.argsort(f, kind="stable")
    bad = np.flatnonzero(np.diff(t[order]) <= 0)
    if len(bad):
        k = int(bad[0])
        a, b = order[k], order[k + 1]
        how = "repeats" if t[b] == t[a] else "goes back"
        raise InputError(f"{p}: t_capture_s {how} at frame {int(f[b])} ({t[b]:.6g} s after {t[a]:.6g} s at frame {int(f[a])}): "
                         "a frame's capture time must follow the frame before it (a clock reset? times of another recording?)")
    return log


def read_traverse(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a traverse CSV with columns ``frame,y_offset_mm`` (docs/spec.md §7) -> (frames (n,), offsets (n,) mm), sorted."""
    p = Path(path)
    t = read_frame_csv(p, ["y_offset_mm"], what="a traverse file")
    f, o = t["frame"], t["y_offset_mm"]
    if not len(f):
        raise InputError(f"{p}: no rows")
    order = np.argsort(f, kind="stable")
    if np.any(np.diff(f[order]) == 0):
        raise InputError(f"{p}: a frame is listed twice")
    if not np.all(np.isfinite(o)):
        raise InputError(f"{p}: y_offset_mm must be finite")
    return f[order], o[order]
