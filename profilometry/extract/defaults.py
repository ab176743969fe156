"""The per-frame options' choices and defaults, in a module without imports: the command line reads them for its
help without importing the extractor (OpenCV, SciPy).  :mod:`~profilometry.extract.extractor` and
:mod:`~profilometry.extract.line` document them and export them too."""

__all__ = ["METHODS", "DEFAULT_METHOD", "DEFAULT_SMOOTH_MM", "DEFAULT_SMOOTH_DEGREE"]

#: the sub-pixel detectors (profilometry.extract.line)
METHODS = ("steger", "gauss", "com")
#: default sub-pixel detector, chosen by the error measured on rendered speckled frames (see profilometry.extract.line)
DEFAULT_METHOD = "com"
#: default speckle-smoothing window along the line: "auto" = 0.3 of the dune's visible extent in x,
#: between AUTO_SMOOTH_MIN_MM and MAX_SMOOTH_MM (edge-preserving; see triangulate.smooth_resample)
DEFAULT_SMOOTH_MM = "auto"
#: degree of the local polynomials of the speckle smoothing: None = automatic, parabolas (2) for windows of at least
#: PARABOLA_MIN_MM, straight lines (1) for shorter ones (a parabola over a few mm is only noisier)
DEFAULT_SMOOTH_DEGREE = None
