"""Per-point height uncertainty (issue 17): the stated 1-sigma against the errors of rendered frames with known truth."""

import dataclasses

import numpy as np
import pytest

import profilometry.extract.uncertainty as U
from profilometry.core.geometry import Camera, Plane, look_at_pose, pixels_to_world_on_plane, project_points
from profilometry.core.rig import Rig
from profilometry.extract.extractor import LineExtractor
from profilometry.extract.triangulate import smooth_resample
from profilometry.extract.uncertainty import (
    Perturbation,
    calibration_perturbations,
    correlation_length,
    height_std_stat,
    height_std_sys,
)
from profilometry.synthetic.laser import GrainTexture, LaserRenderer, wedge_height
from tests.profilometry.conftest import rig_a, rig_b

#: noise levels of the coverage table (README): a clean line and a speckled, noisy one
NOISE = {"low": dict(speckle_contrast=0.3, read_noise=1.0), "high": dict(speckle_contrast=0.7, read_noise=3.0)}
COMMON = dict(speckle_px=1.2, ambient=40.0, ambient_bgr=(0.9, 1.0, 1.15), shot_noise=0.3, jpeg_quality=90)


_rig_a, _rig_b = rig_a, rig_b  # shared with the other extraction tests (tests/profilometry/conftest.py)


def _rig_c():
    """A wider field (300 mm of x on 660x300 px, the extraction benchmark's camera cropped)."""
    rvec, tvec = look_at_pose([150.0, -400.0, 450.0], [150.0, 200.0, 0.0])
    cam = Camera([[1400.0, 0, 330.0], [0, 1400.0, 270.0], [0, 0, 1]], (-0.1, 0.05, 0.0, 0.0, 0.0), rvec, tvec, (660, 300))
    return Rig(cam, Plane([0.0, 1.0, 0.0], 200.0), "red")


#: name -> (rig, dune, x grid, x range rendered)
GEOMETRIES = {
    "a": (_rig_a, wedge_height(35.0, 0.6, front_radius=1.5), np.arange(0.0, 120.01, 0.5), (0.0, 130.0)),
    "b": (_rig_b, wedge_height(30.0, 0.5, front_radius=3.0), np.arange(0.0, 120.01, 0.5), (0.0, 130.0)),
    "c": (_rig_c, wedge_height(60.0, 0.6, front_radius=3.0), np.arange(0.0, 300.01, 0.5), (0.0, 320.0)),
}


def coverage(geometry: str, noise: str, *, frames: int = 4, seed: int = 0) -> tuple[float, float, float]:
    """Fraction of the heights whose error is within the stated 1-sigma and 2-sigma, and the RMS error (mm)."""
    make, dune, x, x_range = GEOMETRIES[geometry]
    rig = make()
    rng = np.random.default_rng(seed)
    r = LaserRenderer(rig.camera, colour=rig.laser_colour, stripe_fwhm_px=4.0, power=180.0)
    tex = GrainTexture(rng, centre=(float(np.mean(x_range)), -300.0), contrast=0.3, extent_mm=650.0)
    ex = LineExtractor(rig, x)
    z = []
    err = []
    for i in range(frames):
        f, truth = r.render(rig.laser_plane, dune, rng=rng, texture=tex, table_angle=0.01 * i, x_range=x_range, **COMMON, **NOISE[noise])
        if i == 0:
            ex.prepare(f)
        h, _, _, stat, sys = ex.measure(f)
        assert np.all(sys[np.isfinite(sys)] == 0)  # an exact rig (no quality): no systematic part
        e = h - truth.height_on_grid(x)
        ok = np.isfinite(e) & np.isfinite(stat)
        assert ok.mean() > 0.8
        z.append(np.abs(e[ok]) / stat[ok])
        err.append(e[ok])
    z = np.concatenate(z)
    return float(np.mean(z <= 1)), float(np.mean(z <= 2)), float(np.sqrt(np.mean(np.concatenate(err) ** 2)))


def test_correlation_length_of_white_and_smoothed_noise():
    rng = np.random.default_rng(1)
    assert abs(correlation_length(rng.normal(size=20000)) - 1.0) < 0.1
    e = np.convolve(rng.normal(size=20000), np.ones(5) / 5, mode="same")
    assert 4.3 < correlation_length(e) < 5.7


