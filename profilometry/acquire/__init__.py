"""Recording an experiment (``profilometry acquire``), one module per concern.

- :mod:`~profilometry.acquire.cameras`: open ``--camera SPEC`` as a :class:`~profilometry.acquire.cameras.Camera`, its settings, its frames with their times;
- :mod:`~profilometry.acquire.pylon_camera`: machine-vision cameras through Basler's pylon SDK: GenICam features, frame ids, triggers;
- :mod:`~profilometry.acquire.timestamps`: dropped and late frames, the frames log ``frames.csv``;
- :mod:`~profilometry.acquire.writers`: the lossless writers (PNG, FFV1) and the sink that feeds them;
- :mod:`~profilometry.acquire.traverse`: the traverse position log joined to the frames -> ``traverse.csv``;
- :mod:`~profilometry.acquire.serial_traverse`: positions read from a serial port during the recording;
- :mod:`~profilometry.acquire.metadata`: ``camera.json``, ``experiment.toml``, the run folder;
- :mod:`~profilometry.acquire.live`: the live preview;
- :mod:`~profilometry.acquire.recorder`: the capture loop (frames -> sink) and the driver :func:`~profilometry.acquire.recorder.acquire`.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(__name__, submodules=['cameras', 'live', 'metadata', 'pylon_camera', 'recorder', 'serial_traverse', 'timestamps', 'traverse', 'writers'], submod_attrs={'recorder': ['acquire']})
