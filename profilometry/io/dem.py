"""HDF5 files of DEM results (format ``profilometry-dem/1``) and the bundled predictions.

A slot file holds, on coordinates ``x``, ``z`` (radii), ``s`` (x/H), ``time``
(dimensionless) and ``station`` (x of the u profiles): ``h`` (x), the
time-averaged free surface; ``phi``, ``u``, ``w`` (x, z), the solid fraction
and velocity fields (blade frame; the base moves at ``-speed``); ``master``
(s), ``(h - h_layer) / H``; ``fx``, ``fz``, ``m_w`` (time), block averages of
the blade force and the wedge mass; ``u_dem``, ``u_bagnold`` (station, z).
Attributes: the summaries of :func:`models.dem.analysis.analyse_slot` (``H``,
``froude``, ``s_tip``, ``theta_deg``, ``slope_blade``, ``slope_front``,
``M_w``, ``mu_x``, ``mu_z``...), ``params`` (JSON), ``lammps_inputs`` (JSON:
the exact input files), ``lammps_version``, ``software``, ``created``.
Everything is dimensionless (module docstring of :mod:`models.dem.params`).

The master curve and its measures (``master``, ``s_tip``, ``theta_deg``,
``slope_blade``, ``slope_front``; in a spread file ``y_minus``, ``y_plus``,
``Y``, ``X`` and the fits that use them) are the experiment's
(:mod:`profilometry.core.measures`); the attribute ``measures`` says so, and
``remeasured`` / ``remeasured_by`` when they were recomputed from the stored
profiles (``python -m profilometry.app.dem_bundle remeasure``) rather than
with the analysis of the runs.
"""

from __future__ import annotations

import json
import os
from importlib import resources
from pathlib import Path

import numpy as np

from profilometry.core.files import software_string, utc_now
from profilometry.io.h5 import Dataset, described, read_dataset, write_dataset

__all__ = ["FORMAT", "DEM_VARIABLES", "describe_dem", "slot_dataset", "write_slot", "read_slot", "spread_dataset", "write_spread", "write_evolution",
           "bundled_paths", "bundled_spread_paths", "load_bundled"]

_R = "grain radii"
#: name -> (units, long_name) of the variables of DEM files: dimensionless (lengths in grain radii,
#: time in sqrt(radius / g), velocities in sqrt(g radius), forces in m g; models.dem.params)
DEM_VARIABLES: dict[str, tuple[str, str]] = {
    "x": ("1", f"distance from the blade face, {_R}"),
    "z": ("1", f"height above the base plane, {_R}"),
    "y": ("1", f"position along the blade from the mound's centre, {_R}"),
    "s": ("1", "distance from the blade over the depth at the blade, x/H"),
    "time": ("1", "dimensionless time, sqrt(radius / g)"),
    "station": ("1", f"x of the velocity profile, {_R}"),
    "h": ("1", f"time-averaged free surface height, {_R}"),
    "phi": ("1", "solid fraction"),
    "u": ("1", "velocity along x in the blade frame, sqrt(g radius)"),
    "w": ("1", "velocity along z in the blade frame, sqrt(g radius)"),
    "master": ("1", "master curve (h - h_layer) / H"),
    "fx": ("1", "block-averaged blade force along x, m g"),
    "fz": ("1", "block-averaged blade force along z, m g"),
    "m_w": ("1", "block-averaged mass of the wedge, grain masses"),
    "u_dem": ("1", "DEM velocity profile u(z) at the station, sqrt(g radius)"),
    "u_bagnold": ("1", "Bagnold velocity profile fitted at the station, sqrt(g radius)"),
    "H_lateral": ("1", f"lateral profile along the blade, {_R}"),
    "h_centre": ("1", f"height along the mound's centre line, {_R}"),
    "H": ("1", f"maximum of the parabola fitted to the lateral profile, {_R}"),
    "H0": ("1", f"lateral profile at the centre cell, {_R}"),
    "Y_fit": ("1", f"half-width of the parabola fitted to the lateral profile, {_R}"),
    "y_c": ("1", f"centre of the parabola fitted to the lateral profile, {_R}"),
    "V": ("1", "volume of the mound, grain radii cubed"),
    "mu_eff": ("1", "effective friction int H^2 dy / (2 V)"),
    "X": ("1", f"run-out along the centre line, {_R}"),
    "Y": ("1", f"half-width between the lateral edges, {_R}"),
    "y_minus": ("1", f"inner lateral edge, {_R}"),
    "y_plus": ("1", f"outer lateral edge, {_R}"),
    "X_quad": ("1", f"run-out along the centre line, zero of the fitted quadratic p(X, 0) (the paper's rule), {_R}"),
    "Y_quad": ("1", f"half-width between the zeros of the fitted quadratic p(0, y) (the paper's rule), {_R}"),
    "y_minus_quad": ("1", f"inner lateral edge, zero of the fitted quadratic p(0, y), {_R}"),
    "y_plus_quad": ("1", f"outer lateral edge, zero of the fitted quadratic p(0, y), {_R}"),
    "M_w": ("1", "mass moving with the blade (wedge mass, from the mean velocity), grain masses"),
    # a slot run's evolution window by window (models.dem.evolution.window_series)
    "passes": ("1", "passes of the base through the domain at the window's middle"),
    "frames": ("1", "dump frames averaged in the window"),
    "h_layer": ("1", f"level of the incoming layer, {_R}"),
    "h_blade": ("1", f"depth above the plane at the blade, H + h_layer, {_R}"),
    "theta_deg": ("degree", "theta_M: the line from the blade to the tip of the master curve"),
    "s_tip": ("1", "tip of the master curve, x/H"),
    "froude": ("1", "local Froude number |U_b| / sqrt(g (H + h_layer))"),
    "crystal_blade": ("1", "fraction of the grains by the blade (0 < x < H/2, above the layer) that are crystalline"),
    "crystal_layer": ("1", "fraction of the grains of the incoming layer that are crystalline"),
    "frozen_blade": ("1", "fraction of the grains by the blade that moved less than 0.5 radii between two frames"),
    "grains_blade": ("1", "grains by the blade counted"),
}


