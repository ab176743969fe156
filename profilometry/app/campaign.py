"""Tables across experiments: theta_M, s_tip, slopes and Fr per experiment, and table 1.

Examples
--------
>>> from profilometry.app.campaign import campaign_table, compare_with_table  # doctest: +SKIP
>>> df = compare_with_table(campaign_table(["a/master.h5", "b/master.h5"]))  # doctest: +SKIP
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from profilometry.core.errors import InputError
from profilometry.core.materials import get_material
from profilometry.io.master import read_master

__all__ = ["COLUMNS", "experiment_row", "campaign_table", "compare_with_table", "material_summary"]

#: Columns of :func:`campaign_table`, in order.
COLUMNS = [
    "experiment",
    "material",
    "mass_g",
    "r0_mm",
    "omega_rad_s",
    "n_profiles",
    "H_mean_mm",
    "theta_M_deg",
    "s_tip",
    "slope_blade",
    "slope_front",
    "froude",
]


def _num(v) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return math.nan
    return v


def experiment_row(mc, *, name: str | None = None) -> dict:
    """One row of the campaign table from a :class:`~profilometry.io.master.MasterCurve`."""
    a = mc.attrs
    material = str(a.get("material", "unknown"))
    try:

        material = get_material(material).key
    except InputError:
        pass
    return {
        "experiment": name if name is not None else str(a.get("source", "")),
        "material": material,
        "mass_g": _num(a.get("mass_g")),
        "r0_mm": _num(a.get("r0_mm")),
        "omega_rad_s": _num(a.get("omega_rad_s")),
        "n_profiles": int(len(mc.H)),
        "H_mean_mm": float(np.nanmean(mc.H)) if len(mc.H) else math.nan,
        "theta_M_deg": _num(a.get("theta_M_deg")),
        "s_tip": _num(a.get("s_tip")),
        "slope_blade": _num(a.get("slope_blade")),
        "slope_front": _num(a.get("slope_front")),
        "froude": _num(a.get("froude")),
    }


def campaign_table(masters: Iterable, *, names: Iterable[str] | None = None):
    """A :class:`pandas.DataFrame` with one row per experiment (columns :data:`COLUMNS`).

    Parameters
    ----------
    masters : iterable of MasterCurve or path-like
        Master curves, or ``master.h5`` files (read with :func:`~profilometry.io.master.read_master`).
    names : iterable of str, optional
        Experiment names (default: the file name, or the curve's ``source``).
    """


    masters = list(masters)
    names = list(names) if names is not None else [None] * len(masters)
    if len(names) != len(masters):
        raise InputError(f"names: {len(names)} names for {len(masters)} experiments")
    rows = []
    for m, name in zip(masters, names):
        if isinstance(m, str | os.PathLike):
            path = Path(m)
            m = read_master(path)
            name = name if name is not None else str(path)
        rows.append(experiment_row(m, name=name))
    return pd.DataFrame(rows, columns=COLUMNS)


def compare_with_table(df):
    """Add the paper's table 1 to a campaign table.

    Adds ``table_theta_M_deg``, ``table_theta_M_err_deg``, ``table_theta_c_deg``,
    ``delta_theta_M_deg`` (measured minus table) and ``within_uncertainty``
    (``|delta| <= table uncertainty``); NaN / False for unknown materials.
    """

    out = df.copy()
    cols = {"table_theta_M_deg": [], "table_theta_M_err_deg": [], "table_theta_c_deg": []}
    for name in out["material"]:
        try:
            m = get_material(name)
            vals = (m.theta_M_deg, m.theta_M_err_deg, m.theta_c_deg)
        except InputError:
            vals = (math.nan, math.nan, math.nan)
        for k, v in zip(cols, vals):
            cols[k].append(v)
    for k, v in cols.items():
        out[k] = v
    out["delta_theta_M_deg"] = out["theta_M_deg"] - out["table_theta_M_deg"]
    out["within_uncertainty"] = (out["delta_theta_M_deg"].abs() <= out["table_theta_M_err_deg"]).fillna(False)
    return out


def material_summary(df):
    """theta_M per material across experiments (mean, std, count) beside table 1's value."""
    table = compare_with_table(df) if "table_theta_M_deg" not in df else df
    g = table.groupby("material")
    out = g["theta_M_deg"].agg(["mean", "std", "count"]).rename(
        columns={"mean": "theta_M_deg_mean", "std": "theta_M_deg_std", "count": "experiments"}
    )
    out["table_theta_M_deg"] = g["table_theta_M_deg"].first()
    out["table_theta_M_err_deg"] = g["table_theta_M_err_deg"].first()
    out["delta_theta_M_deg"] = out["theta_M_deg_mean"] - out["table_theta_M_deg"]
    return out
