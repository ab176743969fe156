"""The parameters the models take from an experiment, with their documented defaults and origins.

The perpendicular model (:mod:`models.perpendicular`) needs the depth ``b`` of
the pre-existing layer under the blade and the three constants of the mu(I)
law (B.9), ``mu1``, ``mu2``, ``I0``; the rotating lateral model
(:mod:`models.lateral`) needs the radius of the table, beyond which grains
leave.  Each value comes from the experiment file when it gives one, else from
the defaults below, and carries a sentence saying where it came from (stated
in ``summary.md``).

Defaults
--------
* ``b`` (``[experiment] layer_mm``): **15 mm**, paper section 2.1: the blade
  is held 15 +- 2 mm above the table and the gap under it is filled with the
  layer before the pile is poured.
* ``mu(I)`` for 1 mm ballotini: **mu1 = tan 21 deg, mu2 = tan 30 deg,
  I0 = 0.3**, paper section 4.1 (the values of figure 14).
* ``mu(I)`` for the other materials of table 1 (0.1 mm ballotini, aquarium
  sand, coarse grit): the paper gives no values.  **Stated choice**: the
  ballotini law shifted to the material's measured dune angle theta_M, i.e.
  ``mu1 = theta_M - 2.4 deg``, ``mu2 = theta_M + 6.6 deg``, ``I0 = 0.3``
  (the offsets are the 1 mm ballotini's, 21 - 23.4 and 30 - 23.4 degrees, so
  the rule gives back the paper's values for them).  At the low Froude number
  of the master curves the model's slope is mu_b(I) at small I, a little
  above mu1, as theta_M is for the ballotini; the width mu2 - mu1 = 9 deg and
  I0 are not measured for these materials and are the ballotini's.  Without
  a material, the 1 mm ballotini values.  Fit them to the measured master
  curves with :func:`models.fit.fit_mu_i`.
* table radius (``[experiment] table_radius_mm``): **1100 mm**, paper section
  2.1 (a table of 2.2 m diameter).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from profilometry.core.materials import get_material
from profilometry.core.scales import PAPER_LAYER_MM

__all__ = ["LAYER_MM", "TABLE_RADIUS_MM", "PAPER_MU_I", "THETA_M_OFFSETS_DEG", "ModelParameters", "model_parameters"]

#: Depth of the pre-existing layer, mm (paper section 2.1: the blade 15 +- 2 mm above the table).
LAYER_MM = PAPER_LAYER_MM
#: Radius of the paper's rotating table, mm (section 2.1: 2.2 m in diameter).
TABLE_RADIUS_MM = 1100.0
#: The paper's mu(I) law (section 4.1, figure 14): material key -> (mu1_deg, mu2_deg, I0).
PAPER_MU_I = {"ballotini_1mm": (21.0, 30.0, 0.3)}
#: The stated choice for the other materials: (mu1 - theta_M, mu2 - theta_M) in degrees, the 1 mm ballotini's offsets.
THETA_M_OFFSETS_DEG = (21.0 - 23.4, 30.0 - 23.4)
#: The paper's I0, used wherever the paper gives no value.
I0_DEFAULT = 0.3


@dataclass
class ModelParameters:
    """b, the mu(I) law, the grain diameter and the table radius of one experiment, with their origins.

    Attributes
    ----------
    b_mm : float
        Depth of the pre-existing layer under the blade, mm.
    mu1_deg, mu2_deg : float
        Friction angles of the mu(I) law at I = 0 and I -> infinity, degrees.
    I0 : float
        The inertia number of the law's mid-point.
    d_mm : float
        Grain diameter, mm.
    table_radius_mm : float
        Radius of the rotating table, mm.
    origin : dict
        ``{name: sentence}``: where each value came from.
    """

    b_mm: float
    mu1_deg: float
    mu2_deg: float
    I0: float
    d_mm: float
    table_radius_mm: float
    origin: dict = field(default_factory=dict)

    def perpendicular_kwargs(self) -> dict:
        """Keyword arguments of :func:`models.perpendicular.perpendicular_profile_for`."""
        return {"mu1_deg": self.mu1_deg, "mu2_deg": self.mu2_deg, "I0": self.I0, "d_mm": self.d_mm, "b_mm": self.b_mm}

    def as_dict(self) -> dict:
        """Values and origins, JSON-ready."""
        return {"b_mm": self.b_mm, "mu1_deg": self.mu1_deg, "mu2_deg": self.mu2_deg, "I0": self.I0, "d_mm": self.d_mm,
                "table_radius_mm": self.table_radius_mm, "origin": dict(self.origin)}


def _material_mu_i(material: str | None) -> tuple[tuple[float, float, float], str]:
    if not material:
        return PAPER_MU_I["ballotini_1mm"], "default without a material: the paper's 1 mm ballotini values (section 4.1)"
    mat = get_material(material)
    if mat.key in PAPER_MU_I:
        return PAPER_MU_I[mat.key], f"default for {mat.key}: the paper's values (section 4.1)"
    lo, hi = THETA_M_OFFSETS_DEG
    values = (round(mat.theta_M_deg + lo, 6), round(mat.theta_M_deg + hi, 6), I0_DEFAULT)
    return values, (f"default for {mat.key} (the paper gives none): theta_M = {mat.theta_M_deg:g} deg "
                    f"{lo:+.1f} / {hi:+.1f} deg, I0 = {I0_DEFAULT:g}, the 1 mm ballotini's law shifted to this material's dune angle")


def model_parameters(*, material: str | None = None, layer_mm: float | None = None, mu1_deg: float | None = None,
                     mu2_deg: float | None = None, I0: float | None = None, d_mm: float | None = None,
                     table_radius_mm: float | None = None, given_by: dict | None = None) -> ModelParameters:
    """The models' parameters: the values given, else the defaults of this module, each with its origin.

    Parameters
    ----------
    material : str, optional
        A material of table 1 (:func:`profilometry.core.materials.get_material`).
    layer_mm, mu1_deg, mu2_deg, I0, d_mm, table_radius_mm : float, optional
        Values given by the experiment (mm, degrees); None: the default.
    given_by : dict, optional
        ``{name: sentence}``: where a given value came from (e.g.
        ``{"mu1_deg": "experiment.toml: [analysis] mu1_deg = 25.0"}``); default ``"given"``.

    Returns
    -------
    ModelParameters
        Not checked against each other: a given ``mu1_deg`` above the
        material's default ``mu2_deg`` is the caller's to refuse, naming what
        the user gave.
    """
    (m1, m2, i0), mu_origin = _material_mu_i(material)
    origin = {}

    def pick(name, value, default, default_origin):
        if value is not None:
            origin[name] = (given_by or {}).get(name, "given")
            return float(value)
        origin[name] = default_origin
        return float(default)

    mat = get_material(material) if material else None
    p = ModelParameters(
        b_mm=pick("layer_mm", layer_mm, LAYER_MM, f"default {LAYER_MM:g} mm: the paper's blade height above the table (section 2.1)"),
        mu1_deg=pick("mu1_deg", mu1_deg, m1, mu_origin),
        mu2_deg=pick("mu2_deg", mu2_deg, m2, mu_origin),
        I0=pick("I0", I0, i0, mu_origin),
        d_mm=pick("d_mm", d_mm, mat.d_mm if mat else 1.0,
                  f"table 1 ({mat.key})" if mat else "default 1 mm (no material given)"),
        table_radius_mm=pick("table_radius_mm", table_radius_mm, TABLE_RADIUS_MM,
                             f"default {TABLE_RADIUS_MM:g} mm: the paper's table of 2.2 m diameter (section 2.1)"),
        origin=origin,
    )
    return p
