"""Undistortion of sub-pixel line positions through a lazily filled table of nodes.

OpenCV's iterative inversion of the lens distortion per point and frame is
the slowest step of a profile; the distortion is smooth, so a table of
undistorted normalized coordinates at nodes every few pixels along the search
axis, interpolated by Catmull-Rom cubics, stays within 1e-3 px of it even for
strong distortion (tested) and costs 1/6 of a per-pixel table to build.
"""

from __future__ import annotations

import numpy as np

from profilometry.core.geometry import Camera, pixels_to_normalized

__all__ = ["UndistortTable"]


class UndistortTable:
    """Undistorted normalized coordinates of the pixels of one camera, by axis.

    Parameters
    ----------
    camera : Camera
    step : int
        Node spacing (px) along the search axis.
    block : int
        Node rows filled at a time.

    Notes
    -----
    The table of an axis has shape (n_nodes, n_other, 2), indexed by (node
    along the search axis, column or row across it): node ``q`` is at
    ``(q - 1) * step`` px (one node beyond each edge of the image, for the
    cubic interpolation there).  Node rows are filled lazily in blocks around
    the rows a frame's line visits, so a traverse, whose band moves, fills
    each once.  A pickled table (sent to a worker process) arrives empty and
    is rebuilt there as needed.
    """

    def __init__(self, camera: Camera, *, step: int = 6, block: int = 5):
        self.camera = camera
        self.step = int(step)
        self.block = int(block)
        self._tables: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def __getstate__(self):
        return {"camera": self.camera, "step": self.step, "block": self.block, "_tables": {}}

    def nodes(self, axis: int, first: float, last: float) -> np.ndarray:
        """The table of ``axis`` (0: search per column, 1: per row) with the nodes around ``first..last`` (px) filled."""
        W, H = self.camera.image_size
        n_search, n_other = (H, W) if axis == 0 else (W, H)
        s, B = self.step, self.block
        entry = self._tables.get(axis)
        if entry is None:
            ns = -(-(n_search - 1) // s) + 3
            entry = (np.empty((ns, n_other, 2)), np.zeros(-(-ns // B), dtype=bool))
            self._tables[axis] = entry
        table, filled = entry
        ns = table.shape[0]
        k0 = int(np.clip(np.floor(first / s), 0, ns - 1)) // B
        k1 = int(np.clip(np.floor(last / s) + 3, 0, ns - 1)) // B
        for k in range(k0, k1 + 1):
            if filled[k]:
                continue
            rows = (np.arange(k * B, min((k + 1) * B, ns), dtype=np.float64) - 1.0) * s
            ss, oo = np.meshgrid(rows, np.arange(n_other, dtype=np.float64), indexing="ij")
            uv = np.column_stack([oo.ravel(), ss.ravel()]) if axis == 0 else np.column_stack([ss.ravel(), oo.ravel()])
            table[k * B:k * B + len(rows)] = pixels_to_normalized(self.camera, uv).reshape(len(rows), n_other, 2)
            filled[k] = True
        return table

    def __call__(self, axis: int, i, j) -> np.ndarray:
        """Normalized undistorted coordinates (n, 2) of pixels at ``i`` (along the search axis, sub-pixel) and integer ``j`` (across it).

        ``i`` must lie inside the image (0 .. size - 1).
        """
        s = float(self.step)
        i = np.asarray(i, float)
        j = np.asarray(j, np.int64)
        T = self.nodes(axis, float(np.min(i)), float(np.max(i)))
        ns, no = T.shape[:2]
        a = i / s + 1.0
        a0 = np.clip(np.floor(a).astype(np.int64), 1, ns - 3)
        t = a - a0
        t2, t3 = t * t, t * t * t
        w = 0.5 * np.column_stack([-t3 + 2 * t2 - t, 3 * t3 - 5 * t2 + 2, -3 * t3 + 4 * t2 + t, t3 - t2])
        flat = T.reshape(-1, 2)
        idx = (a0[:, None] + np.arange(-1, 3)) * no + j[:, None]  # (n, 4) rows of the flat table
        return np.column_stack([np.einsum("nk,nk->n", flat[idx, 0], w), np.einsum("nk,nk->n", flat[idx, 1], w)])
