"""The traverse: a controller's position log joined to the frames by time -> ``traverse.csv``.

:func:`read_traverse_log` reads a position log (CSV of time and position),
:func:`join_traverse` interpolates it at the frames' times, and
:func:`write_traverse_csv` writes ``traverse.csv`` (``frame,y_offset_mm``,
docs/spec.md §7).  :func:`traverse_for_recording` is the step of a recording:
the positions read from a serial port during it or from a log file after it,
on the recording's clock.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import atomic_path

__all__ = ["read_traverse_log", "join_traverse", "write_traverse_csv", "traverse_for_recording"]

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
        offset is ``y - zero_mm`` (docs/spec.md §7: the sheet translated along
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
        raise ParameterError("log_y_mm", "needs the same, non-zero length as log_t_s")
    if lt.size > 1 and np.any(np.diff(lt) <= 0):
        raise ParameterError("log_t_s", "must be strictly increasing")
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


def traverse_for_recording(traverse: str, *, t_capture_s, t_host_s, host_start: float, host_monotonic_start: float, fps: float,
                           clock: str = "epoch", zero_mm: float = 0.0, serial_source=None) -> np.ndarray:
    """The traverse offset (mm) of every frame of a recording, NaN where the positions do not cover it.

    Parameters
    ----------
    traverse : str
        The log file, or ``serial:...`` when ``serial_source`` (a started and
        stopped :class:`~profilometry.acquire.serial_traverse.SerialTraverse`) read the positions.
    t_capture_s, t_host_s : ndarray of shape (N,)
        The frames' capture and host times, s since the first frame.
    host_start, host_monotonic_start : float
        Unix time and host monotonic time (s) at the first frame.
    fps : float
        Frame rate: frames up to one period beyond the log take its end positions.
    clock : {"epoch", "run"}
        Times in the log file: Unix seconds or seconds since the first frame.
    zero_mm : float
        Traverse position at which the rig's sheet was calibrated.

    Raises
    ------
    InputError
        The log cannot be read, holds no position, or does not overlap the recording.
    """
    if serial_source is not None:
        lt, ly = serial_source.samples()  # host monotonic clock
        if lt.size == 0:
            raise InputError(f"{traverse}: no position was read from the serial port")
        lt, ft = lt - host_monotonic_start, t_host_s
    else:
        lt, ly = read_traverse_log(traverse)
        if clock == "epoch":
            lt = lt - host_start
        ft = t_capture_s
    y = join_traverse(ft, lt, ly, zero_mm=zero_mm, tolerance_s=1.0 / fps)
    if not np.isfinite(y).any():
        raise InputError(f"{traverse}: the log's times do not overlap the recording (check the traverse clock: epoch or run)")
    return y
