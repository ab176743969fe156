"""The surface file (``surface.h5``, docs/spec.md §8): the dune's surface h(x, y) per traverse sweep.

Dimensions ``sweep``, ``y``, ``x`` (world mm); ``h(sweep, y, x)`` in mm, NaN
where the laser did not see the surface; ``time(sweep)`` in s;
``volume_mm3(sweep)``; the mass the volume implies with table 1's loose and
compacted densities, ``mass_loose_g(sweep)`` and ``mass_compacted_g(sweep)``
(NaN when the material is unknown); root attribute ``complete`` (one 0/1 per
sweep: the sweep crossed both edges, so its volume is the whole dune's).
Every variable carries ``units`` and ``long_name``; the file opens in
``xarray.open_dataset(path, engine="h5netcdf")``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from profilometry.core.errors import InputError
from profilometry.core.files import software_string, utc_now
from profilometry.io.h5 import Dataset, check_layout, described, read_dataset, write_dataset

__all__ = ["SURFACE_FORMAT", "SurfaceSet", "read_surface", "write_surface", "SURFACE_VARIABLES"]

SURFACE_FORMAT = "profilometry-surface/1"

#: ``name -> (units, long_name[, standard_name])`` of every coordinate and variable of the file.
SURFACE_VARIABLES = {
    "x": ("mm", "distance from the blade face along the table (world x)", "projection_x_coordinate"),
    "y": ("mm", "position along the blade (world y)", "projection_y_coordinate"),
    "sweep": ("1", "traverse sweep index"),
    "h": ("mm", "height of the surface above the layer (NaN: not seen)"),
    "time": ("s", "time of the sweep's frame nearest to the maximum depth", "time"),
    "volume_mm3": ("mm3", "volume of the dune under the surface, blind zone at the blade filled"),
    "mass_loose_g": ("g", "mass of the volume at table 1's loose density"),
    "mass_compacted_g": ("g", "mass of the volume at table 1's compacted density"),
}


@dataclass
class SurfaceSet:
    """The surface h(x, y) of each traverse sweep, its volume and the mass it implies.

    Attributes
    ----------
    x : ndarray of shape (nx,)
        Regular grid of distance from the blade, mm.
    y : ndarray of shape (ny,)
        Regular grid along the blade, mm.
    time : ndarray of shape (nsweep,)
        Time of each sweep, s.
    h : ndarray of shape (nsweep, ny, nx), float32
        Height above the layer, mm; NaN where not seen.
    volume_mm3 : ndarray of shape (nsweep,)
        Volume under the surface, mm^3 (of the part seen, for a partial sweep).
    complete : ndarray of shape (nsweep,), bool
        The sweep crossed both edges of the dune.
    mass_loose_g, mass_compacted_g : ndarray of shape (nsweep,)
        ``volume * rho`` with table 1's loose and compacted densities, g (NaN without a material).
    attrs : dict
        ``edge_mm``, ``material``, ``mass_g``, the densities, ``source``, provenance.
    """

    x: np.ndarray
    y: np.ndarray
    time: np.ndarray
    h: np.ndarray
    volume_mm3: np.ndarray
    complete: np.ndarray
    mass_loose_g: np.ndarray
    mass_compacted_g: np.ndarray
    attrs: dict = field(default_factory=dict)

    def __post_init__(self):
        self.x = np.asarray(self.x, dtype=np.float64)
        self.y = np.asarray(self.y, dtype=np.float64)
        self.time = np.asarray(self.time, dtype=np.float64).reshape(-1)
        n = len(self.time)
        self.h = np.asarray(self.h, dtype=np.float32).reshape(n, len(self.y), len(self.x))
        self.volume_mm3 = np.asarray(self.volume_mm3, dtype=np.float64).reshape(n)
        self.complete = np.asarray(self.complete, dtype=bool).reshape(n)
        self.mass_loose_g = np.asarray(self.mass_loose_g, dtype=np.float64).reshape(n)
        self.mass_compacted_g = np.asarray(self.mass_compacted_g, dtype=np.float64).reshape(n)


def write_surface(path: str | os.PathLike, surf: SurfaceSet) -> Path:
    """Write ``surface.h5`` atomically (units and long_name on every variable)."""
    attrs = {"software": software_string(), "created": utc_now()}
    attrs.update(surf.attrs)
    attrs["format"] = SURFACE_FORMAT
    attrs["complete"] = surf.complete.astype(np.int8)
    ds = Dataset(
        coords={"sweep": np.arange(len(surf.time)), "y": surf.y, "x": surf.x},
        data_vars={
            "h": (("sweep", "y", "x"), surf.h),
            "time": (("sweep",), surf.time),
            "volume_mm3": (("sweep",), surf.volume_mm3),
            "mass_loose_g": (("sweep",), surf.mass_loose_g),
            "mass_compacted_g": (("sweep",), surf.mass_compacted_g),
        },
        attrs=attrs,
        var_attrs=described(SURFACE_VARIABLES),
    )
    return write_dataset(path, ds)


def read_surface(path: str | os.PathLike) -> SurfaceSet:
    """Read ``surface.h5``; :class:`~profilometry.core.errors.InputError` naming the file if not a valid one.

    Checked: the format; ``x`` and ``y`` finite and increasing; ``h`` on
    (sweep, y, x), the per-sweep variables on ``sweep``, none infinite; the
    ``complete`` attribute holding one 0/1 per sweep.
    """
    ds = read_dataset(path, expect_format=SURFACE_FORMAT, what="surface file")
    per_sweep = ("time", "volume_mm3", "mass_loose_g", "mass_compacted_g")
    check_layout(ds, path, coords={"sweep": "index", "y": "increasing", "x": "increasing"},
                 variables={"h": ("sweep", "y", "x"), **{k: ("sweep",) for k in per_sweep}}, finite=("h", *per_sweep))
    complete = np.atleast_1d(np.asarray(ds.attrs.get("complete", []))).reshape(-1)
    if complete.shape != (len(ds["sweep"]),) or not np.isin(complete, (0, 1)).all():
        raise InputError(f"{os.fspath(path)}: attribute complete must hold one 0 or 1 per sweep ({len(ds['sweep'])}), got {complete!r}")
    attrs = {k: v for k, v in ds.attrs.items() if k != "complete"}
    return SurfaceSet(ds["x"], ds["y"], ds["time"], ds["h"], ds["volume_mm3"], complete.astype(bool),
                      ds["mass_loose_g"], ds["mass_compacted_g"], attrs)
