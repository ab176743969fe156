"""Implicit integration of a :class:`~models.lateral.equation.SpreadingEquation` and the diagnostics of its snapshots."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from models.lateral.equation import SpreadingEquation
from models.lateral.grid import Grid
from profilometry.core.measures import profile_edges, profile_maximum

__all__ = ["FILM", "EDGE", "LateralSolution", "solve", "edge_positions", "maximum_position"]

#: Depth of the pre-wetted film, in the solver's depth unit.
FILM = 1e-4
#: Depth that defines the edges of the dune, in the solver's depth unit.
EDGE = 2e-4


def edge_positions(y: np.ndarray, H: np.ndarray, threshold: float = EDGE) -> tuple[np.ndarray, np.ndarray]:
    """Inner and outer edges of each profile: :func:`profilometry.core.measures.profile_edges`.

    The experiment's rule (walking outward from the maximum to the first cell
    below ``threshold``, the crossing interpolated linearly) without its flank
    fit (a solution has no blind zone); where H stays above ``threshold`` up
    to the end of the grid the edge is that end (``at_end="end"``: the
    domain ends at a wall, or the dune has reached it).

    Parameters
    ----------
    y : ndarray of shape (ny,)
        Cell centres (increasing).
    H : ndarray of shape (ny,) or (nt, ny)
        Profiles.
    threshold : float
        Edge depth.

    Returns
    -------
    y_minus, y_plus : ndarray of shape () or (nt,)
        NaN where the maximum itself is below ``threshold``.
    """
    H2 = np.atleast_2d(np.asarray(H, dtype=float))
    edges = np.array([profile_edges(y, row, threshold=threshold, flank=None, at_end="end") for row in H2]).reshape(-1, 2)
    if np.ndim(H) == 1:
        return edges[0, 0], edges[0, 1]
    return edges[:, 0], edges[:, 1]


def maximum_position(y: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and value of the maximum of each profile: :func:`profilometry.core.measures.profile_maximum`.

    A solution is exact and finely resolved: its maximum is refined by the
    parabola through the largest cell and its two neighbours (``points=3``;
    ``top=0`` takes them whatever their depth).

    Parameters
    ----------
    y : ndarray of shape (ny,)
    H : ndarray of shape (ny,) or (nt, ny)

    Returns
    -------
    y_max, H_max : ndarray of shape () or (nt,)
    """
    H2 = np.atleast_2d(np.asarray(H, dtype=float))
    peaks = np.array([profile_maximum(y, row, top=0.0, min_points=3, points=3) for row in H2]).reshape(-1, 2)
    if np.ndim(H) == 1:
        return peaks[0, 0], peaks[0, 1]
    return peaks[:, 0], peaks[:, 1]


@dataclass
class LateralSolution:
    """Snapshots of a lateral-spreading solution, in the solver's units.

    Attributes
    ----------
    t : ndarray of shape (nt,)
    grid : Grid
    H : ndarray of shape (nt, ny)
        Depth including the pre-wetted film.
    film : float
    equation : SpreadingEquation
    stats : dict
        Solver statistics (``nfev``, ``njev``, ``nlu``, ``message``).
    lost : ndarray of shape (nt,)
        int_0^t (flux out through the rim) dt, in the units of :meth:`mass`
        (zeros without an ``outflow`` end): integrated beside q by the solver,
        so that ``dune_mass() + lost`` staying at ``dune_mass()[0]`` checks the scheme.
    """

    t: np.ndarray
    grid: Grid
    H: np.ndarray
    film: float
    equation: SpreadingEquation
    stats: dict = field(default_factory=dict)
    lost: np.ndarray | None = None

    def __post_init__(self):
        if self.lost is None:
            self.lost = np.zeros(len(self.t))

    @property
    def y(self) -> np.ndarray:
        """Cell centres."""
        return self.grid.centers

    def mass(self) -> np.ndarray:
        """int H^2 dy (the conserved quantity, film included), shape (nt,)."""
        return self.grid.integrate(self.H**2)

    def dune_mass(self) -> np.ndarray:
        """int (H^2 - film^2) dy: 2 mu times the volume of the dune above the film, shape (nt,)."""
        span = self.grid.edges[-1] - self.grid.edges[0]
        return self.mass() - self.film**2 * span

    def edges(self, threshold: float = EDGE) -> tuple[np.ndarray, np.ndarray]:
        """Inner and outer edges, shape (nt,) each (see :func:`edge_positions`)."""
        return edge_positions(self.y, self.H, threshold)

    def maximum(self) -> tuple[np.ndarray, np.ndarray]:
        """Position and value of the maximum depth, shape (nt,) each."""
        return maximum_position(self.y, self.H)


