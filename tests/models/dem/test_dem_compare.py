"""The experiment against the DEM at its Froude number: DEM master curves interpolated between runs."""

import re

import numpy as np
import pytest

from profilometry.analysis.compare import dem_curves, dem_slot_size, interpolate_by_froude
from profilometry.core.measures import reached_steady
from profilometry.core.scales import froude_number
from profilometry.io.dem import load_bundled


def _run(name, fr, H, slope):
    s = np.round(np.arange(0.0, 6.0 + 1e-9, 0.05), 10)
    f = np.where(s < 1.0 / slope, 1.0 - slope * s, np.nan)  # a straight wedge of tip 1/slope
    return {"name": name, "froude": fr, "H": H, "s": s, "h_over_H": f}


def test_interpolation_at_the_middle_froude_number_gives_the_middle_curve():
    lo, hi = _run("a", 0.2, 20.0, 0.5), _run("b", 0.4, 40.0, 0.25)  # tips at s = 2 and 4
    it = interpolate_by_froude(0.3, [hi, lo])
    assert it["inside"] and it["weights"] == pytest.approx({"a": 0.5, "b": 0.5})
    s = it["s"]
    m = s < 2.0
    np.testing.assert_allclose(it["h_over_H"][m], 1.0 - 0.375 * s[m], atol=1e-12)  # mean of the two lines
    beyond = (s > 2.0) & (s < 4.0)  # the shorter curve counts as 0 beyond its tip
    np.testing.assert_allclose(it["h_over_H"][beyond], 0.5 * (1.0 - 0.25 * s[beyond]), atol=1e-12)
    assert np.isnan(it["h_over_H"][s > 4.0]).all()
    assert it["H"] == pytest.approx(30.0) and it["H_grains"] == pytest.approx(15.0)
    # a quarter of the way: weights 3/4, 1/4 (not the nearest run)
    q = interpolate_by_froude(0.25, [lo, hi])
    assert q["weights"] == pytest.approx({"a": 0.75, "b": 0.25})
    assert q["h_over_H"][10] == pytest.approx(0.75 * lo["h_over_H"][10] + 0.25 * hi["h_over_H"][10])


def test_no_extrapolation_outside_the_runs_range():
    lo, hi = _run("a", 0.2, 20.0, 0.5), _run("b", 0.4, 40.0, 0.25)
    out = interpolate_by_froude(0.9, [lo, hi])
    assert not out["inside"] and out["weights"] == {"b": 1.0} and out["froude"] == 0.4
    np.testing.assert_allclose(out["h_over_H"][:40], hi["h_over_H"][:40])
    assert interpolate_by_froude(float("nan"), [lo, hi]) is None


def test_compare_uses_the_bundled_runs_interpolated_at_the_experiments_froude_number():
    runs = [r for r in load_bundled() if r["layer"]]
    frs = sorted(r["froude"] for r in runs)
    target = 0.5 * (frs[0] + frs[1])
    curves = dem_curves(load_bundled(), froude=target)
    used = [c for c in curves if c.nearest]
    assert len(used) == 1 and used[0].froude == pytest.approx(target)
    assert "interpolated" in used[0].label and "grains" in used[0].label
    assert np.isfinite(used[0].H_grains) and 3 < used[0].H_grains < 60
    # the bundled Froude numbers are froude_number's of the file's speed and depth
    for r in runs:
        assert r["froude"] == pytest.approx(froude_number(r["speed"], r["H"], layer=float(r["attrs"]["h_layer"]), g=1.0))


def test_a_froude_number_between_the_paper_size_runs_is_compared_with_them():
    """Between the bundled paper-size runs (150 DELTA: |U_b| = 1 and 2 with the layer) the comparison interpolates
    between those, not between the reduced 60 DELTA slot's; elsewhere the slot with the most runs."""
    runs = load_bundled()
    paper = sorted(r["froude"] for r in runs if r["layer"] and r["slot_nx"] == 150)
    assert len(paper) >= 2
    mid = 0.5 * (paper[0] + paper[1])
    assert dem_slot_size(runs, mid) == 150
    used = [c for c in dem_curves(load_bundled(), froude=mid) if c.nearest][0]
    assert used.froude == pytest.approx(mid) and "paper_layer_U" in used.label
    assert 20 < used.H_grains < 35  # the paper's wedges: about 30 grains deep (the reduced slot's: 13-15)
    reduced = sum(r["layer"] and r["slot_nx"] == 60 for r in runs)
    assert dem_slot_size(runs, 0.01) == (60 if reduced > len(paper) else 150)  # below every run: the most runs
    assert dem_slot_size(runs, None) == dem_slot_size(runs, 0.01)


