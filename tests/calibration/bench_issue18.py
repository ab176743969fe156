"""The measurements behind issue 18's figures, as a script (not collected by pytest).

    python -m tests.calibration.bench_issue18 detect 640|1600 [SEED]   # detections: ours, plain OpenCV, SB
    python -m tests.calibration.bench_issue18 reject                   # seconds to reject board-less 1600x1200 views
    python -m tests.calibration.bench_issue18 outliers                 # views dropped by the old and the new rule
    python -m tests.calibration.bench_issue18 sheetcv lab|webcam SEED0 SEED1   # cross-validated vs true sheet error
    python -m tests.calibration.bench_issue18 sysval lab|webcam SEED0 SEED1    # stated h_std_sys vs the heights' true calibration error

All on rendered sets (profilometry.synthetic.boards), on whatever CPU runs it.
"""

import logging
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from calibration import calibrate
from calibration.corners import find_board
from calibration.driver import expand_paths
from calibration.intrinsics import calibrate_intrinsics
from calibration.sheet import plane_distance_on
from profilometry.core.geometry import pixels_to_world_on_plane, project_points
from profilometry.extract.uncertainty import calibration_perturbations, height_std_sys
from profilometry.synthetic import boards as B
from tests.calibration.conftest import BOARD, CHARUCO, RIGS, big_rig, hard_views, plain_opencv, plain_sb, rms_any_order, webcam_rig


def detect(size: str, seed: int = 1) -> None:
    cam = big_rig()[0] if size == "1600" else webcam_rig()[0]
    views = hard_views(cam, BOARD, 16, np.random.default_rng(seed))
    rows = {"ours": [], "plain findChessboardCorners+cornerSubPix": [], "findChessboardCornersSB": []}
    for img, truth, _ in views:
        t = time.perf_counter()
        v = find_board(img, BOARD)
        dt = time.perf_counter() - t
        rows["ours"].append((None if v is None else float(np.sqrt(np.mean(np.sum((v.corners - truth) ** 2, axis=1)))), dt))
        t = time.perf_counter()
        p = plain_opencv(img, BOARD)
        rows["plain findChessboardCorners+cornerSubPix"].append((None if p is None else rms_any_order(p, truth, BOARD), time.perf_counter() - t))
        t = time.perf_counter()
        s = plain_sb(img, BOARD)
        rows["findChessboardCornersSB"].append((None if s is None else rms_any_order(s, truth, BOARD), time.perf_counter() - t))
    print(f"{cam.width}x{cam.height}, 16 views (blur, glare on every other view, uneven light, JPEG 60-95), seed {seed}")
    for name, r in rows.items():
        errs = [e for e, _ in r if e is not None]
        print(f"  {name}: found {len(errs)}, right within 1 px {sum(e < 1 for e in errs)}, within 0.5 px {sum(e < 0.5 for e in errs)}, "
              f"median error {np.median(errs) if errs else float('nan'):.3f} px, {sum(t for _, t in r):.1f} s in all")


def reject() -> None:
    cam, sheet = big_rig()
    rng = np.random.default_rng(2)
    for kind in ("held-up", "table", "table-laser"):
        img = B.render_board_image(cam, None, scene=B.Scene(table=kind != "held-up", uneven=0.4), sheet=sheet if kind == "table-laser" else None,
                                   supersample=1, rng=rng, read_noise=2.0, shot_noise=0.4, jpeg_quality=85)
        for board in (BOARD, CHARUCO):
            t = time.perf_counter()
            assert find_board(img, board) is None
            ours = time.perf_counter() - t
            extra = ""
            if board is BOARD:
                t = time.perf_counter()
                plain_opencv(img, board)
                extra = f", plain findChessboardCorners {time.perf_counter() - t:.2f} s"
            print(f"1600x1200 {kind}, {type(board).__name__}: rejected in {ours:.3f} s{extra}")


def outliers() -> None:
    for name in ("lab", "webcam"):
        spec = RIGS[name]
        cam, _ = spec["rig"]()
        rng = np.random.default_rng(20261213 + len(name))
        kw = dict(spec["kw"])
        scene = kw.pop("scene", B.Scene())
        poses = B.random_board_poses(cam, BOARD, 16, rng, max_tilt_deg=55.0, min_tilt_deg=20.0)
        sets = {
            "clean": [find_board(B.render_board_image(cam, BOARD, rv, tv, supersample=4, rng=rng, scene=replace(scene, table=False), **kw), BOARD)
                      for rv, tv in poses],
            "photograph-like": [find_board(img, BOARD) for img, _, _ in hard_views(cam, BOARD, 16, np.random.default_rng(1))],
        }
        for what, views in sets.items():
            views = [v for v in views if v is not None]
            obj, img = [v.object_points(BOARD) for v in views], [v.corners for v in views]
            old = calibrate_intrinsics(obj, img, cam.image_size, outlier_floor_px=0.0)
            new = calibrate_intrinsics(obj, img, cam.image_size)
            print(f"{name} {what}: {len(views)} views; relative rule drops {len(old.dropped)} (fit {old.rms:.3f} px), "
                  f"with the 0.3 px floor {len(new.dropped)} (fit {new.rms:.3f} px)")
            for i, why in new.drop_reasons.items():
                print(f"    view {i}: {why}")