def describe_dem(ds: Dataset) -> Dataset:
    """``ds`` with the descriptions of :data:`DEM_VARIABLES` for its variables (those it holds win); returns ``ds``.

    A variable the table does not know gets ``units = "1"`` and its name as
    ``long_name`` (DEM results are dimensionless).
    """
    for name in [*ds.coords, *ds.data_vars]:
        spec = DEM_VARIABLES.get(name, ("1", f"{name} (dimensionless DEM result)"))
        ds.var_attrs[name] = {**described({name: spec})[name], **ds.var_attrs.get(name, {})}
    return ds

FORMAT = "profilometry-dem/1"
#: The bundled predictions ship as package data of ``models.dem`` (a resource, not an import:
#: the file formats sit below the models in the layers).
DATA_DIR = Path(str(resources.files("models.dem").joinpath("data")))


def slot_dataset(res, *, compact: bool = False) -> Dataset:
    """A :class:`~profilometry.io.h5.Dataset` of a :class:`~models.dem.analysis.SlotResult`.

    ``compact`` stores the fields as float32 and only up to 8 radii above the
    highest surface point (for the bundled files).
    """
    z = res.z
    zmask = np.ones(len(z), bool)
    ftype = np.float64
    if compact:
        top = np.nanmax(res.h) if np.isfinite(res.h).any() else z[-1]
        zmask = z <= top + 8.0
        ftype = np.float32
    attrs = {"format": FORMAT, "kind": "slot", "software": software_string(), "created": utc_now()}
    attrs.update(res.attrs)
    return describe_dem(Dataset(
        coords={"x": res.x, "z": z[zmask], "s": res.s, "time": res.time, "station": res.stations},
        data_vars={
            "h": (("x",), res.h),
            "phi": (("x", "z"), res.phi[:, zmask].astype(ftype)),
            "u": (("x", "z"), res.u[:, zmask].astype(ftype)),
            "w": (("x", "z"), res.w[:, zmask].astype(ftype)),
            "master": (("s",), res.master),
            "fx": (("time",), res.fx),
            "fz": (("time",), res.fz),
            "m_w": (("time",), res.m_w),
            "u_dem": (("station", "z"), res.u_dem[:, zmask].astype(ftype)),
            "u_bagnold": (("station", "z"), res.u_bagnold[:, zmask].astype(ftype)),
        },
        attrs=attrs,
    ))


def write_slot(path: str | os.PathLike, res, *, compact: bool = False) -> Path:
    """Write a slot result to ``path`` atomically."""
    return write_dataset(path, slot_dataset(res, compact=compact))


