"""The profiles file (``profiles.h5``, SPEC.md section 4): h(time, x) with its coordinates."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._io import software_string, utc_now
from .h5io import Dataset, read_dataset, write_dataset

__all__ = ["PROFILES_FORMAT", "ProfileSet", "read_profiles", "write_profiles", "profiles_dataset"]

PROFILES_FORMAT = "profilometry-profiles/1"


@dataclass
class ProfileSet:
    """Height profiles along the laser line, one per frame.

    Attributes
    ----------
    x : ndarray of shape (nx,)
        World x in mm, uniform grid.
    time : ndarray of shape (nt,)
        Seconds since t = 0 (the pile touching the blade).
    h : ndarray of shape (nt, nx), float32
        Height above the layer in mm; NaN where the line was not seen.
    y : ndarray of shape (nt,)
        World y in mm where the sheet meets z = 0 at x = 0, per frame.
    amplitude : ndarray of shape (nt, nx), float32
        Stripe peak above background in grey levels (NaN where no line).
    attrs : dict
        Root attributes: ``source``, ``rig`` (JSON text), experiment metadata.
    """

    x: np.ndarray
    time: np.ndarray
    h: np.ndarray
    y: np.ndarray
    amplitude: np.ndarray
    attrs: dict = field(default_factory=dict)

    def __post_init__(self):
        self.x = np.asarray(self.x, dtype=np.float64)
        self.time = np.asarray(self.time, dtype=np.float64)
        self.h = np.asarray(self.h, dtype=np.float32).reshape(len(self.time), len(self.x))
        self.y = np.asarray(self.y, dtype=np.float64).reshape(len(self.time))
        self.amplitude = np.asarray(self.amplitude, dtype=np.float32).reshape(self.h.shape)


def profiles_dataset(p: ProfileSet) -> Dataset:
    """The :class:`~profilometry.h5io.Dataset` layout of a profile set."""
    attrs = {"software": software_string(), "created": utc_now(), "source": ""}
    attrs.update(p.attrs)
    attrs["format"] = PROFILES_FORMAT
    return Dataset(
        coords={"x": p.x, "time": p.time},
        data_vars={"h": (("time", "x"), p.h), "y": (("time",), p.y), "amplitude": (("time", "x"), p.amplitude)},
        attrs=attrs,
    )


def write_profiles(path: str | os.PathLike, p: ProfileSet) -> Path:
    """Write ``profiles.h5`` atomically."""
    return write_dataset(path, profiles_dataset(p))


def read_profiles(path: str | os.PathLike) -> ProfileSet:
    """Read ``profiles.h5``; :class:`~profilometry.errors.InputError` if missing or not a profiles file."""
    ds = read_dataset(path, expect_format=PROFILES_FORMAT, what="profiles file")
    return ProfileSet(ds["x"], ds["time"], ds["h"], ds["y"], ds["amplitude"], dict(ds.attrs))
