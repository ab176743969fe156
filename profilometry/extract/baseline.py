"""The plain baseline of issue 4, against which the extractor's accuracy and speed are measured."""

from __future__ import annotations

import numpy as np

from profilometry.core.rig import Rig
from profilometry.extract.line import subpixel_com
from profilometry.extract.signal import laser_signal
from profilometry.extract.triangulate import line_pixels, pixels_to_sheet, shifted_sheet, smooth_resample

__all__ = ["plain_baseline"]


def plain_baseline(frame: np.ndarray, rig: Rig, x_grid, *, y_offset: float = 0.0, half: int = 6):
    """Full-frame colour excess, per-column centre of mass in +-``half`` px around the brightest pixel,
    the same triangulation, linear interpolation onto ``x_grid`` (mm).

    Returns ``(h (nx,), amplitude (nx,))``.
    """
    S = laser_signal(frame, rig.laser_colour)
    idx = np.argmax(S, axis=0)
    amp = S[idx, np.arange(S.shape[1])]
    pos = subpixel_com(S, idx, half=half)
    pos = np.where(amp > 10, pos, np.nan)
    sheet = shifted_sheet(rig.laser_plane, y_offset)
    P = pixels_to_sheet(rig.camera, line_pixels(pos, 0), sheet)
    h, a = smooth_resample(P[:, 0], P[:, 2], np.asarray(x_grid, dtype=np.float64), window_mm=0.0, outlier_mad=0.0, values=amp)
    return h, a
