"""The experiment file (``experiment.toml``): describe an experiment once.

Paths are relative to the TOML file.  Unknown keys and wrong types are
:class:`~profilometry.core.errors.ConfigError` naming the file, the key and the
value as written (``experiment.toml: [video] dx_mm = 0: must be positive``).
A library function that rejects a value taken from the file raises a
:class:`~profilometry.core.errors.ParameterError` naming its own parameter;
:data:`STEP_KEYS` says which key each step's parameters come from and
:meth:`Experiment.reworded` turns the error into the same words.  Example::

    [experiment]
    name = "sand_m1000_r250"
    material = "aquarium_sand"      # a name from the paper's table 1
    mass_g = 1000.0
    r0_mm = 250.0
    omega_rad_s = 0.05
    delta_mm = 10.0
    t0_s = 1.2                      # seconds into the video when the pile touches the blade
    fps = 25.0                      # overrides the video's own frame rate
    # mu = 0.73  rho_g_cm3 = 1.58  d_mm = 0.9   (override table 1)

    [calibration]                   # either an existing rig ...
    rig = "rig.json"
    # ... or the board images (then the rig is calibrated and cached)
    board = "9x6"
    square_mm = 25.0
    intrinsics = "cal/intrinsics/*.png"
    table = "cal/table.png"
    origin_mm = [30.0, 175.0]
    yaw_deg = 0.0
    laser_on = "cal/laser/*_on.png"
    laser_off = "cal/laser/*_off.png"
    laser_colour = "red"

    [video]                         # perpendicular profiles at a fixed laser position
    source = "dune.avi"             # a video, a folder of images or a glob
    reference = "flat.png"          # optional: the flat layer before the dune arrives
    x_range_mm = [0.0, 300.0]
    dx_mm = 0.5

    [sweep]                         # optional: a traverse sweep along the blade
    source = "sweep.avi"
    traverse = "traverse.csv"       # frame,y_offset_mm
    reference = "flat_sweep.png"
    t0_s = -2.0                     # this source's own t0 and fps override [experiment]'s
    fps = 4.0

    [analysis]
    master_start_s = 20.0           # optional; automatic window if absent
    master_count = 12
    master_every_s = 2.0
    edge_mm = 1.0
    smooth_mm = 6.0                 # optional: speckle-smoothing window (mm); default automatic
"""

from __future__ import annotations

import difflib
import os
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from profilometry.core.errors import ConfigError, InputError, ParameterError, reword

__all__ = ["SCHEMA", "STEP_KEYS", "Experiment", "load_experiment", "format_experiment_toml", "experiment_from_dict"]

_NUM = (int, float)
_POS = "positive"
_PATH = "path"
_GLOB = "glob"
_PAIR = "pair"

#: section -> key -> type (a Python type or tuple, or one of "positive", "path", "glob", "pair"), None = free.
#: "positive" is a number > 0: quantities that cannot be zero or negative fail here, before any step runs.
SCHEMA: dict[str, dict[str, object]] = {
    "experiment": {
        "name": str, "material": str, "mass_g": _POS, "r0_mm": _POS, "omega_rad_s": _NUM,
        "delta_mm": _NUM, "t0_s": _NUM, "fps": _POS, "mu": _POS, "rho_g_cm3": _POS, "d_mm": _POS,
        "y0_mm": _NUM, "notes": str, "date": str, "operator": str,
    },
    "calibration": {
        "rig": _PATH, "board": str, "square_mm": _POS, "intrinsics": _GLOB, "table": _PATH,
        "origin_mm": _PAIR, "yaw_deg": _NUM, "laser_on": _GLOB, "laser_off": _GLOB, "laser_colour": str,
    },
    "video": {"source": _GLOB, "reference": _PATH, "x_range_mm": _PAIR, "dx_mm": _POS, "traverse": _PATH, "t0_s": _NUM, "fps": _POS},
    "sweep": {"source": _GLOB, "reference": _PATH, "traverse": _PATH, "x_range_mm": _PAIR, "dx_mm": _POS, "t0_s": _NUM, "fps": _POS},
    "analysis": {
        "master_start_s": _NUM, "master_count": int, "master_every_s": _POS, "edge_mm": _POS, "smooth_mm": _NUM,
        "method": str, "mu1_deg": _NUM, "mu2_deg": _NUM, "I0": _POS,
    },
    "camera": None,  # free-form: what the camera reported during acquisition
    "acquisition": None,  # free-form: acquisition log summary
}

