"""A recording's metadata: ``camera.json``, ``experiment.toml`` (for ``profilometry run``), the run folder.

``experiment.toml`` is written before the first frame and rewritten at the
end with the acquisition summary, each time atomically and only once it loads
as an experiment file (:mod:`profilometry.io.experiment`).  The
``[experiment]`` table comes from ``--meta`` (:func:`profilometry.io.meta.parse_meta`).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from profilometry.core.errors import ParameterError
from profilometry.core.files import atomic_path, software_string
from profilometry.io.experiment import experiment_from_dict, format_experiment_toml

__all__ = ["experiment_sections", "write_experiment_toml", "check_run_dir"]


def check_run_dir(run_dir: Path) -> None:
    """:class:`ParameterError` (``run_dir``) unless ``run_dir`` is missing or an empty folder: a recording never overwrites another."""
    if run_dir.exists():
        if not run_dir.is_dir():
            raise ParameterError("run_dir", f"{run_dir}: exists and is not a folder")
        if any(run_dir.iterdir()):
            raise ParameterError("run_dir", f"{run_dir}: exists and is not empty (an older recording is never overwritten; choose a new folder)")


def experiment_sections(*, meta: dict, source: str, rig: str | None, traverse: str | None, camera: dict, acquisition: dict,
                        camera_features: dict | None = None) -> dict:
    """The sections of ``experiment.toml`` for a recording (paths relative to RUN_DIR).

    ``camera_features`` (a machine-vision camera's features set for the
    recording, as read back) become ``[camera.features]``, which
    ``profilometry acquire --features-from`` reads to set the next recording up the same way.
    """
    sections: dict = {"experiment": dict(meta)}
    if rig:
        sections["calibration"] = {"rig": rig}
    video = {"source": source}
    if traverse:
        video["traverse"] = traverse
    sections["video"] = video
    sections["camera"] = {k: v for k, v in camera.items() if isinstance(v, (str, int, float, bool))}
    if camera_features:
        sections["camera.features"] = {k: v for k, v in camera_features.items() if isinstance(v, (str, int, float, bool))}
    sections["acquisition"] = dict(acquisition)
    return sections


def write_experiment_toml(path: Path, sections: dict) -> None:
    """``experiment.toml`` from its sections, atomically, once it loads as an experiment file (a ``[calibration]`` may be missing)."""
    text = format_experiment_toml(sections, header=f"recorded by profilometry acquire ({software_string()})")

    parsed = tomllib.loads(text)
    if "calibration" not in parsed:  # to be added by the user (told so); everything else must load
        parsed["calibration"] = {"rig": "rig.json"}
    experiment_from_dict(parsed, path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
