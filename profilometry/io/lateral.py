"""The lateral file (``lateral.h5``, docs/spec.md §6), shared by experiment and model.

Experiments (``profilometry lateral``) and the continuum model
(``profilometry model lateral``) both write this layout, so the same code
reads, plots and compares them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from profilometry.core.files import software_string, utc_now
from profilometry.core.types import LateralSet
from profilometry.io.h5 import Dataset, check_layout, described, read_dataset, write_dataset

__all__ = ["LATERAL_FORMAT", "LATERAL_VARIABLES", "read_lateral", "write_lateral"]

LATERAL_FORMAT = "profilometry-lateral/1"

#: name -> (units, long_name[, standard_name]) of every variable of lateral.h5
LATERAL_VARIABLES: dict[str, tuple[str, ...]] = {
    "y": ("mm", "world y, along the blade (radial position on the table)", "projection_y_coordinate"),
    "sweep": ("1", "index of the sweep"),
    "time": ("s", "time of the sweep since the pile first touches the blade", "time"),
    "H": ("mm", "depth at the blade h(x = 0, y) of the sweep"),
    "y_minus": ("mm", "inner edge of the lateral profile (where H falls below the edge threshold)"),
    "y_plus": ("mm", "outer edge of the lateral profile (where H falls below the edge threshold)"),
    "y_max": ("mm", "world y of the lateral profile's maximum"),
    "H_max": ("mm", "maximum of the lateral profile"),
}
#: the tracks with an uncertainty (variables NAME_std, NAME_std_stat, NAME_std_sys on sweep)
TRACKS = ("y_minus", "y_plus", "y_max", "H_max")
_PARTS = {"_std": "1-sigma uncertainty of {} (both parts in quadrature)",
          "_std_stat": "statistical 1-sigma of {} (parametric bootstrap of the depths' scatter, seeded)",
          "_std_sys": "systematic 1-sigma of {} (the heights moved by their calibration error)"}


def write_lateral(path: str | os.PathLike, lat: LateralSet) -> Path:
    """Write ``lateral.h5`` atomically."""
    attrs = {"software": software_string(), "created": utc_now()}
    attrs.update(lat.attrs)
    attrs["format"] = LATERAL_FORMAT
    ds = Dataset(
        coords={"y": lat.y, "sweep": np.arange(len(lat.time))},
        data_vars={
            "time": (("sweep",), lat.time),
            "H": (("sweep", "y"), lat.H),
            "y_minus": (("sweep",), lat.y_minus),
            "y_plus": (("sweep",), lat.y_plus),
            "y_max": (("sweep",), lat.y_max),
            "H_max": (("sweep",), lat.H_max),
        },
        attrs=attrs,
        var_attrs=described(LATERAL_VARIABLES),
    )
    for name, values in lat.std.items():
        base = next((t for t in TRACKS if name.startswith(t + "_std")), None)
        if base is None:
            raise ValueError(f"std: {name!r} is not the uncertainty of a track ({', '.join(TRACKS)})")
        ds.data_vars[name] = (("sweep",), np.asarray(values, dtype=np.float64))
        ds.var_attrs[name] = {"units": "mm", "long_name": _PARTS[name[len(base):]].format(base)}
        ds.var_attrs[base]["ancillary_variables"] = " ".join(k for k in lat.std if k.startswith(base + "_std"))
    return write_dataset(path, ds)


def read_lateral(path: str | os.PathLike) -> LateralSet:
    """Read ``lateral.h5`` (experiment or model); :class:`~profilometry.core.errors.InputError` naming the file if not a valid one.

    Checked: the format; ``y`` finite and increasing; ``H`` on (sweep, y) and the
    tracks ``time``, ``y_minus``, ``y_plus``, ``y_max``, ``H_max`` on ``sweep``,
    without infinite values (NaN: not measured).
    """
    ds = read_dataset(path, expect_format=LATERAL_FORMAT, what="lateral file")
    tracks = ("time", "y_minus", "y_plus", "y_max", "H_max")
    stds = [f"{t}{part}" for t in TRACKS for part in _PARTS]
    check_layout(ds, path, coords={"y": "increasing", "sweep": "index"},
                 variables={"H": ("sweep", "y"), **{k: ("sweep",) for k in tracks}}, optional={k: ("sweep",) for k in stds},
                 finite=("H", *tracks, *stds))
    return LateralSet(ds["y"], ds["time"], ds["H"], ds["y_minus"], ds["y_plus"], ds["y_max"], ds["H_max"], dict(ds.attrs),
                      std={k: ds[k] for k in stds if k in ds})
