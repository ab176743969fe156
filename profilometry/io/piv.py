"""The surface-velocity file (``piv.h5``, docs/spec.md §8), and the heights of ``surface.h5``.

``piv.h5`` holds one velocity field per frame pair on a world grid of the
table plane: dimensions ``time`` (the pair's mid time, s), ``y`` and ``x``
(world mm); variables ``U_x``, ``U_y`` (horizontal components), ``U_z``,
``speed``, ``U_x_surface``, ``U_y_surface`` (in-surface components along the
local slope), all in mm/s, ``h`` (the surface height used, mm), ``s2n``,
``valid`` (bool: stored as int8 with ``dtype = "bool"``, which xarray decodes
as booleans), and per pair ``dt`` (s) and ``frame`` (the first frame's
index).  Every float variable has ``units`` and ``long_name``; root
attributes ``format``, ``window_px``, ``overlap_px``, ``dt_frames``,
``passes``, ``software``, ``created`` and the provenance the driver gives
(``source``, ``rig``, ``rig_sha256``, ``source_sha256``, ``command``), and how the pairs were
computed (``predictor``, ``pairs_afresh``, ``pairs_skipped``, ``footprint_mm`` of a window on
the surface, ``surface_averaged_mm``).
It opens with ``xarray.open_dataset(path, engine="h5netcdf")``.

One layout (:func:`piv_dataset`) for both ways of writing it: at once
(:func:`write_piv`) and pair by pair as the fields come (:class:`PivWriter`,
the sink of ``profilometry piv``, resumable like the profiles' writer).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import software_string, utc_now
from profilometry.io.h5 import Dataset, PartialWriter, _clean_attr, described, read_dataset, write_dataset

__all__ = ["PIV_FORMAT", "PivSet", "PivWriter", "piv_dataset", "write_piv", "read_piv", "read_surface_heights", "PIV_VARIABLES"]

PIV_FORMAT = "profilometry-piv/1"

#: name -> (units, long_name) of every variable of piv.h5
PIV_VARIABLES: dict[str, tuple[str, str]] = {
    "x": ("mm", "world x, perpendicular to the blade (blade face at x = 0)"),
    "y": ("mm", "world y, along the blade (radial position on the table)"),
    "time": ("s", "mid time of the frame pair, since t = 0"),
    "dt": ("s", "time between the two frames of the pair"),
    "U_x": ("mm s-1", "surface velocity, horizontal x component (projection onto the table plane)"),
    "U_y": ("mm s-1", "surface velocity, horizontal y component (projection onto the table plane)"),
    "U_z": ("mm s-1", "surface velocity, vertical component"),
    "speed": ("mm s-1", "surface speed |(U_x, U_y, U_z)|"),
    "U_x_surface": ("mm s-1", "in-surface velocity along the surface's x line (along the local slope): U_x sqrt(1 + (dh/dx)^2)"),
    "U_y_surface": ("mm s-1", "in-surface velocity along the surface's y line (along the local slope): U_y sqrt(1 + (dh/dy)^2)"),
    "h": ("mm", "surface height used to map the image onto the surface"),
    "s2n": ("1", "peak-to-peak signal-to-noise ratio of the nearest correlation"),
    "valid": ("1", "seen, not masked, and from vectors that passed validation"),
    "frame": ("1", "index of the first frame of the pair in the source"),
}

_FIELDS = ("U_x", "U_y", "U_z", "speed", "U_x_surface", "U_y_surface", "h", "s2n")


@dataclass
class PivSet:
    """Surface-velocity fields of a series of frame pairs on one world grid.

    Attributes
    ----------
    x : ndarray of shape (nx,), mm
    y : ndarray of shape (ny,), mm
    time : ndarray of shape (nt,)
        Mid time of every pair, s.
    dt : ndarray of shape (nt,)
        Time between the frames of every pair, s.
    frame : ndarray of int, shape (nt,)
        Index of every pair's first frame.
    U_x, U_y, U_z, speed, U_x_surface, U_y_surface, h, s2n : ndarray of shape (nt, ny, nx)
        See :data:`PIV_VARIABLES` (mm/s; h in mm; s2n dimensionless).
    valid : ndarray of bool, shape (nt, ny, nx)
    attrs : dict
        Root attributes (``window_px``, ``overlap_px``, ``dt_frames``, provenance).
    """

    x: np.ndarray
    y: np.ndarray
    time: np.ndarray
    dt: np.ndarray
    frame: np.ndarray
    U_x: np.ndarray
    U_y: np.ndarray
    U_z: np.ndarray
    speed: np.ndarray
    U_x_surface: np.ndarray
    U_y_surface: np.ndarray
    h: np.ndarray
    s2n: np.ndarray
    valid: np.ndarray
    attrs: dict = field(default_factory=dict)

    def __post_init__(self):
        self.x = np.asarray(self.x, dtype=np.float64)
        self.y = np.asarray(self.y, dtype=np.float64)
        self.time = np.asarray(self.time, dtype=np.float64).reshape(-1)
        n = len(self.time)
        shape = (n, len(self.y), len(self.x))
        self.dt = np.asarray(self.dt, dtype=np.float64).reshape(n)
        self.frame = np.asarray(self.frame, dtype=np.int64).reshape(n)
        for name in _FIELDS:
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float32).reshape(shape))
        self.valid = np.asarray(self.valid, dtype=bool).reshape(shape)


def piv_dataset(ps: PivSet) -> Dataset:
    """The :class:`~profilometry.io.h5.Dataset` layout of a set of PIV fields (the one layout of ``piv.h5``)."""
    attrs = {"software": software_string(), "created": utc_now()}
    attrs.update(ps.attrs)
    attrs["format"] = PIV_FORMAT
    dims = ("time", "y", "x")
    data_vars = {name: (dims, getattr(ps, name)) for name in _FIELDS}
    data_vars["valid"] = (dims, ps.valid.astype(np.int8))
    data_vars["dt"] = (("time",), ps.dt)
    data_vars["frame"] = (("time",), ps.frame)
    var_attrs = described(PIV_VARIABLES)
    var_attrs["valid"]["dtype"] = "bool"  # xarray decodes int8 with this attribute as booleans
    var_attrs["U_x"]["ancillary_variables"] = "valid s2n"
    var_attrs["U_y"]["ancillary_variables"] = "valid s2n"
    return Dataset(coords={"time": ps.time, "y": ps.y, "x": ps.x}, data_vars=data_vars, attrs=attrs, var_attrs=var_attrs)


def write_piv(path: str | os.PathLike, ps: PivSet) -> Path:
    """Write ``piv.h5`` atomically (a temporary name renamed when complete)."""
    return write_dataset(path, piv_dataset(ps))


class PivWriter(PartialWriter):
    """Write ``piv.h5`` pair by pair as the fields come, resumable, renamed into place when complete.

    The sink of ``profilometry piv`` (:class:`~profilometry.io.h5.PartialWriter`):
    :meth:`put` takes one field per frame pair and writes them
    ``chunk`` at a time to ``<path>.partial`` (a valid ``piv.h5`` layout with an
    extendable ``time``); :meth:`finish` seals it and renames it onto ``path``.
    The world grid is known from the first field: the partial file is created
    by :meth:`start` (or found, with its grid, when resumed: :attr:`grid`).

    Parameters
    ----------
    path : path-like
        Final output path.
    attrs : dict
        Root attributes (options, provenance).
    resume : bool
        Continue an existing partial file made with the same ``fingerprint``
        (:attr:`frames` then lists the pairs already there).
    fingerprint : str
        Text identifying the inputs and options (JSON); a partial file with
        another one is not resumed (:class:`~profilometry.core.errors.ParameterError` naming ``resume``).
    chunk : int
        Pairs that :meth:`put` collects before writing them.
    """

    fingerprint_attr = "piv_fingerprint"
    rows_dim = "time"

    def __init__(self, path: str | os.PathLike, attrs: dict | None = None, *, resume: bool = False, fingerprint: str = "",
                 chunk: int = 8):
        self.x = self.y = None
        #: the root attributes of the partial file resumed (empty when started afresh)
        self.resumed_attrs: dict = {}
        super().__init__(path, attrs, resume=resume, fingerprint=fingerprint, chunk=chunk, defer=True)

    @property
    def grid(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The world grid ``(x, y)`` (mm) of the file: set by :meth:`start` or read from the partial file resumed; None before."""
        return None if self.x is None else (self.x, self.y)

    @property
    def frames(self) -> np.ndarray:
        """First-frame indices of the pairs already written."""
        return np.asarray(self._f["frame"][()], dtype=np.int64) if self._f is not None else np.zeros(0, dtype=np.int64)

    def start(self, x, y) -> None:
        """Create the partial file on the world grid ``x`` (nx,), ``y`` (ny,) mm (nothing when it was resumed on that grid)."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        if self._f is not None:
            if self.x.shape != x.shape or self.y.shape != y.shape or not (np.allclose(self.x, x) and np.allclose(self.y, y)):
                raise ParameterError("resume", f"{self.partial} has another world grid; drop --resume to start over")
            return
        self.x, self.y = x, y
        self._open_new()

    def set_attrs(self, **attrs) -> None:
        """Root attributes written into the partial file now (counts a resumed run adds to)."""
        self.attrs.update(attrs)
        if self._f is not None:
            for k, v in attrs.items():
                self._f.attrs[k] = _clean_attr(v)

    def _layout(self) -> Dataset:
        nx, ny = len(self.x), len(self.y)
        empty = np.zeros((0, ny, nx), np.float32)
        return piv_dataset(PivSet(self.x, self.y, np.zeros(0), np.zeros(0), np.zeros(0, np.int64), *([empty] * len(_FIELDS)),
                                  np.zeros((0, ny, nx), bool), attrs=self.attrs))

    def _check(self, f, fingerprint: str) -> tuple[str, ...]:
        if fingerprint != self.fingerprint:
            raise ParameterError("resume", f"{self.partial} was made from other inputs or options; "
                                           f"drop --resume to start over (the partial file is then replaced)")
        names = ("time", "dt", "frame", "valid", *_FIELDS)
        if not all(k in f and isinstance(f[k], h5py.Dataset) for k in (*names, "x", "y")):
            raise OSError("not a piv.h5 layout")
        x, y = f["x"][()], f["y"][()]
        if any(f[k].shape[1:] != (len(y), len(x)) for k in ("valid", *_FIELDS)):
            raise OSError("fields not on the file's grid")
        self.x, self.y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        self.resumed_attrs = dict(f.attrs)
        return names

    def put(self, field, *, time: float, frame: int) -> None:
        """Take one frame pair's field, written with the next ``chunk - 1``.

        Parameters
        ----------
        field : SurfaceVelocity or alike
            Its attributes ``U_x``, ``U_y``, ``U_z``, ``speed``, ``U_x_surface``,
            ``U_y_surface``, ``h``, ``s2n``, ``valid`` of shape (ny, nx) on :attr:`grid`
            (:data:`PIV_VARIABLES`) and ``dt_s``, the time between the pair's frames (s)
            (:class:`~profilometry.analysis.piv.world.SurfaceVelocity`).
        time : float
            The pair's mid time, s.
        frame : int
            Index of the pair's first frame.
        """
        super().put((float(time), int(frame), field))

    def _write(self, rows: list) -> None:
        if self._f is None:
            raise ValueError("PivWriter: start(x, y) before the first rows")
        shape = (len(rows), len(self.y), len(self.x))
        fields = [f for _, _, f in rows]
        columns = [("time", np.array([t for t, _, _ in rows], np.float64)), ("dt", np.array([f.dt_s for f in fields], np.float64)),
                   ("frame", np.array([k for _, k, _ in rows], np.int64)),
                   ("valid", np.asarray([f.valid for f in fields], dtype=bool).reshape(shape).astype(np.int8))]
        columns += [(name, np.asarray([getattr(f, name) for f in fields], dtype=np.float32).reshape(shape)) for name in _FIELDS]
        self._extend(columns)


def read_piv(path: str | os.PathLike) -> PivSet:
    """Read ``piv.h5``; :class:`~profilometry.core.errors.InputError` if missing or not a PIV file."""
    ds = read_dataset(path, expect_format=PIV_FORMAT, what="PIV file")
    return PivSet(ds["x"], ds["y"], ds["time"], ds["dt"], ds["frame"], *(ds[n] for n in _FIELDS), ds["valid"].astype(bool),
                  attrs=dict(ds.attrs))


def read_surface_heights(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Heights of a ``surface.h5`` (docs/spec.md §8: ``h(sweep, y, x)`` in mm, ``time(sweep)`` in s).

    Returns
    -------
    x : ndarray of shape (nx,), mm
    y : ndarray of shape (ny,), mm
    time : ndarray of shape (nsweep,), s
    h : ndarray of shape (nsweep, ny, nx), mm (NaN where unseen)

    Raises
    ------
    InputError
        If the file is missing, not HDF5, or lacks ``x``, ``y``, ``time`` or ``h`` of those shapes.
    """
    ds = read_dataset(path, what="surface file")
    missing = [k for k in ("x", "y", "time", "h") if k not in ds]
    if missing:
        raise InputError(f"{path}: not a surface file (no {', '.join(missing)})")
    x, y = np.asarray(ds["x"], dtype=np.float64), np.asarray(ds["y"], dtype=np.float64)
    time = np.asarray(ds["time"], dtype=np.float64).reshape(-1)
    h = np.asarray(ds["h"], dtype=np.float64)
    if h.shape != (len(time), len(y), len(x)):
        raise InputError(f"{path}: h must have the shape (sweep, y, x) = ({len(time)}, {len(y)}, {len(x)}), got {h.shape}")
    return x, y, time, h
