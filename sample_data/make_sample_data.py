"""Regenerate ``sample_data/`` exactly: one small synthetic bulldozing experiment.

Everything here is made by the package's virtual rig with fixed seeds:

- ``cal/``: square-board images for ``profilometry calibrate`` (intrinsics
  views, the table board at ``--origin 20,160``, boards crossed by the laser
  with laser-off partners), JPEG as from a real camera;
- ``dune.avi``: the laser held at y0 = r0 while the pile of 1 mm glass beads
  hits the blade and settles into its quasi-steady avalanching dune (MJPG);
- ``sweep.avi`` + ``traverse.csv``: the laser swept back and forth along the
  blade (``frame,y_offset_mm``) for the lateral profiles;
- ``experiment.toml``: the experiment for ``profilometry run`` (and ``demo``);
- ``materials.csv``: the paper's table 1;
- ``truth.json``: the camera, the sheet and the dune's truth (theta_M, s_tip,
  edges, quasi-steady window...).

Run it from anywhere: ``python sample_data/make_sample_data.py``.  It takes a
minute or two and writes only inside this folder.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np

from profilometry.core.geometry import Camera, Plane, look_at_pose
from profilometry.core.rig import Board
from profilometry.io.experiment import format_experiment_toml
from profilometry.synthetic.boards import (
    Scene,
    camera_to_dict,
    random_board_poses,
    random_laser_poses,
    render_board_image,
    table_board_pose,
)
from profilometry.synthetic.dune import DuneModel, traverse_frames
from profilometry.synthetic.laser import GrainTexture, LaserRenderer, write_video

HERE = Path(__file__).resolve().parent
SEED = 20261213

#: the experiment (mm, s, g, rad/s)
DUNE = dict(material="ballotini_1mm", mass_g=250.0, r0_mm=250.0, omega_rad_s=0.05, delta_mm=5.0,
            lateral="model", lateral_t_end_s=80.0)
BOARD = Board(9, 6, 30.0)
ORIGIN = (20.0, 160.0)
FPS_FIXED = 1.0
FPS_SWEEP = 2.0
VIDEO_START, VIDEO_END = -1.0, 70.0  # s, relative to the pile touching the blade
T0_S = -VIDEO_START  # seconds into the video when the pile touches the blade
COLOUR = "red"
JPEG_QUALITY = 90


def rig_truth() -> tuple[Camera, Plane]:
    """The camera (640x480, mild barrel distortion) and the laser sheet (tilted 6 deg).

    The camera looks along the blade from 300 mm short of the table's centre,
    so that the sheet is seen at 30-55 degrees wherever the traverse puts it
    (y from 50 to 610 mm); about 1.2 mm of height per pixel at y0.
    """
    K = np.array([[800.0, 0.0, 321.7], [0.0, 801.1, 238.2], [0.0, 0.0, 1.0]])
    dist = np.array([-0.08, 0.06, 3e-4, -2e-4, -0.01])
    rvec, tvec = look_at_pose([90.0, -300.0, 500.0], [60.0, 270.0, 0.0])
    cam = Camera(K, dist, rvec, tvec, (640, 480))
    a = np.deg2rad(6.0)
    sheet = Plane.from_point_normal([0.0, DUNE["r0_mm"], 0.0], [0.02, np.cos(a), np.sin(a)]).oriented(1)
    return cam, sheet


def _imwrite(path: Path, img: np.ndarray) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img, [int(cv2.IMWRITE_JPEG_QUALITY), JPEG_QUALITY]):
        raise RuntimeError(f"{path}: cannot write")
    return str(path.relative_to(HERE))


def make_calibration(cam: Camera, sheet: Plane, rng: np.random.Generator) -> dict:
    out = HERE / "cal"
    shutil.rmtree(out, ignore_errors=True)
    noise = dict(rng=rng, read_noise=1.2, shot_noise=0.25, supersample=4)
    room = Scene(table=False, uneven=0.15)
    table = Scene(uneven=0.15)
    files = {"intrinsics": [], "laser_on": [], "laser_off": []}
    for k, (rv, tv) in enumerate(random_board_poses(cam, BOARD, 14, rng, fill=(0.4, 0.75), min_tilt_deg=20.0, max_tilt_deg=55.0)):
        files["intrinsics"].append(_imwrite(out / "intrinsics" / f"view_{k:02d}.jpg", render_board_image(cam, BOARD, rv, tv, scene=room, **noise)))
    trv, ttv = table_board_pose(BOARD, ORIGIN, 0.0)
    files["table"] = _imwrite(out / "table.jpg", render_board_image(cam, BOARD, trv, ttv, scene=table, **noise))
    poses = random_laser_poses(cam, BOARD, sheet, 6, rng, height_range_mm=(5.0, 110.0))
    for k, (rv, tv) in enumerate(poses):
        on = render_board_image(cam, BOARD, rv, tv, sheet=sheet, laser_colour=COLOUR, laser_power=420.0, scene=table, **noise)
        off = render_board_image(cam, BOARD, rv, tv, scene=table, **noise)
        files["laser_on"].append(_imwrite(out / "laser" / f"pose_{k:02d}_on.jpg", on))
        files["laser_off"].append(_imwrite(out / "laser" / f"pose_{k:02d}_off.jpg", off))
    return files


def _render_frames(renderer: LaserRenderer, dune: DuneModel, sheet: Plane, times, y_offsets, rng, texture):
    omega = dune.omega_rad_s
    for t, dy in zip(times, y_offsets):
        sh = Plane(sheet.normal, sheet.d + sheet.normal[1] * dy)  # the sheet translated along y by dy
        frame, _ = renderer.render(
            sh, dune.surface(t), rng=rng, x_range=(0.0, 160.0), table_angle=omega * t, texture=texture,
            speckle_contrast=0.5, speckle_px=1.3, ambient=30.0, ambient_gradient=(0.25, -0.2),
            read_noise=1.0, shot_noise=0.2, blade_height=70.0,
        )
        yield frame


def main() -> None:
    rng = np.random.default_rng(SEED)
    cam, sheet = rig_truth()
    dune = DuneModel(**DUNE)
    cal_files = make_calibration(cam, sheet, rng)

    renderer = LaserRenderer(cam, colour=COLOUR, stripe_fwhm_px=3.5, power=190.0, supersample=3)
    texture = GrainTexture(rng, grain_mm=1.0, contrast=0.2, mean=0.6, extent_mm=600.0, centre=(-dune.delta_mm, 0.0))

    t_fixed = np.arange(VIDEO_START, VIDEO_END + 1e-9, 1.0 / FPS_FIXED)
    write_video(HERE / "dune.avi", _render_frames(renderer, dune, sheet, t_fixed, np.zeros_like(t_fixed), rng, texture), FPS_FIXED)

    t_sweep, y_sweep = traverse_frames(6.0, y_start=50.0, y_end=610.0, speed_mm_s=50.0, fps=FPS_SWEEP, n_sweeps=4, pause_s=0.5)
    offsets = y_sweep - dune.y0_mm
    write_video(HERE / "sweep.avi", _render_frames(renderer, dune, sheet, t_sweep, offsets, rng, texture), FPS_SWEEP)
    np.savetxt(HERE / "traverse.csv", np.column_stack([np.arange(len(offsets)), offsets]), delimiter=",",
               header="frame,y_offset_mm", comments="", fmt=["%d", "%.3f"])

    sections = {
        "experiment": {"name": "sample_ballotini_250g", "material": DUNE["material"], "mass_g": DUNE["mass_g"],
                       "r0_mm": DUNE["r0_mm"], "omega_rad_s": DUNE["omega_rad_s"], "delta_mm": DUNE["delta_mm"],
                       "t0_s": T0_S, "fps": FPS_FIXED},
        "calibration": {"board": f"{BOARD.cols}x{BOARD.rows}", "square_mm": BOARD.square_mm,
                        "intrinsics": "cal/intrinsics/*.jpg", "table": "cal/table.jpg", "origin_mm": list(ORIGIN),
                        "yaw_deg": 0.0, "laser_on": "cal/laser/*_on.jpg", "laser_off": "cal/laser/*_off.jpg",
                        "laser_colour": COLOUR},
        "video": {"source": "dune.avi", "x_range_mm": [0.0, 150.0], "dx_mm": 0.5},
        "sweep": {"source": "sweep.avi", "traverse": "traverse.csv", "t0_s": -float(t_sweep[0]), "fps": FPS_SWEEP,
                  "x_range_mm": [0.0, 150.0], "dx_mm": 0.5},
        "analysis": {"edge_mm": 2.0},
    }
    (HERE / "experiment.toml").write_text(format_experiment_toml(
        sections, header="A synthetic experiment made by sample_data/make_sample_data.py (seeded; see truth.json)."))
    truth = {
        "format": "profilometry-sample-truth/1",
        "seed": SEED,
        "camera": camera_to_dict(cam),
        "sheet": {"normal": sheet.normal.tolist(), "d": float(sheet.d)},
        "board": {"cols": BOARD.cols, "rows": BOARD.rows, "square_mm": BOARD.square_mm, "origin_xy": list(ORIGIN)},
        "dune": dune.to_dict(),
        "video_times_s": [float(t_fixed[0]), float(t_fixed[-1]), FPS_FIXED],
        "sweep_times_s": [float(t_sweep[0]), float(t_sweep[-1]), FPS_SWEEP],
        "calibration_files": cal_files,
    }
    (HERE / "truth.json").write_text(json.dumps(truth, indent=1) + "\n")
    shutil.copyfile(Path(__file__).resolve().parent.parent / "profilometry" / "core" / "data" / "materials.csv", HERE / "materials.csv")
    total = sum(p.stat().st_size for p in HERE.rglob("*") if p.is_file())
    print(f"sample data: {total / 1e6:.2f} MB in {HERE}")


if __name__ == "__main__":
    main()
