"""The rig file (``rig.json``, docs/spec.md §3): read, write, JSON text."""

from __future__ import annotations

import json
import os
from pathlib import Path

from profilometry.core.errors import InputError
from profilometry.core.files import atomic_path, json_text, read_text
from profilometry.core.rig import Rig, rig_from_dict, rig_to_dict

__all__ = ["load_rig", "save_rig", "rig_json"]

#: Largest rig file read (bytes): one is a few kB.
MAX_RIG_BYTES = 16 * 2**20


def load_rig(path: str | os.PathLike) -> Rig:
    """Read and validate a ``rig.json``; :class:`InputError` names the file and the problem."""
    p = Path(path)
    text = read_text(p, "rig file", max_bytes=MAX_RIG_BYTES)  # a byte-order mark dropped; UTF-16, Latin-1, binary named
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: not valid JSON ({exc})") from None
    except RecursionError:
        raise InputError(f"{p}: not valid JSON (objects or arrays nested too deep)") from None
    except ValueError:  # Python's limit on the digits of an integer (4300)
        raise InputError(f"{p}: not a rig file (an integer of more than 4300 digits)") from None
    if not isinstance(d, dict):
        raise InputError(f"{p}: not a rig file (JSON {type(d).__name__}, expected an object)")
    return rig_from_dict(d, str(p))


def rig_json(rig: Rig) -> str:
    """The rig file's text (valid JSON: a non-finite number, e.g. a quality figure that could not be measured, is null)."""
    return json_text(rig_to_dict(rig), indent=2)


def save_rig(rig: Rig, path: str | os.PathLike) -> Path:
    """Write ``rig.json`` atomically (temporary name, then rename)."""
    with atomic_path(path) as tmp:
        tmp.write_text(rig_json(rig) + "\n")
    return Path(path)
