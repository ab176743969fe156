"""The steady window of a slot run, found from its data, and the throughput read from its logs (pure)."""

import math

import numpy as np
import pytest

from models.dem.analysis import size_attrs, steady_attrs, steady_window
from models.dem.params import SlotParams
from models.dem.parse import parse_throughput


def _relaxing(t, tau, rng, noise=0.01):
    return 1000.0 * (1.0 - 0.6 * np.exp(-t / tau)) * (1.0 + noise * rng.standard_normal(t.size))


def test_steady_window_starts_where_the_relaxation_has_died_out():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 1000.0, 2.0)
    y = _relaxing(t, 60.0, rng)
    t0, t1 = steady_window(t, y, window=100.0, tol=0.05)
    assert t1 == t[-1]
    # the drift over a window [a, a + 100] is about 600 * 100 / 60 * exp(-(a + 50) / 60) (the slope at its
    # middle): below 5 % of 1000 for a > 130; noise and the quarter-window steps move it by tens
    assert 110.0 < t0 < 200.0


def test_steady_window_later_for_a_slower_relaxation():
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 1000.0, 2.0)
    fast = steady_window(t, _relaxing(t, 40.0, rng), window=100.0)[0]
    slow = steady_window(t, _relaxing(t, 120.0, rng), window=100.0)[0]
    assert slow > fast + 100.0


def test_steady_window_none_while_trending_or_too_short():
    t = np.linspace(0.0, 500.0, 200)
    t0, t1 = steady_window(t, 100.0 + 0.5 * t, window=100.0)  # drifts 50 % of its level per window
    assert math.isnan(t0) and t1 == 500.0
    t0, _ = steady_window(t[:60], np.full(60, 5.0), window=100.0)  # flat but 150 long: < 2 windows
    assert math.isnan(t0)
    assert steady_window(t, np.full(t.size, 5.0), window=100.0) == (0.0, 500.0)
    with pytest.raises(ValueError, match="window"):
        steady_window(t, t, window=0.0)


def test_steady_and_size_attributes_state_the_run():
    p = SlotParams(nx=150, particles=20_000, layer=True, gap=20.0)
    a = size_attrs(p)
    assert a["slot_nx"] == 150 and a["slot_ny"] == 5 and a["slot"].startswith("150 x 5 DELTA")
    assert "20000 grains" in a["slot"] and "20 radii up" in a["slot"]
    s = steady_attrs(100.0, 772.2, speed=1.0, length=p.length)
    assert s["steady_from_data"] and s["steady_window_passes"] == pytest.approx(672.2 / p.length)
    assert steady_attrs(math.nan, 50.0, speed=1.0, length=p.length)["steady_from_data"] is False


LOG_RUNNING = """LAMMPS (22 Jul 2025 - Update 4)
  1 by 2 by 1 MPI processor grid
   Step        Atoms        KinEng          CPU
    120000       21060   8590.4771      0
    122000       21060   8590.4771      8.0
    126000       21060   10651.435      24.0
"""


def test_parse_throughput_of_a_run_still_going_and_of_a_finished_one():
    r = parse_throughput(LOG_RUNNING)
    assert r["steps"] == 6000 and r["seconds"] == 24.0 and r["ranks"] == 2 and not r["finished"]
    assert r["atom_steps_per_s"] == pytest.approx(6000 * 21060 / 24.0)
    done = LOG_RUNNING + "Loop time of 30.5 on 2 procs for 8000 steps with 21060 atoms\n"
    r = parse_throughput(done)
    assert r["finished"] and r["steps"] == 8000 and r["seconds"] == 30.5
    assert math.isnan(parse_throughput("nothing")["atom_steps_per_s"])
