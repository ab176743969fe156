"""A sequence of frame pairs -> surface velocities: the pairs of a source, and the state a sequence carries.

:func:`frame_pairs` reads a source's frames into :class:`FramePair` (grey images, laser mask);
:class:`PairVelocity` turns each into a :class:`~profilometry.analysis.piv.world.SurfaceVelocity`,
the previous pair's field predicting the next.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from profilometry.analysis.piv.heights import HeightGrid
from profilometry.analysis.piv.images import blade_mask, grey_for_piv, laser_line_mask
from profilometry.analysis.piv.pair import piv_pair
from profilometry.analysis.piv.world import SurfaceVelocity, check_grid, default_world_grid, window_footprint_mm, world_velocity
from profilometry.core.errors import InputError
from profilometry.core.files import progress

__all__ = ["frame_pairs", "FramePair", "PairVelocity", "REUSE_MAX_INVALID", "SMOOTH_FOOTPRINTS", "WHITE_MASK_FRAMES"]

logger = logging.getLogger(__name__)

#: a pair refined from the previous pair's field is computed afresh when more of its vectors than this fail validation
REUSE_MAX_INVALID = 0.1


#: the measured surface is averaged over this many windows' footprints before the displacements are mapped onto it
SMOOTH_FOOTPRINTS = 1.0


#: frames whose minimum shows a white laser's stripe (the grains move, the stripe stays); renewed every as many frames
WHITE_MASK_FRAMES = 9


def _first_white_mask(src, start: int, size: tuple[int, int]) -> np.ndarray:
    """A white laser's stripe from the minimum of the first WHITE_MASK_FRAMES frames (empty if none decode)."""
    W, H = size
    recent = []
    for fr in src.frames(start):
        img = fr.decoded()
        if img is not None and img.shape[:2] == (H, W):
            recent.append(grey_for_piv(img, "white"))
        if len(recent) == WHITE_MASK_FRAMES:
            break
    return laser_line_mask(recent, "white") if recent else np.zeros((H, W), dtype=bool)


@dataclass
class FramePair:
    """Two frames ``k`` and ``j = k + dt_frames`` ready for PIV: grey images, the laser mask, the first frame."""

    k: int
    j: int
    grey_a: np.ndarray | None
    grey_b: np.ndarray | None
    laser: np.ndarray | None
    image_a: np.ndarray | None

    @property
    def complete(self) -> bool:
        return self.grey_a is not None and self.grey_b is not None


def frame_pairs(src, *, start: int, dt_frames: int, every: int, laser_colour: str, size: tuple[int, int], quiet: bool = True):
    """The source's frame pairs ``(k, k + dt_frames)`` for ``k = start, start + every, ...``.

    Yields :class:`FramePair`; a pair with a frame that could not be decoded comes with
    ``complete`` False.  The laser mask of a pair is the union of its frames' colour
    masks, or for a white laser what stays bright in the minimum of the last
    WHITE_MASK_FRAMES frames (renewed every as many frames).
    """
    W, H = size
    white = laser_colour == "white"
    white_mask = _first_white_mask(src, start, size) if white else None
    recent: deque = deque(maxlen=WHITE_MASK_FRAMES)
    buffer: dict[int, tuple] = {}
    bar = progress(src.frames(start), total=src.count - start if src.count else None, desc="piv", quiet=quiet, unit="frame")
    for fr in bar:
        j = fr.index
        img = fr.decoded()
        if img is not None:
            if img.shape[:2] != (H, W):
                raise InputError(f"{src.name}: frame {j} is {img.shape[1]}x{img.shape[0]}, the rig's camera is {W}x{H}")
            grey = grey_for_piv(img, laser_colour)
            if white:
                recent.append(grey)
                if len(recent) == WHITE_MASK_FRAMES and (j - start) % WHITE_MASK_FRAMES == 0:
                    white_mask = laser_line_mask(list(recent), "white")
            buffer[j] = (grey, None if white else laser_line_mask(img, laser_colour), img)
        k = j - dt_frames
        if k >= start and (k - start) % every == 0:
            if k in buffer and j in buffer:
                (ga, la, ia), (gb, lb, _) = buffer[k], buffer[j]
                yield FramePair(k, j, ga, gb, white_mask if white else la | lb, ia)
            else:
                yield FramePair(k, j, None, None, None, None)
        for old in [i for i in buffer if i <= j - dt_frames]:
            del buffer[old]


