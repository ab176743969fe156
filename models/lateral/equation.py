"""The conservation law (*) of :mod:`models.lateral`: fluxes, evolution rate and exact Jacobian."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from models.lateral.grid import Grid

__all__ = ["SpreadingEquation", "planar_equation", "rotating_equation"]


def _phi(q):
    """H^3 as a smooth odd function of q = H^2 (q may dip below zero in the film)."""
    return q * np.sqrt(np.abs(q))


def _dphi(q):
    return 1.5 * np.sqrt(np.abs(q))


@dataclass(frozen=True)
class SpreadingEquation:
    """q_t + d/dy [a q + b H^3 - D(y) d(H^3)/dy] = 0 with q = H^2, zero flux at both ends.

    Attributes
    ----------
    advection : float
        a, the speed of the linear advection along the blade (>= 0 or < 0).
    drift : float
        b, the coefficient of the nonlinear drift H^3.
    diffusion : float
        D0: D(y) = D0 (``radial`` False) or D0 * y (``radial`` True).
    radial : bool
        Whether the diffusivity grows linearly with y (rotating table, y >= 0).
    name : str
        A label.
    background : float
        Depth of a uniform pre-wetted film that is exempt from the advection
        and drift (their fluxes use q - film^2 and H^3 - film^3), so that the
        film alone is a steady state and does not pile up at the walls.
        :func:`solve` sets it to its ``film``.
    outflow : bool
        The far end of the grid is the table's rim: grains that reach it leave
        (the depth just beyond it is the film, half a cell from the last
        centre; advection and drift carry the last cell's excess out, upwind).
        Otherwise no flux crosses it (a wall).
    """

    advection: float = 0.0
    drift: float = 0.0
    diffusion: float = 1.0 / 3.0
    radial: bool = False
    name: str = "spreading"
    background: float = 0.0
    outflow: bool = False

    def _face_coeffs(self, grid: Grid):
        yf = grid.edges[1:-1]
        D = self.diffusion * (yf if self.radial else np.ones_like(yf))
        return D / grid.gaps

    def _rim_coeff(self, grid: Grid) -> float:
        """D at the rim over the half cell from the last centre to it."""
        y = grid.edges[-1]
        return self.diffusion * (y if self.radial else 1.0) / (0.5 * grid.widths[-1])

    def outflow_flux(self, q: np.ndarray, grid: Grid) -> float:
        """The flux out through the rim (0 without ``outflow``): grains leaving the table per unit time."""
        if not self.outflow:
            return 0.0
        f = self.background
        excess_q, excess_phi = q[-1] - f**2, _phi(q[-1:])[0] - f**3
        return float(max(self.advection, 0.0) * excess_q + (self.drift + self._rim_coeff(grid)) * excess_phi)

    def outflow_derivative(self, q: np.ndarray, grid: Grid) -> float:
        """d(:meth:`outflow_flux`)/dq of the last cell."""
        if not self.outflow:
            return 0.0
        return float(max(self.advection, 0.0) + (self.drift + self._rim_coeff(grid)) * _dphi(q[-1:])[0])

    def fluxes(self, q: np.ndarray, grid: Grid) -> np.ndarray:
        """Fluxes through the n + 1 cell faces (zero at both ends), shape (n + 1,)."""
        phi = _phi(q)
        a = self.advection
        upwind = q[:-1] if a >= 0 else q[1:]
        F = np.zeros(q.size + 1)
        f2 = self.background**2
        F[1:-1] = (
            a * (upwind - f2)
            + self.drift * (0.5 * (phi[:-1] + phi[1:]) - f2 * self.background)
            - self._face_coeffs(grid) * (phi[1:] - phi[:-1])
        )
        F[-1] = self.outflow_flux(q, grid)
        return F

    def rate(self, q: np.ndarray, grid: Grid) -> np.ndarray:
        """dq/dt, shape (n,)."""
        return -np.diff(self.fluxes(q, grid)) / grid.widths

    def jacobian(self, q: np.ndarray, grid: Grid) -> sp.csc_matrix:
        """Exact Jacobian d(rate)/dq, a tridiagonal sparse matrix of shape (n, n)."""
        n = q.size
        dphi = _dphi(q)
        k = self._face_coeffs(grid)
        a = self.advection
        L = np.zeros(n + 1)  # dF_f / dq_{f-1}
        R = np.zeros(n + 1)  # dF_f / dq_f
        L[1:-1] = max(a, 0.0) + (0.5 * self.drift + k) * dphi[:-1]
        R[1:-1] = min(a, 0.0) + (0.5 * self.drift - k) * dphi[1:]
        L[-1] = self.outflow_derivative(q, grid)
        w = grid.widths
        main = -(L[1:] - R[:-1]) / w
        upper = -R[1:-1] / w[:-1]
        lower = L[1:-1] / w[1:]
        return sp.diags([lower, main, upper], [-1, 0, 1], shape=(n, n), format="csc")


def planar_equation() -> SpreadingEquation:
    """Eq. (pb): (H^2)_t = (1/3)(H^3)_yy, time in units of mu/|U_b|."""
    return SpreadingEquation(advection=0.0, drift=0.0, diffusion=1.0 / 3.0, radial=False, name="planar")


def rotating_equation(C: float = 0.0) -> SpreadingEquation:
    """Eq. (advectiondiffusion) / (scal): (H^2)_t + C (H^2)_y = (1/3)[y^2 (H^3/y)_y]_y on y > 0.

    In physical lengths with time in units of mu/Omega, ``C = mu * delta``;
    in the rescaled variables of eq. (scal), ``C = mu delta / H0``.
    """
    return SpreadingEquation(advection=float(C), drift=1.0 / 3.0, diffusion=1.0 / 3.0, radial=True, name="rotating")
