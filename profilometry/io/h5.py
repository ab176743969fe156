"""Self-describing HDF5 files that open in xarray (``engine="h5netcdf"``).

Every output file of the package (profiles, master curves, lateral profiles,
model and DEM results) is a small set of named 1-D coordinates and N-D
variables on them, plus root attributes.  :func:`write_dataset` writes such a
layout with HDF5 dimension scales attached (what netCDF-4 readers expect),
atomically; :func:`read_dataset` reads it back into plain arrays.
Dimensions without a natural coordinate (``profile``, ``sweep``) get an
integer index coordinate.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from profilometry.core.errors import InputError
from profilometry.core.files import atomic_path, available_memory, format_bytes, require_file

__all__ = ["Dataset", "write_dataset", "read_dataset", "check_layout", "attr_value"]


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
    """

    coords: dict = field(default_factory=dict)
    data_vars: dict = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)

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
        return str(value)
    return value


def write_h5_layout(f: h5py.File, ds: Dataset, *, chunked: set[str] | None = None) -> None:
    """Write ``ds`` into an open HDF5 file (dimension scales attached)."""
    chunked = chunked or set()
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
    for k, v in ds.attrs.items():
        f.attrs[k] = _clean_attr(v)


def write_dataset(path: str | os.PathLike, ds: Dataset) -> Path:
    """Write ``ds`` to ``path`` atomically: a temporary file renamed when complete."""
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            write_h5_layout(f, ds)
    return Path(path)


def attr_value(v):
    """Decode an HDF5 attribute into a plain Python value."""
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


def read_dataset(path: str | os.PathLike, *, expect_format: str | None = None, what: str = "file") -> Dataset:
    """Read a file written by :func:`write_dataset` (or by h5netcdf/xarray).

    Raises
    ------
    InputError
        If the file is missing, not HDF5, truncated or damaged (one line naming
        the file, never the HDF5 library's own text), or its ``format``
        attribute differs from ``expect_format``.
    """
    p = require_file(path, what)
    try:
        f = h5py.File(p, "r")
    except (OSError, ValueError, RuntimeError, KeyError):
        raise InputError(f"{p}: {_open_problem(p)}") from None
    name = None
    try:
        with f:
            attrs = {k: attr_value(v) for k, v in f.attrs.items()}
            if expect_format is not None and attrs.get("format") != expect_format:
                raise InputError(f"{p}: format is {attrs.get('format')!r}, expected {expect_format!r} (not a {what})")
            ds = Dataset(attrs=attrs)
            budget = available_memory()
            items = [(n, obj) for n, obj in f.items() if isinstance(obj, h5py.Dataset)]
            for name, obj in items:
                need = int(np.prod(obj.shape, dtype=np.float64) * obj.dtype.itemsize) if obj.shape is not None else 0
                if need > budget:
                    raise InputError(f"{p}: variable {name} claims {format_bytes(need)} ({obj.shape}): damaged?")
            for name, obj in items:
                if obj.is_scale or (obj.ndim == 1 and obj.dims[0] and obj.dims[0][0].name == obj.name):
                    ds.coords[name] = obj[()]
            for name, obj in items:
                if name in ds.coords:
                    continue
                dims = tuple(obj.dims[k][0].name.lstrip("/") if len(obj.dims[k]) else f"dim_{k}" for k in range(obj.ndim))
                ds.data_vars[name] = (dims, obj[()])
    except InputError:
        raise
    except (OSError, ValueError, RuntimeError, KeyError, TypeError, IndexError, AttributeError, UnicodeDecodeError):
        where = f" (variable {name})" if name else ""
        raise InputError(f"{p}: damaged HDF5 file{where}: cannot be read (truncated or overwritten?)") from None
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
        if v.dtype.kind not in "iufb":
            raise InputError(f"{p}: {name} must hold numbers, got {v.dtype}")
        if name in finite and v.dtype.kind == "f" and np.isinf(v).any():
            raise InputError(f"{p}: {name} holds infinite values")
