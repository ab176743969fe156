"""Issue 18, points 1 and 3: detection on photograph-like renders against plain OpenCV; fast rejection; ChArUco.

A view counts as found right when its corners lie within 1 px RMS of the truth
(worse is a misdetection: plain OpenCV's cornerSubPix runs off blurred corners
by 1-8 px).  The figures measured on these seeds are in the tests' comments.
"""

import time

import numpy as np
import pytest

from calibration.corners import find_board, find_corners
from profilometry.synthetic import boards as B
from tests.calibration.conftest import BOARD, CHARUCO, big_rig, hard_views, lab_rig, plain_opencv, plain_sb, rms_any_order, webcam_rig


def _compare(views):
    ours, plain, sb = [], [], []
    for img, truth, _partial in views:
        v = find_board(img, BOARD)
        ours.append(None if v is None else float(np.sqrt(np.mean(np.sum((v.corners - truth) ** 2, axis=1)))))
        p = plain_opencv(img, BOARD)
        plain.append(None if p is None else rms_any_order(p, truth, BOARD))
        s = plain_sb(img, BOARD)
        sb.append(None if s is None else rms_any_order(s, truth, BOARD))
    return ours, plain, sb


def _correct(errs, tol=1.0):
    """Views whose corners were found right: within ``tol`` px RMS of the truth (worse is a misdetection)."""
    return sum(e is not None and e < tol for e in errs)


@pytest.mark.parametrize("rig", ["webcam", "lab"])
def test_detection_at_least_plain_opencv_640(rig):
    """Every view plain OpenCV gets right, we get right; and ours are never wrong when found."""
    cam, _ = {"webcam": webcam_rig, "lab": lab_rig}[rig]()
    views = hard_views(cam, BOARD, 12, np.random.default_rng(1 if rig == "webcam" else 7))
    ours, plain, sb = _compare(views)
    for o, p, s in zip(ours, plain, sb):
        if (p is not None and p < 1.0) or (s is not None and s < 1.0):
            assert o is not None and o < max(0.6, 1.5 * min(e for e in (p, s) if e is not None))
    assert _correct(ours) >= max(_correct(plain), _correct(sb))
    assert all(o < 1.0 for o in ours if o is not None)  # found means right: no view with wrong corners
    assert np.median([o for o in ours if o is not None]) < 0.08


@pytest.mark.slow
def test_detection_at_least_plain_opencv_1600():
    cam, _ = big_rig()
    views = hard_views(cam, BOARD, 16, np.random.default_rng(1))
    ours, plain, sb = _compare(views)
    n_ours, n_plain, n_sb = _correct(ours), _correct(plain), _correct(sb)
    # measured: 15, 13, 12 of 16 (16, 14, 14 found)
    assert n_ours >= max(n_plain, n_sb) and n_ours >= 14
    assert sum(o is not None for o in ours) >= sum(p is not None for p in plain)
    assert all(o < 1.0 for o in ours if o is not None)


def test_boards_partly_out_of_view_are_rejected_not_misread():
    """A chessboard cut by the image border cannot be ordered: no corners (never wrong ones)."""
    cam, _ = webcam_rig()
    views = hard_views(cam, BOARD, 0, np.random.default_rng(3), partial=6, max_blur=1.0)
    for img, _truth, _ in views:
        assert find_board(img, BOARD) is None


def _best_of(fn, n=2):
    best = np.inf
    for _ in range(n):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, best


@pytest.mark.parametrize("kind", ["held-up", "table", "table-laser"])
def test_no_board_rejected_in_under_a_second_at_1600(kind):
    """Measured: 0.06-0.25 s (plain findChessboardCorners: 10-12 s on the same images)."""
    cam, sheet = big_rig()
    rng = np.random.default_rng(2)
    scene = B.Scene(table=kind != "held-up", uneven=0.4)
    img = B.render_board_image(cam, None, scene=scene, sheet=sheet if kind == "table-laser" else None, supersample=1, rng=rng, read_noise=2.0,
                               shot_noise=0.4, jpeg_quality=85)
    assert img.shape[:2] == (1200, 1600)
    for board in (BOARD, CHARUCO):
        out, dt = _best_of(lambda b=board: find_board(img, b))
        assert out is None and dt < 1.0, (board, dt)


def test_charuco_whole_and_partial_views_640():
    """Partial ChArUco boards near the image corners give correctly numbered corners (docs/spec.md §2 order via ids)."""
    cam, _ = webcam_rig()
    views = hard_views(cam, CHARUCO, 6, np.random.default_rng(4), partial=8, fill=(0.45, 0.85), max_blur=1.2)
    found_partial = 0
    for img, truth, partial in views:
        v = find_board(img, CHARUCO)
        if v is None:
            continue
        err = np.linalg.norm(v.corners - truth[v.ids], axis=1)
        assert err.max() < 0.5 and np.sqrt(np.mean(err**2)) < 0.15
        assert np.all(np.diff(v.ids) > 0) and len(v.ids) >= 8
        if partial:
            assert not v.complete(CHARUCO)
            found_partial += 1
        else:
            assert len(v.ids) >= 30
    assert found_partial >= 6


@pytest.mark.slow
def test_charuco_partial_views_1600():
    cam, _ = big_rig()
    views = hard_views(cam, CHARUCO, 2, np.random.default_rng(5), partial=8, fill=(0.35, 0.8), max_blur=1.5, supersample=2)
    found = 0
    for img, truth, partial in views:
        v = find_board(img, CHARUCO)
        if v is None:
            continue
        err = np.linalg.norm(v.corners - truth[v.ids], axis=1)
        # blur up to 3.75 px here; measured: max 0.66 px (a partial view in glare), RMS 0.03-0.23 px
        assert err.max() < 0.8 and np.sqrt(np.mean(err**2)) < 0.3
        found += partial
    assert found >= 6


def test_find_corners_whole_boards_only():
    """``find_corners`` keeps its contract: all corners in canonical order, or None."""
    cam, _ = webcam_rig()
    rv, tv = B.random_board_poses(cam, CHARUCO, 1, np.random.default_rng(6), fill=(0.5, 0.7))[0]
    img = B.render_board_image(cam, CHARUCO, rv, tv, scene=B.Scene(table=False), supersample=3)
    c = find_corners(img, CHARUCO)
    truth = B.project_board_corners(cam, CHARUCO, rv, tv)
    assert c is not None and c.shape == (54, 2) and np.abs(c - truth).max() < 0.1
    pv = B.partial_board_poses(cam, CHARUCO, 1, np.random.default_rng(6))[0]
    part = B.render_board_image(cam, CHARUCO, *pv, scene=B.Scene(table=False), supersample=3)
    assert find_board(part, CHARUCO) is not None and find_corners(part, CHARUCO) is None