def read_slot(path: str | os.PathLike) -> Dataset:
    """Read a slot (or spread) file; ``params`` and ``lammps_inputs`` are decoded from JSON."""
    ds = read_dataset(path, expect_format=FORMAT, what="DEM file")
    for key in ("params", "lammps_inputs"):
        if isinstance(ds.attrs.get(key), str):
            try:
                ds.attrs[key] = json.loads(ds.attrs[key])
            except json.JSONDecodeError:
                pass
    return ds


def spread_dataset(series: dict, attrs: dict) -> Dataset:
    """A Dataset of a spreading run: per time ``H``, ``X``, ``Y`` and the other series of
    :func:`~models.dem.analysis.spread_series`; ``H_lateral`` (time, y) and, when
    present, ``h_centre`` (time, x)."""
    a = {"format": FORMAT, "kind": "spread", "software": software_string(), "created": utc_now()}
    a.update(attrs)
    nt = len(series["time"])
    coords = {"time": series["time"], "y": series["y"]}
    data = {"H_lateral": (("time", "y"), np.asarray(series["H_lateral"]).reshape(nt, -1))}
    for k, v in series.items():
        v = np.asarray(v)
        if k not in ("time", "y", "x") and v.ndim == 1 and len(v) == nt:
            data[k] = (("time",), v)
    if "h_centre" in series and "x" in series:
        coords["x"] = series["x"]
        data["h_centre"] = (("time", "x"), np.asarray(series["h_centre"]).reshape(nt, -1))
    return describe_dem(Dataset(coords=coords, data_vars=data, attrs=a))


def write_evolution(path: str | os.PathLike, series: dict, attrs: dict) -> Path:
    """Write a slot run's window-by-window evolution (:func:`models.dem.evolution.window_series`) atomically."""
    a = {"format": FORMAT, "kind": "evolution", "software": software_string(), "created": utc_now(), **attrs}
    data = {k: (("passes",), np.asarray(v, float)) for k, v in series.items() if k not in ("passes", "s", "master")}
    coords = {"passes": np.asarray(series["passes"], float)}
    if "master" in series:
        coords["s"] = np.asarray(series["s"], float)
        data["master"] = (("passes", "s"), np.asarray(series["master"], float))
    ds = Dataset(coords=coords, data_vars=data, attrs=a)
    ds.var_attrs.update(described({"H": ("1", f"depth at the blade above the incoming layer, h(x_0) - h_layer, {_R}"),
                                   "time": ("1", "dimensionless time at the window's middle, sqrt(radius / g)")}))
    return write_dataset(path, describe_dem(ds))


def write_spread(path: str | os.PathLike, series: dict, attrs: dict) -> Path:
    """Write a spreading result atomically."""
    return write_dataset(path, spread_dataset(series, attrs))


def bundled_paths() -> list[Path]:
    """The bundled slot files, sorted by layer flag then speed."""
    return sorted(DATA_DIR.glob("slot_*.h5"))


def bundled_spread_paths() -> list[Path]:
    """The bundled lateral-spreading files."""
    return sorted(DATA_DIR.glob("spread_*.h5"))


def load_bundled() -> list[dict]:
    """The bundled steady DEM predictions (no LAMMPS needed).

    Returns
    -------
    list of dict
        One per run, sorted by (layer, speed), with keys ``name``, ``speed``
        (|U_b|), ``froude``, ``layer`` (bool), ``s`` and ``h_over_H`` (the
        steady master curve, NaN beyond the data), ``x``, ``h`` (radii),
        ``H``, ``theta_deg``, ``M_w``, ``mu_x``, ``mu_z``, ``particles``,
        ``passes_run``, ``slot_nx`` (slot length in DELTA), ``path`` and ``attrs`` (all file attributes).
    """
    out = []
    for path in bundled_paths():
        ds = read_slot(path)
        a = ds.attrs
        out.append({
            "name": a.get("run_name", path.stem), "speed": float(a["speed"]), "froude": float(a["froude"]),
            "layer": bool(a["layer"]), "s": ds["s"], "h_over_H": ds["master"], "x": ds["x"], "h": ds["h"],
            "H": float(a["H"]), "theta_deg": float(a["theta_deg"]), "M_w": float(a["M_w"]), "mu_x": float(a["mu_x"]),
            "mu_z": float(a["mu_z"]), "particles": int(a["particles"]), "passes_run": float(a["passes_run"]),
            "slot_nx": int(a["slot_nx"]) if "slot_nx" in a else int(a["params"]["nx"]),
            "path": path, "attrs": a,
        })
    out.sort(key=lambda d: (not d["layer"], d["speed"]))
    return out
