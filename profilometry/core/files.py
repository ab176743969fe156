"""Small I/O helpers: atomic outputs, progress bars, path checks."""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from tqdm.auto import tqdm

from profilometry import __version__
from profilometry.core.errors import InputError

__all__ = ["atomic_path", "progress", "require_file", "save_figure", "software_string", "utc_now"]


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

    return f"profilometry {__version__}"


def utc_now() -> str:
    """The current time as an ISO-8601 string with time zone."""

    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def save_figure(fig, path, *, dpi: int = 120) -> Path:
    """Write a matplotlib figure atomically (format from the suffix, PNG by default); returns the path.

    Every figure of the package goes through here, so a failed run never
    leaves a half-written image.  Figures made through the global state are closed by their caller.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=(path.suffix.lstrip(".") or "png"))
    return path
