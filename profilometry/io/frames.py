"""Frame-indexed CSV files: ``frames.csv`` (capture times), ``traverse.csv`` (sheet offsets)."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from profilometry.core.errors import InputError

__all__ = ["read_frame_column"]


def read_frame_column(path: str | os.PathLike, column: str, *, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Read the columns ``frame`` (int) and ``column`` (float) of a CSV file, in file order.

    Headers and cells may carry spaces.  A missing column or a bad cell is an
    :class:`~profilometry.core.errors.InputError` naming the file (``what`` says
    what it is, e.g. "a traverse file") and the line.

    Returns
    -------
    frames : ndarray of int64, shape (n,)
    values : ndarray of float64, shape (n,)
    """

    p = Path(path)
    frames, values = [], []
    with open(p, newline="") as fh:
        reader = csv.DictReader(fh)
        cols = [c.strip() for c in (reader.fieldnames or [])]
        if "frame" not in cols or column not in cols:
            raise InputError(f"{p}: {what} needs the columns frame,{column}, got {','.join(cols) or 'none'}")
        for k, row in enumerate(reader, start=2):
            row = {(key or "").strip(): v for key, v in row.items()}
            try:
                frames.append(int(str(row["frame"]).strip()))
                values.append(float(str(row[column]).strip()))
            except (TypeError, ValueError):
                raise InputError(f"{p}: line {k}: frame must be an integer and {column} a number") from None
    return np.asarray(frames, dtype=np.int64), np.asarray(values, dtype=np.float64)
