"""Calibration from square boards: camera intrinsics, world frame, laser sheet -> ``rig.json``.

Modules: ``corners`` (detection, refinement, canonical order), ``intrinsics``,
``world`` (table board -> world frame, board poses), ``sheet`` (laser line and
sheet fit), ``figures``, ``driver`` (``calibrate`` and ``check_rig`` on image
files) and ``cli`` (the ``profilometry calibrate`` subcommand).
"""

from calibration.corners import canonical_order, find_corners, refine_corners_symmetric
from calibration.driver import CalibrationReport, calibrate, check_rig
from calibration.intrinsics import IntrinsicsResult, calibrate_intrinsics
from calibration.sheet import SheetFit, fit_sheet, laser_signal, line_centres
from calibration.world import board_pose, world_pose_from_table

__all__ = [
    "find_corners",
    "canonical_order",
    "refine_corners_symmetric",
    "calibrate",
    "check_rig",
    "CalibrationReport",
    "calibrate_intrinsics",
    "IntrinsicsResult",
    "fit_sheet",
    "SheetFit",
    "laser_signal",
    "line_centres",
    "board_pose",
    "world_pose_from_table",
]
