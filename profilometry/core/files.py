"""Small I/O helpers: atomic outputs, output locks, memory checks, JSON text, progress bars, path checks.

Safety of outputs (docs/spec.md §7, docs/reliability.md):

* :func:`atomic_path` writes under a unique hidden temporary name beside the output
  (``.NAME.<random>.part.EXT``) and renames it onto the output when complete, holding
  :func:`output_lock` meanwhile: a failed run never leaves a half-written file or destroys
  an older one, and two writers never share a temporary file.
* :func:`output_lock` is an exclusive ``fcntl.flock`` on a lock file beside the output
  (``.NAME.lock``, holding the writer's pid, removed on release); a second process asking
  for it gets an :class:`InputError` naming the holder.  It is re-entrant within a process,
  so the command line can hold it for a whole command while the writers inside take it too.
* :func:`refuse_collisions` refuses an output that is an input (another spelling of the
  same path, a symlink, a hard link, a folder input holding it, a glob input matching it).
* :func:`check_allocation` refuses an array larger than the memory available, with the
  size it would need.
* :func:`json_text` / :func:`write_json`: valid JSON only, a non-finite number as ``null``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno as _errno
import fcntl
import fnmatch
import glob
import hashlib
import json
import math
import os
import re
import resource
import stat
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from profilometry import __version__
from profilometry.core.errors import InputError, ParameterError

__all__ = [
    "atomic_path",
    "all_or_nothing",
    "os_errno",
    "FULL_DISK",
    "free_space",
    "check_free_space",
    "end_without_exit_handlers",
    "must_end_without_exit_handlers",
    "check_output",
    "read_text",
    "FIGURE_SUFFIXES",
    "check_figure",
    "output_lock",
    "lock_file",
    "TEMP_MARK",
    "final_name",
    "refuse_collisions",
    "available_memory",
    "check_allocation",
    "format_bytes",
    "json_safe",
    "json_text",
    "write_json",
    "progress",
    "progress_bar",
    "require_file",
    "save_figure",
    "software_string",
    "utc_now",
]

#: What every temporary name of :func:`atomic_path` holds: ``.NAME.<random>.part.EXT``.
TEMP_MARK = ".part"


# ----------------------------------------------------------------------------------------------
# output locks
_HELD: dict[str, list] = {}  # real path -> [fd, depth]
_HELD_GUARD = threading.Lock()


#: Longest file name (bytes) of the file systems in use (ext4, XFS, APFS, NTFS: 255).
NAME_MAX = 255


def _short(name: str, room: int) -> str:
    """``name``, or its start and a hash of it, in at most ``room`` bytes of UTF-8 (a hidden name beside a long output)."""
    if len(name.encode()) <= room:
        return name
    tag = hashlib.sha256(name.encode()).hexdigest()[:8]
    head = name.encode()[: max(room - 9, 1)].decode("utf-8", "ignore")
    return f"{head}~{tag}"


def lock_file(path: str | os.PathLike) -> Path:
    """The lock file of output ``path``: ``.NAME.lock`` beside it (the real path, so every spelling shares it).

    A name too long for the lock's 6 more characters is shortened (its start and a hash):
    any name the file system takes can be an output.
    """
    real = Path(os.path.realpath(path))
    return real.parent / f".{_short(real.name, NAME_MAX - 6)}.lock"


def check_output(path: str | os.PathLike, label: str | None = None) -> None:
    """Refuse an output that exists and is not a regular file (a device, FIFO, socket or folder).

    Writing an output replaces it by renaming a new file onto it: ``-o /dev/null``
    would replace the system's null device with a regular file (as root), and a
    FIFO would lose whoever reads it.  A symlink to a regular file is followed
    (the file it names is replaced).

    Raises
    ------
    InputError
        ``LABEL: PATH is a character device, not a regular file; choose a file name``.
    """
    p = os.fspath(path)
    try:
        mode = os.stat(p).st_mode
    except OSError:
        return  # not there yet (or a dangling link): written as a new file
    if stat.S_ISREG(mode):
        return
    kind = ("a folder" if stat.S_ISDIR(mode) else "a character device" if stat.S_ISCHR(mode) else "a block device" if stat.S_ISBLK(mode)
            else "a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
    who = f"{label}: " if label else ""
    raise InputError(f"{who}{p} is {kind}, not a regular file; give a file name (an output replaces what is there)")


#: Suffixes of the figure formats matplotlib writes (its Agg, PDF, PS, SVG and PGF backends, Pillow's JPEG/TIFF/WebP).
FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg", ".tif", ".tiff", ".webp", ".pgf")


def check_figure(path: str | os.PathLike, label: str) -> None:
    """Refuse a figure file whose suffix is not a format the figures are written in (before any work is done).

    Raises
    ------
    InputError
        ``LABEL: PATH: unknown figure format '.xyz' (use .png, .pdf, ...)``.
    """
    suffix = Path(path).suffix.lower()
    if suffix and suffix not in FIGURE_SUFFIXES:
        raise InputError(f"{label}: {os.fspath(path)}: unknown figure format {suffix!r} (use {', '.join(FIGURE_SUFFIXES)})")


#: Byte-order marks of text encodings other than UTF-8 (longest first).
_BOMS = ((b"\xff\xfe\x00\x00", "UTF-32"), (b"\x00\x00\xfe\xff", "UTF-32"), (b"\xff\xfe", "UTF-16"), (b"\xfe\xff", "UTF-16"))


def read_text(path: str | os.PathLike, what: str = "file", *, max_bytes: int = 64 * 2**20) -> str:
    """The text of a UTF-8 file (a byte-order mark, as Excel and Notepad write it, dropped).

    Parameters
    ----------
    path : path-like
    what : str
        What the file is, for messages (``"experiment file"``).
    max_bytes : int
        Largest file read: a configuration file is kB; a huge one is not one.

    Raises
    ------
    InputError
        Naming the file: missing, too large, binary (a NUL byte), UTF-16 or UTF-32
        text, or not UTF-8 (with the first byte that is not, as Latin-1 text has).
    """
    p = require_file(path, what)
    size = p.stat().st_size
    if size > max_bytes:
        raise InputError(f"{p}: {format_bytes(size)} is too large for a {what}")
    raw = p.read_bytes()
    for bom, enc in _BOMS:
        if raw.startswith(bom):
            raise InputError(f"{p}: {enc} text; save the {what} as UTF-8")
    nul = raw.find(b"\0")
    if nul >= 0 and len(raw) >= 4 and max(raw[0::2].count(0), raw[1::2].count(0)) > 0.4 * (len(raw) // 2):
        raise InputError(f"{p}: UTF-16 text (without a byte-order mark); save the {what} as UTF-8")
    if nul >= 0:
        raise InputError(f"{p}: binary data (a NUL byte at offset {nul}), not a text {what}")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputError(f"{p}: line {line}: byte 0x{raw[exc.start]:02X} is not UTF-8 (Latin-1 or Windows text?); "
                         f"save the {what} as UTF-8") from None


def _holder(fd: int) -> str:
    """The pid written in a lock file by its holder ('?' if it has not written it yet)."""
    for _ in range(20):
        with contextlib.suppress(OSError):
            text = os.pread(fd, 64, 0).decode(errors="replace").strip()
            if text:
                return text
        time.sleep(0.01)
    return "?"


def _make_parent(final: Path) -> Path:
    parent = final.parent if str(final.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{final}: cannot create output folder {parent} ({exc.strerror or exc})") from None
    if not parent.is_dir():
        raise InputError(f"{final}: {parent} is not a folder")
    return parent


@contextlib.contextmanager
def output_lock(path: str | os.PathLike) -> Iterator[Path]:
    """Hold an exclusive lock on output ``path`` (a file or a folder) for the block.

    The lock is ``fcntl.flock`` on :func:`lock_file` ``(path)``, which holds this
    process's pid while locked and is removed on release (the kernel releases the
    lock of a killed process; a stale lock file left by ``kill -9`` is simply taken
    over).  Re-entrant within a process.  Use it around anything that writes
    ``path`` over some time (a resumable partial file, an output folder).

    Raises
    ------
    InputError
        ``PATH: being written by another profilometry process (pid N)``, or the
        output's folder cannot be created or written.
    """
    final = Path(path)
    key = os.path.realpath(final)
    with _HELD_GUARD:
        if key in _HELD:
            _HELD[key][1] += 1
            nested = True
        else:
            nested = False
    if nested:
        try:
            yield final
        finally:
            with _HELD_GUARD:
                _HELD[key][1] -= 1
        return
    _make_parent(Path(key))
    lock = lock_file(final)
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise InputError(f"{final}: cannot write in {lock.parent} ({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _holder(fd)
            os.close(fd)
            raise InputError(f"{final}: being written by another profilometry process (pid {pid})") from None
        # the previous holder removes the lock file on release: make sure the file locked is still the one named
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    with contextlib.suppress(OSError):  # the pid is for messages only: a full disk must not leave the lock file behind
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    with _HELD_GUARD:
        _HELD[key] = [fd, 1]
    try:
        yield final
    finally:
        with _HELD_GUARD:
            _HELD.pop(key, None)
        with contextlib.suppress(OSError):
            os.unlink(lock)  # while still holding it: a waiting writer sees another inode and retries
        os.close(fd)


# ----------------------------------------------------------------------------------------------
# atomic outputs
def final_name(path: str | os.PathLike) -> str:
    """The output a temporary name of :func:`atomic_path` stands for (``path`` itself otherwise).

    >>> final_name("/data/.master.h5.k2j3x9.part.h5")
    '/data/master.h5'
    """
    p = Path(path)
    name = p.name
    if name.startswith(".") and TEMP_MARK in name:
        stem = name[1:name.rindex(TEMP_MARK)]
        if "." in stem:
            return str(p.with_name(stem.rsplit(".", 1)[0]))
    return str(path)


#: errno values of a full disk or quota (ENOSPC, EDQUOT, EFBIG).
FULL_DISK = (_errno.ENOSPC, _errno.EDQUOT, _errno.EFBIG)


def os_errno(exc: BaseException) -> int | None:
    """The errno of an ``OSError``, also where a library gives it only in its text (HDF5: ``errno = 28``, in a ``RuntimeError`` too)."""
    if getattr(exc, "errno", None):
        return exc.errno
    m = re.search(r"errno = (\d+)", str(exc))
    return int(m.group(1)) if m else None


def free_space(path: str | os.PathLike) -> int:
    """Bytes an unprivileged writer may still write on the file system holding ``path`` (its folder if it does not exist)."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    st = os.statvfs(p)
    return int(st.f_bavail) * int(st.f_frsize)


