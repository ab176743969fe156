"""Frame-indexed CSV files: ``frames.csv`` (capture times), ``traverse.csv`` (sheet offsets).

One reader, :func:`read_frame_csv`, reads both (and any CSV file with a
``frame`` column); :func:`read_frames_csv` and :func:`read_traverse` add what
each file must satisfy.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from profilometry.core.errors import InputError
from profilometry.core.files import read_text

__all__ = ["read_frame_csv", "read_frames_csv", "read_traverse", "FRAME_LOG", "FRAME_LOG_COLUMNS"]

#: Largest frame CSV read (bytes): a day's frames at 1000 fps is about 3 GB; a log of a few hours is MB.
MAX_CSV_BYTES = 1 << 30

#: name of the frames log written by ``profilometry acquire``
FRAME_LOG = "frames.csv"
#: its columns, in order: frame number, capture time (s since the first frame), frames missing just before, host time (s)
FRAME_LOG_COLUMNS = ("frame", "t_capture_s", "dropped", "t_host_s")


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
        ``frame`` (int64), ``t_capture_s`` (s), and where present ``dropped`` (int64) and ``t_host_s`` (s).

    Raises
    ------
    InputError
        If the file lacks the columns ``frame`` and ``t_capture_s``, has a bad
        row, lists a frame twice, has a time that is not finite, or a time that
        repeats or goes back from one frame to the next.
    """
    p = Path(path)
    log = read_frame_csv(p, FRAME_LOG_COLUMNS[1:2], optional=FRAME_LOG_COLUMNS[2:], what="a frames log", integer=("frame", "dropped"))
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
    """Read a traverse CSV with columns ``frame,y_offset_mm`` (SPEC section 7) -> (frames (n,), offsets (n,) mm), sorted."""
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
