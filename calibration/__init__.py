"""Calibration from square boards: camera intrinsics, world frame, laser sheet -> ``rig.json``.

Modules: ``boards`` (chessboard and ChArUco kinds, parsing), ``corners``
(detection, refinement, canonical order), ``intrinsics`` (with the outlier
rule and split-half cross-validation), ``world`` (table board -> world
frame, board poses), ``sheet`` (laser line, sheet fit, leave-one-pose-out
cross-validation, the table-line check), ``quality`` (the verdict), ``plan``
(which poses are missing), ``figures`` and ``driver`` (``calibrate``,
``check_rig`` and ``plan_calibration`` on image files).
"""

from calibration.boards import CharucoBoard, parse_board
from calibration.corners import BoardView, canonical_order, find_board, find_corners, refine_corners_symmetric
from calibration.driver import CalibrationReport, calibrate, check_rig, plan_calibration
from calibration.intrinsics import IntrinsicsResult, calibrate_intrinsics, crossvalidate_intrinsics
from calibration.plan import plan_sheet_poses
from calibration.quality import verdict
from calibration.sheet import SheetFit, crossvalidate_sheet, fit_sheet, laser_signal, line_centres
from calibration.world import board_pose, world_pose_from_table

__all__ = [
    "CharucoBoard",
    "parse_board",
    "BoardView",
    "find_board",
    "find_corners",
    "canonical_order",
    "refine_corners_symmetric",
    "calibrate",
    "check_rig",
    "plan_calibration",
    "CalibrationReport",
    "calibrate_intrinsics",
    "crossvalidate_intrinsics",
    "IntrinsicsResult",
    "fit_sheet",
    "crossvalidate_sheet",
    "SheetFit",
    "laser_signal",
    "line_centres",
    "plan_sheet_poses",
    "verdict",
    "board_pose",
    "world_pose_from_table",
]
