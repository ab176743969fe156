"""The 1-D finite-volume grid of the lateral models (:mod:`models.lateral`)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

__all__ = ["Grid"]


@dataclass(frozen=True)
class Grid:
    """A 1-D finite-volume grid given by its cell edges.

    Attributes
    ----------
    edges : ndarray of shape (n + 1,)
        Strictly increasing cell edges.
    """

    edges: np.ndarray

    def __post_init__(self):
        e = np.asarray(self.edges, dtype=float)
        if e.ndim != 1 or e.size < 4 or not np.all(np.diff(e) > 0):
            raise ValueError("edges must be a strictly increasing 1-D array of at least 4 values")
        object.__setattr__(self, "edges", e)

    @classmethod
    def uniform(cls, lo: float, hi: float, n: int) -> Grid:
        """``n`` equal cells on [lo, hi]."""
        return cls(np.linspace(lo, hi, int(n) + 1))

    @functools.cached_property
    def centers(self) -> np.ndarray:
        """Cell centres, shape (n,)."""
        return 0.5 * (self.edges[1:] + self.edges[:-1])

    @functools.cached_property
    def widths(self) -> np.ndarray:
        """Cell widths, shape (n,)."""
        return np.diff(self.edges)

    @functools.cached_property
    def gaps(self) -> np.ndarray:
        """Distances between neighbouring centres, shape (n - 1,)."""
        return np.diff(self.centers)

    @property
    def size(self) -> int:
        """Number of cells."""
        return self.edges.size - 1

    def integrate(self, values) -> np.ndarray:
        """Midpoint-rule integral over the grid of cell values (last axis)."""
        return np.asarray(values) @ self.widths
