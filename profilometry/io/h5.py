"""Self-describing HDF5 files that open in xarray (``engine="h5netcdf"``).

Every output file of the package (profiles, master curves, lateral profiles,
model and DEM results) is a small set of named 1-D coordinates and N-D
variables on them, plus root attributes.  :func:`write_dataset` writes such a
layout with HDF5 dimension scales attached (what netCDF-4 readers expect),
atomically; :func:`read_dataset` reads it back into plain arrays.
Dimensions without a natural coordinate (``profile``, ``sweep``) get an
integer index coordinate.

Damaged files.  The HDF5 library is not safe on damaged bytes: a flipped byte
in its metadata can abort the process, double-free or segfault (about one
file in fifty with 64 random bytes flipped), where no Python handler runs.  So
a file is never parsed in-process before it is known to read:

* a file is read in a forked child process whose memory is limited, and its
  arrays are sent back pickled: if the library crashes there, the file is
  refused as damaged and the command goes on to its one error line;
* a file whose bytes are known to be those this user's profilometry wrote
  is read in-process (no fork, no copy): every file :func:`write_dataset`
  makes is *sealed*, a 512-byte HDF5 user block (ignored by every HDF5
  reader, xarray included) holding the length and SHA-256 of the rest and
  an HMAC of it keyed with a secret of this user (:func:`seal`,
  :func:`seal_state`, :func:`seal_key_file`).  The SHA-256 proves integrity;
  the HMAC origin: a seal recomputed by someone else over crashing bytes
  lacks it, so that file, like one edited since (with h5py, say) or made by
  another user, is simply read the safe way.  Another writer adopts it by
  creating its file with ``userblock_size=USERBLOCK`` and calling
  :func:`seal` once it is complete.

Inputs are data, never directions: a variable that is an external link,
keeps its bytes in external raw files or is a virtual dataset is refused
before any data is read (:func:`outside_storage`).
"""

from __future__ import annotations

import contextlib
import faulthandler
import hashlib
import hmac
import io
import json
import os
import pickle
import resource
import select
import shlex
import signal
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import (
    atomic_path,
    available_memory,
    check_free_space,
    end_without_exit_handlers,
    format_bytes,
    os_errno,
    output_lock,
    require_file,
    software_string,
    utc_now,
)
from profilometry.core.log import get_logger

__all__ = ["Dataset", "write_dataset", "read_dataset", "check_layout", "attr_value", "USERBLOCK", "seal", "seal_state", "readable_hdf5",
           "described", "recording_provenance", "provenance", "file_sha256", "VARIABLE_ATTRS", "outside_storage", "seal_key_file",
           "library_noise_dropped_on_failure", "PartialWriter", "ROWS_ATTR"]

logger = get_logger(__name__)

#: Attributes every variable of an output file carries (CF conventions; docs/spec.md §8).
VARIABLE_ATTRS = ("units", "long_name")
#: Attributes the HDF5 library and netCDF readers keep on a variable for themselves (not descriptions).
_INTERNAL_ATTRS = ("DIMENSION_LIST", "REFERENCE_LIST", "CLASS", "NAME", "_Netcdf4Dimid", "_Netcdf4Coordinates", "_FillValue")


@dataclass
class Dataset:
    """Arrays read from (or to be written to) a file.

    Attributes
    ----------
    coords : dict of str to ndarray of shape (n,)
        Dimension coordinates; each name is also a dimension.
    data_vars : dict of str to (tuple of str, ndarray)
        Variables with their dimension names.
    attrs : dict
        Root attributes (str, numbers, arrays; dicts are stored as JSON text).
    var_attrs : dict of str to dict
        Attributes of each coordinate and variable: ``units`` and ``long_name``
        for every one (:func:`write_dataset` refuses a file without them; an
        integer index coordinate ``0, 1, ...`` is described by itself), and
        ``standard_name``, ``ancillary_variables`` where they apply.
    """

    coords: dict = field(default_factory=dict)
    data_vars: dict = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)
    var_attrs: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.coords:
            return self.coords[name]
        if name in self.data_vars:
            return self.data_vars[name][1]
        raise KeyError(name)

    def __contains__(self, name: str) -> bool:
        return name in self.coords or name in self.data_vars


def _clean_attr(value):
    if isinstance(value, dict | list) and not (isinstance(value, list) and value and all(isinstance(v, (int, float)) for v in value)):
        return json.dumps(value)
    if isinstance(value, bool | np.bool_):
        return int(value)
    if value is None:
        return "none"
    if isinstance(value, Path):
        value = str(value)
    if isinstance(value, str):
        # text read from a damaged file may hold undecodable bytes (surrogates): HDF5 stores UTF-8 only
        return value.encode("utf-8", "replace").decode("utf-8")
    return value


def described(table: dict) -> dict[str, dict]:
    """``{name: (units, long_name[, standard_name])}`` -> :attr:`Dataset.var_attrs` (dicts pass through).

    Examples
    --------
    >>> described({"x": ("mm", "world x", "projection_x_coordinate")})["x"]["standard_name"]
    'projection_x_coordinate'
    """
    out = {}
    for name, spec in table.items():
        if isinstance(spec, dict):
            out[name] = dict(spec)
            continue
        a = {"units": spec[0], "long_name": spec[1]}
        if len(spec) > 2 and spec[2]:
            a["standard_name"] = spec[2]
        out[name] = a
    return out


