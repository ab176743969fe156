"""The master-curve file (``master.h5``, SPEC.md section 5)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from profilometry.core.files import software_string, utc_now
from profilometry.io.h5 import Dataset, read_dataset, write_dataset

__all__ = ["MASTER_FORMAT", "MasterCurve", "write_master", "read_master"]

MASTER_FORMAT = "profilometry-master/1"


@dataclass
class MasterCurve:
    """A master curve h/H against s = x/H with the profiles it was built from.

    Attributes
    ----------
    s : ndarray of shape (ns,)
        The x/H grid.
    mean, std : ndarray of shape (ns,)
        Mean and standard deviation of h/H over the profiles (NaN where no data).
    count : ndarray of shape (ns,), int
        Profiles contributing at each s.
    H : ndarray of shape (np,)
        Depth at the blade of each profile used, mm.
    time : ndarray of shape (np,)
        Time of each profile, s.
    y : ndarray of shape (np,)
        Lateral position of each profile, mm.
    froude : ndarray of shape (np,)
        Local Froude number of each profile (NaN when Omega is unknown).
    attrs : dict
        ``theta_M_deg``, ``s_tip``, ``slope_blade``, ``slope_front``, ``froude``
        (mean, when Omega is known), ``material`` and the selection used.
    scaled : ndarray of shape (np, ns), optional
        The scaled profiles on the s grid (kept in memory for figures; written as ``scaled``).
    """

    s: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    count: np.ndarray
    H: np.ndarray
    time: np.ndarray
    y: np.ndarray
    froude: np.ndarray
    attrs: dict = field(default_factory=dict)
    scaled: np.ndarray | None = None

    @property
    def theta_M_deg(self) -> float:
        return float(self.attrs.get("theta_M_deg", np.nan))

    @property
    def s_tip(self) -> float:
        return float(self.attrs.get("s_tip", np.nan))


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
    ds = Dataset(coords={"s": np.asarray(mc.s, dtype=np.float64), "profile": np.arange(n)}, data_vars=data_vars, attrs=attrs)
    return write_dataset(path, ds)


def read_master(path: str | os.PathLike) -> MasterCurve:
    """Read ``master.h5``; :class:`~profilometry.core.errors.InputError` if missing or not a master file."""
    ds = read_dataset(path, expect_format=MASTER_FORMAT, what="master-curve file")
    n = len(ds["H"])
    get = lambda k: ds[k] if k in ds else np.full(n, np.nan)  # noqa: E731
    return MasterCurve(
        s=ds["s"], mean=ds["mean"], std=ds["std"], count=ds["count"], H=ds["H"], time=ds["time"],
        y=get("y"), froude=get("froude"), attrs=dict(ds.attrs), scaled=ds["scaled"] if "scaled" in ds else None,
    )
