"""The profiles file (``profiles.h5``, SPEC.md section 4): h(time, x) with its coordinates."""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import h5py
import numpy as np

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import software_string, utc_now
from profilometry.core.types import ProfileSet
from profilometry.io.h5 import (
    USERBLOCK,
    Dataset,
    _clean_attr,
    check_layout,
    described,
    read_dataset,
    seal,
    write_dataset,
    write_h5_layout,
)

__all__ = ["PROFILES_FORMAT", "PROFILES_VARIABLES", "ProfileRow", "ProfileWriter", "read_profiles", "write_profiles", "profiles_dataset"]

PROFILES_FORMAT = "profilometry-profiles/1"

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


class ProfileWriter:
    """Write ``profiles.h5`` in chunks of frames, resumable, renamed into place when complete.

    A sink: :meth:`put` takes one :class:`ProfileRow` per frame and writes
    them ``chunk`` at a time (:meth:`append` writes rows at once).  Rows go to
    ``<path>.partial`` (a valid profiles layout with an extendable ``time``
    dimension); :meth:`finish` renames it onto ``path``, so the final name
    never holds a half-written file and an older file survives a failed run.
    A later writer with ``resume=True`` and the same ``fingerprint``
    continues after the rows already there (:meth:`close` keeps every row put).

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
        Text identifying the inputs and options; a partial file with another
        fingerprint is not resumed (:class:`~profilometry.core.errors.ParameterError` naming ``resume``).
    chunk : int
        Rows that :meth:`put` collects before writing them.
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
        if resume and self.partial.exists():
            try:
                f = h5py.File(self.partial, "a")
            except OSError:
                raise ParameterError("resume", f"{self.partial}: partial file is not readable HDF5; delete it or start afresh") from None
            fp = f.attrs.get("extract_fingerprint", "")
            fp = fp.decode() if isinstance(fp, bytes) else str(fp)
            if fp != self.fingerprint or f["x"].shape != self.x.shape or not np.allclose(f["x"][()], self.x):
                f.close()
                raise ParameterError("resume", f"{self.partial}: made from other inputs or options; delete it or start afresh")
            rows = [k for k in ("time", "h", "y", "amplitude", *STD_VARIABLES) if k in f]
            n = min(f[k].shape[0] for k in rows)
            for k in rows:
                f[k].resize(n, axis=0)
            self._f = f
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            base = {"software": software_string(), "created": utc_now(), "source": ""}
            base.update(attrs or {})
            base["format"] = PROFILES_FORMAT
            base["extract_fingerprint"] = self.fingerprint
            nx = len(self.x)
            data_vars = {"h": (("time", "x"), np.zeros((0, nx), np.float32)), "y": (("time",), np.zeros(0)),
                         "amplitude": (("time", "x"), np.zeros((0, nx), np.float32)),
                         **{k: (("time", "x"), np.zeros((0, nx), np.float32)) for k in STD_VARIABLES}}
            ds = Dataset(coords={"x": self.x, "time": np.zeros(0)}, data_vars=data_vars, attrs=base,
                         var_attrs=_profiles_var_attrs(["x", "time", *data_vars]))
            f = h5py.File(self.partial, "w", userblock_size=USERBLOCK)
            write_h5_layout(f, ds, chunked={"time"})
            f.flush()
            self._f = f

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
        for name, arr in columns:
            if name not in f:  # a partial file of an older version, resumed
                continue
            d = f[name]
            d.resize(n + k, axis=0)
            d[n:] = arr
        f.flush()

    def heights_measured(self) -> int:
        """Heights measured so far (finite values of ``h`` in the rows written)."""
        h = self._f["h"]
        return int(sum(np.isfinite(h[i:i + 256]).sum() for i in range(0, h.shape[0], 256)))

    def discard(self) -> None:
        """Close and delete the partial file (nothing to keep or resume)."""
        if self._f is not None:
            self._f.close()
            self._f = None
        self._rows = []
        self.partial.unlink(missing_ok=True)

    def close(self) -> None:
        """Write the rows held, close the partial file (kept for ``resume``)."""
        if self._f is not None:
            try:
                self.flush()
            finally:
                self._f.close()
                self._f = None

    def finish(self, attrs: dict | None = None) -> Path:
        """Write the rows held, add final attributes, close, and rename the partial file onto ``path``."""
        self.flush()
        for k, v in (attrs or {}).items():
            self._f.attrs[k] = _clean_attr(v)
        self.close()
        seal(self.partial)
        os.replace(self.partial, self.path)
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
