"""The rig file (``rig.json``, SPEC.md section 3): read, write, JSON text."""

from __future__ import annotations

import json
import os
from pathlib import Path

from profilometry.core.errors import InputError
from profilometry.core.files import atomic_path, json_text, require_file
from profilometry.core.rig import Rig, rig_from_dict, rig_to_dict

__all__ = ["load_rig", "save_rig", "rig_json"]


def load_rig(path: str | os.PathLike) -> Rig:
    """Read and validate a ``rig.json``; :class:`InputError` names the file and the problem."""
    p = require_file(path, "rig file")
    try:
        d = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: not valid JSON ({exc})") from None
    return rig_from_dict(d, str(p))


def rig_json(rig: Rig) -> str:
    """The rig file's text (valid JSON: a non-finite number, e.g. a quality figure that could not be measured, is null)."""
    return json_text(rig_to_dict(rig), indent=2)


def save_rig(rig: Rig, path: str | os.PathLike) -> Path:
    """Write ``rig.json`` atomically (temporary name, then rename)."""
    with atomic_path(path) as tmp:
        tmp.write_text(rig_json(rig) + "\n")
    return Path(path)
