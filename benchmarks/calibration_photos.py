"""Issue 25 (calibration on the photographs labs take): rendered photo sets through ``calibrate`` with only the board given.

Each set (:func:`profilometry.synthetic.boards.render_photo_set`): a chessboard
with odd x odd squares (8x6 inner corners, so the table board's corner 0 is
stated with ``corner0``), whole and partly visible intrinsics views, laser
poses whose line runs off the paper, two whose line runs on the printed
margin only, and one pose displaced by 3 cm.  Measured: the fraction of the
intrinsics views kept; the focal length and principal point against a plain
OpenCV solve (``findChessboardCorners`` + ``cornerSubPix`` +
``calibrateCamera``) on the same image files, and against the truth; the
sheet's angle and offset from the true sheet; the RMS distance of held-out
laser poses' triangulated points from their true boards; the laser poses used
and dropped; the verdict.

Usage::

    python benchmarks/calibration_photos.py [--sets webcam,1280] [--seed 25] [--out DIR]
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from calibration.driver import calibrate, expand_paths
from calibration.sheet import board_region_mask, laser_points_on_board, laser_signal, line_centres, plane_distance_on
from profilometry.core.geometry import Camera, Plane, look_at_pose, pixels_to_world_on_plane, rotation_matrix
from profilometry.core.rig import Board
from profilometry.synthetic import boards as B

BOARD = Board(8, 6, 20.0)


def webcam():
    """640x480 webcam: strong distortion (the renderer's example)."""
    return B.example_camera("webcam")


def cam1280():
    """1280x1024 machine-vision camera, mild barrel distortion."""
    K = np.array([[1480.0, 0, 641.7], [0, 1482.0, 509.3], [0, 0, 1]])
    dist = np.array([-0.10, 0.08, 3e-4, -2e-4, -0.02])
    rvec, tvec = look_at_pose([60.0, -130.0, 640.0], [150.0, 185.0, 0.0])
    a = np.deg2rad(8.0)
    sheet = Plane.from_point_normal([150.0, 180.0, 0.0], [0.03, np.cos(a), np.sin(a)]).oriented(1)
    return Camera(K, dist, rvec, tvec, (1280, 1024)), sheet


SETS = {
    "webcam": dict(rig=webcam, colour="green", origin=(30.0, 140.0), kw=dict(read_noise=2.5, shot_noise=0.4, jpeg_quality=85,
                                                                                scene=B.Scene(uneven=0.3))),
    "1280": dict(rig=cam1280, colour="red", origin=(40.0, 150.0), kw=dict(read_noise=2.0, shot_noise=0.3)),
}


def render(name: str, folder: Path, seed: int):
    spec = SETS[name]
    cam, sheet = spec["rig"]()
    rng = np.random.default_rng(seed)
    truth = B.render_photo_set(folder, cam, sheet, BOARD, rng=rng, origin_xy=spec["origin"], laser_colour=spec["colour"], n_intrinsics=12,
                               n_partial=4, n_laser=5, n_margin=2, displaced_mm=30.0, supersample=2,
                               intrinsics_kw=dict(max_tilt_deg=55.0, min_tilt_deg=20.0), laser_kw=dict(height_range_mm=(5.0, 100.0)),
                               **spec["kw"])
    # held-out laser poses, never calibrated with
    held = B.random_laser_poses(cam, BOARD, sheet, 3, rng, margin_mm=BOARD.square_mm, height_range_mm=(5.0, 100.0))
    for k, (rv, tv) in enumerate(held):
        for on in (True, False):
            img = B.render_board_image(cam, BOARD, rv, tv, sheet=sheet if on else None, laser_colour=spec["colour"], rng=rng,
                                       margin_mm=BOARD.square_mm, supersample=2, **spec["kw"])
            (folder / "heldout").mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(folder / f"heldout/pose_{k:02d}_{'on' if on else 'off'}.png"), img)
    return truth, cam, sheet, held


def plain_opencv(files, board):
    """Plain OpenCV on the same files: whole boards only, default flags; (K, D, views found)."""
    obj, img, size = [], [], None
    for f in files:
        g = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        size = (g.shape[1], g.shape[0])
        ok, c = cv2.findChessboardCorners(g, (board.cols, board.rows))
        if not ok:
            continue
        c = cv2.cornerSubPix(g, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-3))
        obj.append(board.object_points().astype(np.float32))
        img.append(c)
    _, K, D, _, _ = cv2.calibrateCamera(obj, img, size, None, None)
    return K, D.ravel(), len(obj)


