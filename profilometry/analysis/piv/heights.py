"""The surface the image is mapped onto: heights on a world grid, pixels back-projected onto it, heights from laser profiles.

Part of :mod:`profilometry.analysis.piv` (see there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import map_coordinates, uniform_filter1d

from profilometry.core.errors import ParameterError
from profilometry.core.geometry import Camera, HeightFn, pixel_rays, rays_to_surface

__all__ = ["HeightGrid", "pixels_to_world_on_surface", "heights_from_profiles"]



@dataclass(frozen=True)
class HeightGrid:
    """Heights ``h(y, x)`` on a rectilinear world grid (mm), bilinear in between, 0 outside.

    A grid of one row is a surface uniform along y (what a single laser
    profile tells).  NaN heights count as 0 (z = 0 where nothing was seen).

    Parameters
    ----------
    x : ndarray of shape (nx,), increasing, mm
    y : ndarray of shape (ny,), increasing, mm
    h : ndarray of shape (ny, nx), mm
    """

    x: np.ndarray
    y: np.ndarray
    h: np.ndarray

    def __post_init__(self):
        x = np.asarray(self.x, dtype=np.float64).ravel()
        y = np.asarray(self.y, dtype=np.float64).ravel()
        h = np.asarray(self.h, dtype=np.float64)
        if h.ndim == 1:
            h = h[None, :]
        if h.shape != (len(y), len(x)):
            raise ParameterError("h", f"must have shape (len(y), len(x)) = ({len(y)}, {len(x)}), got {h.shape}")
        if len(x) < 2 or np.any(np.diff(x) <= 0):
            raise ParameterError("x", "must hold at least two increasing values")
        if np.any(np.diff(y) <= 0):
            raise ParameterError("y", "must be increasing")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "h", np.where(np.isfinite(h), h, 0.0))

    @classmethod
    def flat(cls) -> HeightGrid:
        """The layer alone: h = 0 everywhere."""
        return cls(np.array([-1e6, 1e6]), np.array([0.0]), np.zeros((1, 2)))

    @property
    def z_max(self) -> float:
        """The highest point, mm (>= 0)."""
        return float(max(np.max(self.h), 0.0))

    @property
    def z_min(self) -> float:
        """The lowest point, mm (<= 0)."""
        return float(min(np.min(self.h), 0.0))

    def _index(self, x, y):
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        ix = np.interp(x, self.x, np.arange(len(self.x)))
        out = (x < self.x[0]) | (x > self.x[-1])
        if len(self.y) == 1:
            iy = np.zeros_like(ix)
        else:
            iy = np.interp(y, self.y, np.arange(len(self.y)))
            out = out | (y < self.y[0]) | (y > self.y[-1])
        return np.broadcast_arrays(iy, ix, out)

    def _sample(self, table: np.ndarray, x, y) -> np.ndarray:
        iy, ix, out = self._index(x, y)
        shape = iy.shape
        vals = map_coordinates(table, [iy.ravel(), ix.ravel()], order=1, mode="nearest").reshape(shape)
        return np.where(out, 0.0, vals)

    def __call__(self, x, y) -> np.ndarray:
        """Height (mm) at world points ``(x, y)`` (mm, any broadcastable shapes); 0 outside the grid."""
        return self._sample(self.h, x, y)

    def smoothed(self, width_mm: float) -> HeightGrid:
        """The surface averaged over ``width_mm`` (a running mean along x, and y where the grid has rows).

        What a PIV window sees: its displacement is the mean over its footprint,
        so it is mapped onto the surface as smooth as the footprint (the noise of
        measured heights on the scale of a displacement would otherwise enter the
        velocity: a 0.3 mm ripple over the 2 mm a grain moves between frames tilts
        the mapped step by several per cent).  A width below two grid steps
        returns the grid itself.
        """
        out = self.h
        for axis, coords in ((1, self.x), (0, self.y)):
            if len(coords) < 3:
                continue
            n = int(round(width_mm / float(np.median(np.diff(coords))))) | 1  # odd: centred on each sample
            if n >= 3:
                out = uniform_filter1d(out, size=n, axis=axis, mode="nearest")
        return self if out is self.h else HeightGrid(self.x, self.y, out)

    def slopes(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """``(dh/dx, dh/dy)`` at world points (central differences on the grid, bilinear in between)."""
        hx = np.gradient(self.h, self.x, axis=1)
        hy = np.gradient(self.h, self.y, axis=0) if len(self.y) > 1 else np.zeros_like(self.h)
        return self._sample(hx, x, y), self._sample(hy, x, y)


def pixels_to_world_on_surface(camera: Camera, uv, height: HeightGrid | HeightFn, *, z_max_mm: float | None = None,
                               z_min_mm: float | None = None) -> np.ndarray:
    """Back-project pixels (N, 2) onto the surface ``z = h(x, y)``: world points (N, 3) in mm, NaN if none.

    Parameters
    ----------
    camera : Camera
    uv : ndarray of shape (N, 2)
        Pixels (u right, v down).
    height : HeightGrid or callable
        The surface; a callable needs ``z_max_mm`` (and ``z_min_mm`` if below 0).
    """
    if z_max_mm is None:
        if not isinstance(height, HeightGrid):
            raise ParameterError("z_max_mm", "is needed with a height function")
        z_max_mm = height.z_max
    if z_min_mm is None:
        z_min_mm = height.z_min if isinstance(height, HeightGrid) else 0.0
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    out = np.full((len(uv), 3), np.nan)
    ok = np.all(np.isfinite(uv), axis=1)
    if ok.any():
        o, D = pixel_rays(camera, uv[ok])
        out[ok] = rays_to_surface(o, D, height, z_max_mm=z_max_mm, z_min_mm=z_min_mm)
    return out


def heights_from_profiles(x, time, h, y, *, t: float) -> HeightGrid:
    """The surface at time ``t`` from laser profiles (``profiles.h5``: h(time, x) at y(time)).

    A single laser position (all y within 1e-6 mm): the profile nearest in
    time, taken as uniform along y.  A traverse: for every distinct y (bins of
    half the median step) the profile nearest in time to ``t``, 0 outside the
    swept y range.  A gap inside a profile (the line lost over a few grains)
    is bridged linearly along x, the unseen strip between the blade (x = 0) and
    a profile's first seen point is held at that point's height; NaN heights
    beyond a profile's last seen point (and behind the blade) count as 0 (the layer).

    Parameters
    ----------
    x : ndarray of shape (nx,), mm
    time : ndarray of shape (nt,), s
    h : ndarray of shape (nt, nx), mm
    y : ndarray of shape (nt,), mm
    t : float
        Time of the surface wanted, s.
    """
    x = np.asarray(x, dtype=np.float64)
    time = np.asarray(time, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64).reshape(len(time), len(x))
    y = np.asarray(y, dtype=np.float64).reshape(len(time))
    if len(time) == 0:
        raise ParameterError("time", "no profiles")
    ok = np.isfinite(time) & np.isfinite(y)
    if not ok.any():
        raise ParameterError("time", "no profile has a finite time and y")
    time, h, y = time[ok], h[ok], y[ok]
    if np.ptp(y) <= 1e-6:
        k = int(np.argmin(np.abs(time - t)))
        return HeightGrid(x, np.array([float(y[k])]), _bridge_gaps(x, h[k])[None, :])
    steps = np.abs(np.diff(y))
    steps = steps[steps > 1e-6]
    bin_mm = 0.5 * float(np.median(steps)) if len(steps) else 1.0
    keys = np.round(y / bin_mm).astype(np.int64)
    rows_y, rows_h = [], []
    for key in np.unique(keys):
        idx = np.flatnonzero(keys == key)
        k = idx[np.argmin(np.abs(time[idx] - t))]
        rows_y.append(y[k])
        rows_h.append(_bridge_gaps(x, h[k]))
    order = np.argsort(rows_y)
    return HeightGrid(x, np.asarray(rows_y)[order], np.asarray(rows_h)[order])


def _bridge_gaps(x: np.ndarray, h: np.ndarray) -> np.ndarray:
    """``h`` (nx,) with its NaN between the first and last finite values interpolated linearly along ``x``, and
    those between the blade face (x = 0) and the first finite value held at that value.

    The extraction leaves the few mm at the blade unmeasured where the blade's
    own line and the stripe's blur meet (issue 20): the dune fills them, and
    counting them as the layer would put a cliff beside the blade that the
    windows' footprint averaging (:meth:`HeightGrid.smoothed`) spreads over the
    first windows.
    """
    seen = np.isfinite(h)
    if seen.sum() < 2:
        return h
    first, last = np.flatnonzero(seen)[[0, -1]]
    out = h.copy()
    k = np.arange(len(h))
    inner = ~seen & (k > first) & (k < last)
    out[inner] = np.interp(x[inner], x[seen], h[seen])
    out[(k < first) & (x >= 0.0)] = h[first]
    return out