def test_stated_sigma_of_a_smoothed_noisy_line_matches_its_scatter_over_seeds():
    """White noise of 0.2 mm on a sloping line: the stated sigma of the smoothed height is its actual scatter (+-30 %;
    the correction for what the fit absorbs, needed for speckle's correlated errors, states white noise ~20 % high)."""
    x = np.arange(0.0, 100.0, 0.5)
    xg = np.arange(20.0, 80.0, 0.5)
    hs, ss = [], []
    for seed in range(60):
        z = 0.3 * x + np.random.default_rng(seed).normal(0.0, 0.2, x.size)
        h, _ = smooth_resample(x, z, xg, window_mm=10.0, degree=1)
        hs.append(h - 0.3 * xg)
        ss.append(height_std_stat(x, z, xg, h, window_mm=10.0, degree=1))
    actual = np.std(np.array(hs), axis=0).mean()
    stated = np.sqrt(np.mean(np.array(ss) ** 2))
    assert 0.9 < stated / actual < 1.3, (stated, actual)
    # and a noisier stretch of line gets a larger sigma
    z = 0.3 * x + np.random.default_rng(0).normal(0.0, np.where(x < 50, 0.1, 0.4))
    h, _ = smooth_resample(x, z, xg, window_mm=10.0, degree=1)
    s = height_std_stat(x, z, xg, h, window_mm=10.0, degree=1)
    assert np.median(s[xg > 60]) > 2.5 * np.median(s[xg < 40])


@pytest.fixture(scope="module")
def table():
    """(geometry, noise) -> (1-sigma coverage, 2-sigma coverage, RMS error): the README's coverage table."""
    return {(g, n): coverage(g, n) for g in sorted(GEOMETRIES) for n in sorted(NOISE)}


@pytest.mark.slow
def test_stated_one_sigma_covers_60_to_76_percent_of_the_errors(table):
    """Three geometries, two noise levels, 4 rendered frames each (1-sigma should hold 68 % of gaussian errors).

    Seed 0 (this test): 60-76 % per cell, 71 % pooled.  Over seeds 0-5 the cells' means are 68-74 % and each cell
    scatters by about +-6 % between seeds (59-81 %; 4 frames of errors correlated along the line), pooled 71 %: the
    76-77 % of geometry c, high noise, is that seed's draw (its mean over the six seeds is 71 %), and a coverage above
    68 % is a sigma on the safe side, not an overstated precision."""
    for cell, (c1, c2, _) in table.items():
        assert 0.58 <= c1 <= 0.78, (cell, c1)  # one cell: 4 frames of errors correlated along the line
        assert c2 >= 0.85, (cell, c2)
    pooled = float(np.mean([c[0] for c in table.values()]))
    assert 0.60 <= pooled <= 0.76, pooled


def test_systematic_sigma_is_the_scatter_of_heights_over_rigs_drawn_from_the_stated_errors():
    """Sheets drawn with offsets of the stated 1-sigma move the extracted heights by the stated h_std_sys."""
    make, dune, x, x_range = GEOMETRIES["a"]
    rig = dataclasses.replace(make(), quality={"laser_plane_error_mm": 0.3})
    rng = np.random.default_rng(3)
    f, _ = LaserRenderer(rig.camera, colour="red", stripe_fwhm_px=4.0, power=180.0).render(rig.laser_plane, dune, rng=rng,
                                                                                          x_range=x_range, **COMMON, **NOISE["low"])
    ex = LineExtractor(rig, x, line_sigma_px=1.7)
    h0, _, _, _, sys = ex.measure(f)
    hs = []
    for d in rng.normal(rig.laser_plane.d, 0.3, 40):
        other = Rig(rig.camera, Plane(rig.laser_plane.normal, d), "red")
        hs.append(LineExtractor(other, x, line_sigma_px=1.7).process(f)[0])
    hs = np.array(hs)
    seen = np.isfinite(hs).sum(axis=0) >= 2  # columns seen in at least two of the rigs (the line's ends may be trimmed)
    actual = np.full(hs.shape[1], np.nan)
    actual[seen] = np.nanstd(hs[:, seen], axis=0)
    ok = np.isfinite(actual) & np.isfinite(sys) & (x > 5) & (x < 110)
    assert np.median(sys[ok]) > 0.05
    assert abs(np.median(sys[ok]) / np.median(actual[ok]) - 1) < 0.25


