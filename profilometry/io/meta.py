"""Experiment metadata given as ``key=value`` text (``--meta`` of ``extract`` and ``acquire``).

:func:`parse_meta` turns ``["material=sand", "mass_g=1000"]`` into a table:
the keys of the ``[experiment]`` table of ``experiment.toml``
(:data:`profilometry.io.experiment.SCHEMA`) get that table's types, other keys
a number where the value reads as one, else the text.  The same table goes
into ``profiles.h5``'s root attributes or, checked as that file would be,
into ``experiment.toml``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping

from profilometry.core.errors import ParameterError
from profilometry.io.experiment import SCHEMA, experiment_from_dict

__all__ = ["parse_meta", "check_experiment_meta", "RESERVED_KEYS"]

#: root attributes of the output files that metadata may not replace: the format and the provenance
#: (docs/spec.md §8; :func:`profilometry.io.h5.provenance`), and any ``*_sha256``
RESERVED_KEYS = ("format", "source", "rig", "software", "created", "command", "source_sha256", "rig_file", "rig_sha256",
                 "experiment", "experiment_sha256", "reference", "traverse", "frames_log")


def _number(text: str) -> int | float | None:
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return None


def _typed(key: str, text: str):
    """The value of ``key=text``: the [experiment] schema's type for its keys, else a number where the text reads as one."""
    kind = SCHEMA["experiment"].get(key)
    if kind is str:
        return text
    num = _number(text)
    if kind is None:
        return text if num is None else num
    if num is None or not math.isfinite(num):
        return text  # the schema check names the key and the file
    return int(num) if kind is int else float(num)


def parse_meta(items: Iterable[str] | None, *, toml_path: str | os.PathLike | None = None) -> dict:
    """``["material=sand", "mass_g=1000"]`` -> ``{"material": "sand", "mass_g": 1000.0}``.

    Parameters
    ----------
    items : iterable of str
        ``"key=value"`` strings; keys of letters, digits and ``_``, not one of
        :data:`RESERVED_KEYS`.
    toml_path : path-like, optional
        Check the table as the ``[experiment]`` table of this experiment file
        (:func:`check_experiment_meta`): its keys only, its types.

    Returns
    -------
    dict
        Values typed by the ``[experiment]`` schema where the key is in it
        (a string stays a string), else int, float or the text.

    Raises
    ------
    ParameterError
        ``meta``: an item without ``=``, a bad or reserved key.
    ConfigError
        With ``toml_path``: an unknown key or a bad value, as the file would give.

    Examples
    --------
    >>> parse_meta(["name=run 1", "mass_g=1000", "count=3", "note=x"])
    {'name': 'run 1', 'mass_g': 1000.0, 'count': 3, 'note': 'x'}
    """
    out: dict = {}
    for item in items or []:
        if "=" not in item:
            raise ParameterError("meta", f"expected key=value, got {item!r}")
        key, value = (s.strip() for s in item.split("=", 1))
        if not key or not key.replace("_", "").isalnum():
            raise ParameterError("meta", f"bad key {key!r} in {item!r} (letters, digits, _)")
        if key in RESERVED_KEYS or key.endswith("_sha256"):
            raise ParameterError("meta", f"key {key!r} is reserved (the file records it from the inputs themselves)")
        if not value.isprintable():
            raise ParameterError("meta", f"the value of {key!r} holds control characters (a newline, an escape, a NUL)")
        out[key] = _typed(key, value)
    if toml_path is not None:
        check_experiment_meta(out, toml_path)
    return out


def check_experiment_meta(table: Mapping, toml_path: str | os.PathLike) -> None:
    """:class:`~profilometry.core.errors.ConfigError` naming ``toml_path`` unless ``table`` is a valid ``[experiment]`` table."""
    experiment_from_dict({"experiment": dict(table), "calibration": {"rig": "rig.json"}, "video": {"source": "frames"}}, toml_path)