#: Bytes kept free beyond a write's own (the HDF5 library's metadata when it closes a file, a lock file, a rename).
FREE_RESERVE = 1 << 20


def check_free_space(path: str | os.PathLike, n_bytes: float, *, what: str = "the next rows") -> None:
    """Refuse a write of ``n_bytes`` to ``path`` that would fill its disk (:data:`FREE_RESERVE` kept free).

    A file kept open across writes (the extraction's partial file) must stop
    *before* its disk is full: the HDF5 library, failing a write in the middle,
    leaves its cache dirty and can crash the process when it closes the file.

    Raises
    ------
    InputError
        ``PATH: the disk is full (N MiB free, WHAT need M MiB)``.
    """
    try:
        free = free_space(path)
    except OSError:
        return  # no statvfs here: the write itself will say
    if free < n_bytes + FREE_RESERVE:
        need = f"{what} need {format_bytes(n_bytes)} and " if n_bytes > 0 else ""
        raise InputError(f"{final_name(path)}: the disk is full ({format_bytes(free)} free; {need}{format_bytes(FREE_RESERVE)} "
                         "is kept free)")


_END_HARD: list[str] = []


def end_without_exit_handlers(reason: str) -> None:
    """Mark the process as one whose exit handlers must not run (a library's state broken: a failed HDF5 write).

    The command line then ends the process with :func:`os._exit` once its error
    line is written (never inside a library caller's own process: a test, a notebook).
    """
    _END_HARD.append(reason)


