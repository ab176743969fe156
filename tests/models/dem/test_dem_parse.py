"""Dump, series and log parsing as pure functions."""

import numpy as np
import pytest

from models.dem.parse import iter_dump, parse_dump_text, parse_loop_time, parse_performance, parse_section_times, parse_series_text


def _frame(step, rows):
    head = ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(len(rows)), "ITEM: BOX BOUNDS pp pp mm",
            "-10 10", "0 5", "-2 50", "ITEM: ATOMS id x y z vx vz"]
    return "\n".join(head + [" ".join(str(v) for v in r) for r in rows]) + "\n"


def test_parse_dump_text_and_truncation(tmp_path):
    rng = np.random.default_rng(3)
    a = rng.normal(size=(4, 5))
    rows = [[k + 1, *a[k]] for k in range(4)]
    text = _frame(100, rows) + _frame(200, rows[:2])
    frames = parse_dump_text(text)
    assert [f.step for f in frames] == [100, 200]
    assert len(frames[0]) == 4 and frames[0]["id"].dtype == np.int64
    np.testing.assert_allclose(frames[0]["vz"], a[:, 4])
    np.testing.assert_allclose(frames[0].box, [[-10, 10], [0, 5], [-2, 50]])
    truncated = text + _frame(300, rows)[:-40]
    assert [f.step for f in parse_dump_text(truncated)] == [100, 200]
    p = tmp_path / "dump.0.slot"
    p.write_text(truncated)
    assert [f.step for f in iter_dump(p)] == [100, 200]
    assert [f.step for f in iter_dump(p, min_step=150)] == [200]
    with pytest.raises(ValueError, match="header"):
        parse_dump_text("ITEM: TIMESTEP\n1\nbad\n")


def test_parse_series_and_performance():
    text = "# Time-averaged data for fix series\n# TimeStep v_fx v_fy v_fz v_vxs\n2000 -1 0 2 -300\n4000 -2 0 3 -200.5\n"
    s = parse_series_text(text)
    assert s.shape == (2, 5) and s[1, 4] == -200.5
    log = ("Loop time of 3.35498 on 1 procs for 3000 steps with 7110 atoms\n\n"
           "Performance: 121357.082 tau/day, 894.193 timesteps/s, 6.358 Matom-step/s\n")
    perf = parse_performance(log)
    assert perf[0]["timesteps_per_s"] == pytest.approx(894.193)
    assert perf[0]["atom_steps_per_s"] == pytest.approx(6.358e6)
    assert parse_loop_time(log) == [{"seconds": 3.35498, "procs": 1, "steps": 3000, "atoms": 7110}]


def test_parse_section_times():
    log = ("Section |  min time  |  avg time  |  max time  |%varavg| %total\n"
           "---------------------------------------------------------------\n"
           "Pair    | 458.58     | 458.58     | 458.58     |   0.0 | 87.89\n"
           "Output  | 1.0848     | 1.2        | 1.3        |   0.0 |  0.21\n"
           "Other   |            | 0.06472    |            |       |  1.93\n")
    t = parse_section_times(log)
    assert t == {"Pair": 458.58, "Output": 1.2, "Other": 0.06472}
