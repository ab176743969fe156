"""The profiles file (``profiles.h5``, SPEC.md section 4): h(time, x) with its coordinates."""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import NamedTuple

import h5py
import numpy as np

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import check_free_space, end_without_exit_handlers, os_errno, output_lock, software_string, utc_now
from profilometry.core.log import get_logger
from profilometry.core.types import ProfileSet
from profilometry.io.h5 import (
    USERBLOCK,
    Dataset,
    _clean_attr,
    check_layout,
    described,
    library_noise_dropped_on_failure,
    read_dataset,
    readable_hdf5,
    seal,
    write_dataset,
    write_h5_layout,
)

__all__ = ["PROFILES_FORMAT", "PROFILES_VARIABLES", "ProfileRow", "ProfileWriter", "read_profiles", "write_profiles", "profiles_dataset"]

PROFILES_FORMAT = "profilometry-profiles/1"

logger = get_logger(__name__)

#: name -> (units, long_name[, standard_name]) of every variable of profiles.h5
PROFILES_VARIABLES: dict[str, tuple[str, ...]] = {
    "x": ("mm", "world x, perpendicular to the blade (blade face at x = 0)", "projection_x_coordinate"),
    "time": ("s", "time since the pile first touches the blade", "time"),
    "h": ("mm", "surface height above the layer (NaN where the laser line was not seen)"),
    "y": ("mm", "world y where the laser sheet meets z = 0 at x = 0", "projection_y_coordinate"),
    "amplitude": ("1", "laser stripe peak above background, grey levels"),
    "h_std": ("mm", "1-sigma uncertainty of h (statistical and systematic parts in quadrature)"),
    "h_std_stat": ("mm", "statistical 1-sigma of h: the stripe centre's scatter in this frame (independent between frames)"),
    "h_std_sys": ("mm", "systematic 1-sigma of h: the calibration's uncertainty (correlated along the line and between frames)"),
}
#: the uncertainty variables of h (SPEC.md section 8)
STD_VARIABLES = ("h_std", "h_std_stat", "h_std_sys")


def _profiles_var_attrs(names) -> dict[str, dict]:
    out = described({k: PROFILES_VARIABLES[k] for k in names})
    if "h_std" in names:
        out["h"]["ancillary_variables"] = " ".join(STD_VARIABLES)
    return out


class ProfileRow(NamedTuple):
    """One frame's row of the profiles file: ``time`` (s), ``h`` (nx,) mm, ``y`` mm, ``amplitude`` (nx,) grey levels,
    and the 1-sigma parts of h (nx,) mm (None: not known, NaN in the file)."""

    time: float
    h: np.ndarray
    y: float
    amplitude: np.ndarray
    h_std_stat: np.ndarray | None = None
    h_std_sys: np.ndarray | None = None


def profiles_dataset(p: ProfileSet) -> Dataset:
    """The :class:`~profilometry.io.h5.Dataset` layout of a profile set."""
    attrs = {"software": software_string(), "created": utc_now(), "source": ""}
    attrs.update(p.attrs)
    attrs["format"] = PROFILES_FORMAT
    data_vars = {"h": (("time", "x"), p.h), "y": (("time",), p.y), "amplitude": (("time", "x"), p.amplitude)}
    if p.h_std is not None:
        nan = np.full(p.h.shape, np.nan, np.float32)
        data_vars["h_std"] = (("time", "x"), p.h_std)
        data_vars["h_std_stat"] = (("time", "x"), nan if p.h_std_stat is None else p.h_std_stat)
        data_vars["h_std_sys"] = (("time", "x"), nan if p.h_std_sys is None else p.h_std_sys)
    return Dataset(coords={"x": p.x, "time": p.time}, data_vars=data_vars, attrs=attrs,
                   var_attrs=_profiles_var_attrs(["x", "time", *data_vars]))


def write_profiles(path: str | os.PathLike, p: ProfileSet) -> Path:
    """Write ``profiles.h5`` atomically."""
    return write_dataset(path, profiles_dataset(p))