def must_end_without_exit_handlers() -> bool:
    """Whether :func:`end_without_exit_handlers` was called in this process."""
    return bool(_END_HARD)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a unique temporary path beside ``path``; rename it onto ``path`` on success.

    A failed block removes the temporary file, so an older ``path`` is never
    destroyed and a half-written file is never left under the final name.  The
    output's lock (:func:`output_lock`) is held for the block, and the temporary
    name is unique (``.NAME.<random>.part.EXT``), so two writers never share it.
    An ``OSError`` about the temporary file (disk full, ...) is re-raised naming
    ``path`` instead.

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

    Raises
    ------
    InputError
        ``path`` is a folder, its folder cannot be made, or another process writes it.
    """
    final = Path(path)
    if final.is_dir():
        raise InputError(f"{final}: is a folder, not a file")
    check_output(final)
    with output_lock(final):
        parent = _make_parent(final)
        ext = suffix if suffix is not None else final.suffix
        tail = TEMP_MARK + ext
        # ".NAME." + 8 random characters + tail within NAME_MAX: a long legal name is not refused for its temporary's
        stem = _short(final.name, NAME_MAX - 10 - len(tail.encode()))
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{stem}.", suffix=tail, dir=parent)
        except OSError as exc:
            raise InputError(f"{final}: cannot write in {parent} ({exc.strerror or exc})") from None
        os.close(fd)
        tmp_path = Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; outputs get the usual permissions
        try:
            yield tmp_path
            if _PENDING:
                _PENDING[-1].append((tmp_path, final))  # renamed when the all-or-nothing block ends
            else:
                os.replace(tmp_path, final)
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp_path.unlink()
            if exc.filename in (None, str(tmp_path), str(final)):
                # name the output, never the hidden temporary file (nor a library's raw text)
                code = os_errno(exc)
                kept = f"; the older {final.name} is kept" if final.exists() else ""
                why = (f"{os.strerror(code)} (nothing written{kept})" if code in FULL_DISK
                       else exc.strerror if exc.errno and exc.strerror else os.strerror(code) if code else "cannot write the file")
                raise OSError(code or _errno.EIO, why, str(final)) from exc
            raise
        except BaseException:
            with contextlib.suppress(OSError):
                tmp_path.unlink()
            raise


#: Outputs of the open :func:`all_or_nothing` blocks waiting for their rename: [(temporary, final)], innermost last.
_PENDING: list[list[tuple[Path, Path]]] = []


@contextlib.contextmanager
def all_or_nothing() -> Iterator[None]:
    """Outputs written in the block (by :func:`atomic_path`) appear together when it ends, or none of them.

    A command writing a result and its figure (``model fit-mu-i -o fit.json --figure
    fit.png``) that fails on the figure leaves no ``fit.json`` either: never half of
    an output set.  The outputs are renamed onto their names at the end of the block;
    on an error every temporary file is removed and older outputs are kept.  An output
    written in the block cannot be read back under its name inside it (use it for
    commands whose outputs are written last).  Locks of the outputs are held by the
    caller (the command line holds every declared output's for the whole command).
    """
    _PENDING.append([])
    ok = False
    try:
        yield
        ok = True
    finally:
        pending = _PENDING.pop()
        if ok:
            for k, (tmp, final) in enumerate(pending):
                try:
                    os.replace(tmp, final)
                except OSError as exc:
                    for t, _ in pending[k:]:
                        with contextlib.suppress(OSError):
                            t.unlink()
                    raise OSError(exc.errno or _errno.EIO, exc.strerror or "cannot write the file", str(final)) from exc
        else:
            for tmp, _ in pending:
                with contextlib.suppress(OSError):
                    tmp.unlink()


def save_figure(fig, path, *, dpi: int = 120) -> Path:
    """Write a matplotlib figure atomically (format from the suffix, PNG by default); returns the path.

    Every figure of the package goes through here, so a failed run never
    leaves a half-written image.  Figures made through the global state are closed by their caller.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=(path.suffix.lstrip(".") or "png"))
    return path


