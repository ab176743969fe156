"""Heights from frames of a laser line (``profilometry extract``).

- :mod:`~profilometry.extract.signal`, :mod:`~profilometry.extract.line`, :mod:`~profilometry.extract.triangulate`:
  pure functions on arrays (laser signal, sub-pixel line, search band, rays on the sheet, speckle smoothing);
- :mod:`~profilometry.extract.extractor`: :class:`~profilometry.extract.extractor.LineExtractor`, one frame -> one profile;
- :mod:`~profilometry.extract.batch`: :func:`~profilometry.extract.batch.batch`, any iterable of frames -> a sink, in workers;
- :mod:`~profilometry.extract.driver`: :func:`~profilometry.extract.driver.extract`, a source -> ``profiles.h5``;
- :mod:`~profilometry.extract.baseline`: the plain baseline that accuracy and speed are measured against.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(__name__, submodules=['baseline', 'batch', 'driver', 'extractor', 'line', 'signal', 'triangulate'], submod_attrs={'extractor': ['LineExtractor'], 'batch': ['batch'], 'driver': ['extract']})
