"""Laser profilometry of bulldozed granular dunes.

The package turns films of a laser line on a dune into heights h(x, y, t) in mm
and those into the physics of Sauret et al., *Bulldozing of granular material*:
master curves, lateral profiles and edge tracks.  Coordinates and file formats
follow ``SPEC.md``: world frame in mm (x perpendicular to the blade, y along
it, z up, z = 0 the top of the underlying layer), image pixels (u, v) with
OpenCV's convention.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
