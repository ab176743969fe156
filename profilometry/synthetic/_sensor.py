"""Sensor and colour helpers shared by the synthetic renderers.

Radiance images are float arrays in grey levels (0 = black, 255 = the sensor's
saturation level) of shape (H, W, 3) in BGR order, or (H, W) grey.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "expose",
    "to_grey",
    "jpeg_roundtrip",
    "pixel_grid",
    "supersample_offsets",
    "box_downsample",
]


def expose(
    radiance: np.ndarray,
    *,
    rng: np.random.Generator | None = None,
    read_noise: float = 0.0,
    shot_noise: float = 0.0,
    full_well: float = 255.0,
) -> np.ndarray:
    """Turn a radiance image into 8-bit sensor counts.

    Parameters
    ----------
    radiance : ndarray of shape (H, W) or (H, W, 3)
        Expected signal in grey levels; values above ``full_well`` saturate.
    rng : numpy.random.Generator, optional
        Required when any noise is non-zero.
    read_noise : float
        Standard deviation of additive Gaussian noise, grey levels.
    shot_noise : float
        Photon-noise factor: standard deviation ``shot_noise * sqrt(signal)``.
    full_well : float
        Signal that maps to 255.

    Returns
    -------
    ndarray of uint8, same shape
    """
    img = np.asarray(radiance, dtype=np.float64) * (255.0 / full_well)
    if read_noise or shot_noise:
        if rng is None:
            raise ValueError("rng: a numpy.random.Generator is needed when noise is on")
        sigma = np.sqrt(read_noise**2 + (shot_noise**2) * np.clip(img, 0, None))
        img = img + sigma * rng.standard_normal(img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def to_grey(img: np.ndarray) -> np.ndarray:
    """BGR (H, W, 3) uint8 to grey (H, W) uint8 (OpenCV's weights); grey passes through."""
    if img.ndim == 2:
        return img
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


def jpeg_roundtrip(img: np.ndarray, quality: int = 90) -> np.ndarray:
    """Compress and decompress an 8-bit image with JPEG at ``quality`` (0-100)."""
    ok, buf = cv2.imencode(".jpg", img, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:  # pragma: no cover
        raise RuntimeError("JPEG encoding failed")
    flag = cv2.IMREAD_COLOR if img.ndim == 3 else cv2.IMREAD_GRAYSCALE
    return cv2.imdecode(buf, flag)


def pixel_grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates ``(u, v)``, each of shape (height, width) (OpenCV convention)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return u, v


def supersample_offsets(n: int) -> np.ndarray:
    """Offsets (n*n, 2) in pixels of an n x n grid of samples inside a pixel (box filter)."""
    s = (np.arange(n) + 0.5) / n - 0.5
    du, dv = np.meshgrid(s, s)
    return np.column_stack([du.ravel(), dv.ravel()])


def box_downsample(samples: np.ndarray, n: int) -> np.ndarray:
    """Average an (H*n, W*n, ...) supersampled image down to (H, W, ...)."""
    H, W = samples.shape[0] // n, samples.shape[1] // n
    shape = (H, n, W, n) + samples.shape[2:]
    return samples[: H * n, : W * n].reshape(shape).mean(axis=(1, 3))
