"""Running filters of 1-D profiles (a window of ``size`` samples, the ends extended by their values).

The profiles along a line are short (a few thousand samples), so NumPy's
sliding windows do it in a few operations, without SciPy's ndimage (whose
import is a third of the extractor's start-up).  The window of sample ``i``
is ``[i - size // 2, i - size // 2 + size)``, as ``scipy.ndimage``'s filters
with ``mode="nearest"`` and ``origin=0``: the median and the maximum are the
same values, the mean the same to rounding.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

__all__ = ["running_median", "running_max", "running_mean"]


def _windows(a: np.ndarray, size: int) -> np.ndarray:
    a = np.asarray(a)
    size = max(int(size), 1)
    left = size // 2
    return sliding_window_view(np.pad(a, (left, size - 1 - left), mode="edge"), size)


def running_median(a: np.ndarray, size: int) -> np.ndarray:
    """Median (n,) of every window of ``size`` samples of ``a`` (n,) (an even ``size``: the upper of the two middle values)."""
    if len(a) == 0:
        return np.asarray(a, dtype=np.float64)
    w = _windows(a, size)
    k = w.shape[1] // 2
    return np.partition(w, k, axis=1)[:, k]


def running_max(a: np.ndarray, size: int) -> np.ndarray:
    """Maximum (n,) of every window of ``size`` samples of ``a`` (n,)."""
    if len(a) == 0:
        return np.asarray(a)
    return _windows(a, size).max(axis=1)


def running_mean(a: np.ndarray, size: int) -> np.ndarray:
    """Mean (n,) of every window of ``size`` samples of ``a`` (n,) (float64)."""
    a = np.asarray(a, dtype=np.float64)
    if len(a) == 0:
        return a
    size = max(int(size), 1)
    left = size // 2
    c = np.concatenate([[0.0], np.cumsum(np.pad(a, (left, size - 1 - left), mode="edge"))])
    return (c[size:] - c[:-size]) / size
