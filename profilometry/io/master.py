"""The master-curve file (``master.h5``, docs/spec.md §5)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from profilometry.core.files import software_string, utc_now
from profilometry.core.types import MasterCurve
from profilometry.io.h5 import Dataset, check_layout, described, read_dataset, write_dataset

__all__ = ["MASTER_FORMAT", "MASTER_VARIABLES", "write_master", "read_master"]

MASTER_FORMAT = "profilometry-master/1"

#: name -> (units, long_name) of every variable of master.h5
MASTER_VARIABLES: dict[str, tuple[str, ...]] = {
    "s": ("1", "distance from the blade over the depth at the blade, x/H"),
    "profile": ("1", "index of the profile used"),
    "mean": ("1", "mean over the profiles of the height over the depth at the blade, h/H"),
    "std": ("1", "standard deviation over the profiles of h/H (their spread)"),
    "count": ("1", "number of profiles contributing at s"),
    "H": ("mm", "depth at the blade of the profile, h(x = 0)"),
    "time": ("s", "time of the profile since the pile first touches the blade", "time"),
    "y": ("mm", "world y of the profile (where the laser sheet meets the blade)", "projection_y_coordinate"),
    "froude": ("1", "Froude number of the profile, (omega y)^2 / (g H)"),
    "scaled": ("1", "the profile's h/H on the s grid"),
    "mean_std": ("1", "measurement 1-sigma of mean (statistical and systematic parts in quadrature; not the spread std)"),
    "mean_std_stat": ("1", "statistical 1-sigma of mean: bootstrap over the profiles (seeded), times sqrt(n/(n-1)) t_0.975,n-1 / 1.96"),
    "mean_std_sys": ("1", "systematic 1-sigma of mean: the profiles moved by their calibration error h_std_sys"),
}


def write_master(path: str | os.PathLike, mc: MasterCurve) -> Path:
    """Write ``master.h5`` atomically (dims ``s`` and ``profile``)."""
    attrs = {"software": software_string(), "created": utc_now()}
    attrs.update({k: v for k, v in mc.attrs.items() if v is not None})
    attrs["format"] = MASTER_FORMAT
    n = len(mc.H)
    data_vars = {
        "mean": (("s",), np.asarray(mc.mean, dtype=np.float64)),
        "std": (("s",), np.asarray(mc.std, dtype=np.float64)),
        "count": (("s",), np.asarray(mc.count, dtype=np.int64)),
        "H": (("profile",), np.asarray(mc.H, dtype=np.float64)),
        "time": (("profile",), np.asarray(mc.time, dtype=np.float64)),
        "y": (("profile",), np.asarray(mc.y, dtype=np.float64)),
        "froude": (("profile",), np.asarray(mc.froude, dtype=np.float64)),
    }
    if mc.scaled is not None:
        data_vars["scaled"] = (("profile", "s"), np.asarray(mc.scaled, dtype=np.float32))
    parts = {k: np.asarray(v, dtype=np.float64) for k, v in (("mean_std_stat", mc.mean_std_stat), ("mean_std_sys", mc.mean_std_sys))
             if v is not None}
    if parts:
        data_vars["mean_std"] = (("s",), np.sqrt(sum(np.nan_to_num(v, nan=0.0) ** 2 for v in parts.values())))
        data_vars["mean_std"][1][~np.isfinite(parts.get("mean_std_stat", next(iter(parts.values()))))] = np.nan
        data_vars.update({k: (("s",), v) for k, v in parts.items()})
    ds = Dataset(coords={"s": np.asarray(mc.s, dtype=np.float64), "profile": np.arange(n)}, data_vars=data_vars, attrs=attrs,
                 var_attrs=described({k: MASTER_VARIABLES[k] for k in ("s", "profile", *data_vars)}))
    if "mean_std" in data_vars:
        ds.var_attrs["mean"]["ancillary_variables"] = " ".join(k for k in ("mean_std", "mean_std_stat", "mean_std_sys") if k in data_vars)
    return write_dataset(path, ds)


def read_master(path: str | os.PathLike) -> MasterCurve:
    """Read ``master.h5``; :class:`~profilometry.core.errors.InputError` naming the file if missing or not a valid master file.

    Checked: the format; ``s`` finite and increasing; ``mean``, ``std``,
    ``count`` on ``s`` and ``H``, ``time`` on ``profile``, without infinite values.
    """
    ds = read_dataset(path, expect_format=MASTER_FORMAT, what="master-curve file")
    check_layout(ds, path, coords={"s": "increasing", "profile": "index"},
                 variables={"mean": ("s",), "std": ("s",), "count": ("s",), "H": ("profile",), "time": ("profile",)},
                 optional={"y": ("profile",), "froude": ("profile",), "scaled": ("profile", "s"), "mean_std": ("s",),
                           "mean_std_stat": ("s",), "mean_std_sys": ("s",)}, finite=("mean", "std", "H", "time"))
    n = len(ds["H"])
    get = lambda k: ds[k] if k in ds else np.full(n, np.nan)  # noqa: E731
    return MasterCurve(
        s=ds["s"], mean=ds["mean"], std=ds["std"], count=ds["count"], H=ds["H"], time=ds["time"],
        y=get("y"), froude=get("froude"), attrs=dict(ds.attrs), scaled=ds["scaled"] if "scaled" in ds else None,
        mean_std_stat=ds["mean_std_stat"] if "mean_std_stat" in ds else None,
        mean_std_sys=ds["mean_std_sys"] if "mean_std_sys" in ds else None,
    )