def test_perturbations_follow_the_quality_figures():
    rig = _rig_a()
    assert calibration_perturbations(rig.camera, rig.laser_plane, {}) == []
    q = {"intrinsics_std": {"fx": 0.5, "fy": 0.5, "cx": 0.3, "cy": 0.3, "k1": 0.001}, "table_rms_px": 0.2, "laser_plane_error_mm": 0.1}
    names = [p.name for p in calibration_perturbations(rig.camera, rig.laser_plane, q, board={"cols": 9, "rows": 6, "square_mm": 25.0},
                                                       centre_xy=(60.0, 200.0))]
    assert names[:5] == ["fx", "fy", "cx", "cy", "k1"] and len([n for n in names if n.startswith("pose_")]) == 6
    assert names[-1] == "sheet_offset"


def test_intrinsics_move_along_the_axes_of_their_covariance():
    """With ``intrinsics_cov`` the intrinsics move along its principal axes: a diagonal covariance gives the marginal
    sigmas' result, and correlated parameters (fx with fy, k1 with k2 and k3) the linear propagation of the whole
    covariance, checked against 300 rigs drawn from it (where moving each parameter alone overstates the error)."""
    rig = _rig_a()
    board, centre = {"cols": 9, "rows": 6, "square_mm": 25.0}, (60.0, 200.0)
    names = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
    sd = np.array([0.8, 0.8, 0.6, 0.6, 0.004, 0.01, 2e-4, 2e-4, 0.008])
    corr = np.eye(9)
    for (i, j), r in {(0, 1): 0.95, (4, 5): -0.95, (4, 8): 0.85, (5, 8): -0.9}.items():  # fx-fy dominate on this rig
        corr[i, j] = corr[j, i] = r
    cov = corr * np.outer(sd, sd)
    x = np.linspace(10.0, 110.0, 60)
    P = np.column_stack([x, np.full_like(x, 200.0), 30.0 - 0.25 * x])
    grid = np.linspace(12.0, 108.0, 40)

    def stated(q):
        return height_std_sys(rig.camera, rig.laser_plane, P, grid, calibration_perturbations(rig.camera, rig.laser_plane, q, board=board,
                                                                                                centre_xy=centre))

    marginal = stated({"intrinsics_std": dict(zip(names, sd))})
    diagonal = stated({"intrinsics_cov": np.diag(sd**2).tolist()})
    np.testing.assert_allclose(diagonal, marginal, rtol=1e-6)
    full = stated({"intrinsics_cov": cov.tolist()})
    assert np.median(full) < 0.5 * np.median(marginal)  # measured 0.25: the correlated parameters' effects largely cancel
    # against rigs drawn from the covariance (each with the pose re-solved, as a calibration would)
    rng = np.random.default_rng(5)
    L = np.linalg.cholesky(cov)
    moves = [Perturbation("draw", *_drawn_rig(rig, L @ rng.standard_normal(9), board, centre)) for _ in range(300)]
    Q0 = np.interp(grid, P[:, 0], P[:, 2])
    uv = project_points(rig.camera, P)
    dh = []
    for m in moves:
        Q = pixels_to_world_on_plane(m.camera, uv, m.sheet)
        o = np.argsort(Q[:, 0])
        dh.append(np.interp(grid, Q[o, 0], Q[o, 2]) - Q0)
    actual = np.std(np.array(dh), axis=0)
    assert abs(np.median(full) / np.median(actual) - 1) < 0.1  # measured 1.03
    assert calibration_perturbations(rig.camera, rig.laser_plane, {"intrinsics_cov": [[1.0, 2.0], [2.0, 1.0]]}) == []  # not 9 x 9


def _drawn_rig(rig, move, board, centre):
    """The rig with intrinsics moved by ``move`` (fx fy cx cy k1 k2 p1 p2 k3) and the pose re-solved from the table board."""
    K = np.asarray(rig.camera.camera_matrix, float).copy()
    D = np.zeros(5)
    D[: len(np.ravel(rig.camera.dist_coeffs))] = np.ravel(rig.camera.dist_coeffs)[:5]
    K[(0, 1, 0, 1), (0, 1, 2, 2)] += move[:4]
    D += move[4:]
    rvec, tvec = U._resolve_pose(rig.camera, K, D, U._table_corners(board, centre))
    return U._with_camera(rig.camera, K=K, dist=D, rvec=rvec, tvec=tvec), rig.laser_plane


if __name__ == "__main__":  # the README's coverage table: python tests/profilometry/test_uncertainty.py
    print("| geometry | noise | 1σ coverage | 2σ coverage | RMS error (mm) |\n|---|---|---|---|---|")
    for g in sorted(GEOMETRIES):
        for n in sorted(NOISE):
            c1, c2, rms = coverage(g, n)
            print(f"| {g} | {n} | {100 * c1:.0f} % | {100 * c2:.0f} % | {rms:.3f} |")