def solve(
    equation: SpreadingEquation,
    grid: Grid,
    H_initial: np.ndarray,
    t_snapshots,
    *,
    film: float = FILM,
    method: str = "BDF",
    rtol: float = 1e-4,
    atol: float | None = None,
    tracker: Callable[[float, np.ndarray], None] | None = None,
    progress: Callable[[float], None] | None = None,
) -> LateralSolution:
    """Integrate eq. (*) from H_initial (+ film) and return snapshots.

    Parameters
    ----------
    equation : SpreadingEquation
    grid : Grid
        For a radial (rotating) equation the grid must start at y = 0 or above.
    H_initial : ndarray of shape (n,)
        Initial depth at the cell centres, without the film (>= 0).
    t_snapshots : array_like of shape (nt,)
        Increasing output times, the first one being the initial time.
    film : float, optional
        Pre-wetted film added to ``H_initial`` (>= 0).
    method : {"BDF", "Radau"}, optional
        Implicit SciPy integrator (sparse LU of the tridiagonal Jacobian).
    rtol, atol : float, optional
        Tolerances on q = H^2; ``atol`` defaults to 0.1 film^2 (1e-14 without film).
    tracker : callable, optional
        Called as ``tracker(t, H)`` at each snapshot.
    progress : callable, optional
        Called as ``progress(t)`` with the time the integrator has reached, as it goes (for a progress bar).

    Returns
    -------
    LateralSolution
    """
    H0 = np.asarray(H_initial, dtype=float)
    t_snap = np.asarray(t_snapshots, dtype=float)
    if H0.shape != (grid.size,):
        raise ValueError(f"H_initial has shape {H0.shape}, expected ({grid.size},)")
    if np.any(~np.isfinite(H0)) or np.any(H0 < 0):
        raise ValueError("H_initial must be finite and >= 0")
    if t_snap.ndim != 1 or t_snap.size < 1 or np.any(np.diff(t_snap) <= 0):
        raise ValueError("t_snapshots must be a strictly increasing 1-D array")
    if equation.radial and grid.edges[0] < 0:
        raise ValueError("a radial equation needs a grid in y >= 0")
    if method not in ("BDF", "Radau"):
        raise ValueError(f"method must be 'BDF' or 'Radau', got {method!r}")
    q0 = (H0 + film) ** 2
    equation = replace(equation, background=film)
    if atol is None:
        atol = 0.1 * film**2 if film > 0 else 1e-14
    if t_snap.size > 1 and equation.outflow:
        return _solve_with_outflow(equation, grid, q0, t_snap, film=film, method=method, rtol=rtol, atol=atol, tracker=tracker,
                                   progress=progress)
    if t_snap.size == 1:
        H = np.sqrt(q0)[None, :]
        if tracker is not None:
            tracker(float(t_snap[0]), H[0])
        return LateralSolution(t_snap, grid, H, film, equation, {"nfev": 0})
    # Newton iterations that fail (and are retried with a smaller step) may overflow:
    # that is SciPy's normal step control, not an error of the result checked below
    with np.errstate(invalid="ignore", over="ignore"):
        sol = _integrate(equation, grid, q0, t_snap, method=method, rtol=rtol, atol=atol, progress=progress)
    if not sol.success:
        raise RuntimeError(f"lateral solver failed: {sol.message}")
    if not np.all(np.isfinite(sol.y)):
        raise RuntimeError("lateral solver produced non-finite values")
    H = np.sqrt(np.clip(sol.y.T, 0.0, None))
    if tracker is not None:
        for t, row in zip(sol.t, H, strict=True):
            tracker(float(t), row)
    stats = {"nfev": int(sol.nfev), "njev": int(sol.njev), "nlu": int(sol.nlu), "message": sol.message}
    return LateralSolution(sol.t, grid, H, film, equation, stats)


def _solve_with_outflow(equation, grid, q0, t_snap, *, film, method, rtol, atol, tracker, progress=None) -> LateralSolution:
    """:func:`solve` with a rim: the volume that has left, int F_out dt, integrated as one more unknown."""
    n = q0.size

    def rate(t, z):
        if progress is not None:
            progress(t)
        q = z[:n]
        return np.r_[equation.rate(q, grid), equation.outflow_flux(q, grid)]

    def jac(t, z):
        q = z[:n]
        J = equation.jacobian(q, grid)
        row = sp.csr_matrix(([equation.outflow_derivative(q, grid)], ([0], [n - 1])), shape=(1, n))
        return sp.bmat([[J, sp.csc_matrix((n, 1))], [row, sp.csc_matrix((1, 1))]], format="csc")

    with np.errstate(invalid="ignore", over="ignore"):
        sol = solve_ivp(rate, (t_snap[0], t_snap[-1]), np.r_[q0, 0.0], method=method, t_eval=t_snap, jac=jac,
                        rtol=rtol, atol=np.r_[np.full(n, atol), atol * grid.widths.sum()])
    if not sol.success:
        raise RuntimeError(f"lateral solver failed: {sol.message}")
    if not np.all(np.isfinite(sol.y)):
        raise RuntimeError("lateral solver produced non-finite values")
    H = np.sqrt(np.clip(sol.y[:n].T, 0.0, None))
    if tracker is not None:
        for t, row in zip(sol.t, H, strict=True):
            tracker(float(t), row)
    stats = {"nfev": int(sol.nfev), "njev": int(sol.njev), "nlu": int(sol.nlu), "message": sol.message}
    return LateralSolution(sol.t, grid, H, film, equation, stats, lost=sol.y[n].copy())


def _integrate(equation, grid, q0, t_snap, *, method, rtol, atol, progress=None):
    def rate(t, q):
        if progress is not None:
            progress(t)
        return equation.rate(q, grid)

    return solve_ivp(
        rate,
        (t_snap[0], t_snap[-1]),
        q0,
        method=method,
        t_eval=t_snap,
        jac=lambda t, q: equation.jacobian(q, grid),
        rtol=rtol,
        atol=atol,
    )
