"""Physical-unit drivers of the lateral models: the rotating (eq. advectiondiffusion) and planar (eq. pb) bulldozers."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from models import initial as _initial
from models import similarity as _sim
from models.lateral.equation import planar_equation, rotating_equation
from models.lateral.grid import Grid
from models.lateral.solver import EDGE, LateralSolution, solve
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import available_memory, check_allocation, progress_bar
from profilometry.core.scales import advection_number, depth_scale, time_scale
from profilometry.core.types import LateralSet

__all__ = ["Rescaling", "rescaling", "rotating_model", "rotating_model_for_experiment", "planar_model", "check_grid",
           "DomainTooSmallError"]


class DomainTooSmallError(RuntimeError):
    """The dune reached the end of the computational domain."""


@dataclass(frozen=True)
class Rescaling:
    """Scales of eq. (scal): y = y0 * yhat, H = H0 * Hhat, t = t0 * that, and C."""

    y0: float
    H0: float
    t0: float
    C: float


def rescaling(*, mu: float, omega_rad_s: float, delta_mm: float, volume_mm3: float, y0_mm: float) -> Rescaling:
    """H0 = sqrt(2 mu V / y0), t0 = mu y0 / (|Omega| H0), C = mu delta / H0 (eq. scal; :mod:`profilometry.core.scales`)."""
    H0 = depth_scale(mu=mu, volume_mm3=volume_mm3, y0_mm=y0_mm)
    return Rescaling(y0=y0_mm, H0=H0, t0=time_scale(mu=mu, y0_mm=y0_mm, omega_rad_s=omega_rad_s, H0_mm=H0),
                     C=advection_number(mu=mu, delta_mm=delta_mm, H0_mm=H0))


#: Largest magnitude of the drivers' inputs (mm, mm^3, s, rad/s, mm/s): a lab's table with a wide margin.
MAX_INPUT = 1e12
#: Memory the implicit solver holds per cell, bytes: q, the BDF's difference arrays, the Newton work vectors, the
#: sparse tridiagonal Jacobian and its LU (about 40 doubles).
BYTES_PER_CELL = 40 * 8
#: Most cells of the grid a run starts on (the domain doubling may take it to 8 times that, as memory allows): a guard
#: on time, not memory (2e6 cells are 640 MB): the implicit solver's work grows with the cells times its steps.  It
#: replaces a cap of 2e5 on the largest grid, which refused the rotating similarity run to t = 5000 t0 (6.9e4 cells
#: to start on).  4e5 accepts that run (and the 3.49e5 cells it was refused at) and refuses a table turning at 50 rad/s
#: to t = 1e4 s (6.4e5 cells to start on, which had not finished after 120 s); what a run at the bound takes is not
#: measured here, and the progress bar shows it as it goes.
MAX_CELLS = 400_000


def _check(**kw):
    for name, (value, lo, strict) in kw.items():
        ok = (value is not None and not isinstance(value, bool) and np.isfinite(value)
              and (value > lo if strict else value >= lo) and abs(value) <= MAX_INPUT)
        if not ok:
            raise ParameterError(name, f"must be {'>' if strict else '>='} {lo:g} (and at most {MAX_INPUT:g}), got {value!r}")


#: Fastest rotation (rad/s, about 10^4 rpm) and blade speed (mm/s, 10 km/s) the drivers take: beyond any bulldozer.
MAX_OMEGA_RAD_S = 1e3
MAX_UB_MM_S = 1e7
#: Range of the slopes mu and mu_s (tan of 0.06 to 89.4 degrees).
SLOPES = (1e-3, 100.0)


def _check_slopes(mu, mu_s) -> None:
    for name, v in (("mu", mu), ("mu_s", mu_s)):
        if v is not None and not (SLOPES[0] <= v <= SLOPES[1]):
            raise ParameterError(name, f"must be a slope in [{SLOPES[0]:g}, {SLOPES[1]:g}], got {v!r}")


def check_grid(first_cells: float, largest_cells: float, n_snapshots: int, *, param: str, what: str) -> None:
    """Refuse a run that would not finish in reasonable time or not fit in memory.

    Parameters
    ----------
    first_cells : float
        Cells of the grid the run starts on: at most :data:`MAX_CELLS` (the solver's time grows with it).
    largest_cells : float
        Cells of the largest grid the domain doubling may reach: it and its ``n_snapshots`` snapshots must fit in
        the memory available (:data:`BYTES_PER_CELL` per cell, 4 doubles per cell and snapshot).
    param, what : str
        The input that makes the grid so large, and what is being made (for the message).

    Raises
    ------
    profilometry.core.errors.ParameterError
    """
    if not first_cells <= MAX_CELLS:
        raise ParameterError(param, f"{what} needs {first_cells:.3g} cells (at most {MAX_CELLS:.3g}: the implicit "
                                    "solver's time grows with the cells and its steps): the dune would spread too far for the resolution; shorten the time "
                                    "or coarsen the grid")
    check_allocation(largest_cells * BYTES_PER_CELL, param, what=what)
    check_allocation(float(n_snapshots) * largest_cells * 8.0 * 4, "n_snapshots",
                     what=f"{n_snapshots} snapshots of {largest_cells:.3g} cells")


def _too_large(first_cells: float, largest_cells: float) -> bool:
    return not (first_cells <= MAX_CELLS and largest_cells * BYTES_PER_CELL <= available_memory())


def _grid_param(too_large: bool, default_too_large: bool, times_given: bool, cell_given: bool) -> str:
    """Which input makes a grid too fine: the resolution asked for, else the time span."""
    if cell_given:
        return "cell_mm"
    if too_large and not default_too_large:
        return "cells_per_width"
    return "times_s" if times_given else "t_end_s"


#: A run's progress bar appears after this many seconds (none on short runs).
PROGRESS_DELAY_S = 1.0


def _run_growing(make_grid, equation, initial_on, t_hat, *, rtol, method, far_fraction=0.97, max_tries=4, rim=math.inf,
                 progress=False):
    """Solve on a domain that is doubled until the dune stays clear of its far end, or that far end is the rim.

    ``rim``: the table's rim in the grid's unit; a grid that reaches it is cut
    there and its far end lets the grains out (:attr:`SpreadingEquation.outflow`).
    ``progress``: a bar on stderr of the time reached (shown on runs longer than a second).
    """
    bar = progress_bar(float(t_hat[-1]), desc="lateral model", quiet=not progress, unit="t0", delay=PROGRESS_DELAY_S)
    try:
        return _grow(make_grid, equation, initial_on, t_hat, rtol=rtol, method=method, far_fraction=far_fraction,
                     max_tries=max_tries, rim=rim, bar=bar)
    finally:
        bar.close()


def _grow(make_grid, equation, initial_on, t_hat, *, rtol, method, far_fraction, max_tries, rim, bar):
    scale = 1.0

    def advance(t):
        bar.update(max(0.0, min(float(t), bar.total) - bar.n))

    for _ in range(max_tries):
        grid = make_grid(scale)
        bar.reset(total=float(t_hat[-1]))
        if grid.edges[-1] >= rim:
            keep = grid.edges < rim
            grid = Grid(np.r_[grid.edges[keep], rim]) if keep.sum() >= 4 else Grid.uniform(grid.edges[0], rim, 8)
            if grid.widths[-1] < 0.5 * grid.widths[0] and grid.size > 4:  # no sliver of a cell at the rim
                grid = Grid(np.r_[grid.edges[:-2], rim])
            bar.set_description(f"lateral model on {grid.size} cells")
            return solve(replace(equation, outflow=True), grid, initial_on(grid.centers), t_hat, rtol=rtol, method=method,
                         progress=advance)
        bar.set_description(f"lateral model on {grid.size} cells")
        sol = solve(equation, grid, initial_on(grid.centers), t_hat, rtol=rtol, method=method, progress=advance)
        far = grid.centers > grid.edges[0] + far_fraction * (grid.edges[-1] - grid.edges[0])
        near = grid.centers < grid.edges[0] + (1 - far_fraction) * (grid.edges[-1] - grid.edges[0])
        touches = np.any(sol.H[:, far] > EDGE)
        if not equation.radial:
            touches = touches or np.any(sol.H[:, near] > EDGE)
        if not touches:
            return sol
        scale *= 2.0
    raise DomainTooSmallError("the dune kept reaching the end of the domain; give a larger domain")


def _snapshot_times(times_s, t_end_s, n_snapshots, t0):
    """Solver times (from 0) in units of t0, and which of them to keep."""
    if times_s is None:
        return np.linspace(0.0, t_end_s / t0, int(n_snapshots)), slice(None)
    t = np.asarray(times_s, dtype=float)
    if t.ndim != 1 or t.size < 1 or np.any(~np.isfinite(t)) or np.any(t < 0) or np.any(np.diff(t) <= 0):
        raise InputError("times_s must be increasing, finite and >= 0")
    if t[0] == 0:
        return t / t0, slice(None)
    return np.r_[0.0, t] / t0, slice(1, None)


def _lateral_set(sol: LateralSolution, *, y_scale: float, H_scale: float, t_scale: float, attrs: dict, keep=slice(None),
                 edge_mm: float | None = None, volume_scale: float | None = None):
    edge = EDGE if edge_mm is None else max(edge_mm / H_scale, 2.0 * sol.film)
    y_minus, y_plus = sol.edges(edge)
    y_max, H_max = sol.maximum()
    attrs = dict(attrs)
    if volume_scale is not None:
        lost = sol.lost[keep]
        attrs["volume_lost_mm3"] = float(lost[-1] * volume_scale) if len(lost) else 0.0
        attrs["t_lost_s"] = float(sol.t[keep][-1] * t_scale) if len(lost) else 0.0
    attrs["edge_mm"] = edge * H_scale
    attrs["film_mm"] = sol.film * H_scale
    return LateralSet(
        y=sol.y * y_scale, time=sol.t[keep] * t_scale, H=sol.H[keep] * H_scale,
        y_minus=y_minus[keep] * y_scale, y_plus=y_plus[keep] * y_scale, y_max=y_max[keep] * y_scale,
        H_max=H_max[keep] * H_scale, attrs=attrs,
    )


def rotating_model(
    *,
    mu: float,
    omega_rad_s: float,
    delta_mm: float,
    volume_mm3: float,
    y0_mm: float,
    t_end_s: float | None = None,
    n_snapshots: int = 21,
    initial: str = "limited-sandpile",
    width_mm: float | None = None,
    mu_s: float | None = None,
    cells_per_width: int = 40,
    domain_mm: float | None = None,
    cell_mm: float | None = None,
    times_s=None,
    rtol: float = 1e-4,
    method: str = "BDF",
    edge_mm: float | None = None,
    table_radius_mm: float | None = None,
    progress: bool = False,
) -> LateralSet:
    """The rotating bulldozer, eq. (advectiondiffusion), in physical units.

    Solved in the rescaled form (scal) with C = mu delta / H0, the film and
    edge thresholds being 1e-4 H0 and 2e-4 H0.  With ``table_radius_mm`` the
    table ends: the blade (the line x = 0, a distance delta from the axis)
    crosses the rim at y_rim = sqrt(R^2 - delta^2); the domain stops there
    and the grains that reach it leave (:attr:`SpreadingEquation.outflow`).
    The volume that has left by the last snapshot is the attribute
    ``volume_lost_mm3`` (integrated by the solver, so that the volume left on
    the table plus it is the initial volume to rounding).

    Parameters
    ----------
    mu : float
        Perpendicular slope (tan theta_M).
    omega_rad_s : float
        Rotation rate, rad/s (its magnitude is used).
    delta_mm : float
        Offset of the rotation axis in front of the blade, mm (>= 0).
    volume_mm3 : float
        Volume of grains V = m / rho, mm^3.
    y0_mm : float
        Centre of the initial dune along the blade, mm.
    t_end_s : float, optional
        Final time, s (required unless ``times_s`` is given).
    n_snapshots : int
        Number of snapshots, equally spaced in t from 0 to ``t_end_s``.
    initial : str
        One of :data:`models.initial.SHAPES`.
    width_mm : float, optional
        Half-width of a gaussian or parabola (default y0/4).
    mu_s : float, optional
        Slope of the sandpile cone (default ``mu``).
    cells_per_width : int
        Cells across the initial half-width (and at least 200 cells across
        the domain).
    domain_mm : float, optional
        Outer end of the domain (default: estimated from the similarity
        solution and the drift, doubled while the dune reaches it).
    cell_mm : float, optional
        Cell size (overrides ``cells_per_width``); with ``domain_mm`` it fixes
        the grid, as a fit that compares runs needs.
    times_s : array_like, optional
        Snapshot times, s (increasing, >= 0; overrides ``n_snapshots`` and
        ``t_end_s``); t = 0 is always computed and kept only if listed.
    table_radius_mm : float, optional
        Radius R of the table, mm (None: a table without end).
    progress : bool
        A progress bar on stderr on runs longer than a second.

    Returns
    -------
    profilometry.io.lateral.LateralSet
        ``kind="model"``, ``geometry="rotating"``, with the scales as
        attributes and, with a table radius, ``table_radius_mm``, ``rim_mm``
        (y_rim), ``volume_lost_mm3`` and ``t_lost_s`` (the time it refers to).
    """
    _check(mu=(mu, 0, True), omega_rad_s=(abs(omega_rad_s) if omega_rad_s is not None else None, 0, True),
           delta_mm=(delta_mm, 0, False), volume_mm3=(volume_mm3, 0, True), y0_mm=(y0_mm, 0, True))
    if times_s is None:
        _check(t_end_s=(t_end_s, 0, True), n_snapshots=(n_snapshots, 2, False))
    _check_slopes(mu, mu_s)
    if abs(omega_rad_s) > MAX_OMEGA_RAD_S:
        raise ParameterError("omega_rad_s", f"must be at most {MAX_OMEGA_RAD_S:g} rad/s in magnitude, got {omega_rad_s!r}")
    if width_mm is not None:
        _check(width_mm=(width_mm, 0, True))
    _check(cells_per_width=(cells_per_width, 4, False))
    sc = rescaling(mu=mu, omega_rad_s=omega_rad_s, delta_mm=delta_mm, volume_mm3=volume_mm3, y0_mm=y0_mm)
    width_mm = y0_mm / 4 if width_mm is None else width_mm
    hw = _initial.half_width(initial, volume=volume_mm3, mu=mu, width=width_mm, mu_s=mu_s)
    if initial != "gaussian" and y0_mm - hw < 0:
        raise ParameterError("volume_mm3", f"the initial {initial} (half-width {hw:.4g} mm) crosses y = 0: move y0 out or reduce the volume")
    rim_hat = math.inf
    if table_radius_mm is not None:
        _check(table_radius_mm=(table_radius_mm, 0, True))
        if not table_radius_mm > delta_mm:
            raise ParameterError("table_radius_mm", f"must exceed delta ({delta_mm:g} mm): the blade must cross the table, got {table_radius_mm!r}")
        rim_mm = math.sqrt(table_radius_mm**2 - delta_mm**2)
        if not rim_mm > y0_mm + (hw if initial != "gaussian" else 0.0):
            raise ParameterError("table_radius_mm", f"the initial {initial} (from y0 = {y0_mm:g} mm, half-width {hw:.4g} mm) "
                                                    f"does not fit inside the rim at y = {rim_mm:.4g} mm, got {table_radius_mm!r}")
        rim_hat = rim_mm / y0_mm
    t_hat, keep = _snapshot_times(times_s, t_end_s, n_snapshots, sc.t0)
    reach = 1.0 + hw / y0_mm + sc.C * t_hat[-1] + float(_sim.rotating_extent(t_hat[-1], volume=0.5, mu=1.0, omega=1.0))
    L0 = 1.25 * reach if domain_mm is None else domain_mm / y0_mm
    dy = min(hw / y0_mm / cells_per_width, L0 / 200) if cell_mm is None else cell_mm / y0_mm

    # the grid the run starts on, and the largest the domain doubling may reach (3 doublings), no further than the rim
    first, largest = min(L0, rim_hat) / dy, min(8 * L0, rim_hat) / dy
    too_large = _too_large(first, largest)
    if too_large and cell_mm is None and domain_mm is None:
        # what makes it so fine: the pile's size next to y0 even before it spreads, or the spreading over time
        at_rest = 1.25 * (1.0 + hw / y0_mm)
        dy_rest = min(hw / y0_mm / 40, at_rest / 200)
        if _too_large(at_rest / dy_rest, 8 * at_rest / dy_rest):
            raise ParameterError("y0_mm", f"the initial {initial} (half-width {hw:.3g} mm) is too small next to y0 = {y0_mm:g} mm "
                                          f"to resolve on at most {MAX_CELLS:.3g} cells: move y0 in or increase the volume")
    dy_default = min(hw / y0_mm / 40, L0 / 200)
    param = _grid_param(too_large, _too_large(min(L0, rim_hat) / dy_default, min(8 * L0, rim_hat) / dy_default),
                        times_s is not None, cell_mm is not None)
    if param in ("t_end_s", "times_s") and sc.C * t_hat[-1] > 0.5 * reach:
        param = "delta_mm"  # the drift C t = mu delta t / H0 carries the dune away
    check_grid(first, largest, len(t_hat), param=param, what=f"the domain to t = {t_hat[-1] * sc.t0:g} s")

    def make_grid(scale):
        L = L0 * scale
        return Grid.uniform(0.0, L, max(int(math.ceil(L / dy)), 8))

    def initial_on(yhat):
        H = _initial.initial_profile(initial, yhat * y0_mm, volume=volume_mm3, mu=mu, y0=y0_mm, width=width_mm, mu_s=mu_s)
        return H / sc.H0

    sol = _run_growing(make_grid, rotating_equation(sc.C), initial_on, t_hat, rtol=rtol, method=method, rim=rim_hat,
                       progress=progress)
    attrs = {
        "kind": "model", "geometry": "rotating", "initial": initial, "mu": mu, "omega_rad_s": abs(omega_rad_s),
        "delta_mm": delta_mm, "volume_mm3": volume_mm3, "y0_mm": y0_mm, "H0_mm": sc.H0, "t0_s": sc.t0, "C": sc.C,
        "ub_mm_s": math.nan,
    }
    if table_radius_mm is not None:
        attrs.update(table_radius_mm=float(table_radius_mm), rim_mm=rim_hat * y0_mm)
    # int q dy in the rescaled units is 2 mu V / (H0^2 y0)
    volume_scale = sc.H0**2 * y0_mm / (2.0 * mu) if table_radius_mm is not None else None
    return _lateral_set(sol, y_scale=y0_mm, H_scale=sc.H0, t_scale=sc.t0, attrs=attrs, keep=keep, edge_mm=edge_mm,
                        volume_scale=volume_scale)


def rotating_model_for_experiment(
    *, mu: float, omega_rad_s: float, delta_mm: float, volume_mm3: float, y0_mm: float, t_end_s: float,
    n_snapshots: int, initial: str = "limited-sandpile", mu_s: float | None = None, edge_mm: float | None = None,
    table_radius_mm: float | None = None,
) -> LateralSet:
    """The rotating model for one experiment (the pipeline's entry point); see :func:`rotating_model`.

    ``edge_mm`` measures the model's edges at the experiment's edge threshold
    (mm) instead of the paper's 2e-4 H0, so that the tracks compare;
    ``table_radius_mm`` ends the table there (grains leave beyond the rim).
    """
    return rotating_model(mu=mu, omega_rad_s=omega_rad_s, delta_mm=delta_mm, volume_mm3=volume_mm3, y0_mm=y0_mm,
                          t_end_s=t_end_s, n_snapshots=n_snapshots, initial=initial, mu_s=mu_s, edge_mm=edge_mm,
                          table_radius_mm=table_radius_mm)


def planar_model(
    *,
    mu: float,
    ub_mm_s: float,
    volume_mm3: float,
    y0_mm: float,
    t_end_s: float,
    n_snapshots: int,
    initial: str = "gaussian",
    width_mm: float | None = None,
    mu_s: float | None = None,
    cells_per_width: int = 40,
    rtol: float = 1e-4,
    method: str = "BDF",
    progress: bool = False,
) -> LateralSet:
    """The planar bulldozer, eq. (pb), in physical units.

    Solved in the units L0 = (2 mu V)^(1/3) (so that int H^2 dy = 1) and
    t0 = mu L0 / |U_b|; film and edge thresholds 1e-4 L0 and 2e-4 L0.
    Parameters as in :func:`rotating_model`, with ``ub_mm_s`` the blade speed
    |U_b| in mm/s; ``width_mm`` defaults to L0; ``progress``: a bar on stderr.

    Returns
    -------
    profilometry.io.lateral.LateralSet
        ``kind="model"``, ``geometry="planar"``; ``H0_mm`` = L0, ``t0_s`` = t0.
    """
    _check(mu=(mu, 0, True), ub_mm_s=(abs(ub_mm_s) if ub_mm_s is not None else None, 0, True),
           volume_mm3=(volume_mm3, 0, True), y0_mm=(y0_mm, -math.inf, True), t_end_s=(t_end_s, 0, True),
           n_snapshots=(n_snapshots, 2, False), cells_per_width=(cells_per_width, 4, False))
    _check_slopes(mu, mu_s)
    if abs(ub_mm_s) > MAX_UB_MM_S:
        raise ParameterError("ub_mm_s", f"must be at most {MAX_UB_MM_S:g} mm/s in magnitude, got {ub_mm_s!r}")
    if width_mm is not None:
        _check(width_mm=(width_mm, 0, True))
    L0 = (2.0 * mu * volume_mm3) ** (1.0 / 3.0)
    t0 = mu * L0 / abs(ub_mm_s)
    width_mm = L0 if width_mm is None else width_mm
    hw = _initial.half_width(initial, volume=volume_mm3, mu=mu, width=width_mm, mu_s=mu_s) / L0
    t_hat = np.linspace(0.0, t_end_s / t0, int(n_snapshots))
    reach = 1.25 * (hw + float(_sim.planar_extent(t_hat[-1], volume=0.5, mu=1.0, speed=1.0)))
    dy = min(hw / cells_per_width, reach / 200)
    c = y0_mm / L0

    first, largest = 2 * reach / dy, 16 * reach / dy
    dy_default = min(hw / 40, reach / 200)
    check_grid(first, largest, len(t_hat), what=f"the domain to t = {t_end_s:g} s",
               param=_grid_param(_too_large(first, largest), _too_large(2 * reach / dy_default, 16 * reach / dy_default), False, False))

    def make_grid(scale):
        L = reach * scale
        return Grid.uniform(c - L, c + L, max(int(math.ceil(2 * L / dy)), 8))

    def initial_on(yhat):
        return _initial.initial_profile(initial, yhat * L0, volume=volume_mm3, mu=mu, y0=y0_mm, width=width_mm, mu_s=mu_s) / L0

    sol = _run_growing(make_grid, planar_equation(), initial_on, t_hat, rtol=rtol, method=method, progress=progress)
    attrs = {
        "kind": "model", "geometry": "planar", "initial": initial, "mu": mu, "ub_mm_s": abs(ub_mm_s),
        "omega_rad_s": math.nan, "delta_mm": math.nan, "volume_mm3": volume_mm3, "y0_mm": y0_mm,
        "H0_mm": L0, "t0_s": t0, "C": math.nan,
    }
    return _lateral_set(sol, y_scale=L0, H_scale=L0, t_scale=t0, attrs=attrs)
