"""Laser profilometry of bulldozed granular dunes.

The package turns films of a laser line on a dune into heights h(x, y, t) in mm
and those into the physics of Sauret et al., *Bulldozing of granular material*:
master curves, lateral profiles and edge tracks.  Coordinates and file formats
follow ``docs/spec.md``: world frame in mm (x perpendicular to the blade, y along
it, z up, z = 0 the top of the underlying layer), image pixels (u, v) with
OpenCV's convention.

Layers, bottom to top (each imports only from below; import-linter checks it):
:mod:`profilometry.core` (foundation), :mod:`profilometry.io` (file formats),
:mod:`profilometry.extract`, :mod:`profilometry.analysis`, :mod:`profilometry.plots`
(algorithms, beside the sibling packages ``calibration`` and ``models``),
:mod:`profilometry.synthetic` (the virtual rig), :mod:`profilometry.acquire`,
:mod:`profilometry.app` (pipeline and command line).  Submodules and the names
below are loaded on first use (``lazy_loader``).
"""

import lazy_loader as _lazy

__version__ = "0.1.0"

__getattr__, __dir__, __all__ = _lazy.attach(
    __name__,
    submodules=["acquire", "analysis", "app", "core", "extract", "io", "plots", "synthetic"],
    submod_attrs={
        "io.rig": ["load_rig", "save_rig"],
        "io.profiles": ["read_profiles", "write_profiles"],
        "io.master": ["read_master", "write_master"],
        "io.lateral": ["read_lateral", "write_lateral"],
        "analysis.master": ["master_curve", "depth_series"],
        "analysis.lateral": ["lateral_profiles"],
        "app.pipeline": ["run_experiment"],
        "extract.extractor": ["LineExtractor"],
    },
)
__all__ = [*__all__, "__version__"]