# ----------------------------------------------------------------------------------------------
# an output that is an input
def _same(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def _inside(path: str, folder: str) -> bool:
    p, f = os.path.realpath(path), os.path.realpath(folder)
    return p != f and p.startswith(f.rstrip(os.sep) + os.sep)


def _is_glob(text: str) -> bool:
    return any(c in text for c in "*?[")


def _matches(path: str, pattern: str) -> bool:
    """Whether ``path`` would be one of the files of glob ``pattern`` (component by component, as :mod:`glob`)."""
    for p, g in ((os.path.abspath(path), os.path.abspath(pattern)), (os.path.realpath(path), os.path.realpath(pattern))):
        pp, gp = Path(p).parts, Path(g).parts
        if len(pp) == len(gp) and all(fnmatch.fnmatchcase(a, b) for a, b in zip(pp, gp)):
            return True
    return False


def refuse_collisions(inputs: Sequence[tuple[str, str | os.PathLike]], outputs: Sequence[tuple[str, str | os.PathLike]],
                      *, output_folders: Sequence[tuple[str, str | os.PathLike]] = (), param: str | None = None) -> None:
    """Refuse any output that would overwrite, or be written into, an input.

    Parameters
    ----------
    inputs : sequence of (label, path)
        What is read: files, folders or globs.  ``label`` is what the user wrote
        (an option, a TOML key).
    outputs : sequence of (label, path)
        Files to be written.  Each must differ from every input (by
        ``os.path.samefile``, so symlinks, hard links and ``..`` spellings count),
        lie outside every input folder, match no input glob, and differ from the
        other outputs.
    output_folders : sequence of (label, path)
        Folders to be written into: none may be an input file or lie inside an
        input folder.

    param : str, optional
        Raise :class:`ParameterError` under this parameter's name instead (library
        code whose outputs all follow from one parameter, e.g. an output folder).

    Raises
    ------
    InputError
        ``LABEL: PATH is the INPUT-LABEL input (INPUT); choose another output``.
    """

    def refuse(label: str, problem: str):
        raise (ParameterError(param, problem) if param is not None else InputError(f"{label}: {problem}"))

    ins = [(label, os.fspath(p)) for label, p in inputs if p is not None and os.fspath(p) != ""]
    outs = [(label, os.fspath(p)) for label, p in outputs if p is not None and os.fspath(p) != ""]
    for label, out in outs:
        for in_label, inp in ins:
            if os.path.lexists(inp):
                if _same(out, inp):
                    refuse(label, f"{out} is the {in_label} input ({inp}); choose another output")
                if os.path.isdir(inp) and _inside(out, inp):
                    refuse(label, f"{out} lies in the {in_label} input folder {inp}; choose another output")
            elif _is_glob(inp):
                if any(_same(out, m) for m in glob.glob(inp)) or _matches(out, inp):
                    refuse(label, f"{out} matches the {in_label} input {inp!r}; choose another output")
    for i, (label, out) in enumerate(outs):
        for other_label, other in outs[i + 1:]:
            if _same(out, other):
                raise InputError(f"{label} and {other_label}: both write {out}; give each its own file")
    for label, folder in [(lb, os.fspath(p)) for lb, p in output_folders if p is not None]:
        for in_label, inp in ins:
            if not os.path.lexists(inp):
                if _is_glob(inp):
                    # the folders a glob's files lie in are input folders too (calibrate --figures cal/intrinsics
                    # with --intrinsics 'cal/intrinsics/*.png' would write its PNGs among the boards')
                    dirs = {os.path.dirname(m) or "." for m in glob.glob(inp)}
                    pattern_dir = os.path.dirname(inp) or "."
                    if (any(_same(folder, d) or _inside(folder, d) for d in dirs)
                            or any(_matches(os.path.join(*Path(folder).parts[:k]), pattern_dir)
                                   for k in range(1, len(Path(folder).parts) + 1))):
                        refuse(label, f"{folder} is in the folder of the {in_label} input {inp!r}; choose another folder")
                continue
            if os.path.isfile(inp) and _same(folder, inp):
                refuse(label, f"{folder} is the {in_label} input ({inp}), not a folder")
            if os.path.isdir(inp) and (_same(folder, inp) or _inside(folder, inp)):
                refuse(label, f"{folder} is in the {in_label} input folder {inp}; choose another folder")


# ----------------------------------------------------------------------------------------------
# memory
def format_bytes(n: float) -> str:
    """``1.5 GiB``-style text of a byte count."""
    if not math.isfinite(n):
        return "an unbounded amount"
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024.0
    return f"{n:.3g} PiB"  # pragma: no cover


def available_memory() -> int:
    """Bytes this process may still allocate: the system's available memory, and the address-space limit if set."""
    avail = None
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):  # pragma: no cover - not Linux
            avail = 2**63
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        with contextlib.suppress(OSError, ValueError):
            with open("/proc/self/statm") as fh:
                used = int(fh.read().split()[0]) * resource.getpagesize()
            avail = min(avail, soft - used)
    return max(int(avail), 0)


