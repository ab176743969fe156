"""File formats and sources: HDF5 layouts (profiles, master curves, lateral sets, DEM predictions), ``rig.json``, ``experiment.toml``, frame-indexed CSVs, videos and image folders.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(__name__, submodules=['dem', 'experiment', 'frames', 'h5', 'lateral', 'master', 'profiles', 'rig', 'sources'])
