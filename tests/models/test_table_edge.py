"""The rotating model's table edge: grains leave beyond the rim, the volume lost is reported and balances."""

import math
from dataclasses import replace

import numpy as np
import pytest

from models.figures import FIGURE17, figure_three_shapes, three_shapes_runs
from models.initial import parabola
from models.lateral import Grid, SpreadingEquation, rotating_equation, rotating_model, solve
from profilometry.app.cli import main
from profilometry.app.report import model_section
from profilometry.core.errors import ParameterError
from profilometry.core.materials import get_material
from profilometry.io.lateral import read_lateral, write_lateral

SAND_V = get_material("aquarium_sand").volume_mm3(1000.0)


def test_pure_advection_out_of_the_rim_loses_what_crossed_it():
    """a q advection alone (no drift, no diffusion): the volume lost by t is the integral of q0 over [rim - a t, rim]."""
    grid = Grid.uniform(0.0, 1.0, 2000)
    y = grid.centers
    H0 = np.where(np.abs(y - 0.5) < 0.2, np.cos(np.pi * (y - 0.5) / 0.4), 0.0)
    eq = SpreadingEquation(advection=1.0, drift=0.0, diffusion=0.0, outflow=True)
    t = np.array([0.0, 0.25, 0.35, 0.5, 0.8])
    sol = solve(eq, grid, H0, t, film=1e-4, rtol=1e-6)
    fine = np.linspace(0.0, 1.0, 200001)
    q0 = np.interp(fine, y, H0) ** 2
    expect = [np.trapezoid(np.where(fine >= 1.0 - tt, q0, 0.0), fine) for tt in t]
    np.testing.assert_allclose(sol.lost, expect, atol=3e-3 * expect[-1])
    assert sol.lost[1] == pytest.approx(0.0, abs=1e-6) and sol.lost[-1] == pytest.approx(expect[-1], rel=1e-3)


def test_volume_on_the_table_plus_lost_is_the_initial_volume():
    grid = Grid.uniform(0.0, 2.0, 400)
    H0 = parabola(grid.centers, volume=0.5, mu=1.0, y0=1.0, width=0.5)
    sol = solve(replace(rotating_equation(0.5), outflow=True), grid, H0, np.linspace(0.0, 20.0, 11))
    assert sol.lost[-1] > 0.99 * sol.dune_mass()[0]  # nearly everything has gone over the rim
    np.testing.assert_allclose(sol.dune_mass() + sol.lost, sol.dune_mass()[0], rtol=0, atol=1e-12)
    assert np.all(np.diff(sol.lost) >= -1e-12)


def test_the_papers_delta_2cm_run_passes_the_rim_within_about_a_minute(tmp_path):
    """Aquarium sand, 1 kg at y0 = 25 cm, delta = 2 cm, a 2.2 m table: the outer edge reaches y_rim; mass balances in mm^3."""
    kw = dict(mu=FIGURE17["mu"], omega_rad_s=0.05, delta_mm=20.0, volume_mm3=SAND_V, y0_mm=250.0, initial="limited-sandpile",
              mu_s=FIGURE17["mu_s"], times_s=np.arange(0.0, 121.0, 10.0), cell_mm=4.0)
    free = rotating_model(**kw, domain_mm=2400.0)
    edge = rotating_model(**kw, table_radius_mm=1100.0)
    rim = math.sqrt(1100.0**2 - 20.0**2)
    assert edge.attrs["rim_mm"] == pytest.approx(rim) and edge.y[-1] < rim
    crossing = free.time[np.argmax(free.y_plus > rim)]
    assert 40.0 < crossing < 90.0 and free.y_plus[-1] > rim + 100
    assert np.all(edge.y_plus <= rim)
    dy = edge.y[1] - edge.y[0]
    widths = np.full(edge.y.size, dy)
    widths[-1] = 2 * (rim - edge.y[-1])  # the last cell ends at the rim
    on_table = (edge.H**2 - edge.attrs["film_mm"] ** 2) @ widths / (2 * FIGURE17["mu"])
    assert on_table[-1] + edge.attrs["volume_lost_mm3"] == pytest.approx(on_table[0], rel=1e-6)
    assert 0.02 * SAND_V < edge.attrs["volume_lost_mm3"] < 0.5 * SAND_V and edge.attrs["t_lost_s"] == 120.0
    # what summary.md says of it
    edge.attrs["table_radius_origin"] = "given"
    write_lateral(tmp_path / "lateral_model.h5", edge)
    line = " ".join(model_section(tmp_path))
    assert f"table radius 1100 mm (given); volume lost over the rim by t = 120 s: {edge.attrs['volume_lost_mm3']:.3g} mm³" in line
    # before the dune reaches the rim, the table's end changes nothing
    early = edge.time < crossing - 10
    np.testing.assert_allclose(edge.y_plus[early], free.y_plus[early], atol=2 * dy)
    np.testing.assert_allclose(edge.H_max[early], free.H_max[early], rtol=1e-3)


def test_a_rim_inside_the_pile_is_refused_by_its_name():
    with pytest.raises(ParameterError) as exc:
        rotating_model(mu=0.7, omega_rad_s=0.05, delta_mm=20.0, volume_mm3=SAND_V, y0_mm=250.0, t_end_s=10.0, table_radius_mm=300.0)
    assert exc.value.param == "table_radius_mm" and "does not fit inside the rim" in str(exc.value)


def test_figure_17_from_three_initial_shapes_against_tracks(tmp_path, capsys):
    runs = three_shapes_runs(volume_mm3=SAND_V, t_end_s=40.0, every_s=10.0, cell_mm=4.0)
    # after the short transient the three shapes converge (paper: within about 10 s)
    late = {k: (v.y_plus[-1], v.H_max[-1]) for k, v in runs.items()}
    yp, hm = np.array(list(late.values())).T
    assert np.ptp(yp) < 0.03 * yp.mean() and np.ptp(hm) < 0.03 * hm.mean()
    png = figure_three_shapes(tmp_path / "f17.png", volume_mm3=SAND_V, runs=runs, measured=runs["sandpile"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    write_lateral(tmp_path / "lateral.h5", runs["triangle"])
    assert read_lateral(tmp_path / "lateral.h5").attrs["table_radius_mm"] == 1100.0
    assert main(["model", "figures", "--which", "17", "--lateral", str(tmp_path / "lateral.h5"), "--t-end", "20",
                 "--out", str(tmp_path / "figs")]) == 0
    assert "figure 17 ->" in capsys.readouterr().err and (tmp_path / "figs" / "figure17_three_shapes.png").is_file()
