"""The lateral file (``lateral.h5``, SPEC.md section 6), shared by experiment and model.

Experiments (``profilometry lateral``) and the continuum model
(``profilometry model lateral``) both write this layout, so the same code
reads, plots and compares them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from profilometry.core.files import software_string, utc_now
from profilometry.io.h5 import Dataset, read_dataset, write_dataset

__all__ = ["LATERAL_FORMAT", "LateralSet", "read_lateral", "write_lateral"]

LATERAL_FORMAT = "profilometry-lateral/1"


@dataclass
class LateralSet:
    """Lateral profiles H(y, t) along the blade and their edge tracks.

    Attributes
    ----------
    y : ndarray of shape (ny,)
        Position along the blade, mm.
    time : ndarray of shape (nsweep,)
        Time of each sweep (or model snapshot), s.
    H : ndarray of shape (nsweep, ny)
        Depth at the blade h(x=0, y, t), mm; NaN where not measured.
    y_minus, y_plus, y_max, H_max : ndarray of shape (nsweep,)
        Inner and outer edges (where H falls below the edge threshold, mm),
        the position of the maximum (mm) and the maximum depth (mm).
    attrs : dict
        ``edge_mm``, ``y0_mm`` and, where known, ``H0_mm``, ``t0_s``, ``C``,
        ``mu``, ``omega_rad_s``, ``delta_mm``, ``kind`` ("experiment"/"model").
    """

    y: np.ndarray
    time: np.ndarray
    H: np.ndarray
    y_minus: np.ndarray
    y_plus: np.ndarray
    y_max: np.ndarray
    H_max: np.ndarray
    attrs: dict = field(default_factory=dict)

    def __post_init__(self):
        self.y = np.asarray(self.y, dtype=np.float64)
        self.time = np.asarray(self.time, dtype=np.float64)
        n = len(self.time)
        self.H = np.asarray(self.H, dtype=np.float64).reshape(n, len(self.y))
        for name in ("y_minus", "y_plus", "y_max", "H_max"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float64).reshape(n))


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
    )
    return write_dataset(path, ds)


def read_lateral(path: str | os.PathLike) -> LateralSet:
    """Read ``lateral.h5`` (experiment or model)."""
    ds = read_dataset(path, expect_format=LATERAL_FORMAT, what="lateral file")
    return LateralSet(ds["y"], ds["time"], ds["H"], ds["y_minus"], ds["y_plus"], ds["y_max"], ds["H_max"], dict(ds.attrs))