def _variable_attrs(ds: Dataset) -> dict[str, dict]:
    """The attributes of every variable of ``ds``; ``ValueError`` naming a variable without ``units`` or ``long_name``.

    This is the one place that keeps the package's files self-describing
    (docs/spec.md §8): a writer that forgets to describe a variable fails
    in its tests, not on a user's disk a year later.
    """
    out = {}
    for name in [*ds.coords, *ds.data_vars]:
        a = dict(ds.var_attrs.get(name, {}))
        arr = np.asarray(ds[name])
        if not a and name in ds.coords and arr.dtype.kind in "iu" and np.array_equal(arr, np.arange(len(arr))):
            a = {"units": "1", "long_name": f"index of the {name}"}
        missing = [k for k in VARIABLE_ATTRS if not str(a.get(k, "")).strip()]
        if missing:
            raise ValueError(f"variable {name!r}: no {' or '.join(missing)} attribute (every variable of an output file "
                             f"is described: give Dataset.var_attrs[{name!r}])")
        out[name] = a
    return out


# ----------------------------------------------------------------------------------------------
# provenance: what every output records of where it came from
_PROVENANCE: dict[str, str] = {}


@contextlib.contextmanager
def recording_provenance(**attrs):
    """Root attributes every file written inside the block records (unless its writer gives them).

    The command line sets ``command`` (:func:`profilometry.app.cli.main`); the
    pipeline adds ``experiment`` and ``experiment_sha256``.  Blocks nest; the
    inner values win.
    """
    saved = dict(_PROVENANCE)
    _PROVENANCE.update({k: str(v) for k, v in attrs.items() if v is not None})
    try:
        yield
    finally:
        _PROVENANCE.clear()
        _PROVENANCE.update(saved)


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def provenance(attrs: dict) -> dict:
    """``attrs`` completed with the provenance of docs/spec.md §8 (what ``attrs`` gives wins).

    ``software``, ``created``, ``command`` (the command line of the running
    ``profilometry`` command, else the Python process's), the attributes of
    :func:`recording_provenance`, and ``source_sha256`` when ``source`` names
    an existing file.
    """
    out = {"software": software_string(), "created": utc_now(),
           "command": shlex.join([Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python", *sys.argv[1:]])}
    out.update(_PROVENANCE)
    out.update(attrs)
    src = str(out.get("source", "") or "")
    if src and "source_sha256" not in out:
        with contextlib.suppress(OSError):
            if os.path.isfile(src):
                out["source_sha256"] = file_sha256(src)
    return out


def write_h5_layout(f: h5py.File, ds: Dataset, *, chunked: set[str] | None = None) -> None:
    """Write ``ds`` into an open HDF5 file (dimension scales attached, every variable described, provenance recorded).

    Raises
    ------
    ValueError
        A variable without ``units`` or ``long_name`` (:attr:`Dataset.var_attrs`),
        or one whose shape does not match its dimensions.
    """
    chunked = chunked or set()
    var_attrs = _variable_attrs(ds)
    for name, values in ds.coords.items():
        arr = np.asarray(values)
        d = f.create_dataset(name, data=arr, maxshape=(None,) if name in chunked else None)
        d.make_scale(name)
    for name, (dims, values) in ds.data_vars.items():
        arr = np.asarray(values)
        if arr.ndim != len(dims):
            raise ValueError(f"{name}: {arr.ndim}-D array for dims {dims}")
        for k, dim in enumerate(dims):
            if dim not in ds.coords:
                raise ValueError(f"{name}: dimension {dim!r} has no coordinate")
            if arr.shape[k] != len(ds.coords[dim]):
                raise ValueError(f"{name}: axis {k} has {arr.shape[k]} values, {dim} has {len(ds.coords[dim])}")
        kw = {}
        if arr.dtype.kind == "f":
            kw["fillvalue"] = np.nan
        if any(d in chunked for d in dims) and arr.ndim:
            kw["maxshape"] = tuple(None if d in chunked else s for d, s in zip(dims, arr.shape))
            kw["chunks"] = True
        v = f.create_dataset(name, data=arr, **kw)
        for k, dim in enumerate(dims):
            v.dims[k].attach_scale(f[dim])
    for name, a in var_attrs.items():
        for k, v in a.items():
            f[name].attrs[k] = _clean_attr(v)
    for k, v in provenance(ds.attrs).items():
        f.attrs[k] = _clean_attr(v)


@contextlib.contextmanager
def library_noise_dropped_on_failure():
    """Hold what is printed on ``sys.stderr`` in the block; show it if the block succeeds, drop it if it fails.

    A write failing inside the HDF5 library (a full disk) makes h5py print a traceback for
    every object it then cannot free; the command's one error line says what happened.
    """
    saved, buf = sys.stderr, io.StringIO()
    sys.stderr = buf
    ok = False
    try:
        yield
        ok = True
    finally:
        sys.stderr = saved
        if ok and buf.getvalue():
            saved.write(buf.getvalue())


#: Failed writes whose HDF5 objects must never be freed (:func:`write_dataset`).
_BROKEN: list[BaseException] = []


def write_dataset(path: str | os.PathLike, ds: Dataset) -> Path:
    """Write ``ds`` to ``path`` atomically (a temporary file renamed when complete), sealed (:func:`seal`).

    The disk must hold the arrays (and :data:`~profilometry.core.files.FREE_RESERVE` more): a write
    failing inside the HDF5 library can leave it broken (closing the file then crashes the process).
    A failed write is an ``OSError`` naming ``path`` (an older file there is kept).
    """
    need = sum(np.asarray(v).nbytes for v in ds.coords.values()) + sum(np.asarray(v).nbytes for _, v in ds.data_vars.values())
    check_free_space(path, 1.1 * need + 65536, what="its arrays")
    with atomic_path(path) as tmp:
        try:
            with library_noise_dropped_on_failure(), h5py.File(tmp, "w", userblock_size=USERBLOCK) as f:
                write_h5_layout(f, ds)
        except (OSError, RuntimeError) as exc:
            code = os_errno(exc)
            if code is None:
                raise
            # the library reports a failed write (its errno in its text, sometimes as a RuntimeError); its objects are
            # kept alive (freeing them makes the library write again, and crash): the process ends without exit handlers
            _BROKEN.append(exc)
            end_without_exit_handlers(f"{tmp}: a write failed inside the HDF5 library")
            raise OSError(code, os.strerror(code), str(tmp)) from None
        seal(tmp)
    return Path(path)


# ----------------------------------------------------------------------------------------------
# seals and probes: a damaged file never reaches the HDF5 library in-process
#: Size of the user block holding the seal (bytes; HDF5 looks for its superblock at 0, 512, 1024, ...).
USERBLOCK = 512
_SEAL_MAGIC = b"profilometry-seal/2 "
_OLD_SEAL_MAGIC = b"profilometry-seal/1 sha256 "

#: The file holding this user's seal key (32 random bytes, mode 0600), made on first use; ``PROFILOMETRY_SEAL_KEY``
#: names another.  Without one (a read-only home), a key for this process only: its files are then read in a child later.
SEAL_KEY_ENV = "PROFILOMETRY_SEAL_KEY"
_KEY: list[bytes] = []


def seal_key_file() -> Path:
    """Where this user's seal key is kept: ``$PROFILOMETRY_SEAL_KEY``, else ``$XDG_CONFIG_HOME/profilometry/seal.key``
    (``~/.config/profilometry/seal.key``)."""
    if os.environ.get(SEAL_KEY_ENV):
        return Path(os.environ[SEAL_KEY_ENV])
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "profilometry" / "seal.key"


def _read_key(p: Path) -> bytes | None:
    """The key in ``p`` if it is this user's own, private, 32-byte file (else None: another user could forge seals)."""
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not (hasattr(os, "getuid") and st.st_uid == os.getuid()) or st.st_mode & 0o077 or st.st_size != 32:
            return None
        key = os.read(fd, 32)
        return key if len(key) == 32 else None
    finally:
        os.close(fd)


def _seal_key() -> bytes:
    """This user's seal key (:func:`seal_key_file`), made on first use; a key for this process if none can be kept."""
    if _KEY:
        return _KEY[0]
    p = seal_key_file()
    key = _read_key(p)
    if key is None and not p.exists():
        with contextlib.suppress(OSError):
            p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
            fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "wb") as fh:
                fh.write(os.urandom(32))
        key = _read_key(p)  # another process may have made it first: read what is there
    _KEY.append(key if key is not None else os.urandom(32))
    return _KEY[0]


def _digest(path: Path, start: int) -> tuple[int, str, str]:
    """Length, SHA-256 and keyed HMAC-SHA256 (:func:`_seal_key`) of the bytes of ``path`` from ``start``."""
    h = hashlib.sha256()
    m = hmac.new(_seal_key(), digestmod=hashlib.sha256)
    n = 0
    with open(path, "rb") as fh:
        fh.seek(start)
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
            m.update(chunk)
            n += len(chunk)
    return n, h.hexdigest(), m.hexdigest()


def seal(path: str | os.PathLike) -> None:
    """Write the length, SHA-256 and keyed HMAC of a complete HDF5 file's bytes after :data:`USERBLOCK` into its user block.

    The SHA-256 says whether the bytes are those written (``info`` shows it to
    anyone); the HMAC, keyed with this user's secret key (:func:`seal_key_file`),
    says that this user's profilometry wrote them: only then is the file parsed
    in-process.  A seal recomputed by someone else over bytes that crash the
    HDF5 library cannot carry the HMAC, so such a file is read in a child.
    The file must have been created with ``h5py.File(path, "w", userblock_size=USERBLOCK)`` and be closed.
    """
    p = Path(path)
    n, digest, mac = _digest(p, USERBLOCK)
    text = _SEAL_MAGIC + f"{n} sha256={digest} hmac-sha256={mac}\n".encode()
    with open(p, "r+b") as fh:
        fh.write(text.ljust(USERBLOCK, b"\0"))


def seal_state(path: str | os.PathLike) -> str:
    """What a file's seal says.

    Returns
    -------
    str
        ``"intact"`` (bytes as this user's profilometry wrote them: read in-process),
        ``"intact, sealed elsewhere"`` (bytes as written, by another user, machine or an
        older version: read in a child process, like any other file), ``"truncated"`` or
        ``"damaged"`` (a sealed file that changed), or ``"unsealed"``.
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(USERBLOCK)
    except OSError:
        return "unsealed"
    try:
        if head.startswith(_SEAL_MAGIC):
            n_text, d_text, m_text = head[len(_SEAL_MAGIC):].split(b"\n", 1)[0].decode().split()
            digest, mac = d_text.removeprefix("sha256="), m_text.removeprefix("hmac-sha256=")
        elif head.startswith(_OLD_SEAL_MAGIC):
            n_text, digest = head[len(_OLD_SEAL_MAGIC):].split(b"\n", 1)[0].decode().split()
            mac = None
        else:
            return "unsealed"
        n = int(n_text)
    except ValueError:
        return "damaged"
    size = p.stat().st_size - USERBLOCK
    if size < n:
        return "truncated"
    if size != n:
        return "damaged"
    n_now, digest_now, mac_now = _digest(p, USERBLOCK)
    if digest_now != digest:
        return "damaged"
    return "intact" if mac is not None and hmac.compare_digest(mac_now, mac) else "intact, sealed elsewhere"


#: Seconds a child reading a file may take (plus one per 20 MB of file).  Reading an intact file of a
#: few hundred MB takes seconds; the HDF5 library can loop for ever on damaged metadata.
CHILD_SECONDS = 15.0


def _in_child(fn, p: Path):
    """``fn(p)`` run in a forked child process with limited memory; its result (or its exception) comes back pickled.

    What the HDF5 library does on damaged bytes (abort, double free, segfault,
    unbounded allocation) stays in the child: the parent sees an
    :class:`InputError` naming the file.  Without ``os.fork`` (not Linux or
    macOS), ``fn(p)`` runs in-process.
    """
    if not hasattr(os, "fork"):  # pragma: no cover
        return fn(p)
    r, w = os.pipe()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # Python 3.12+: fork with threads running
        pid = os.fork()
    if pid == 0:  # the child: no return from here
        code = 0
        try:
            os.close(r)
            faulthandler.disable()  # a crash here is expected on a damaged file: no dump on the parent's terminal
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.dup2(null, 2)
            with open("/proc/self/statm") as fh:
                used = int(fh.read().split()[0]) * resource.getpagesize()
            soft, hard = resource.getrlimit(resource.RLIMIT_AS)
            want = used + _budget(p)
            if soft == resource.RLIM_INFINITY or want < soft:
                resource.setrlimit(resource.RLIMIT_AS, (want, hard))
            cpu = int(_child_seconds(p)) + 1  # a library loop on damaged bytes ends in SIGXCPU, not a hang
            soft, hard = resource.getrlimit(resource.RLIMIT_CPU)
            if hard != resource.RLIM_INFINITY:
                cpu = min(cpu, hard)
            if soft == resource.RLIM_INFINITY or cpu < soft:
                resource.setrlimit(resource.RLIMIT_CPU, (cpu, hard))
            try:
                payload = (True, fn(p))
            except InputError as exc:
                payload = (False, str(exc))
            except MemoryError:
                payload = (False, f"{p}: damaged HDF5 file: reading it asks for more memory than its size allows")
            except Exception:  # noqa: BLE001 - the library's own errors on damaged bytes
                payload = (False, f"{p}: damaged HDF5 file: cannot be read (truncated or overwritten?)")
            with os.fdopen(w, "wb") as fh:
                pickle.dump(payload, fh, protocol=pickle.HIGHEST_PROTOCOL)
        except BaseException:  # noqa: BLE001
            code = 3
        finally:
            os._exit(code)
    os.close(w)
    # a generous deadline: a child stuck on a lock another thread held at fork time must not hang the command
    seconds = _child_seconds(p)
    deadline = time.monotonic() + seconds
    chunks = []
    try:
        with os.fdopen(r, "rb") as fh:
            while True:
                left = deadline - time.monotonic()
                if left <= 0 or not select.select([fh], [], [], left)[0]:
                    os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
                    raise InputError(f"{p}: reading the HDF5 file did not finish in {seconds:.0f} s")
                chunk = os.read(fh.fileno(), 1 << 20)
                if not chunk:
                    break
                chunks.append(chunk)
        data = b"".join(chunks)
        _, status = os.waitpid(pid, 0)
    except BaseException:
        # interrupted (Ctrl-C, a time limit): do not leave the child behind
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        raise
    if os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGXCPU:
        raise InputError(f"{p}: damaged HDF5 file: reading it did not finish in {seconds:.0f} s of CPU time")
    if os.WIFSIGNALED(status) or not data:
        sig = os.WTERMSIG(status) if os.WIFSIGNALED(status) else None
        how = signal.Signals(sig).name if sig in signal.Signals._value2member_map_ else f"exit {os.WEXITSTATUS(status)}"
        raise InputError(f"{p}: damaged HDF5 file: the HDF5 library crashes reading it ({how})")
    if os.WEXITSTATUS(status) != 0:  # the child failed while sending its result (out of memory pickling it)
        raise InputError(f"{p}: damaged HDF5 file: reading it fails (exit {os.WEXITSTATUS(status)}): what it holds does not fit "
                         "in the memory its size allows")
    try:
        ok, value = pickle.loads(data)
    except Exception:  # noqa: BLE001 - a result cut short
        raise InputError(f"{p}: damaged HDF5 file: cannot be read (truncated or overwritten?)") from None
    if not ok:
        raise InputError(value)
    return value


def _child_seconds(p: Path) -> float:
    """Wall-clock seconds a child reading ``p`` may take: :data:`CHILD_SECONDS` plus one per 20 MB."""
    return CHILD_SECONDS + p.stat().st_size / 20e6


def _budget(p: Path) -> int:
    """Bytes a reader of ``p`` may allocate: what its data can hold (a little more for compressed data), within what is free."""
    return int(min(available_memory(), max(16 * p.stat().st_size, 2**30)))


def outside_storage(f: h5py.File) -> str | None:
    """What of an open file's top-level variables lies outside it (None: nothing).

    An HDF5 variable can be an *external link* to a dataset of another file,
    keep its bytes in *external raw files* (``dataset.external``), or be a
    *virtual dataset* mapping other files: a crafted input would then read
    ``/etc/passwd`` (or a private file) as heights and copy it into an output.
    An input's data is in the input; such a file is refused (issue 32).
    Soft links to another variable of the same file are left (they point at it).
    """
    for name in f.keys():
        link = f.get(name, getlink=True)
        if isinstance(link, h5py.ExternalLink):
            return f"variable {name} is an external link to {link.filename!r}:{link.path}"
        obj = f.get(name)
        if isinstance(obj, h5py.Dataset):
            if obj.external:
                files = ", ".join(repr(os.fsdecode(e[0])) for e in obj.external[:3])
                return f"variable {name} keeps its data in external file(s) {files}"
            if obj.is_virtual:
                srcs = ", ".join(sorted({repr(m.file_name) for m in obj.virtual_sources()})[:3])
                return f"variable {name} is a virtual dataset of {srcs}"
    return None


def _outside_problem(p: Path, f: h5py.File) -> None:
    """:class:`InputError` naming the file and the variable whose data lies outside it (:func:`outside_storage`)."""
    what = outside_storage(f)
    if what is not None:
        raise InputError(f"{p}: {what}; refused: an input's data must be in the file itself (it could read any file)")


def _holds_datasets(p: Path) -> bool:
    try:
        with h5py.File(p, "r") as f:
            return (len(f.keys()) > 0 and outside_storage(f) is None
                    and all(isinstance(f[k], h5py.Dataset) and f[k].shape is not None for k in f))
    except (OSError, ValueError, KeyError, RuntimeError):
        return False


def readable_hdf5(path: str | os.PathLike) -> bool:
    """Whether an HDF5 output reads back and holds datasets (a damaged file is opened in a child process only)."""
    p = Path(path)
    try:
        if not p.is_file() or p.stat().st_size == 0 or not _has_signature(p):
            return False
        if seal_state(p) == "intact":
            return _holds_datasets(p)
        return bool(_in_child(_holds_datasets, p))
    except (InputError, OSError):
        return False


def quiet_nans(a):
    """``a`` with every signalling NaN made a quiet one (other values and non-float data unchanged).

    A flipped byte can leave a signalling NaN in float data; numpy then warns
    ("invalid value encountered") on every cast or sum of it.  Quiet NaN is
    what the formats mean by "not measured".
    """
    if isinstance(a, np.ndarray) and a.dtype.kind in "fc":
        nan = np.isnan(a)
        if nan.any():
            a = a.copy()
            a[nan] = np.nan
    elif isinstance(a, np.floating) and np.isnan(a):
        a = a.dtype.type(np.nan)
    return a


def attr_value(v):
    """Decode an HDF5 attribute into a plain Python value."""
    v = quiet_nans(v)
    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v.item()
    if isinstance(v, np.generic):
        v = v.item()
    return v


_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _has_signature(p: Path) -> bool:
    """Whether the file holds the HDF5 signature where the format puts it (offset 0, 512, 1024, ...)."""
    try:
        size = p.stat().st_size
        with open(p, "rb") as fh:
            off = 0
            while off + 8 <= size:
                fh.seek(off)
                if fh.read(8) == _HDF5_SIGNATURE:
                    return True
                off = 512 if off == 0 else off * 2
    except OSError:
        return False
    return False


def _open_problem(p: Path) -> str:
    """What to say of a file h5py cannot open (never h5py's own text)."""
    if p.stat().st_size == 0:
        return "empty file, not HDF5"
    if not _has_signature(p):
        return "not an HDF5 file"
    return "not a complete HDF5 file (truncated?)"


def _load(p: Path) -> Dataset:
    """Open ``p`` and read every dataset and attribute into a :class:`Dataset` (:class:`InputError` if it cannot)."""
    try:
        f = h5py.File(p, "r")
    except (OSError, ValueError, RuntimeError, KeyError, MemoryError):
        raise InputError(f"{p}: {_open_problem(p)}") from None
    name = None
    try:
        with f:
            _outside_problem(p, f)  # before any of its data is read
            ds = Dataset(attrs={k: attr_value(v) for k, v in f.attrs.items()})
            budget = _budget(p)
            items = [(n, obj) for n, obj in f.items() if isinstance(obj, h5py.Dataset)]
            for name, obj in items:
                need = int(np.prod(obj.shape, dtype=np.float64) * obj.dtype.itemsize) if obj.shape is not None else 0
                if need > budget:
                    shape = "x".join(map(str, obj.shape))
                    raise InputError(f"{p}: damaged HDF5 file: variable {name} claims {format_bytes(need)} ({shape}), "
                                     "more than the file can hold")
            for name, obj in items:
                if obj.is_scale or (obj.ndim == 1 and obj.dims[0] and obj.dims[0][0].name == obj.name):
                    ds.coords[name] = quiet_nans(obj[()])
            for name, obj in items:
                if name in ds.coords:
                    continue
                dims = tuple(obj.dims[k][0].name.lstrip("/") if len(obj.dims[k]) else f"dim_{k}" for k in range(obj.ndim))
                ds.data_vars[name] = (dims, quiet_nans(obj[()]))
            for name, obj in items:
                a = {k: attr_value(v) for k, v in obj.attrs.items() if k not in _INTERNAL_ATTRS}
                if a:
                    ds.var_attrs[name] = a
    except InputError:
        raise
    except (OSError, ValueError, RuntimeError, KeyError, TypeError, IndexError, AttributeError, UnicodeDecodeError, MemoryError):
        where = f" (variable {name})" if name else ""
        raise InputError(f"{p}: damaged HDF5 file{where}: cannot be read (truncated or overwritten?)") from None
    return ds


def read_dataset(path: str | os.PathLike, *, expect_format: str | None = None, what: str = "file") -> Dataset:
    """Read a file written by :func:`write_dataset` (or by h5netcdf/xarray).

    A sealed file whose seal matches is read in-process; any other (unsealed,
    edited, damaged) in a child process (the module docstring: the HDF5 library
    is not safe on damaged bytes).

    Raises
    ------
    InputError
        If the file is missing, not HDF5, truncated or damaged (one line naming
        the file, never the HDF5 library's own text), or its ``format``
        attribute differs from ``expect_format``.
    """
    p = require_file(path, what)
    if p.stat().st_size == 0 or not _has_signature(p):
        raise InputError(f"{p}: {_open_problem(p)}")
    ds = _load(p) if seal_state(p) == "intact" else _in_child(_load, p)
    if expect_format is not None and ds.attrs.get("format") != expect_format:
        raise InputError(f"{p}: format is {ds.attrs.get('format')!r}, expected {expect_format!r} (not a {what})")
    return ds


def check_layout(ds: Dataset, path: str | os.PathLike, *, coords: dict[str, str], variables: dict[str, tuple[str, ...]],
                 optional: dict[str, tuple[str, ...]] | None = None, finite: tuple[str, ...] = ()) -> None:
    """Check a dataset read from ``path`` against the layout its format promises.

    Parameters
    ----------
    coords : dict
        Coordinate -> ``"increasing"`` (finite, strictly increasing), ``"index"``
        (any finite values) or ``"any"``.
    variables : dict
        Required variable -> its dimensions (coordinates above): the variable's
        shape must be their lengths.
    optional : dict, optional
        The same for variables that may be absent.
    finite : tuple of str
        Variables that must hold no infinite value (NaN allowed: not measured).

    Raises
    ------
    InputError
        Naming the file and the variable.
    """
    p = os.fspath(path)
    for name, rule in coords.items():
        if name not in ds:
            raise InputError(f"{p}: variable {name} is missing")
        v = np.asarray(ds[name])
        if v.ndim != 1:
            raise InputError(f"{p}: {name} must be 1-D, got shape {v.shape}")
        if rule in ("increasing", "index") and v.dtype.kind not in "iuf":
            raise InputError(f"{p}: {name} must hold numbers, got {v.dtype}")
        if rule in ("increasing", "index") and not np.isfinite(v).all():
            raise InputError(f"{p}: {name} must be finite (it holds NaN or inf)")
        if rule == "increasing" and len(v) > 1 and not np.all(np.diff(v) > 0):
            raise InputError(f"{p}: {name} must be increasing")
    specs = [(n, d, True) for n, d in variables.items()] + [(n, d, False) for n, d in (optional or {}).items()]
    for name, dims, required in specs:
        if name not in ds:
            if required:
                raise InputError(f"{p}: variable {name} is missing")
            continue
        v = np.asarray(ds[name])
        want = tuple(len(ds[d]) for d in dims)
        if v.shape != want:
            shape = lambda t: "x".join(map(str, t)) or "scalar"  # noqa: E731
            raise InputError(f"{p}: {name} has shape {shape(v.shape)}, expected {shape(want)} ({', '.join(dims)})")
        if v.dtype.kind not in "iuf":  # a boolean h (true/false) is not heights
            raise InputError(f"{p}: {name} must hold numbers, got {'booleans' if v.dtype.kind == 'b' else v.dtype}")
        if name in finite and v.dtype.kind == "f" and np.isinf(v).any():
            raise InputError(f"{p}: {name} holds infinite values")


# ----------------------------------------------------------------------------------------------
# the resumable sink: rows along an extendable first dimension, renamed into place when complete
#: the partial file's attribute counting the rows completely written (a crash in the middle of a write leaves fewer)
ROWS_ATTR = "rows_written"


#: HDF5 files left open after a failed write (closing them would crash the process: :meth:`PartialWriter._abandon`).
_ABANDONED: list = []


class PartialWriter:
    """Rows written to ``<path>.partial`` as they come, resumable, sealed and renamed onto ``path`` when complete.

    The common part of the sinks of ``extract`` (:class:`~profilometry.io.profiles.ProfileWriter`)
    and ``piv`` (:class:`~profilometry.io.piv.PivWriter`).  A subclass gives the empty
    layout (:meth:`_layout`: a :class:`Dataset` whose ``rows_dim`` coordinate and the variables
    along it are empty), the check of a partial file to resume (:meth:`_check`) and
    the writing of rows (:meth:`_write`).  :meth:`put` collects rows and writes them
    ``chunk`` at a time; the partial file is a valid layout of its own after every
    write (its ``rows_dim`` extendable); :meth:`finish` seals it
    (:func:`seal`) and renames it onto ``path``, so the final name never holds a
    half-written file and an older file survives a failed run.  The writer holds
    the output's lock (:func:`~profilometry.core.files.output_lock`) from its
    creation to :meth:`finish`, :meth:`close` or :meth:`discard`: a second
    writer of the same output (another process) is refused.

    A writer with ``resume=True`` and the same ``fingerprint`` continues after
    the rows already there (:meth:`close` keeps every row put); a partial file
    that does not read back (truncated, a disk that filled up in the middle of a
    write) is started afresh, with a warning.  With ``defer=True`` the new file is
    created by the first :meth:`_open_new` (a layout known only from the first row).

    Raises
    ------
    InputError
        The output is being written by another process.
    ParameterError
        ``resume``: the partial file was made from other inputs or options (raised by :meth:`_check`).
    """

    #: the root attribute holding the fingerprint
    fingerprint_attr = "fingerprint"
    #: the extendable dimension
    rows_dim = "time"

    def __init__(self, path: str | os.PathLike, attrs: dict | None = None, *, resume: bool = False, fingerprint: str = "",
                 chunk: int = 32, defer: bool = False):
        self.chunk = max(1, int(chunk))
        self._rows: list = []
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self.fingerprint = str(fingerprint)
        self.attrs = dict(attrs or {})
        self._f = None
        self._lock = contextlib.ExitStack()
        self._lock.enter_context(output_lock(self.path))
        try:
            self._f = self._resumed() if resume and self.partial.exists() else None
            if self._f is None and not defer:
                self._open_new()
        except BaseException:
            self._lock.close()
            raise

    # -- what a subclass gives
    def _layout(self) -> Dataset:
        """The empty layout of a new partial file (the attributes are :attr:`attrs`)."""
        raise NotImplementedError

    def _check(self, f: h5py.File, fingerprint: str) -> tuple[str, ...]:
        """Check a partial file to resume (``fingerprint``: its own); the names of its variables along :attr:`rows_dim`.

        Raise :class:`~profilometry.core.errors.ParameterError` (``resume``) where it was made from other
        inputs or options, ``OSError``, ``KeyError`` or ``ValueError`` where it is damaged.
        """
        raise NotImplementedError

    def _write(self, rows: list) -> None:
        """Write rows that :meth:`put` collected (with :meth:`_extend`)."""
        raise NotImplementedError

    # -- the common part
    def _resumed(self):
        """The partial file opened to continue it; None (with a warning) where it is damaged and must be started afresh."""
        if not readable_hdf5(self.partial):  # checked in a child process: a damaged file can crash the HDF5 library
            logger.warning("%s: the partial file does not read back (truncated, or the disk filled up); starting afresh", self.partial)
            return None
        f = h5py.File(self.partial, "a")
        try:
            fp = f.attrs.get(self.fingerprint_attr, "")
            names = self._check(f, fp.decode() if isinstance(fp, bytes) else str(fp))
            n = min(f[k].shape[0] for k in names)
            n = min(n, int(f.attrs.get(ROWS_ATTR, n)))
            for k in names:
                f[k].resize(n, axis=0)
        except ParameterError:
            f.close()
            raise
        except (OSError, KeyError, ValueError, TypeError) as exc:
            f.close()
            logger.warning("%s: the partial file is damaged (%s); starting afresh", self.partial, exc)
            return None
        return f

    def _open_new(self) -> None:
        """Create the new, empty partial file (replacing any there)."""
        ds = self._layout()
        attrs = {"software": software_string(), "created": utc_now()}
        attrs.update(ds.attrs)
        attrs[self.fingerprint_attr] = self.fingerprint
        ds = Dataset(coords=ds.coords, data_vars=ds.data_vars, attrs=attrs, var_attrs=ds.var_attrs)
        self.partial.unlink(missing_ok=True)
        check_free_space(self.path, 0, what="a new file")  # never open an HDF5 file on a full disk (see :meth:`_extend`)
        f = h5py.File(self.partial, "w", userblock_size=USERBLOCK)
        write_h5_layout(f, ds, chunked={self.rows_dim})
        f.attrs[ROWS_ATTR] = 0
        f.flush()
        self._f = f

    @property
    def rows_done(self) -> int:
        """Rows already written (not counting those :meth:`put` still holds)."""
        return int(self._f[self.rows_dim].shape[0]) if self._f is not None else 0

    def _extend(self, columns) -> None:
        """Append rows: ``columns`` is ``[(name, array of k rows), ...]``, one for every variable along :attr:`rows_dim`; flushed to disk.

        Raises
        ------
        InputError
            The disk has no room for the rows (checked before writing: a write failing inside the HDF5
            library can crash the process when the file is closed), or a write failed all the same (a disk
            filled by another process meanwhile); the rows written before are kept for a resume.
        """
        f = self._f
        n = f[self.rows_dim].shape[0]
        k = max((len(arr) for _, arr in columns), default=0)
        need = 2 * sum(np.asarray(arr).nbytes for _, arr in columns)
        try:
            check_free_space(self.partial, need, what=f"{k} more rows")
        except InputError as exc:
            raise InputError(f"{self.path}: {str(exc).split(': ', 1)[1]}: the {n} rows written are kept in {self.partial.name} "
                             "(free some space, then run again with --resume)") from None
        opened = []  # kept open after a failed write: releasing them makes the library write (and fail) again
        try:
            with library_noise_dropped_on_failure():
                self._write_columns(f, columns, opened, n, k)
        except (OSError, RuntimeError) as exc:
            self._rows = []
            _ABANDONED.extend([*opened, exc])
            self._abandon()
            code = os_errno(exc)
            why = os.strerror(code) if code else "cannot write the file"
            raise InputError(f"{self.path}: {why} while writing rows {n} to {n + k - 1}; the rows before are kept in "
                             f"{self.partial.name} for --resume") from None

    @staticmethod
    def _write_columns(f, columns, opened: list, n: int, k: int) -> None:
        """Write ``k`` rows after the ``n`` there (each opened dataset appended to ``opened``), then flush."""
        for name, arr in columns:
            if name not in f:  # a partial file of an older version, resumed
                continue
            d = f[name]
            opened.append(d)
            d.resize(n + k, axis=0)
            d[n:] = arr
        if k:
            f.attrs[ROWS_ATTR] = n + k  # the rows are complete: a resume keeps them
        f.flush()

    def _abandon(self) -> None:
        """Drop the HDF5 file after a failed write, never closing it.

        A write failing inside the HDF5 library (a disk filled by another process
        after :func:`~profilometry.core.files.check_free_space`) leaves it in a state
        where closing the file, now or at exit, crashes the process (SIGSEGV).  The
        file stays open, and the command line ends the process without the
        library's exit handlers (:func:`~profilometry.core.files.end_without_exit_handlers`);
        the partial file holds the rows of every complete write, checked in a child
        process when resumed.
        """
        f, self._f = self._f, None
        if f is not None:
            _ABANDONED.append(f)
        end_without_exit_handlers(f"{self.partial}: a write failed inside the HDF5 library")

    def put(self, row) -> None:
        """Take one row; written with the next ``chunk - 1`` (or by :meth:`flush`, :meth:`close`, :meth:`finish`)."""
        self._rows.append(row)
        if len(self._rows) >= self.chunk:
            self.flush()

    def flush(self) -> None:
        """Write the rows that :meth:`put` holds."""
        if self._rows:
            rows, self._rows = self._rows, []
            self._write(rows)

    def discard(self) -> None:
        """Close and delete the partial file (nothing to keep or resume); the output's lock is released."""
        try:
            if self._f is not None:
                self._f.close()
                self._f = None
            self._rows = []
            self.partial.unlink(missing_ok=True)
        finally:
            self._lock.close()

    def _close_file(self) -> None:
        if self._f is not None:
            try:
                self.flush()
            finally:
                if self._f is not None:
                    try:
                        self._f.close()
                        self._f = None
                    except (OSError, RuntimeError) as exc:
                        self._abandon()
                        code = os_errno(exc)
                        raise InputError(f"{self.path}: {os.strerror(code) if code else 'cannot write the file'} while "
                                         f"closing {self.partial.name}") from None

    def close(self) -> None:
        """Write the rows held, close the partial file (kept for ``resume``); the output's lock is released."""
        try:
            self._close_file()
        finally:
            self._lock.close()

    def finish(self, attrs: dict | None = None) -> Path:
        """Write the rows held, add final attributes, close, seal and rename the partial file onto ``path``."""
        try:
            self.flush()
            if self._f is None:
                raise ValueError(f"{self.partial}: nothing was written")
            for k, v in (attrs or {}).items():
                self._f.attrs[k] = _clean_attr(v)
            if ROWS_ATTR in self._f.attrs:  # the partial file's bookkeeping
                del self._f.attrs[ROWS_ATTR]
            sealable = self._f.userblock_size == USERBLOCK  # a partial file of an older version has no room for the seal
            self._close_file()
            if sealable:
                seal(self.partial)
            os.replace(self.partial, self.path)
        finally:
            self._lock.close()
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
