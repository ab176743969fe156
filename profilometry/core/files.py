"""Small I/O helpers: atomic outputs, progress bars, path checks."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from profilometry.core.errors import InputError

__all__ = ["atomic_path", "progress", "require_file", "software_string", "utc_now"]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    A failed block removes the temporary file, so an older ``path`` is never
    destroyed and a half-written file is never left under the final name.

    Parameters
    ----------
    path : path-like
        The final output path.  Its folder is created if missing.
    suffix : str, optional
        Suffix of the temporary name (defaults to that of ``path``, so that
        libraries choosing a format by extension still work).

    Yields
    ------
    pathlib.Path
        The temporary path to write to.
    """
    final = Path(path)
    parent = final.parent if str(final.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{final}: cannot create output folder ({exc.strerror})") from exc
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=(suffix if suffix is not None else final.suffix) + ".part", dir=parent)
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; outputs get the usual permissions
    try:
        yield tmp_path
        os.replace(tmp_path, final)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise


def progress(iterable: Iterable, *, total: int | None = None, desc: str = "", quiet: bool = False, unit: str = "it"):
    """Wrap an iterable in a progress bar on stderr (none when ``quiet``)."""
    if quiet:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True)


def require_file(path: str | os.PathLike, what: str = "file") -> Path:
    """Return ``Path(path)`` or raise :class:`InputError` naming it if it is not a readable file."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: {what} not found")
    if not p.is_file():
        raise InputError(f"{p}: {what} is not a file")
    if not os.access(p, os.R_OK):
        raise InputError(f"{p}: {what} is not readable")
    return p


def software_string() -> str:
    """``"profilometry X.Y.Z"``, recorded in every output file."""
    from profilometry import __version__

    return f"profilometry {__version__}"


def utc_now() -> str:
    """The current time as an ISO-8601 string with time zone."""
    import datetime as _dt

    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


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
    import csv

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
