"""The per-frame shortcuts of the extractor (issue 31) against the exact computations they replace."""

import dataclasses

import numpy as np
from scipy import ndimage

from profilometry.app.cli import main
from profilometry.extract._filters import running_max, running_mean, running_median
from profilometry.extract.extractor import LineExtractor
from profilometry.extract.triangulate import smooth_resample
from profilometry.extract.uncertainty import height_std_sys
from profilometry.io.profiles import read_profiles
from profilometry.io.rig import save_rig
from profilometry.synthetic.laser import write_video
from tests.profilometry.conftest import rig_a, rig_b
from tests.profilometry.test_extract import X_GRID, _render

#: a calibration's quality figures (rig.json): every kind of perturbation, intrinsics each moved alone
QUALITY = {"intrinsics_std": {"fx": 0.8, "fy": 0.8, "cx": 0.6, "cy": 0.6, "k1": 0.004, "k2": 0.01, "p1": 2e-4, "p2": 2e-4, "k3": 0.008},
           "table_rms_px": 0.2, "laser_plane_error_mm": 0.1}


def test_systematic_sigma_from_the_map_is_the_per_frame_computation():
    """On rendered frames of two rigs (the second's line runs down the image), with a traverse offset: the systematic
    1-sigma from the rig's precomputed map is the exact re-triangulation of the frame's line (rtol 1e-2; measured 3e-5)."""
    for make in (rig_a, rig_b):
        rig = dataclasses.replace(make(), quality=QUALITY)
        frames, _ = _render(rig, 2, 5, dropouts=[(75.0, 95.0)], blade_height=60.0)
        ex = LineExtractor(rig, X_GRID)
        ex.prepare(frames[0])
        for frame, offset in zip(frames, (0.0, 1.5)):
            h, _, _, _, fast = ex.measure(frame, offset)
            P = ex.drop_blade_points(ex.line_points(frame, offset)[0], offset)
            exact = height_std_sys(ex.camera, rig.laser_plane, P, X_GRID, ex._moved[1])
            exact = np.where(np.isfinite(h), exact, np.nan)
            ok = np.isfinite(exact)
            assert ok.mean() > 0.7 and np.array_equal(ok, np.isfinite(fast))
            assert np.median(exact[ok]) > 0.05  # a sigma worth comparing
            np.testing.assert_allclose(fast[ok], exact[ok], rtol=1e-2)


def test_runs_between_holes_are_smoothed_each_on_its_own_in_one_pass():
    """smooth_resample smooths all the runs of points between holes in the same array operations: each run's heights
    are those of the run smoothed alone (straight lines and parabolas, a kink in one run, a run too short to fit; the
    outlier test, made over all the points, off)."""
    rng = np.random.default_rng(4)
    x = np.arange(0.0, 200.0, 0.19)
    z = np.where(x < 60, 20.0 + 0.5 * x, 50.0 - 0.4 * (x - 60)) + 0.02 * (x - 120) ** 2 * (x > 120) + rng.normal(0, 0.3, x.size)
    keep = ~(((x > 90) & (x < 100)) | ((x > 150) & (x < 152)) | ((x > 152.6) & (x < 160)))  # 3 holes, a 3-point run
    x, z = x[keep], z[keep]
    xg = np.arange(0.0, 200.01, 0.5)
    for window, degree in ((10.0, 1), (32.0, 2), (20.0, 2)):
        whole, _ = smooth_resample(x, z, xg, window_mm=window, degree=degree, outlier_mad=0.0, max_gap_mm=2.0)
        for lo, hi in ((0.0, 90.0), (100.0, 150.0), (160.0, 200.0)):  # the runs of 3 or more points
            part = (x >= lo) & (x <= hi)
            on = (xg > lo + 1) & (xg < hi - 1)
            alone, _ = smooth_resample(x[part], z[part], xg, window_mm=window, degree=degree, outlier_mad=0.0, max_gap_mm=2.0)
            np.testing.assert_allclose(whole[on], alone[on], rtol=0, atol=1e-9)
        assert np.isfinite(whole[(xg > 10) & (xg < 85)]).all() and np.isnan(whole[(xg > 92) & (xg < 98)]).all()


def test_extract_profile_prints_a_profile_of_one_frame(tmp_path, capsys):
    """``profilometry extract --profile``: the profile of one frame (cProfile, top entries) on stderr, --quiet or not."""
    rig = rig_a()
    frames, _ = _render(rig, 2, 3)
    video = write_video(tmp_path / "run.avi", frames, fps=20.0)
    assert main(["extract", str(video), "--rig", str(save_rig(rig, tmp_path / "rig.json")), "-o", str(tmp_path / "p.h5"),
                 "--x-range", "0,120", "--profile", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "profile of one frame" in err and "ms of CPU per frame" in err
    assert "cumulative" in err and "process_frame" in err
    assert read_profiles(tmp_path / "p.h5").h.shape[0] == 2


def test_running_filters_are_scipy_ndimage_s():
    """The extractor's 1-D running median, maximum and mean (no SciPy import at start-up) are ndimage's, mode nearest."""
    rng = np.random.default_rng(0)
    for n in (1, 2, 7, 100, 1601):
        a = rng.normal(size=n)
        for size in (1, 3, 5, 21, 31):
            np.testing.assert_array_equal(running_median(a, size), ndimage.median_filter(a, size=size, mode="nearest"))
        for size in (1, 2, 3, 4, 33, 64):
            np.testing.assert_array_equal(running_max(a, size), ndimage.maximum_filter1d(a, size, mode="nearest"))
            np.testing.assert_allclose(running_mean(a, size), ndimage.uniform_filter1d(a, size, mode="nearest"), rtol=0, atol=1e-12)