def heldout_rms(rig, folder: Path, truth_cam, held, colour: str) -> float:
    """RMS distance (mm) of held-out poses' laser points, triangulated with the rig, from their true boards."""
    d = []
    for k, (rv, tv) in enumerate(held):
        on = cv2.imread(str(folder / f"heldout/pose_{k:02d}_on.png"))
        off = cv2.imread(str(folder / f"heldout/pose_{k:02d}_off.png"))
        # the line's pixels, found on the true board's paper (the rig is what is tested, not the finding)
        R_wc, t_wc = truth_cam.R, truth_cam.tvec
        rb, _ = cv2.Rodrigues(R_wc @ rotation_matrix(rv))
        tb = R_wc @ tv + t_wc
        sig = laser_signal(on, off, colour=colour, normalize=False)
        mask = board_region_mask(truth_cam, BOARD, rb.ravel(), tb, margin_mm=0.5 * BOARD.square_mm)
        uv = line_centres(sig, mask, albedo=cv2.cvtColor(off, cv2.COLOR_BGR2GRAY))
        _, keep = laser_points_on_board(uv, truth_cam, BOARD, rb.ravel(), tb, margin_mm=0.5 * BOARD.square_mm)
        P = pixels_to_world_on_plane(rig.camera, uv[keep], rig.laser_plane)
        n = rotation_matrix(rv)[:, 2]
        d.append((P - tv) @ n)
    d = np.concatenate(d)
    return float(np.sqrt(np.mean(d**2)))


def measure(name: str, seed: int, out: Path) -> dict:
    folder = out / f"photos_{name}"
    t0 = time.perf_counter()
    truth, cam, sheet, held = render(name, folder, seed)
    t_render = time.perf_counter() - t0
    intr_files = expand_paths([str(folder / "intrinsics" / "*.png")], "intrinsics")
    t0 = time.perf_counter()
    rep = calibrate(board=BOARD, intrinsics=intr_files, table=folder / "table.png", origin_xy=truth["origin_xy"],
                    laser_on=expand_paths([str(folder / "laser" / "*_on.png")], "laser_on"),
                    laser_off=expand_paths([str(folder / "laser" / "*_off.png")], "laser_off"),
                    laser_colour=truth["laser_colour"], corner0=truth["corner0"])
    t_cal = time.perf_counter() - t0
    q = rep.rig.quality
    K, Kt = rep.rig.camera.camera_matrix, cam.camera_matrix
    Kp, _, n_plain = plain_opencv(intr_files, BOARD)
    n = rep.rig.laser_plane.normal
    region = rep.sheet_cv.region if rep.sheet_cv is not None else None
    off = plane_distance_on(region, rep.rig.laser_plane, sheet) if region is not None else np.array([abs(rep.rig.laser_plane.d - sheet.d)])
    dropped = q.get("laser_poses_dropped") or {}
    margin_used = sum(any(str(f).endswith(m) for f in rep.laser_files) for m in truth["files"]["margin"])
    return {
        "set": f"{name} {cam.width}x{cam.height}",
        "views_kept": f"{q['intrinsics_views']}/{len(intr_files)} ({100 * q['intrinsics_views'] / len(intr_files):.0f} %, "
                      f"{q['intrinsics_partial_views']} partial; plain OpenCV finds {n_plain})",
        "f_vs_plain_pct": 100 * (K[0, 0] / Kp[0, 0] - 1),
        "f_vs_truth_pct": 100 * (K[0, 0] / Kt[0, 0] - 1),
        "pp_vs_plain_px": float(np.hypot(K[0, 2] - Kp[0, 2], K[1, 2] - Kp[1, 2])),
        "pp_vs_truth_px": float(np.hypot(K[0, 2] - Kt[0, 2], K[1, 2] - Kt[1, 2])),
        "sheet_angle_deg": float(np.degrees(np.arccos(min(1.0, abs(float(n @ sheet.normal)))))),
        "sheet_offset_mm": float(np.sqrt(np.mean(off**2))),
        "heldout_rms_mm": heldout_rms(rep.rig, folder, cam, held, truth["laser_colour"]),
        "laser_poses": f"{q['laser_poses']} used ({margin_used}/{len(truth['files']['margin'])} margin-only), "
                       f"dropped {[Path(f).name for f in dropped]} (displaced: {Path(truth['files']['displaced']).name})",
        "sheet_cv_mm": q.get("laser_plane_cv_mm"),
        "verdict": f"{q['verdict']} ({q['verdict_reason']})",
        "seconds": f"render {t_render:.0f}, calibrate {t_cal:.0f}",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default=",".join(SETS))
    ap.add_argument("--seed", type=int, default=25)
    ap.add_argument("--out", help="folder for the rendered sets (default: a temporary one)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp)
        for name in args.sets.split(","):
            r = measure(name, args.seed, out)
            print(r["set"])
            for k, v in r.items():
                if k != "set":
                    print(f"  {k}: {v:.3f}" if isinstance(v, float) else f"  {k}: {v}")
            print(flush=True)


if __name__ == "__main__":
    main()