def read_profiles(path: str | os.PathLike) -> ProfileSet:
    """Read ``profiles.h5``; :class:`~profilometry.core.errors.InputError` naming the file if it is not a valid one.

    Checked: the format attribute; ``x`` and ``time`` present, finite and
    increasing; ``h`` of shape (time, x) and ``y`` of shape (time,) present,
    without infinite values (NaN is "not seen"); ``amplitude`` of shape
    (time, x) if present (NaN when absent); ``h_std_stat``, ``h_std_sys`` of
    shape (time, x) if present (None when absent).
    """
    ds = read_dataset(path, expect_format=PROFILES_FORMAT, what="profiles file")
    check_layout(ds, path, coords={"x": "increasing", "time": "increasing"},
                 variables={"h": ("time", "x"), "y": ("time",)},
                 optional={"amplitude": ("time", "x"), **{k: ("time", "x") for k in STD_VARIABLES}}, finite=("h", "y", *STD_VARIABLES))
    if len(ds["x"]) < 2:
        raise InputError(f"{path}: x has {len(ds['x'])} point(s); a profile needs at least 2")
    h = np.asarray(ds["h"], dtype=np.float64)
    amplitude = ds["amplitude"] if "amplitude" in ds else np.full(h.shape, np.nan, dtype=np.float32)
    return ProfileSet(np.asarray(ds["x"], dtype=np.float64), np.asarray(ds["time"], dtype=np.float64), h,
                      np.asarray(ds["y"], dtype=np.float64), amplitude, dict(ds.attrs),
                      h_std_stat=ds["h_std_stat"] if "h_std_stat" in ds else None, h_std_sys=ds["h_std_sys"] if "h_std_sys" in ds else None)


#: what the fingerprint's keys of :func:`~profilometry.extract.driver.extract` are called in a refusal to resume
_FINGERPRINT_WORDS = {"source": "the source's path", "count": "the source's frame count",
                      "source_files": "the source's size, modification time or content", "rig": "the rig", "x": "the x grid",
                      "reference": "the reference image", "traverse": "the traverse", "times": "the frames log"}
#: the partial file's attribute counting the rows completely written (a crash in the middle of a write leaves fewer)
_ROWS_ATTR = "rows_written"


def _what_differs(old: str, new: str, source: str) -> str:
    """The inputs or options two fingerprints (JSON objects) disagree on, in words; "" where they are not JSON."""
    try:
        a, b = json.loads(old), json.loads(new)
    except ValueError:
        return ""
    if not isinstance(a, dict) or not isinstance(b, dict):
        return ""
    keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    words = [_FINGERPRINT_WORDS.get(k, f"option {k}") for k in keys]
    if any(k in ("source", "count", "source_files") for k in keys):
        words.insert(0, f"{source} is not the source it was made from")
    return ", ".join(words)


#: HDF5 files left open after a failed write (closing them would crash the process: :meth:`ProfileWriter._abandon`).
_ABANDONED: list = []


