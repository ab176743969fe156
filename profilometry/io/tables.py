"""Small numeric CSV tables read by the package (a model's profile ``x_mm,h_mm``).

:func:`read_table` checks what a hand-edited or damaged CSV can get wrong, and
names the file and the line: not text, empty, a header other than the one
expected, a row that is not numbers, values that are not finite, too few rows.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from profilometry.core.errors import InputError
from profilometry.core.files import require_file

__all__ = ["read_table"]

#: Largest table read (bytes): a model profile is a few kB; a huge file is not one.
MAX_TABLE_BYTES = 256 * 2**20


def read_table(path: str | os.PathLike, columns: Sequence[str], *, what: str = "table", min_rows: int = 2) -> np.ndarray:
    """Read a CSV whose header is exactly ``columns`` and whose rows are finite numbers.

    Parameters
    ----------
    path : path-like
        The CSV file.
    columns : sequence of str
        The header expected (``("x_mm", "h_mm")``).
    what : str
        What the file is, for messages (``"perpendicular model"``).
    min_rows : int
        Fewest rows accepted.

    Returns
    -------
    ndarray of shape (n, len(columns))

    Raises
    ------
    InputError
        Naming the file (and the line) and what is wrong.
    """
    p = require_file(path, f"{what} file")
    if p.stat().st_size > MAX_TABLE_BYTES:
        raise InputError(f"{p}: {p.stat().st_size} bytes is too large for a {what} CSV")
    raw = p.read_bytes()
    if b"\0" in raw:
        raise InputError(f"{p}: not a text CSV (binary data)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text CSV (not UTF-8)") from None
    lines = [(k + 1, ln.strip()) for k, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    want = ",".join(columns)
    if not lines:
        raise InputError(f"{p}: empty {what} CSV (expected a header {want} and rows)")
    header = [c.strip() for c in lines[0][1].split(",")]
    if header != list(columns):
        raise InputError(f"{p}: line {lines[0][0]}: expected the header {want}, got {lines[0][1][:80]!r}")
    rows = []
    for n, ln in lines[1:]:
        cells = ln.split(",")
        if len(cells) != len(columns):
            raise InputError(f"{p}: line {n}: expected {len(columns)} values ({want}), got {len(cells)}")
        try:
            values = [float(c) for c in cells]
        except ValueError:
            raise InputError(f"{p}: line {n}: not numbers: {ln[:80]!r}") from None
        if not all(np.isfinite(values)):
            raise InputError(f"{p}: line {n}: values must be finite, got {ln[:80]!r}")
        rows.append(values)
    if len(rows) < min_rows:
        raise InputError(f"{p}: {len(rows)} rows; a {what} CSV needs at least {min_rows}")
    return np.asarray(rows, dtype=np.float64)