#: Where the pipeline's steps take their library parameters from: step -> parameter ->
#: the (section, key) pairs that give it, first found wins.  ``"{source}"`` is the step's
#: own source section (``video`` or ``sweep``).  Parameters the pipeline derives (a speed
#: from omega and y, a volume from the mass) are not listed: their errors keep the
#: parameter's name.
STEP_KEYS: dict[str, dict[str, tuple[tuple[str, str], ...]]] = {
    "calibrate": {
        "board": (("calibration", "board"),),
        "square_mm": (("calibration", "square_mm"),),
        "intrinsics": (("calibration", "intrinsics"),),
        "table": (("calibration", "table"),),
        "origin_xy": (("calibration", "origin_mm"),),
        "yaw_deg": (("calibration", "yaw_deg"),),
        "laser_on": (("calibration", "laser_on"),),
        "laser_off": (("calibration", "laser_off"),),
        "laser_colour": (("calibration", "laser_colour"),),
        "rig": (("calibration", "rig"),),
    },
    "extract": {
        "source": (("{source}", "source"),),
        "reference": (("{source}", "reference"),),
        "fps": (("{source}", "fps"), ("experiment", "fps")),
        "t0": (("{source}", "t0_s"), ("experiment", "t0_s")),
        "x_range": (("{source}", "x_range_mm"),),
        "dx": (("{source}", "dx_mm"),),
        "traverse": (("{source}", "traverse"),),
        "smooth_mm": (("analysis", "smooth_mm"),),
        "method": (("analysis", "method"),),
    },
    "master-curve": {
        "start": (("analysis", "master_start_s"),),
        "count": (("analysis", "master_count"),),
        "every": (("analysis", "master_every_s"),),
    },
    "lateral": {
        "edge_mm": (("analysis", "edge_mm"),),
        "y0": (("experiment", "y0_mm"), ("experiment", "r0_mm")),
    },
    "model-perpendicular": {
        "mu1_deg": (("analysis", "mu1_deg"),),
        "mu2_deg": (("analysis", "mu2_deg"),),
        "I0": (("analysis", "I0"),),
        "d_mm": (("experiment", "d_mm"),),
    },
    "model-lateral": {
        "omega_rad_s": (("experiment", "omega_rad_s"),),
        "delta_mm": (("experiment", "delta_mm"),),
        "y0_mm": (("experiment", "y0_mm"), ("experiment", "r0_mm")),
    },
}

_TYPE_NAMES = {str: "a string", int: "an integer", _NUM: "a number", _POS: "a positive number", _PATH: "a path (string)",
               _GLOB: "a path or glob (string)", _PAIR: "a pair of numbers [a, b]"}


@dataclass
class Experiment:
    """A validated experiment description.

    Attributes
    ----------
    path : pathlib.Path
        The TOML file as it was given (paths inside are resolved relative to its folder).
    sections : dict
        ``{section: {key: value}}`` with paths resolved to absolute strings.
    raw : dict
        The same values as written in the file (for messages).
    """

    path: Path
    sections: dict = field(default_factory=dict)
    raw: dict = field(default_factory=dict, repr=False)

    def get(self, section: str, key: str, default=None):
        return self.sections.get(section, {}).get(key, default)

    @property
    def name(self) -> str:
        return str(self.get("experiment", "name", self.path.stem))

    def metadata(self) -> dict:
        """Experiment parameters for file attributes (numbers and strings)."""
        return {k: v for k, v in self.sections.get("experiment", {}).items()}

    def describe(self, section: str, key: str) -> str:
        """``"experiment.toml: [video] dx_mm = 0"``: the file, the key and its value as written."""
        body = self.raw.get(section, {})
        value = body[key] if key in body else self.get(section, key)
        return f"{self.path}: [{section}] {key} = {_toml_value(value)}"

    def _key_of(self, step: str, param: str, source: str | None) -> tuple[str, str] | None:
        for section, key in STEP_KEYS.get(step, {}).get(param, ()):
            section = section.format(source=source or "")
            if key in self.sections.get(section, {}):
                return section, key
        return None

    def step_values(self, step: str, *, source: str | None = None) -> dict:
        """The parameters of ``step`` that this file gives (:data:`STEP_KEYS`), ``{param: value}``."""
        out = {}
        for param in STEP_KEYS.get(step, {}):
            found = self._key_of(step, param, source)
            if found is not None:
                out[param] = self.get(*found)
        return out

    def where(self, step: str, param: str, *, source: str | None = None) -> str | None:
        """What the user wrote for ``step``'s parameter ``param``: :meth:`describe` of its key, or None."""
        found = self._key_of(step, param, source)
        return self.describe(*found) if found is not None else None

    @contextmanager
    def reworded(self, step: str, *, source: str | None = None) -> Iterator[None]:
        """Re-raise a :class:`ParameterError` of ``step``'s library call under the key that gave the value.

        >>> exp = experiment_from_dict({"video": {"source": "a.avi", "dx_mm": 0.5}, "calibration": {"rig": "r.json"}},
        ...                            "experiment.toml")
        >>> try:
        ...     with exp.reworded("extract", source="video"):
        ...         raise ParameterError("dx", "must be below the x range, got 0.5")
        ... except ParameterError as exc:
        ...     print(exc)
        experiment.toml: [video] dx_mm = 0.5: must be below the x range, got 0.5

        A parameter the file did not give keeps its name (``dx: ...``) and is not
        re-worded again by the command line: the value did not come from a flag.
        """
        try:
            yield
        except ParameterError as exc:
            raise reword(exc, lambda p: self.where(step, p, source=source) or p) from None


