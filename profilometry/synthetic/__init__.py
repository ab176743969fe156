"""The virtual rig: synthetic cameras, boards, laser sheets and dunes with known truth.

Used by the tests, by ``sample_data/make_sample_data.py`` and by anyone who
wants to plan a camera and laser set-up before building it.  Modules:

- ``_sensor``: laser colours, sensor exposure (noise, saturation), compression,
  supersampling helpers shared by the renderers;
- ``boards``: chessboards at any pose, the table board, laser lines on boards;
- ``laser``: laser-line frames on a dune surface (speckle, grain texture, video);
- ``dune``: the dune model of synthetic experiments and its ground truth;
- ``flow``: textured frames of grains carried by the table and a known surface flow (PIV truth).
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(__name__, submodules=["boards", "dune", "flow", "laser", "virtual_camera"])
