"""The foundation: errors, geometry, laser colours, materials, rig and data types, the measures and scales every layer shares, file helpers.

Imports nothing above itself; :mod:`calibration` and :mod:`models` use only this layer.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(__name__, submodules=['colours', 'errors', 'files', 'geometry', 'materials', 'measures', 'rig', 'scales', 'types'])