def _calibrated(name: str, seed: int):
    """Render one calibration set of rig ``name`` (in a temporary folder) and calibrate it: (report, true camera, true sheet)."""
    spec = RIGS[name]
    cam, sheet = spec["rig"]()
    d = Path(tempfile.mkdtemp())
    try:
        truth = B.render_calibration_set(
            d, cam, sheet, BOARD, origin_xy=spec["origin"], yaw_deg=spec["yaw"], laser_colour=spec["colour"], n_intrinsics=16, n_laser=6,
            rng=np.random.default_rng(seed), intrinsics_kw=dict(max_tilt_deg=55.0, min_tilt_deg=20.0), laser_kw=dict(height_range_mm=(5.0, 110.0)),
            supersample=4, reference=True, **spec["kw"],
        )
        rep = calibrate(
            board=BOARD, intrinsics=expand_paths([str(d / "intrinsics" / "*.png")], "x"), table=d / "table.png", origin_xy=truth["origin_xy"],
            yaw_deg=truth["yaw_deg"], laser_on=expand_paths([str(d / "laser" / "*_on.png")], "x"),
            laser_off=expand_paths([str(d / "laser" / "*_off.png")], "x"), laser_colour=truth["laser_colour"], reference=d / "reference.png",
        )
    finally:
        shutil.rmtree(d)
    return rep, cam, sheet


def sheetcv(name: str, seed0: int, seed1: int) -> None:
    logging.disable(logging.WARNING)
    ratios = []
    for seed in range(seed0, seed1):
        rep, _, sheet = _calibrated(name, seed)
        q = rep.rig.quality
        true = float(np.sqrt(np.mean(plane_distance_on(rep.sheet_cv.region, rep.rig.laser_plane, sheet) ** 2)))
        r = q["laser_plane_error_mm"] / true
        ratios.append(r)
        print(f"{name} seed {seed}: {q['laser_poses']} poses, cross-validated {q['laser_plane_error_mm']:.4f} mm, true {true:.4f} mm, "
              f"ratio {r:.2f}; leave-one-out {q['laser_plane_cv_mm']:.3f} mm; table line {q['table_line_offset_mm']:+.3f} mm; "
              f"dropped {len(q['intrinsics_dropped'])}; verdict {q['verdict']}", flush=True)
    if ratios:
        print(f"geometric mean of the ratios {np.exp(np.mean(np.log(ratios))):.2f}; within 2x: {sum(0.5 <= r <= 2 for r in ratios)} of {len(ratios)}")


def sysval(name: str, seed0: int, seed1: int) -> None:
    """Issue 17: the stated systematic 1-sigma of h (extract.uncertainty) against the heights' true error from the calibration.

    For each rendered and calibrated set, flat lines at heights 0, 15, 30 and 45 mm on the true sheet are
    seen by the true camera and triangulated with the calibrated rig: the height error at each pixel is the
    calibration's alone (no line noise).  Their RMS per set is compared with the RMS stated ``h_std_sys``.
    """
    logging.disable(logging.WARNING)
    ratios, hits = [], []
    for seed in range(seed0, seed1):
        rep, cam, sheet = _calibrated(name, seed)
        rig = rep.rig
        region = rep.sheet_cv.region
        x = np.linspace(np.percentile(region[:, 0], 10), np.percentile(region[:, 0], 90), 121)
        n = sheet.normal
        errs, sigmas = [], []
        for z in (0.0, 15.0, 30.0, 45.0):
            y = (sheet.d - n[0] * x - n[2] * z) / n[1]
            P = np.column_stack([x, y, np.full_like(x, z)])
            uv = project_points(cam, P)
            Q = pixels_to_world_on_plane(rig.camera, uv, rig.laser_plane)
            err = Q[:, 2] - z
            board = {"cols": rig.board.cols, "rows": rig.board.rows, "square_mm": rig.board.square_mm}
            pert = calibration_perturbations(rig.camera, rig.laser_plane, rig.quality, board=board,
                                             centre_xy=(float(np.mean(x)), float(np.mean(y))))
            order = np.argsort(Q[:, 0])
            grid = np.linspace(Q[:, 0].min() + 2, Q[:, 0].max() - 2, 80)
            sig = height_std_sys(rig.camera, rig.laser_plane, Q[order], grid, pert)
            errs.append(np.interp(grid, Q[order, 0], err[order]))
            sigmas.append(sig)
        e, s = np.concatenate(errs), np.concatenate(sigmas)
        r = float(np.sqrt(np.mean(e**2)) / np.sqrt(np.mean(s**2)))
        ratios.append(r)
        hits.append(float(np.mean(np.abs(e) <= s)))
        print(f"{name} seed {seed}: true RMS {np.sqrt(np.mean(e**2)):.4f} mm, stated sys RMS {np.sqrt(np.mean(s**2)):.4f} mm, "
              f"ratio {r:.2f}, within 1 sigma {hits[-1]:.0%}", flush=True)
    if ratios:
        pooled = float(np.sqrt(np.mean(np.square(ratios))))
        print(f"{name}: RMS of the ratios {pooled:.2f} (1 = honest), geometric mean {np.exp(np.mean(np.log(ratios))):.2f}, "
              f"points within 1 sigma {np.mean(hits):.0%}, sets within 2x {sum(0.5 <= r <= 2 for r in ratios)} of {len(ratios)}")


if __name__ == "__main__":
    cmd, *rest = sys.argv[1:] or ["detect"]
    if cmd == "detect":
        detect(rest[0] if rest else "640", int(rest[1]) if len(rest) > 1 else 1)
    elif cmd == "reject":
        reject()
    elif cmd == "outliers":
        outliers()
    elif cmd == "sheetcv":
        sheetcv(rest[0], int(rest[1]), int(rest[2]))
    elif cmd == "sysval":
        sysval(rest[0], int(rest[1]), int(rest[2]))
    else:
        raise SystemExit(__doc__)