class PairVelocity:
    """PIV of successive pairs on one camera, mapped onto the surface: the state a sequence carries.

    The previous pair's field is the predictor of the next (one deformed pass; afresh
    with ``passes`` passes when more than REUSE_MAX_INVALID of its vectors fail); the
    blade mask is kept while the surface does not change by more than 1 mm; the world
    grid and the windows' footprint on the surface are found on the first pair, and the
    displacements are mapped onto the surface averaged over that footprint (:meth:`mean_surface`).
    """

    def __init__(self, camera, *, window_px: int, overlap_px: int, passes: int, reuse: bool, step_mm=None,
                 x_range=None, y_range=None):
        self.camera, self.window_px, self.overlap_px, self.passes = camera, window_px, overlap_px, passes
        self.reuse, self.step_mm, self.x_range, self.y_range = reuse, step_mm, x_range, y_range
        self.previous = None
        self.afresh = 0
        self.grid: tuple[np.ndarray, np.ndarray] | None = None
        self.footprint_mm: float | None = None
        self._blade: tuple[HeightGrid | None, np.ndarray | None] = (None, None)

    def blade(self, hg: HeightGrid) -> np.ndarray:
        """The blade's mask for the surface ``hg`` (recomputed when the surface moved)."""
        old, mask = self._blade
        if old is None or old.h.shape != hg.h.shape or not np.allclose(old.h, hg.h, atol=1.0) or not (
                np.array_equal(old.x, hg.x) and np.array_equal(old.y, hg.y)):
            mask = blade_mask(self.camera, hg)
            self._blade = (hg, mask)
        return mask

    def field(self, pair: FramePair, mask: np.ndarray):
        """The image-side field of a pair (from the previous pair's field where that works)."""
        field = None
        if self.reuse and self.previous is not None and self.passes >= 2:
            field = piv_pair(pair.grey_a, pair.grey_b, window_px=self.window_px, overlap_px=self.overlap_px, passes=2,
                             mask=mask, predictor=self.previous)
            unmasked = ~field.masked
            if unmasked.any() and field.valid[unmasked].mean() < 1.0 - REUSE_MAX_INVALID:
                logger.info("pair %d-%d: %.0f %% of the vectors failed from the previous field; computed afresh",
                            pair.k, pair.j, 100 * (1 - field.valid[unmasked].mean()))
                field = None
                self.afresh += 1
        if field is None:
            field = piv_pair(pair.grey_a, pair.grey_b, window_px=self.window_px, overlap_px=self.overlap_px,
                             passes=self.passes, mask=mask)
        self.previous = field
        return field

    def world(self, field, hg: HeightGrid, dt_s: float) -> SurfaceVelocity:
        """The field on the world grid (chosen from the first field, or by x_range, y_range)."""
        if self.grid is None:
            dx, dy = default_world_grid(field, self.camera, hg, step_mm=self.step_mm)
            step = float(dx[1] - dx[0]) if len(dx) > 1 else float(self.step_mm or 5.0)
            xr = self.x_range if self.x_range is not None else (dx[0], dx[-1])
            yr = self.y_range if self.y_range is not None else (dy[0], dy[-1])
            check_grid(xr, yr, step, "x_range" if self.x_range is not None else "y_range")
            if self.x_range is not None:
                dx = np.arange(self.x_range[0], self.x_range[1] + 1e-9, step)
            if self.y_range is not None:
                dy = np.arange(self.y_range[0], self.y_range[1] + 1e-9, step)
            self.grid = (dx, dy)
        return world_velocity(field, self.camera, hg, dt_s=dt_s, x_mm=self.grid[0], y_mm=self.grid[1])

    def mean_surface(self, field, hg: HeightGrid) -> HeightGrid:
        """The measured surface averaged over SMOOTH_FOOTPRINTS windows' footprint (found on the first pair).

        What a window sees: its displacement is the mean over its footprint.  On heights
        measured by the laser line over black-and-white grains (0.3 mm RMS), the
        rotating table's speed error falls from 4.7 % to 2.2 % (1.3 % to 1.5 % on the true heights).
        """
        if self.footprint_mm is None:
            self.footprint_mm = window_footprint_mm(field, self.camera, hg)
        return hg.smoothed(SMOOTH_FOOTPRINTS * self.footprint_mm) if math.isfinite(self.footprint_mm) else hg

    def __call__(self, pair: FramePair, hg: HeightGrid, dt_s: float) -> SurfaceVelocity:
        mask = self.blade(hg) | pair.laser
        field = self.field(pair, mask)
        sv = self.world(field, self.mean_surface(field, hg), dt_s)
        sv.h = hg(*np.meshgrid(sv.x, sv.y))  # the file keeps the surface as measured
        return sv
