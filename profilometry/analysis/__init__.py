"""Analysis of measured heights: master curves, lateral profiles and edge tracks, comparisons with models.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(__name__, submodules=['compare', 'lateral', 'master'])
