"""Grey levels for PIV and the masks of what not to correlate: the laser stripe and the blade.

Part of :mod:`profilometry.analysis.piv` (see there).
"""

from __future__ import annotations

import cv2
import numpy as np

from profilometry.analysis.piv.heights import HeightGrid, pixels_to_world_on_surface
from profilometry.core.colours import laser_bgr
from profilometry.core.errors import ParameterError
from profilometry.core.geometry import Camera, HeightFn

__all__ = ["grey_for_piv", "laser_line_mask", "blade_mask"]


def _laser_channel_order(laser_colour: str) -> np.ndarray:
    try:
        return laser_bgr(laser_colour)
    except ValueError:
        raise ParameterError("laser_colour", f"must be red, green, blue or white, got {laser_colour!r}") from None


def grey_for_piv(frame: np.ndarray, laser_colour: str = "red") -> np.ndarray:
    """Grey levels for correlation: the colour channel with the least laser light.

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3) (BGR) or (H, W)
    laser_colour : str
        ``red``, ``green``, ``blue`` or ``white`` (white: the usual grey, and
        the stripe must be masked).

    Returns
    -------
    ndarray of float32, shape (H, W)
    """
    img = np.asarray(frame)
    if img.ndim == 2:
        return img.astype(np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ParameterError("frame", f"must be (H, W) or (H, W, 3), got shape {img.shape}")
    w = _laser_channel_order(laser_colour)
    if np.ptp(w) < 1e-9:
        return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2GRAY).astype(np.float32)
    return img[..., int(np.argmin(w))].astype(np.float32)


def laser_line_mask(frames, laser_colour: str = "red", *, threshold: float = 20.0, width_px: int = 15,
                    dilate_px: int = 3, min_length_px: int = 60) -> np.ndarray:
    """Pixels of the laser stripe (a narrow bright line), dilated.

    A coloured laser: in each frame, the laser's excess over the other
    channels (``R - max(G, B)`` for a red one), which neutral grains do not
    have; the union over the frames.  A white laser (or grey frames): the
    minimum over the frames of their grey levels, where the grains, moving
    from frame to frame, leave their darkest value and the stripe, which
    stays, still adds its light (give several frames, over which the grains
    move by more than their size), keeping the pieces at least
    ``min_length_px`` long (bright grains leave short streaks).  Then the
    white top-hat of that signal with a disc of ``width_px`` (features
    narrower than the disc remain, slowly varying light does not), smoothed
    over 3 px, above ``threshold`` grey levels, dilated by ``dilate_px``.

    Parameters
    ----------
    frames : ndarray of shape (H, W, 3) (BGR) or (H, W), or a sequence of them
    laser_colour : str
    threshold : float
        Grey levels above the local background.
    width_px : int
        Diameter of the opening, px: wider than the stripe.
    dilate_px : int
        Growth of the mask on every side, px.
    min_length_px : int
        White laser: shortest piece of line kept, px.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    if not threshold > 0:
        raise ParameterError("threshold", f"must be positive, got {threshold}")
    if width_px < 3:
        raise ParameterError("width_px", f"must be at least 3, got {width_px}")
    if dilate_px < 0:
        raise ParameterError("dilate_px", f"must be >= 0, got {dilate_px}")
    stack = [np.asarray(frames)] if isinstance(frames, np.ndarray) else [np.asarray(f) for f in frames]
    if not stack:
        raise ParameterError("frames", "no frame")
    w = _laser_channel_order(laser_colour)
    coloured = np.ptp(w) >= 1e-9 and all(f.ndim == 3 for f in stack)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(width_px), int(width_px)))

    def line(signal):
        tophat = cv2.morphologyEx(signal, cv2.MORPH_TOPHAT, disc)
        return cv2.GaussianBlur(tophat, (0, 0), sigmaX=1.0) > threshold

    if coloured:
        k = int(np.argmax(w))
        o1, o2 = (c for c in range(3) if c != k)
        mask = np.zeros(stack[0].shape[:2], dtype=bool)
        for f in stack:
            mask |= line(f[..., k].astype(np.float32) - np.maximum(f[..., o1], f[..., o2]).astype(np.float32))
    else:
        grey = [f.astype(np.float32) if f.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_BGR2GRAY).astype(np.float32)
                for f in stack]
        mask = line(np.minimum.reduce(grey))
        # the stripe is long; what bright grains leave in the minimum is short
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
        extent = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT])
        long_ = extent >= min_length_px
        long_[0] = False  # the background
        mask = long_[labels]
    out = mask.astype(np.uint8)
    if dilate_px > 0:
        out = cv2.dilate(out, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1, 2 * dilate_px + 1)))
    return out.astype(bool)


def blade_mask(camera: Camera, height: HeightFn | None = None, *, margin_mm: float = 2.0) -> np.ndarray:
    """Pixels that see the blade or beyond it: their surface point has ``x < margin_mm``.

    The blade face is the plane x = 0; a ray that meets it (or the blade's
    top, or the table behind it) first reaches the surface ``z = h(x, y)`` at
    x < 0 when the blade is ignored, so one rule covers all three.  Rays that
    never reach the surface (above the horizon) are masked too.

    Parameters
    ----------
    camera : Camera
    height : callable, optional
        The surface (default: the flat layer z = 0).
    margin_mm : float
        Also mask the first ``margin_mm`` in front of the blade.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    W, H = camera.image_size
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    # every 4th pixel is plenty for a mask: the boundary is then refined by interpolation
    step = 4
    us, vs = u[::step, ::step], v[::step, ::step]
    P = pixels_to_world_on_surface(camera, np.column_stack([us.ravel(), vs.ravel()]), height or HeightGrid.flat())
    x = P[:, 0].reshape(us.shape)
    x = np.where(np.isfinite(x), x, -1e9)
    xf = cv2.resize(x.astype(np.float32), (us.shape[1] * step, us.shape[0] * step), interpolation=cv2.INTER_LINEAR)[:H, :W]
    if xf.shape != (H, W):
        xf = np.pad(xf, ((0, H - xf.shape[0]), (0, W - xf.shape[1])), mode="edge")
    return xf < margin_mm
