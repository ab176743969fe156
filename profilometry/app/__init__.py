"""The application layer: the pipeline, the step cache, typed results and every command's CLI.

The only layer that imports :mod:`calibration` and :mod:`models`.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(__name__, submodules=['acquire_cli', 'calibrate_cli', 'cli', 'compare_cli', 'dem_bundle', 'dem_cli', 'demo_cli', 'extract_cli', 'lateral_cli', 'master_cli', 'model_cli', 'pipeline', 'pipeline_cli', 'results', 'steps'])