def _check_value(value, kind, where: str):
    if kind is str or kind in (_PATH, _GLOB):
        ok = isinstance(value, str) and (kind is str or value.strip() != "")
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind == _NUM:
        ok = isinstance(value, _NUM) and not isinstance(value, bool)
    elif kind == _POS:
        if not isinstance(value, _NUM) or isinstance(value, bool):
            raise ConfigError(f"{where}: must be a number")
        ok = value > 0  # NaN is not
        if not ok:
            raise ConfigError(f"{where}: must be positive")
    elif kind == _PAIR:
        ok = isinstance(value, list) and len(value) == 2 and all(isinstance(v, _NUM) and not isinstance(v, bool) for v in value)
    else:  # pragma: no cover
        ok = True
    if not ok:
        raise ConfigError(f"{where}: must be {_TYPE_NAMES.get(kind, kind)}")


def experiment_from_dict(data: dict, path: str | os.PathLike) -> Experiment:
    """Validate a parsed TOML mapping; resolve paths relative to ``path``'s folder."""
    path = Path(path)
    base = path.parent.resolve()
    sections: dict = {}
    for sec, body in data.items():
        if sec not in SCHEMA:
            raise ConfigError(f"{path}: unknown section [{sec}] (known: {', '.join(SCHEMA)})")
        if not isinstance(body, dict):
            raise ConfigError(f"{path}: {sec} must be a [{sec}] table")
        keys = SCHEMA[sec]
        out = {}
        for key, value in body.items():
            where = f"{path}: [{sec}] {key} = {_toml_value(value)}"
            if keys is None:
                out[key] = value
                continue
            if key not in keys:

                near = difflib.get_close_matches(key, list(keys), n=1)
                hint = f" (did you mean {near[0]!r}?)" if near else ""
                raise ConfigError(f"{path}: [{sec}] {key}: unknown key{hint}")
            kind = keys[key]
            _check_value(value, kind, where)
            if kind in (_PATH, _GLOB):
                p = Path(value).expanduser()
                value = str(p if p.is_absolute() else base / p)
            if kind == _PAIR:
                value = [float(v) for v in value]
            out[key] = value
        sections[sec] = out
    video = sections.get("video")
    sweep = sections.get("sweep")
    if not video and not sweep:
        raise ConfigError(f"{path}: needs a [video] or a [sweep] section with a source")
    for sec in ("video", "sweep"):
        if sec in sections and "source" not in sections[sec]:
            raise ConfigError(f"{path}: [{sec}] source is missing")
    if sweep is not None and "traverse" not in sweep:
        raise ConfigError(f"{path}: [sweep] traverse is missing (a CSV frame,y_offset_mm)")
    cal = sections.get("calibration", {})
    if "rig" not in cal:
        missing = [k for k in ("intrinsics", "table", "origin_mm") if k not in cal]
        if missing:
            raise ConfigError(f"{path}: [calibration] needs rig = \"rig.json\" or the board images ({', '.join(missing)} missing)")
        if "laser_on" not in cal:
            raise ConfigError(f"{path}: [calibration] laser_on is missing (laser images to find the sheet)")
    return Experiment(path, sections, raw=data)


def load_experiment(path: str | os.PathLike) -> Experiment:
    """Read and validate ``experiment.toml``."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: experiment file not found")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text file") from None
    return experiment_from_dict(data, p)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, os.PathLike):
        v = os.fspath(v)
    s = str(v).replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{s}"'


def format_experiment_toml(sections: dict, *, header: str = "") -> str:
    """TOML text of ``{section: {key: value}}`` (flat tables of strings, numbers, lists)."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    for sec, body in sections.items():
        if lines:
            lines.append("")
        lines.append(f"[{sec}]")
        for k, v in body.items():
            if v is None:
                continue
            lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"
