import math

import pytest

from profilometry.core.errors import InputError
from profilometry.core.materials import get_material, material_keys, materials, materials_table


def test_four_materials_of_table_1():
    assert material_keys() == ["ballotini_1mm", "ballotini_0.1mm", "aquarium_sand", "coarse_grit"]
    sand = get_material("aquarium_sand")
    assert (sand.d_mm, sand.d_err_mm) == (0.9, 0.15)
    assert (sand.theta_start_deg, sand.theta_stop_deg, sand.theta_c_deg, sand.theta_M_deg) == (37.9, 33.7, 36.1, 36.1)
    assert sand.theta_start_err_deg == 1.3 and sand.theta_M_err_deg == 0.5
    grit = get_material("grit")
    assert grit.theta_M_deg == 35.5 and grit.theta_c_err_deg == 1.5 and grit.d_mm == 3.0


@pytest.mark.parametrize(
    "alias, key",
    [("ballotini_1mm", "ballotini_1mm"), ("glass_1mm", "ballotini_1mm"), ("Glass-1mm", "ballotini_1mm"),
     ("sand", "aquarium_sand"), ("Aquarium sand", "aquarium_sand"), ("grit", "coarse_grit"),
     ("glass_0.1mm", "ballotini_0.1mm"), ("fine ballotini", "ballotini_0.1mm")],
)
def test_aliases(alias, key):
    assert get_material(alias).key == key


def test_density_is_mean_of_loose_and_compacted_and_volume():
    m = get_material("ballotini_1mm")
    assert m.rho_g_cm3 == pytest.approx((1.48 + 1.61) / 2)
    assert m.volume_mm3(1000.0) == pytest.approx(1000.0 / 1.545 * 1000.0)
    assert m.mu_M == pytest.approx(math.tan(math.radians(23.4)))


def test_unknown_name_lists_known_ones():
    with pytest.raises(InputError) as e:
        get_material("talc")
    msg = str(e.value)
    assert "talc" in msg and all(k in msg for k in material_keys()) and "\n" not in msg


def test_table_as_dataframe():
    df = materials_table()
    assert list(df.index) == [m.key for m in materials()]
    assert df.loc["coarse_grit", "rho_g_cm3"] == pytest.approx(1.55)
