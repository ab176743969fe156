"""The four granular materials of the paper's table 1, with lookup by name.

The table ships as ``profilometry/core/data/materials.csv`` (one row per material):
mean grain diameter ``d`` with its uncertainty, the loose and compacted
apparent densities, and the characteristic angles theta_start, theta_stop,
theta_c (rotating drum) and theta_M (master curves of the bulldozed dunes),
each with its uncertainty.  Units: mm, g/cm^3, degrees.

Examples
--------
>>> from profilometry.core.materials import get_material
>>> m = get_material("glass_1mm")
>>> m.key, round(m.rho_g_cm3, 3), m.theta_M_deg
('ballotini_1mm', 1.545, 23.4)
"""

from __future__ import annotations

import csv
import functools
import math
from dataclasses import asdict, dataclass
from importlib import resources

import pandas as pd

from profilometry.core.errors import InputError

__all__ = ["Material", "get_material", "materials", "material_keys", "materials_table", "normalise_name"]


@dataclass(frozen=True)
class Material:
    """One row of the paper's table 1.

    Attributes
    ----------
    key : str
        Canonical name (``ballotini_1mm``, ``ballotini_0.1mm``, ``aquarium_sand``, ``coarse_grit``).
    name : str
        Human-readable name.
    aliases : tuple of str
        Other accepted names.
    d_mm, d_err_mm : float
        Mean grain diameter and its uncertainty, mm.
    rho_loose_g_cm3, rho_compacted_g_cm3 : float
        Apparent densities with loose packing and after compaction, g/cm^3.
    theta_start_deg, theta_stop_deg, theta_c_deg, theta_M_deg : float
        Starting and stopping angles of avalanches and the dynamic angle in a
        rotating drum; the angle of the bulldozed dune's master curve; degrees.
    theta_start_err_deg, theta_stop_err_deg, theta_c_err_deg, theta_M_err_deg : float
        Their uncertainties, degrees.
    """

    key: str
    name: str
    aliases: tuple
    d_mm: float
    d_err_mm: float
    rho_loose_g_cm3: float
    rho_compacted_g_cm3: float
    theta_start_deg: float
    theta_start_err_deg: float
    theta_stop_deg: float
    theta_stop_err_deg: float
    theta_c_deg: float
    theta_c_err_deg: float
    theta_M_deg: float
    theta_M_err_deg: float

    @property
    def rho_g_cm3(self) -> float:
        """Apparent density used for volumes: the mean of loose and compacted, g/cm^3."""
        return 0.5 * (self.rho_loose_g_cm3 + self.rho_compacted_g_cm3)

    @property
    def mu_M(self) -> float:
        """Leading-order perpendicular slope ``tan(theta_M)``."""
        return math.tan(math.radians(self.theta_M_deg))

    @property
    def mu_M_std(self) -> float:
        """1-sigma of :attr:`mu_M` from ``theta_M_err_deg`` (``sec^2 theta_M`` times it, in radians)."""
        return math.radians(self.theta_M_err_deg) / math.cos(math.radians(self.theta_M_deg)) ** 2

    @property
    def rho_std_g_cm3(self) -> float:
        """1-sigma of :attr:`rho_g_cm3`: the loose-to-compacted range taken as uniform (half-range / sqrt 3), g/cm^3."""
        return 0.5 * abs(self.rho_compacted_g_cm3 - self.rho_loose_g_cm3) / math.sqrt(3.0)

    def volume_std_mm3(self, mass_g: float) -> float:
        """1-sigma of :meth:`volume_mm3` from :attr:`rho_std_g_cm3` (the mass taken as exact), mm^3."""
        return self.volume_mm3(mass_g) * self.rho_std_g_cm3 / self.rho_g_cm3

    def volume_mm3(self, mass_g: float) -> float:
        """Volume ``V = m / rho`` of ``mass_g`` grams of this material, mm^3 (:func:`volume_mm3` at its :attr:`rho_g_cm3`)."""
        return volume_mm3(mass_g, self.rho_g_cm3)

    def to_dict(self) -> dict:
        """Plain dict (aliases as a list) plus ``rho_g_cm3`` and ``mu_M``."""
        d = asdict(self)
        d["aliases"] = list(self.aliases)
        d["rho_g_cm3"] = self.rho_g_cm3
        d["mu_M"] = self.mu_M
        return d


def volume_mm3(mass_g: float, rho_g_cm3: float) -> float:
    """Volume ``V = m / rho`` of ``mass_g`` grams at the bulk density ``rho_g_cm3`` (g/cm^3), mm^3: the one rule.

    Examples
    --------
    >>> volume_mm3(1.5, 1.5)
    1000.0
    """
    return float(mass_g) / float(rho_g_cm3) * 1000.0


def normalise_name(name: str) -> str:
    """Lower case, spaces, hyphens and slashes turned into underscores."""
    out = str(name).strip().lower()
    for ch in " -/":
        out = out.replace(ch, "_")
    while "__" in out:
        out = out.replace("__", "_")
    return out


@functools.lru_cache(maxsize=1)
def _load() -> tuple[Material, ...]:
    text = resources.files("profilometry.core").joinpath("data/materials.csv").read_text(encoding="utf-8")
    rows = []
    for row in csv.DictReader(text.splitlines()):
        kw = {k: float(v) for k, v in row.items() if k not in ("key", "name", "aliases")}
        aliases = tuple(a.strip() for a in row["aliases"].split(";") if a.strip())
        rows.append(Material(key=row["key"], name=row["name"], aliases=aliases, **kw))
    return tuple(rows)


def materials() -> tuple[Material, ...]:
    """All materials of table 1, in the paper's order."""
    return _load()


def material_keys() -> list[str]:
    """Canonical names of the materials."""
    return [m.key for m in _load()]


def get_material(name: str | Material) -> Material:
    """Look a material up by its key, an alias, or its printed name (case-insensitive).

    Raises
    ------
    InputError
        If the name is unknown; the message lists the known names.
    """
    if isinstance(name, Material):
        return name
    want = normalise_name(name)
    for m in _load():
        names = {normalise_name(m.key), normalise_name(m.name)} | {normalise_name(a) for a in m.aliases}
        if want in names:
            return m
    known = ", ".join(f"{m.key} ({', '.join(m.aliases[:3])})" for m in _load())
    raise InputError(f"material: unknown material {name!r}; known: {known}")


def materials_table():
    """Table 1 as a :class:`pandas.DataFrame` indexed by key (with ``rho_g_cm3`` and ``mu_M``)."""

    df = pd.DataFrame([m.to_dict() for m in _load()]).set_index("key")
    df["aliases"] = df["aliases"].map(lambda a: ";".join(a))
    return df
