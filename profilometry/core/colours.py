"""Laser colours: the names the package accepts and a colour sensor's response to each."""

from __future__ import annotations

import numpy as np

__all__ = ["LASER_COLOURS", "LASER_BGR", "laser_bgr"]


#: Relative response of the B, G, R channels of a colour sensor to each laser colour.
LASER_BGR: dict[str, tuple[float, float, float]] = {
    "red": (0.02, 0.08, 1.0),
    "green": (0.12, 1.0, 0.10),
    "blue": (1.0, 0.20, 0.03),
    "white": (1.0, 1.0, 1.0),
}


def laser_bgr(colour: str) -> np.ndarray:
    """BGR channel weights of shape (3,) for a laser colour (red, green, blue, white)."""
    try:
        return np.asarray(LASER_BGR[colour], dtype=np.float64)
    except KeyError:
        raise ValueError(f"colour: must be one of {', '.join(LASER_BGR)}, got {colour!r}") from None


LASER_COLOURS = ("red", "green", "blue", "white")
