"""Lateral spreading of a bulldozed dune along the blade (paper, section 4.2).

All the models of the paper are conservation laws for q = H^2 (the area
H^2 / (2 mu) of each wedge-shaped cross-section, times 2 mu) of the form

    q_t + d/dy [ a q + b H^3 - D(y) d(H^3)/dy ] = 0,                      (*)

* planar bulldozer, eq. (pb), in time units mu/|U_b|:  a = b = 0, D = 1/3;
* rotating bulldozer, eq. (advectiondiffusion), in time units mu/Omega:
  a = mu delta, b = 1/3, D = y/3 on y > 0, no flux through y = 0;
* its rescaled form, eq. (scal): the same with a = C = mu delta / H0 in the
  variables y/y0, H/H0, t/t0.

The modules follow py-pde's layout (grid, equation, solver and storage apart):

* :mod:`.grid` - :class:`Grid`, the cell edges;
* :mod:`.equation` - :class:`SpreadingEquation` (fluxes, evolution rate and its
  tridiagonal Jacobian), :func:`planar_equation`, :func:`rotating_equation`;
* :mod:`.solver` - :func:`solve` (implicit BDF or Radau from SciPy with the
  sparse analytic Jacobian; snapshots are handed to a ``tracker`` callable, the
  solver never opens a file), :class:`LateralSolution` and the diagnostics
  (:func:`edge_positions`, :func:`maximum_position`: the experiment's rules of
  :mod:`profilometry.core.measures` applied to each snapshot);
* :mod:`.drivers` - :func:`rotating_model` and :func:`planar_model`, which take
  physical units (mm, s, rad/s) and return a
  :class:`profilometry.io.lateral.LateralSet`.

Discretisation: finite volumes on cell averages of q, so int H^2 dy is
conserved to rounding (the Jacobian is exact, hence the Newton iterations
conserve it too).  The diffusive flux is -D(y_f) (H^3_{i+1} - H^3_i)/dy, the
H^3 drift is centred (the cell Peclet number dy/y_f is at most 1), the
a q advection is upwind.  The paper's pre-wetted film (H = 1e-4 in the
solver's units) is added to the initial condition so that the diffusivity
3 D H / 2 never vanishes; edges are where H falls to 2e-4.

The public names below are imported lazily (``lazy_loader``), as in every
package of the project.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(
    __name__,
    submodules=["drivers", "equation", "grid", "solver"],
    submod_attrs={
        "grid": ["Grid"],
        "equation": ["SpreadingEquation", "planar_equation", "rotating_equation"],
        "solver": ["FILM", "EDGE", "LateralSolution", "solve", "edge_positions", "maximum_position"],
        "drivers": ["Rescaling", "rescaling", "rotating_model", "rotating_model_for_experiment", "planar_model",
                    "check_grid", "DomainTooSmallError"],
    },
)
