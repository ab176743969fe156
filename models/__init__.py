"""Continuum models of bulldozed granular dunes (Sauret et al., section 4.1-4.2).

* :mod:`models.perpendicular` - the perpendicular mu(I) profile, eq. (B.10), by quadrature;
* :mod:`models.lateral` - lateral spreading along the blade: grid, equation (planar
  ``pb``, rotating ``advectiondiffusion`` / rescaled ``scal``), implicit solver,
  diagnostics and physical-unit drivers returning a ``LateralSet``;
* :mod:`models.similarity` - the similarity solutions (pbsim1-2, ssrot1-2);
* :mod:`models.initial` - initial lateral profiles (Gaussian, parabola, triangle,
  rearranged and slope-limited sandpiles);
* :mod:`models.fit` - least-squares mu and delta from edge tracks and H_max(t); mu1, mu2 (I0)
  of the mu(I) law from master curves;
* :mod:`models.rheology` - b, mu(I) and the table radius: defaults with their origins;
* :mod:`models.figures` - the paper's model figures 14-17 and the mu(I) fit's figure;
* :mod:`profilometry.app.model_cli` - ``profilometry model``.

The public names below are imported lazily by ``lazy_loader`` (``import models``
stays cheap for the command-line dispatcher and for ``models.dem``), as in every
package of the project.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(
    __name__,
    submodules=["dem", "figures", "fit", "initial", "lateral", "perpendicular", "rheology", "similarity"],
    submod_attrs={
        'perpendicular': ['G_MM_S2', 'OverturningError', 'PerpendicularProfile', 'friction_coefficient', 'inertia_number', 'inertial_bracket', 'surface_slope', 'perpendicular_profile', 'perpendicular_profile_for'],
        'lateral': ['FILM', 'EDGE', 'Grid', 'SpreadingEquation', 'planar_equation', 'rotating_equation', 'LateralSolution', 'solve', 'edge_positions', 'maximum_position', 'Rescaling', 'rescaling', 'rotating_model', 'rotating_model_for_experiment', 'planar_model', 'DomainTooSmallError'],
        'similarity': ['planar_extent', 'planar_hmax', 'planar_profile', 'rotating_extent', 'rotating_hmax', 'rotating_ymax', 'rotating_profile'],
        'initial': ['SHAPES', 'gaussian', 'parabola', 'triangle', 'rearranged_sandpile', 'limited_sandpile', 'initial_profile'],
        'fit': ['FitResult', 'fit_rotating', 'MuIFit', 'fit_mu_i', 'master_model'],
        'rheology': ['LAYER_MM', 'TABLE_RADIUS_MM', 'PAPER_MU_I', 'ModelParameters', 'model_parameters'],
    },
)
