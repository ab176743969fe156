import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from profilometry.analysis.lateral import lateral_profiles
from profilometry.analysis.master import depth_series, master_curve
from profilometry.plots import figures as plots
from profilometry.synthetic.dune import DuneModel, fixed_frames, synthetic_profiles, traverse_frames


@pytest.fixture(scope="module")
def experiment():
    m = DuneModel()
    t1, y1 = fixed_frames(0.5, 60.0, fps=1.0, y=m.y0_mm)
    t2, y2 = traverse_frames(61.0, y_start=60.0, y_end=700.0, speed_mm_s=400.0, fps=50.0, n_sweeps=3, pause_s=5.0)
    ps = synthetic_profiles(m, np.r_[t1, t2], np.r_[y1, y2], rng=np.random.default_rng(2))
    return m, ps, master_curve(ps), lateral_profiles(ps)


def _is_png(path):
    data = path.read_bytes()
    return data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_figures_are_written(experiment, tmp_path):
    m, ps, mc, lat = experiment
    assert mc.attrs["y0_mm"] == m.y0_mm  # the held position, not the end of the traverse
    assert _is_png(plots.plot_master_curve(mc, tmp_path / "a.png"))
    assert _is_png(plots.plot_master_curves([mc, mc], tmp_path / "b.png", labels=["one", "two"]))
    assert _is_png(plots.plot_depth_series(depth_series(ps), tmp_path / "c.png"))
    assert _is_png(plots.plot_lateral(lat, tmp_path / "d.png"))
    assert _is_png(plots.plot_lateral(lat, tmp_path / "d2.png", scaled=True))
    assert _is_png(plots.plot_edge_tracks([lat, lat], tmp_path / "e.png", labels=["x", "y"]))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png", "c.png", "d.png", "d2.png", "e.png"]


def test_plots_are_headless_and_never_touch_pyplot(tmp_path):
    """With a GUI backend asked for and no display, figures are still written, and pyplot is never imported."""
    script = f"""
import sys
import numpy as np
from profilometry.core.types import MasterCurve
from profilometry.plots import figures
s = np.linspace(0, 3, 50)
mean = np.clip(1 - s / 2.4, 0, None)
mc = MasterCurve(s, mean, 0.02 + 0 * s, np.full(50, 5), np.array([40.0]), np.array([1.0]), np.array([250.0]),
                 np.array([0.03]), attrs={{"theta_M_deg": 22.6, "s_tip": 2.4}})
figures.plot_master_curve(mc, {str(tmp_path / "m.png")!r})
import matplotlib
assert "matplotlib.pyplot" not in sys.modules, "pyplot imported"
print(matplotlib.get_backend())
"""
    env = {**os.environ, "MPLBACKEND": "TkAgg", "DISPLAY": ""}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=Path(__file__).parents[2])
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().lower() == "agg"
    assert _is_png(tmp_path / "m.png")