def check_allocation(n_bytes: float, param: str, *, what: str = "the result") -> None:
    """Refuse an allocation of ``n_bytes`` larger than the memory available.

    Parameters
    ----------
    n_bytes : float
        What the computation will hold at once (its arrays and temporaries), bytes.
    param : str
        The parameter whose value makes it that large (the error names it; the
        command line re-words it to its option, the pipeline to its key).
    what : str
        What is being made, for the message (``"a grid of 1e9 points"``).

    Raises
    ------
    ParameterError
        ``PARAM: WHAT would need N GiB of memory; M GiB is available``.
    """
    n = float(n_bytes)
    avail = available_memory()
    if not (n <= avail):
        raise ParameterError(param, f"{what} would need {format_bytes(n)} of memory; {format_bytes(avail)} is available")


# ----------------------------------------------------------------------------------------------
# JSON
def json_safe(obj):
    """``obj`` with plain Python values only: numpy scalars and arrays unpacked, paths as text, non-finite numbers None.

    >>> json_safe({"a": float("nan"), "b": [np.float32(1.5), np.inf], "c": np.arange(2)})
    {'a': None, 'b': [1.5, None], 'c': [0, 1]}
    """
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [json_safe(v) for v in obj.tolist()] if obj.ndim else json_safe(obj.item())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def json_text(obj, *, indent: int | None = 1) -> str:
    """Valid JSON text of ``obj`` (docs/spec.md §8): :func:`json_safe`, then ``allow_nan=False``."""
    return json.dumps(json_safe(obj), indent=indent, allow_nan=False, default=str)


def write_json(path: str | os.PathLike, obj, *, indent: int | None = 1) -> Path:
    """Write :func:`json_text` of ``obj`` to ``path`` atomically (with a final newline); returns the path."""
    text = json_text(obj, indent=indent) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


# ----------------------------------------------------------------------------------------------
# small helpers
def progress(iterable: Iterable, *, total: int | None = None, desc: str = "", quiet: bool = False, unit: str = "it"):
    """Wrap an iterable in a progress bar on stderr (none when ``quiet``)."""
    if quiet:
        return iterable

    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True)


def progress_bar(total: float, *, desc: str = "", quiet: bool = False, unit: str = "it", delay: float = 0.0):
    """A progress bar on stderr advanced by hand (``bar.update(n)``, ``bar.close()``); it draws nothing when ``quiet``,
    nor before ``delay`` seconds have passed (a short run shows none)."""
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True, disable=quiet, delay=delay)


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
