"""The profiles file (``profiles.h5``, docs/spec.md §4): h(time, x) with its coordinates."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import NamedTuple

import h5py
import numpy as np

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import software_string, utc_now
from profilometry.core.types import ProfileSet
from profilometry.io.experiment import LENGTH_MM
from profilometry.io.h5 import (
    Dataset,
    PartialWriter,
    check_layout,
    described,
    read_dataset,
    write_dataset,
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
#: the uncertainty variables of h (docs/spec.md §8)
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
    shape (time, x) if present (None when absent); heights and positions within
    :data:`~profilometry.io.experiment.LENGTH_MM` and standard deviations not
    negative (a flipped byte makes a finite 1e38).
    """
    ds = read_dataset(path, expect_format=PROFILES_FORMAT, what="profiles file")
    check_layout(ds, path, coords={"x": "increasing", "time": "increasing"},
                 variables={"h": ("time", "x"), "y": ("time",)},
                 optional={"amplitude": ("time", "x"), **{k: ("time", "x") for k in STD_VARIABLES}}, finite=("h", "y", *STD_VARIABLES))
    if len(ds["x"]) < 2:
        raise InputError(f"{path}: x has {len(ds['x'])} point(s); a profile needs at least 2")
    h = np.asarray(ds["h"], dtype=np.float64)
    for name in ("h", "y", "x"):
        v = np.asarray(ds[name], dtype=np.float64)
        if np.nanmax(np.abs(v), initial=0.0) > LENGTH_MM:
            raise InputError(f"{path}: {name} holds {np.nanmax(np.abs(v)):.3g} mm, beyond any lab's table ({LENGTH_MM:g} mm): "
                             "the file is damaged")
    for name in STD_VARIABLES:
        if name in ds and np.nanmin(np.asarray(ds[name], dtype=np.float64), initial=0.0) < 0:
            raise InputError(f"{path}: {name} holds a negative standard deviation: the file is damaged")
    amplitude = ds["amplitude"] if "amplitude" in ds else np.full(h.shape, np.nan, dtype=np.float32)
    return ProfileSet(np.asarray(ds["x"], dtype=np.float64), np.asarray(ds["time"], dtype=np.float64), h,
                      np.asarray(ds["y"], dtype=np.float64), amplitude, dict(ds.attrs),
                      h_std_stat=ds["h_std_stat"] if "h_std_stat" in ds else None, h_std_sys=ds["h_std_sys"] if "h_std_sys" in ds else None)


#: what the fingerprint's keys of :func:`~profilometry.extract.driver.extract` are called in a refusal to resume
_FINGERPRINT_WORDS = {"source": "the source's path", "count": "the source's frame count",
                      "source_files": "the source's size, modification time or content", "rig": "the rig", "x": "the x grid",
                      "reference": "the reference image", "traverse": "the traverse", "times": "the frames log"}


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


class ProfileWriter(PartialWriter):
    """Write ``profiles.h5`` in chunks of frames, resumable, renamed into place when complete.

    A sink (:class:`~profilometry.io.h5.PartialWriter`): :meth:`put` takes one :class:`ProfileRow` per frame and writes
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

    fingerprint_attr = "extract_fingerprint"
    rows_dim = "time"

    def __init__(self, path: str | os.PathLike, x, attrs: dict | None = None, *, resume: bool = False, fingerprint: str = "",
                 chunk: int = 32):
        self.x = np.asarray(x, dtype=np.float64)
        super().__init__(path, attrs, resume=resume, fingerprint=fingerprint, chunk=chunk)

    def _check(self, f, fingerprint: str) -> tuple[str, ...]:
        if fingerprint != self.fingerprint or "x" not in f or f["x"].shape != self.x.shape or not np.allclose(f["x"][()], self.x):
            what = _what_differs(fingerprint, self.fingerprint, str(self.attrs.get("source", "the source"))) or "the x grid"
            raise ParameterError("resume", f"{self.partial} was made from other inputs or options ({what}); "
                                           f"drop --resume to start over (the partial file is then replaced)")
        names = ("time", "h", "y", "amplitude")
        shapes_ok = all(k in f and isinstance(f[k], h5py.Dataset) for k in names) and all(
            f[k].ndim == 2 and f[k].shape[1] == len(self.x) for k in ("h", "amplitude"))
        if not shapes_ok:
            raise OSError("not a profiles layout")
        return names + tuple(k for k in STD_VARIABLES if k in f)

    def _layout(self) -> Dataset:
        base = {"source": ""}
        base.update(self.attrs)
        base["format"] = PROFILES_FORMAT
        nx = len(self.x)
        data_vars = {"h": (("time", "x"), np.zeros((0, nx), np.float32)), "y": (("time",), np.zeros(0)),
                     "amplitude": (("time", "x"), np.zeros((0, nx), np.float32)),
                     **{k: (("time", "x"), np.zeros((0, nx), np.float32)) for k in STD_VARIABLES}}
        return Dataset(coords={"x": self.x, "time": np.zeros(0)}, data_vars=data_vars, attrs=base,
                       var_attrs=_profiles_var_attrs(["x", "time", *data_vars]))

    @property
    def frames_done(self) -> int:
        """Rows already written (not counting those :meth:`put` still holds)."""
        return self.rows_done

    def _write(self, rows: list[ProfileRow]) -> None:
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
        shape = (k, len(self.x))
        stat = np.full(shape, np.nan, np.float32) if h_std_stat is None else np.asarray(h_std_stat, dtype=np.float32).reshape(shape)
        sys_ = np.full(shape, np.nan, np.float32) if h_std_sys is None else np.asarray(h_std_sys, dtype=np.float32).reshape(shape)
        total = np.sqrt(np.where(np.isfinite(stat), stat, 0.0) ** 2 + np.where(np.isfinite(sys_), sys_, 0.0) ** 2)
        total[~(np.isfinite(stat) | np.isfinite(sys_))] = np.nan
        self._extend([("time", t), ("y", yy), ("h", h), ("amplitude", a), ("h_std", total), ("h_std_stat", stat), ("h_std_sys", sys_)])

    def heights_measured(self) -> int:
        """Heights measured so far (finite values of ``h`` in the rows written)."""
        h = self._f["h"]
        return int(sum(np.isfinite(h[i:i + 256]).sum() for i in range(0, h.shape[0], 256)))
