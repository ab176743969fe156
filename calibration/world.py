"""The world frame from the table board (docs/spec.md §§1-2) and board poses."""

from __future__ import annotations

import cv2
import numpy as np

from profilometry.core.geometry import Plane, rotation_matrix
from profilometry.core.rig import Board

__all__ = ["board_pose", "world_pose_from_table", "board_plane_camera", "reprojection_rms"]


def board_pose(corners: np.ndarray, board: Board, camera_matrix, dist_coeffs, ids=None) -> tuple[np.ndarray, np.ndarray, float]:
    """Board-to-camera pose from canonical corners (N, 2) px: ``(rvec, tvec, rms_px)``.

    ``ids`` (N,): the corners' canonical indices, for a partial view (default: all, in order).
    """
    obj = board.object_points() if ids is None else board.object_points()[np.asarray(ids, dtype=np.int64)]
    img = np.asarray(corners, dtype=np.float64).reshape(-1, 1, 2)
    K = np.asarray(camera_matrix, dtype=np.float64)
    D = np.asarray(dist_coeffs, dtype=np.float64)
    ok, r, t = cv2.solvePnP(obj, img, K, D, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, r, t = cv2.solvePnP(obj, img, K, D, flags=cv2.SOLVEPNP_ITERATIVE)
    r, t = cv2.solvePnPRefineLM(obj, img, K, D, r, t, (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
    return r.ravel(), t.ravel(), reprojection_rms(corners, board, K, D, r, t, ids=ids)


def reprojection_rms(corners, board: Board, camera_matrix, dist_coeffs, rvec, tvec, ids=None) -> float:
    """RMS distance (px) between corners (N, 2) and the board projected at ``(rvec, tvec)`` (board to camera)."""
    obj = board.object_points() if ids is None else board.object_points()[np.asarray(ids, dtype=np.int64)]
    uv, _ = cv2.projectPoints(obj, np.asarray(rvec, float), np.asarray(tvec, float), np.asarray(camera_matrix, float), np.asarray(dist_coeffs, float))
    return float(np.sqrt(np.mean(np.sum((uv.reshape(-1, 2) - np.asarray(corners).reshape(-1, 2)) ** 2, axis=1))))


def world_pose_from_table(rvec_bc, tvec_bc, *, origin_xy=(0.0, 0.0), yaw_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera ``(rvec, tvec)`` from the table board's board-to-camera pose.

    The table board lies on z = 0 with corner 0 at world ``(X, Y) = origin_xy``
    and its x axis at ``yaw_deg`` from world x: ``X_world = Rz(yaw) X_board + (X, Y, 0)``.
    """
    R_bc = rotation_matrix(rvec_bc)
    a = np.deg2rad(yaw_deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    o = np.array([float(origin_xy[0]), float(origin_xy[1]), 0.0])
    R_wc = R_bc @ Rz.T
    t_wc = np.asarray(tvec_bc, float).ravel() - R_wc @ o
    r, _ = cv2.Rodrigues(R_wc)
    return r.ravel(), t_wc


def board_plane_camera(rvec_bc, tvec_bc) -> Plane:
    """The board's plane in the camera frame (mm)."""
    R = rotation_matrix(rvec_bc)
    return Plane.from_point_normal(np.asarray(tvec_bc, float).ravel(), R[:, 2])
