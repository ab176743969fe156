"""The laser signal of a colour frame: colour excess, background removal.

A laser line is nearly monochromatic while the grains, the ambient light and
their gradients are close to grey, so the *colour excess* of the laser's
channel over the larger of the two others (for a red laser ``R - max(G, B)``)
keeps the line and drops most of a moving grain texture and of an
ambient-light gradient.  What remains (a tinted ambient light on a textured
surface, fixed reflections) is removed by:

- a **local background**: a grey-level opening along the search direction
  with a structuring element longer than the stripe is wide, i.e. the lower
  envelope of each profile (it follows moving texture and gradients), and/or
- a **reference** frame (the flat layer before the dune arrives): its signal,
  with its own laser line removed by the same opening, is subtracted (fixed
  reflections, hot pixels, a red object in view).

All functions take and return arrays; signals are float32 grey levels.
"""

from __future__ import annotations

import cv2
import numpy as np

from profilometry.core.errors import ParameterError

__all__ = ["laser_signal", "local_background", "remove_local_background", "reference_background", "CHANNEL"]

#: index of the laser's channel in a BGR frame (None: use the grey level)
CHANNEL = {"blue": 0, "green": 1, "red": 2, "white": None}


def laser_signal(frame: np.ndarray, colour: str = "red", *, dtype=np.float32) -> np.ndarray:
    """Colour excess of the laser's channel, as grey levels (float32, or uint8 with ``dtype=np.uint8``).

    Parameters
    ----------
    frame : ndarray of uint8, shape (H, W, 3) BGR, or (H, W) grey
    colour : str
        ``red``, ``green``, ``blue`` (channel minus the larger other channel,
        clipped at 0) or ``white`` (the grey level).

    dtype : numpy dtype
        ``np.float32`` (default) or ``np.uint8`` (faster downstream, for 8-bit frames).

    Returns
    -------
    ndarray of shape (H, W)
    """
    if np.dtype(dtype) == np.uint8 and np.asarray(frame).dtype == np.uint8:
        return _laser_signal_u8(np.asarray(frame), colour)
    if colour not in CHANNEL:
        raise ParameterError("colour", f"must be one of {', '.join(CHANNEL)}, got {colour!r}")
    f = np.asarray(frame)
    if f.ndim == 2:
        return f.astype(np.float32)
    if f.ndim != 3 or f.shape[2] < 3:
        raise ParameterError("frame", f"expected (H, W) or (H, W, 3), got shape {f.shape}")
    c = CHANNEL[colour]
    if c is None:
        return cv2.cvtColor(np.ascontiguousarray(f[..., :3]), cv2.COLOR_BGR2GRAY).astype(np.float32)
    others = [k for k in range(3) if k != c]
    if f.dtype == np.uint8:
        mx = cv2.max(f[..., others[0]], f[..., others[1]])
        return cv2.subtract(np.ascontiguousarray(f[..., c]), mx).astype(np.float32)
    f = f.astype(np.float32)
    return np.clip(f[..., c] - np.maximum(f[..., others[0]], f[..., others[1]]), 0, None)


def _laser_signal_u8(f: np.ndarray, colour: str) -> np.ndarray:
    if colour not in CHANNEL:
        raise ParameterError("colour", f"must be one of {', '.join(CHANNEL)}, got {colour!r}")
    if f.ndim == 2:
        return f
    c = CHANNEL[colour]
    if c is None:
        return cv2.cvtColor(np.ascontiguousarray(f[..., :3]), cv2.COLOR_BGR2GRAY)
    chans = cv2.split(np.ascontiguousarray(f[..., :3]))
    others = [k for k in range(3) if k != c]
    return cv2.subtract(chans[c], cv2.max(chans[others[0]], chans[others[1]]))


def local_background(signal: np.ndarray, *, axis: int = 0, length: int = 15) -> np.ndarray:
    """Lower envelope of each profile along ``axis``: a grey-level opening of ``length`` pixels.

    The opening removes any bright feature narrower than ``length`` (the
    stripe) and keeps slowly varying background.  Choose ``length`` about four
    times the stripe's FWHM.
    """
    length = max(int(length) | 1, 3)
    ksize = (1, length) if axis == 0 else (length, 1)  # cv2 kernel is (width, height)
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, ksize)
    s = np.ascontiguousarray(signal)
    if s.dtype != np.uint8:
        s = s.astype(np.float32, copy=False)
    return cv2.morphologyEx(s, cv2.MORPH_OPEN, kernel, borderType=cv2.BORDER_REPLICATE)


def remove_local_background(signal: np.ndarray, *, axis: int = 0, length: int = 15) -> np.ndarray:
    """``signal`` minus its :func:`local_background` (>= 0; uint8 stays uint8, else float32)."""
    s = np.ascontiguousarray(signal)
    if s.dtype != np.uint8:
        s = s.astype(np.float32, copy=False)
    return cv2.subtract(s, local_background(s, axis=axis, length=length))


def reference_background(reference: np.ndarray, colour: str = "red", *, axis: int = 0, length: int = 15) -> np.ndarray:
    """Background signal of a reference frame with its own laser line removed.

    Parameters
    ----------
    reference : ndarray of uint8, shape (H, W, 3) or (H, W)
        The flat layer before the dune arrives (laser on or off).
    colour : str
        The rig's laser colour.
    axis, length
        As in :func:`local_background`: the line in the reference is removed
        by an opening along the search axis.

    Returns
    -------
    ndarray of float32, shape (H, W)
        To be subtracted from each frame's :func:`laser_signal`.
    """
    return local_background(laser_signal(reference, colour), axis=axis, length=length)
