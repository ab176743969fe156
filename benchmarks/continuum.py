"""Benchmark: a figure-15-sized planar bulldozer run, timed against two baselines.

The run of the paper's figure 15: H(y, 0) = exp(-y^2/10) + 1e-4 on
-60 < y < 60, up to t = 1e3 mu/|U_b|, ten snapshots equally spaced in t^2.

* ``implicit (sparse Jacobian)``: :func:`models.lateral.solve` (SciPy BDF with
  the exact tridiagonal Jacobian, sparse LU);
* ``implicit (dense FD Jacobian)``: the same integrator without the Jacobian,
  so SciPy builds a dense one by finite differences and factorises it densely;
* ``explicit``: forward Euler on the same finite volumes at 0.45 of the
  stability limit dt = dy^2 / (2 max D_eff), D_eff = (3/2) D H.

Each is run on the figure's grid (480 cells) and, with ``--fine``, the sparse
implicit and explicit ones on a 4x finer grid; timed (best of ``--repeat``)
and checked against the similarity solution (Y and H_max at t = 1e3).  Run on one core::

    OMP_NUM_THREADS=1 python benchmarks/continuum.py [--repeat 3] [--fine]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
from dataclasses import replace

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from models import similarity as sim  # noqa: E402
from models.lateral import FILM, Grid, edge_positions, maximum_position, planar_equation, solve  # noqa: E402

T_END = 1e3
T_SNAP = np.sqrt(np.linspace(0.0, T_END**2, 11))


def _initial(grid):
    return np.exp(-grid.centers**2 / 10)


def run_sparse(grid):
    sol = solve(planar_equation(), grid, _initial(grid), T_SNAP)
    return sol.t, sol.H[-1] ** 2, sol.stats["nfev"]


def run_dense(grid):
    eq = planar_equation()

    eq = replace(eq, background=FILM)
    q0 = (_initial(grid) + FILM) ** 2
    with np.errstate(invalid="ignore", over="ignore"):
        sol = solve_ivp(lambda t, q: eq.rate(q, grid), (0.0, T_END), q0, method="BDF", t_eval=T_SNAP,
                        rtol=1e-4, atol=0.1 * FILM**2)
    return sol.t, sol.y[:, -1], sol.nfev


def run_explicit(grid):
    eq = planar_equation()
    q = (_initial(grid) + FILM) ** 2
    dy = grid.widths.min()
    t, n = 0.0, 0
    while t < T_END:
        dt = min(0.45 * dy**2 / (2 * eq.diffusion * 1.5 * np.sqrt(q.max())), T_END - t)
        q = q + dt * eq.rate(q, grid)
        t += dt
        n += 1
    return None, q, n


def check(grid, q_end):
    H = np.sqrt(np.clip(q_end, 0, None))
    V = (grid.integrate(H**2) - FILM**2 * (grid.edges[-1] - grid.edges[0])) / 2

    _, yp = edge_positions(grid.centers, H)
    _, hm = maximum_position(grid.centers, H)
    return yp / sim.planar_extent(T_END, volume=V, mu=1, speed=1), hm / sim.planar_hmax(T_END, volume=V, mu=1, speed=1)


def timed(fn, grid, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(grid)
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--fine", action="store_true", help="also run the 4x finer grid (slow baselines)")
    args = ap.parse_args(argv)
    sizes = [480, 1920] if args.fine else [480]
    print(f"figure-15 run: Gaussian exp(-y^2/10) + 1e-4, t <= {T_END:g} mu/|U_b|, best of {args.repeat}")
    for n in sizes:
        grid = Grid.uniform(-60.0, 60.0, n)
        rows = []
        methods = [("implicit (sparse Jacobian)", run_sparse), ("implicit (dense FD Jacobian)", run_dense),
                   ("explicit (forward Euler)", run_explicit)]
        if n > 480:  # the dense finite-difference Jacobian takes minutes there
            methods.pop(1)
        for name, fn in methods:
            rep = args.repeat if name.startswith("implicit (sparse") or n <= 480 else 1
            sec, (_, q_end, count) = timed(fn, grid, rep)
            y_ratio, h_ratio = check(grid, q_end)
            rows.append((name, sec, count, y_ratio, h_ratio))
            print(f"  ... {n} cells, {name}: {sec:.3f} s", file=sys.stderr, flush=True)
        base = rows[0][1]
        print(f"\n{n} cells (dy = {120 / n:.3g}):")
        print(f"  {'method':<30}{'time s':>9}{'evals/steps':>13}{'Y/Y_sim':>10}{'Hmax/sim':>10}{'time/ours':>11}")
        for name, sec, count, yr, hr in rows:
            print(f"  {name:<30}{sec:9.3f}{count:13d}{yr:10.4f}{hr:10.4f}{sec / base:11.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