def test_runs_without_the_layer_are_interpolated_at_the_froude_number_too():
    """The paper-size runs without the layer (|U_b| = 1 and 2) give one curve at the experiment's Fr, like the layer's;
    the gap is measured against the layer's curve."""
    runs = load_bundled()
    paper = sorted(r["froude"] for r in runs if not r["layer"] and r["slot_nx"] == 150)
    assert len(paper) >= 2
    mid = 0.5 * (paper[0] + paper[1])
    assert dem_slot_size(runs, mid, layer=False) == 150
    curves = dem_curves(load_bundled(), froude=mid)
    bare = [c for c in curves if not c.layer]
    assert len(bare) == 1 and bare[0].froude == pytest.approx(mid) and not bare[0].nearest
    assert "interpolated" in bare[0].label and "paper_nolayer_U" in bare[0].label
    assert 20 < bare[0].H_grains < 40
    assert sum(c.nearest for c in curves) == 1 and [c for c in curves if c.nearest][0].layer


def test_the_paper_size_runs_with_the_layer_put_fr_near_0_3_at_speed_3():
    """The paper (section 4.3.1): the wedge collapses "for Fr < 0.3 (|U_b| < 3)".  With its local Froude number
    (section 4.1: the depth above the plane, H + b) the bundled paper-size runs with the layer, interpolated
    linearly in |U_b|, put Fr = 0.34 at |U_b| = 3 (0.40 on the depth above the layer alone)."""
    runs = sorted((r for r in load_bundled() if r["layer"] and r["slot_nx"] == 150), key=lambda r: r["speed"])
    u = np.array([r["speed"] for r in runs])
    fr = np.array([r["froude"] for r in runs])
    assert u.min() < 3.0 < u.max() and np.all(np.diff(fr) > 0)
    fr3 = float(np.interp(3.0, u, fr))
    assert fr3 == pytest.approx(0.3, abs=0.05)
    assert 2.5 < float(np.interp(0.3, fr, u)) <= 3.0
    # the depth above the layer alone (the old axis) puts it at 0.40, outside that band
    old = np.array([froude_number(r["speed"], r["H"], layer=0.0, g=1.0) for r in runs])
    assert float(np.interp(3.0, u, old)) > 0.37


def test_runs_that_never_reached_a_steady_window_are_not_compared_with():
    """Issue 28: the reduced slot's |U_b| = 0.5 and 2 with the layer never found a steady window in M_w(t)
    (0.41 and 1.40 passes); no comparison, at any Froude number, interpolates with them or falls back on them."""
    runs = load_bundled()
    unsteady = {r["name"] for r in runs if not reached_steady(r["attrs"])}
    assert {"layer_U0.5", "layer_U2"} <= unsteady and "paper_layer_U0.5" not in unsteady
    for fr in np.linspace(0.02, 0.8, 40):
        for c in dem_curves(load_bundled(), froude=float(fr)):
            used = set(re.findall(r"(?:×|nearest run )([\w.]+)", c.label))
            assert used and not used & unsteady, (fr, c.label)
    # at the experiment's highest Froude numbers the reduced slot's steady runs (U = 1 and 3.5) are interpolated
    high = next(c for c in dem_curves(load_bundled(), froude=0.45) if c.layer)
    assert "layer_U3.5" in high.label and "×layer_U2" not in high.label


def test_reached_steady_reads_the_files_steady_window():
    assert reached_steady({"steady_from_data": True, "steady_window_passes": 1.1})
    assert not reached_steady({"steady_from_data": False, "steady_window_passes": 0.0})
    assert not reached_steady({})  # a file that does not say is not steady
    assert not reached_steady({"steady_from_data": True, "steady_window_passes": "n/a"})
