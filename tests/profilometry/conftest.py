"""Rigs the extraction and uncertainty tests render with (plain functions, imported as ``tests.profilometry.conftest``)."""

from profilometry.core.geometry import Camera, Plane, look_at_pose
from profilometry.core.rig import Rig


def rig_a() -> Rig:
    """Red laser, vertical sheet, ~0.6 mm of height per pixel of line shift."""
    rvec, tvec = look_at_pose([60.0, -400.0, 450.0], [60.0, 200.0, 0.0])
    cam = Camera([[1400.0, 0, 320.0], [0, 1400.0, 240.0], [0, 0, 1]], (-0.12, 0.05, 0.0005, -0.0005, 0.0), rvec, tvec, (640, 480))
    return Rig(cam, Plane([0.0, 1.0, 0.0], 200.0), "red")


def rig_b() -> Rig:
    """Green laser, tilted sheet, camera rolled by 90 degrees (the line runs down the image), other distortion."""
    rvec, tvec = look_at_pose([30.0, -380.0, 420.0], [65.0, 190.0, 5.0], up=(1.0, 0.0, 0.3))
    cam = Camera([[1350.0, 0, 330.0], [0, 1340.0, 250.0], [0, 0, 1]], (0.06, -0.02, -0.0006, 0.0004, 0.0), rvec, tvec, (640, 480))
    return Rig(cam, Plane([0.06, 1.0, -0.1], 190.0), "green")
