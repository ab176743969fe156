"""Figures in the paper's style (matplotlib, Agg; files written atomically).
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(__name__, submodules=['compare', 'figures'])
