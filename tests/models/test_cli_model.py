"""``profilometry model``: perpendicular CSV, lateral file in the docs/spec.md §6 layout, bad values -> exit 2."""

import math

import numpy as np
import pytest

from models.perpendicular import perpendicular_profile_for
from profilometry.app.cli import main
from profilometry.io.lateral import read_lateral


def test_perpendicular_csv(tmp_path):
    out = tmp_path / "perp.csv"
    assert main(["model", "perpendicular", "--H", "50", "--speed", "12.5", "--b", "0", "--d", "1", "--mu1", "21",
                 "--mu2", "30", "--I0", "0.3", "-o", str(out), "--quiet"]) == 0
    assert out.read_text().splitlines()[0] == "x_mm,h_mm"
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    x, h = perpendicular_profile_for(H_mm=50, speed_mm_s=12.5, mu1_deg=21, mu2_deg=30, I0=0.3, d_mm=1)
    np.testing.assert_allclose(data[:, 0], x, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(data[:, 1], h, rtol=1e-8)


def test_perpendicular_froude_and_overturning(tmp_path, capsys):
    out = tmp_path / "p.csv"
    assert main(["model", "perpendicular", "--H", "50", "--froude", "0.9", "--b", "20", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "overturns" in err[0] and not out.exists()
    assert main(["model", "perpendicular", "--H", "50", "--froude", "0.9", "--b", "20", "--allow-overturn", "-o", str(out), "-q"]) == 0
    h = np.loadtxt(out, delimiter=",", skiprows=1)[:, 1]
    assert h[-1] > 0  # stops where the front is vertical


@pytest.mark.parametrize("argv,option", [
    (["perpendicular", "--H", "-1", "--speed", "3"], "--H"),
    (["perpendicular", "--H", "50", "--speed", "3", "--mu1", "95"], "--mu1"),
    (["lateral", "--geometry", "rotating", "--mu", "0.7", "--volume", "1e5", "--y0", "200", "--t-end", "5"], "--omega"),
    (["lateral", "--geometry", "rotating", "--mu", "0.7", "--omega", "0.1", "--delta", "-3", "--volume", "1e5",
      "--y0", "200", "--t-end", "5"], "--delta"),
    (["lateral", "--geometry", "planar", "--mu", "0.7", "--ub", "5", "--mass", "100", "--t-end", "5"], "--density"),
    (["lateral", "--geometry", "planar", "--mu", "-0.7", "--ub", "5", "--volume", "100", "--t-end", "5"], "--mu"),
    # ranges and sizes (issue 14): a traceback, a process killed for memory or a run without end before
    (["perpendicular", "--H", "1e308", "--speed", "3"], "--H"),
    (["perpendicular", "--H", "50", "--speed", "3", "--g", "1e300"], "--g"),
    (["perpendicular", "--H", "50", "--speed", "3", "--points", "100000000"], "--points"),
    (["lateral", "--geometry", "rotating", "--mu", "0.7", "--omega", "1e12", "--volume", "1e5", "--y0", "200", "--t-end", "5"],
     "--omega"),
    (["lateral", "--geometry", "rotating", "--mu", "0.7", "--omega", "0.1", "--volume", "1e5", "--y0", "200", "--t-end", "1e9"],
     "--t-end"),
    (["lateral", "--geometry", "rotating", "--mu", "0.7", "--omega", "0.1", "--volume", "1e5", "--y0", "200", "--t-end", "5",
      "--snapshots", "100000000"], "--snapshots"),
    (["lateral", "--geometry", "rotating", "--mu", "0.7", "--omega", "0.1", "--volume", "1e5", "--y0", "200", "--t-end", "5",
      "--cells-per-width", "100000000"], "--cells-per-width"),
    (["lateral", "--geometry", "rotating", "--mu", "0.7", "--omega", "0.1", "--volume", "1e5", "--y0", "1e9", "--t-end", "5"], "--y0"),
    (["lateral", "--geometry", "rotating", "--mu", "0.7", "--mu-s", "1e308", "--omega", "0.1", "--volume", "1e5", "--y0", "200",
      "--t-end", "5"], "--mu-s"),
])
def test_bad_values_exit_2_naming_the_option(tmp_path, capsys, argv, option):
    out = tmp_path / "out"
    assert main(["model", *argv, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and option in err[0]
    assert not out.exists()


def test_lateral_rotating_file_reads_like_an_experiment(tmp_path):
    out = tmp_path / "lateral_model.h5"
    assert main(["model", "lateral", "--geometry", "rotating", "--theta-m", "36", "--omega", "0.05", "--delta", "20",
                 "--initial", "limited-sandpile", "--mass", "1000", "--density", "1.55", "--y0", "250",
                 "--t-end", "30", "--snapshots", "4", "--cells-per-width", "15", "-o", str(out), "-q"]) == 0
    lat = read_lateral(out)
    assert lat.attrs["kind"] == "model" and lat.attrs["geometry"] == "rotating"
    mu = math.tan(math.radians(36))
    H0 = math.sqrt(2 * mu * 1000 / 1.55 * 1000 / 250)
    assert lat.attrs["H0_mm"] == pytest.approx(H0)
    assert lat.attrs["C"] == pytest.approx(mu * 20 / H0)
    assert lat.attrs["t0_s"] == pytest.approx(mu * 250 / (0.05 * H0))
    assert lat.attrs["edge_mm"] == pytest.approx(2e-4 * H0)
    assert lat.H.shape == (4, lat.y.size) and lat.time[-1] == pytest.approx(30.0)
    assert np.all(lat.y_minus < lat.y_max) and np.all(lat.y_max < lat.y_plus)
    assert np.all(np.diff(lat.y_plus) > 0) and np.all(np.diff(lat.H_max) < 0)
    # volume conserved in mm^3
    V = (np.sum(lat.H**2, axis=1) - lat.attrs["film_mm"] ** 2 * lat.y.size) * (lat.y[1] - lat.y[0]) / (2 * mu)
    np.testing.assert_allclose(V, 1000 / 1.55 * 1000, rtol=1e-3)


def test_figures_subcommand_writes_png_under_the_papers_numbers(tmp_path, capsys):
    assert main(["model", "figures", "--which", "14", "--out", str(tmp_path), "-q"]) == 0
    png = tmp_path / "figure14_perpendicular.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["model", "figures", "--which", "11", "--out", str(tmp_path), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown figure 11 (choose from 14, 15, 16, 17, the paper's numbers)" in err[0]