class ProfileWriter:
    """Write ``profiles.h5`` in chunks of frames, resumable, renamed into place when complete.

    A sink: :meth:`put` takes one :class:`ProfileRow` per frame and writes
    them ``chunk`` at a time (:meth:`append` writes rows at once).  Rows go to
    ``<path>.partial`` (a valid profiles layout with an extendable ``time``
    dimension); :meth:`finish` seals it (:func:`~profilometry.io.h5.seal`) and
    renames it onto ``path``, so the final name never holds a half-written
    file and an older file survives a failed run.  The writer holds the
    output's lock (:func:`~profilometry.core.files.output_lock`) from its
    creation to :meth:`finish`, :meth:`close` or :meth:`discard`: a second
    writer of the same output (another process) is refused.

    A later writer with ``resume=True`` and the same ``fingerprint``
    continues after the rows already there (:meth:`close` keeps every row
    put); a partial file that does not read back (truncated, a disk that
    filled up in the middle of a write) is started afresh, with a warning.

    Parameters
    ----------
    path : path-like
        Final output path.
    x : ndarray of shape (nx,)
        The x grid (mm).
    attrs : dict
        Root attributes (``source``, ``rig``, metadata...).
    resume : bool
        Continue an existing partial file instead of starting afresh.
    fingerprint : str
        Text identifying the inputs and options (a JSON object: what differs
        is then named); a partial file with another fingerprint is not resumed
        (:class:`~profilometry.core.errors.ParameterError` naming ``resume``).
    chunk : int
        Rows that :meth:`put` collects before writing them.

    Raises
    ------
    InputError
        The output is being written by another process.
    ParameterError
        ``resume``: the partial file was made from other inputs or options.
    """

    def __init__(self, path: str | os.PathLike, x, attrs: dict | None = None, *, resume: bool = False, fingerprint: str = "",
                 chunk: int = 32):
        self.chunk = max(1, int(chunk))
        self._rows: list[ProfileRow] = []
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self.x = np.asarray(x, dtype=np.float64)
        self.fingerprint = str(fingerprint)
        self._f = None
        self._lock = contextlib.ExitStack()
        self._lock.enter_context(output_lock(self.path))
        try:
            self._f = self._resumed(attrs or {}) if resume and self.partial.exists() else None
            if self._f is None:
                self._f = self._create(attrs or {})
        except BaseException:
            self._lock.close()
            raise

    def _resumed(self, attrs: dict):
        """The partial file opened to continue it; None (with a warning) where it is damaged and must be started afresh."""
        if not readable_hdf5(self.partial):  # checked in a child process: a damaged file can crash the HDF5 library
            logger.warning("%s: the partial file does not read back (truncated, or the disk filled up); starting afresh",
                           self.partial)
            return None
        f = h5py.File(self.partial, "a")
        try:
            fp = f.attrs.get("extract_fingerprint", "")
            fp = fp.decode() if isinstance(fp, bytes) else str(fp)
            if fp != self.fingerprint or "x" not in f or f["x"].shape != self.x.shape or not np.allclose(f["x"][()], self.x):
                what = _what_differs(fp, self.fingerprint, str(attrs.get("source", "the source"))) or "the x grid"
                raise ParameterError("resume", f"{self.partial} was made from other inputs or options ({what}); "
                                               f"drop --resume to start over (the partial file is then replaced)")
            names = ("time", "h", "y", "amplitude")
            shapes_ok = all(k in f and isinstance(f[k], h5py.Dataset) for k in names) and all(
                f[k].ndim == 2 and f[k].shape[1] == len(self.x) for k in ("h", "amplitude"))
            if not shapes_ok:
                raise OSError("not a profiles layout")
            names = names + tuple(k for k in STD_VARIABLES if k in f)
            n = min(f[k].shape[0] for k in names)
            n = min(n, int(f.attrs.get(_ROWS_ATTR, n)))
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

    def _create(self, attrs: dict):
        """A new, empty partial file (replacing any there)."""
        base = {"software": software_string(), "created": utc_now(), "source": ""}
        base.update(attrs)
        base["format"] = PROFILES_FORMAT
        base["extract_fingerprint"] = self.fingerprint
        nx = len(self.x)
        data_vars = {"h": (("time", "x"), np.zeros((0, nx), np.float32)), "y": (("time",), np.zeros(0)),
                     "amplitude": (("time", "x"), np.zeros((0, nx), np.float32)),
                     **{k: (("time", "x"), np.zeros((0, nx), np.float32)) for k in STD_VARIABLES}}
        ds = Dataset(coords={"x": self.x, "time": np.zeros(0)}, data_vars=data_vars, attrs=base,
                     var_attrs=_profiles_var_attrs(["x", "time", *data_vars]))
        self.partial.unlink(missing_ok=True)
        check_free_space(self.path, 0, what="a new file")  # never open an HDF5 file on a full disk (see :meth:`append`)
        f = h5py.File(self.partial, "w", userblock_size=USERBLOCK)
        write_h5_layout(f, ds, chunked={"time"})
        f.attrs[_ROWS_ATTR] = 0
        f.flush()
        return f

    @property
    def frames_done(self) -> int:
        """Rows already written (not counting those :meth:`put` still holds)."""
        return int(self._f["time"].shape[0])

    def put(self, row: ProfileRow) -> None:
        """Take one frame's row; written with the next ``chunk - 1`` (or by :meth:`flush`, :meth:`close`, :meth:`finish`)."""
        self._rows.append(row)
        if len(self._rows) >= self.chunk:
            self.flush()

    def flush(self) -> None:
        """Write the rows that :meth:`put` holds."""
        if self._rows:
            rows, self._rows = self._rows, []
            nan = np.full(len(self.x), np.nan, np.float32)
            self.append([r.time for r in rows], [r.h for r in rows], [r.y for r in rows], [r.amplitude for r in rows],
                        h_std_stat=[nan if r.h_std_stat is None else r.h_std_stat for r in rows],
                        h_std_sys=[nan if r.h_std_sys is None else r.h_std_sys for r in rows])

    def append(self, time, h, y, amplitude, *, h_std_stat=None, h_std_sys=None) -> None:
        """Append k rows: ``time`` (k,), ``h`` (k, nx), ``y`` (k,), ``amplitude`` (k, nx), the 1-sigma parts of h (k, nx)
        (None: NaN); flushed to disk."""
        t = np.atleast_1d(np.asarray(time, dtype=np.float64))
        k = len(t)
        if k == 0:
            return
        h = np.asarray(h, dtype=np.float32).reshape(k, len(self.x))
        a = np.asarray(amplitude, dtype=np.float32).reshape(k, len(self.x))
        yy = np.atleast_1d(np.asarray(y, dtype=np.float64)).reshape(k)
        f = self._f
        n = f["time"].shape[0]
        shape = (k, len(self.x))
        stat = np.full(shape, np.nan, np.float32) if h_std_stat is None else np.asarray(h_std_stat, dtype=np.float32).reshape(shape)
        sys_ = np.full(shape, np.nan, np.float32) if h_std_sys is None else np.asarray(h_std_sys, dtype=np.float32).reshape(shape)
        total = np.sqrt(np.where(np.isfinite(stat), stat, 0.0) ** 2 + np.where(np.isfinite(sys_), sys_, 0.0) ** 2)
        total[~(np.isfinite(stat) | np.isfinite(sys_))] = np.nan
        columns = [("time", t), ("y", yy), ("h", h), ("amplitude", a), ("h_std", total), ("h_std_stat", stat), ("h_std_sys", sys_)]
        # stop before the disk is full: a write failing inside the HDF5 library can crash the process when it closes the file
        need = 2 * sum(arr.nbytes for _, arr in columns)
        try:
            check_free_space(self.partial, need, what=f"{k} more rows")
        except InputError as exc:
            raise InputError(f"{self.path}: {str(exc).split(': ', 1)[1]}: the {n} rows written are kept in {self.partial.name} "
                             "(free some space, then extract again with --resume)") from None
        opened = []  # kept open after a failed write: releasing them makes the library write (and fail) again
        try:
            with library_noise_dropped_on_failure():
                self._write_rows(f, columns, opened, n, k)
        except (OSError, RuntimeError) as exc:
            # the disk filled up meanwhile (another writer): close without another write, the partial file as it is
            self._rows = []
            _ABANDONED.extend([*opened, exc])
            self._abandon()
            code = os_errno(exc)
            why = os.strerror(code) if code else "cannot write the file"
            raise InputError(f"{self.path}: {why} while writing rows {n} to {n + k - 1}; the rows before are kept in "
                             f"{self.partial.name} for --resume") from None

    @staticmethod
    def _write_rows(f, columns, opened: list, n: int, k: int) -> None:
        """Write ``k`` rows after the ``n`` there (each opened dataset appended to ``opened``), then flush."""
        for name, arr in columns:
            if name not in f:  # a partial file of an older version, resumed
                continue
            d = f[name]
            opened.append(d)
            d.resize(n + k, axis=0)
            d[n:] = arr
        f.attrs[_ROWS_ATTR] = n + k  # the rows are complete: a resume keeps them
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

    def heights_measured(self) -> int:
        """Heights measured so far (finite values of ``h`` in the rows written)."""
        h = self._f["h"]
        return int(sum(np.isfinite(h[i:i + 256]).sum() for i in range(0, h.shape[0], 256)))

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
            for k, v in (attrs or {}).items():
                self._f.attrs[k] = _clean_attr(v)
            if _ROWS_ATTR in self._f.attrs:  # the partial file's bookkeeping
                del self._f.attrs[_ROWS_ATTR]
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
