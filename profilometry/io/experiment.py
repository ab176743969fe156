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
    layer_mm = 15.0                 # depth b of the layer under the blade (default 15: the paper's blade height)
    table_radius_mm = 1100.0        # grains leave the rotating model beyond the rim (default: the paper's 2.2 m table)

    [calibration]                   # either an existing rig ...
    rig = "rig.json"
    # ... or the board images (then the rig is calibrated and cached)
    board = "9x6"                   # or "charuco:9x6[:DICT_5X5_100]" (then marker_mm, default 0.75 squares)
    square_mm = 25.0
    intrinsics = "cal/intrinsics/*.png"
    table = "cal/table.png"
    origin_mm = [30.0, 175.0]
    yaw_deg = 0.0
    # corner0 = "bottom-left"       # a board with no unique corner 0 (odd x odd squares): where it lies in the table image
    laser_on = "cal/laser/*_on.png"
    laser_off = "cal/laser/*_off.png"
    laser_colour = "red"
    reference = "cal/bare_table_on.png"   # optional: the bare table with the laser on; the sheet must meet z = 0
    reference_off = "cal/bare_table_off.png"   # on the line seen there (and the same frame with the laser off)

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
    mu1_deg = 21.0                  # the mu(I) law of the perpendicular model; absent: the defaults
    mu2_deg = 30.0                  # of models.rheology (the paper's for 1 mm ballotini, a stated
    I0 = 0.3                        # choice for the other materials), stated in summary.md

    [piv]                           # optional: surface velocity by PIV -> piv.h5, piv.png
    # source = "grains.avi"         # default: [video] source (its fps and t0_s too)
    window_px = 32                  # the options of `profilometry piv`: --window, --overlap, ...
    overlap_px = 16
    dt_frames = 1
    every = 5                       # frames between the pairs' starts; start, count, passes
    # x_range_mm = [0.0, 150.0]  y_range_mm = [150.0, 350.0]  step_mm = 5.0  fps = 25.0  t0_s = 1.2
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from profilometry.core.errors import ConfigError, InputError, ParameterError, printable, reword
from profilometry.core.files import read_text
from profilometry.core.materials import get_material

__all__ = ["SCHEMA", "STEP_KEYS", "Experiment", "load_experiment", "format_experiment_toml", "experiment_from_dict"]

_NUM = (int, float)
_PATH = "path"
_GLOB = "glob"

_INF = math.inf


@dataclass(frozen=True)
class Num:
    """A number in a range: ``lo < v`` (or ``<=``) and ``v <= hi`` (or ``<``), finite; ``integer`` for whole numbers.

    The bounds are what any experiment on a lab table can hold (a mass of at most
    100 kg, lengths of at most 100 m, times within about 11 days of the video's
    start): a value beyond them is a typo or a poisoned file, refused at load,
    before any step runs.
    """

    lo: float = -_INF
    hi: float = _INF
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False

    def problem(self, v) -> str | None:
        """What is wrong with ``v`` (None: nothing)."""
        if isinstance(v, bool) or not isinstance(v, int if self.integer else _NUM):
            return "must be an integer" if self.integer else "must be a number"
        if not math.isfinite(v):
            return "must be a finite number"
        lo_ok = v > self.lo if self.lo_open else v >= self.lo
        hi_ok = v < self.hi if self.hi_open else v <= self.hi
        if not lo_ok:
            if self.lo == 0 and self.lo_open:
                return "must be positive"
            return f"must be {'>' if self.lo_open else '>='} {self.lo:g}"
        if not hi_ok:
            return f"must be {'<' if self.hi_open else '<='} {self.hi:g}"
        return None


@dataclass(frozen=True)
class Pair:
    """Two numbers ``[a, b]``, each within ``bound`` in magnitude; ``increasing``: ``a < b``."""

    bound: float = 1e5
    increasing: bool = False

    def problem(self, v) -> str | None:
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, _NUM) and not isinstance(x, bool) for x in v)):
            return "must be a pair of numbers [a, b]"
        if not all(math.isfinite(x) for x in v):
            return "must be finite numbers"
        if not all(abs(x) <= self.bound for x in v):
            return f"must lie within ±{self.bound:g}"
        if self.increasing and not v[0] < v[1]:
            return "must be increasing: [a, b] with a < b"
        return None


#: Fastest rotating table (rad/s, about 48 rpm: a blade tip at 250 mm moving at 1.25 m/s); the rate is a magnitude.
MAX_OMEGA_RAD_S = 5.0
#: Plausible bounds (mm, s, g, rad/s, degrees): see :class:`Num`.
LENGTH_MM = 1e5
TIME_S = 1e6
_POS = Num(0.0, _INF, lo_open=True)  # any positive number
_PAIR = Pair()

#: Most points of an x grid (x_range_mm over dx_mm): a 0.01 mm step over 10 m.
MAX_X_POINTS = 1_000_000

#: Largest PIV window (px) and most correlation passes an experiment file may ask for.
MAX_PIV_WINDOW_PX = 4096
MAX_PIV_PASSES = 10

#: section -> key -> kind: a Python type, a :class:`Num` range, a :class:`Pair`, or one of "path", "glob"; None = free.
#: Quantities that cannot be zero, negative, non-finite or beyond any lab's table fail here, before any step runs.
SCHEMA: dict[str, dict[str, object]] = {
    "experiment": {
        "name": str, "material": str, "mass_g": Num(0, 1e5, lo_open=True), "r0_mm": Num(0, LENGTH_MM, lo_open=True),
        "omega_rad_s": Num(0.0, MAX_OMEGA_RAD_S), "delta_mm": Num(0, LENGTH_MM), "t0_s": Num(-TIME_S, TIME_S),
        "fps": Num(0, 1e6, lo_open=True), "mu": Num(0, 100.0, lo_open=True), "rho_g_cm3": Num(0, 25.0, lo_open=True),
        "d_mm": Num(0, 1e3, lo_open=True), "y0_mm": Num(0, LENGTH_MM, lo_open=True),
        "layer_mm": Num(0, 1e3), "table_radius_mm": Num(0, LENGTH_MM, lo_open=True), "notes": str, "date": str, "operator": str,
    },
    "calibration": {
        "rig": _PATH, "board": str, "square_mm": Num(0, 1e4, lo_open=True), "intrinsics": _GLOB, "table": _PATH,
        "origin_mm": Pair(LENGTH_MM), "yaw_deg": Num(-360.0, 360.0), "laser_on": _GLOB, "laser_off": _GLOB, "laser_colour": str,
        "marker_mm": Num(0, 1e4, lo_open=True), "reference": _PATH, "reference_off": _PATH, "corner0": str,
    },
    "video": {"source": _GLOB, "reference": _PATH, "x_range_mm": Pair(LENGTH_MM, increasing=True), "dx_mm": Num(0, 1e4, lo_open=True),
              "traverse": _PATH, "t0_s": Num(-TIME_S, TIME_S), "fps": Num(0, 1e6, lo_open=True)},
    "sweep": {"source": _GLOB, "reference": _PATH, "traverse": _PATH, "x_range_mm": Pair(LENGTH_MM, increasing=True),
              "dx_mm": Num(0, 1e4, lo_open=True), "t0_s": Num(-TIME_S, TIME_S), "fps": Num(0, 1e6, lo_open=True)},
    "analysis": {
        "master_start_s": Num(-TIME_S, TIME_S), "master_count": Num(1, 1e6, integer=True), "master_every_s": Num(0, TIME_S, lo_open=True),
        "edge_mm": Num(0, 1e4, lo_open=True), "smooth_mm": Num(0, 1e4), "method": str, "mu1_deg": Num(0, 90, lo_open=True, hi_open=True),
        "mu2_deg": Num(0, 90, lo_open=True, hi_open=True), "I0": Num(0, 1e3, lo_open=True),
    },
    # the options of ``profilometry piv`` (app.piv_cli); the window within what any camera's image holds
    "piv": {
        "source": _GLOB, "window_px": Num(8, MAX_PIV_WINDOW_PX, integer=True), "overlap_px": Num(0, MAX_PIV_WINDOW_PX, integer=True),
        "dt_frames": Num(1, 1e6, integer=True), "passes": Num(1, MAX_PIV_PASSES, integer=True), "every": Num(1, 1e6, integer=True),
        "start": Num(0, 1e9, integer=True), "count": Num(1, 1e9, integer=True), "x_range_mm": Pair(LENGTH_MM, increasing=True),
        "y_range_mm": Pair(LENGTH_MM, increasing=True), "step_mm": Num(0, 1e4, lo_open=True), "t0_s": Num(-TIME_S, TIME_S),
        "fps": Num(0, 1e6, lo_open=True),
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
        "marker_mm": (("calibration", "marker_mm"),),
        "reference": (("calibration", "reference"),),
        "reference_off": (("calibration", "reference_off"),),
        "corner0": (("calibration", "corner0"),),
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
    # a PIV source other than the video keeps its own fps and t0 ([piv]'s, else [experiment]'s)
    "piv": {
        "source": (("piv", "source"), ("video", "source")),
        "window_px": (("piv", "window_px"),),
        "overlap_px": (("piv", "overlap_px"),),
        "dt_frames": (("piv", "dt_frames"),),
        "passes": (("piv", "passes"),),
        "every": (("piv", "every"),),
        "start": (("piv", "start"),),
        "count": (("piv", "count"),),
        "x_range": (("piv", "x_range_mm"),),
        "y_range": (("piv", "y_range_mm"),),
        "step_mm": (("piv", "step_mm"),),
        "fps": (("piv", "fps"), ("{source}", "fps"), ("experiment", "fps")),
        "t0": (("piv", "t0_s"), ("{source}", "t0_s"), ("experiment", "t0_s")),
    },
    "model-perpendicular": {
        "mu1_deg": (("analysis", "mu1_deg"),),
        "mu2_deg": (("analysis", "mu2_deg"),),
        "I0": (("analysis", "I0"),),
        "d_mm": (("experiment", "d_mm"),),
        "b_mm": (("experiment", "layer_mm"),),
    },
    "model-lateral": {
        "omega_rad_s": (("experiment", "omega_rad_s"),),
        "delta_mm": (("experiment", "delta_mm"),),
        "y0_mm": (("experiment", "y0_mm"), ("experiment", "r0_mm")),
        "table_radius_mm": (("experiment", "table_radius_mm"),),
        # the volume is the mass over the density: a pile too large for the blade is named by its mass
        "volume_mm3": (("experiment", "mass_g"),),
    },
}

_TYPE_NAMES = {str: "a string", int: "an integer", _NUM: "a number", _PATH: "a path (string)", _GLOB: "a path or glob (string)"}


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
    if isinstance(kind, (Num, Pair)):
        problem = kind.problem(value)
        if problem is not None:
            raise ConfigError(f"{where}: {problem}")
        return
    if kind is str or kind in (_PATH, _GLOB):
        ok = isinstance(value, str) and (kind is str or value.strip() != "")
        if ok and "\0" in value:
            raise ConfigError(f"{where}: holds a NUL character")
        if ok and kind in (_PATH, _GLOB) and not value.isprintable():
            raise ConfigError(f"{where}: holds control characters; a path is printable text")
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind == _NUM:
        ok = isinstance(value, _NUM) and not isinstance(value, bool) and math.isfinite(value)
    else:  # pragma: no cover
        ok = True
    if not ok:
        raise ConfigError(f"{where}: must be {_TYPE_NAMES.get(kind, kind)}")


def _check_together(path: Path, sections: dict, raw: dict) -> None:
    """Checks of keys against each other: the x grid of each source, the mu(I) angles."""

    def where(sec, key):
        return f"{path}: [{sec}] {key} = {_toml_value(raw[sec][key])}"

    for sec in ("video", "sweep"):
        body = sections.get(sec, {})
        x0, x1 = body.get("x_range_mm", (0.0, 300.0))  # extract's default
        if "dx_mm" in body:
            dx = body["dx_mm"]
            if dx > x1 - x0:
                raise ConfigError(f"{where(sec, 'dx_mm')}: must be below the x range ({x1 - x0:g} mm)")
            points = (x1 - x0) / dx + 1
            if points > MAX_X_POINTS:
                raise ConfigError(f"{where(sec, 'dx_mm')}: gives {points:.3g} points over x_range_mm; at most {MAX_X_POINTS:g}")
    material = sections.get("experiment", {}).get("material")
    if material:
        try:
            get_material(material)
        except InputError as exc:
            problem = str(exc).split(": ", 1)[-1]
            raise ConfigError(f"{where('experiment', 'material')}: {problem}") from None
    ex = sections.get("experiment", {})
    centre = ex.get("y0_mm", ex.get("r0_mm"))
    if "table_radius_mm" in ex and centre is not None and not ex["table_radius_mm"] > centre:
        name = "y0_mm" if "y0_mm" in ex else "r0_mm"
        raise ConfigError(f"{where('experiment', 'table_radius_mm')}: must be beyond the pile's centre ({name} = {centre:g})")
    pv = sections.get("piv", {})
    if "overlap_px" in pv and not pv["overlap_px"] < pv.get("window_px", 32):  # piv's default window
        raise ConfigError(f"{where('piv', 'overlap_px')}: must be below window_px ({pv.get('window_px', 32)})")
    an = sections.get("analysis", {})
    if "mu1_deg" in an and "mu2_deg" in an and an["mu2_deg"] < an["mu1_deg"]:
        raise ConfigError(f"{where('analysis', 'mu2_deg')}: must be >= mu1_deg ({an['mu1_deg']:g})")


#: Largest experiment file read (bytes): one is a few kB.
MAX_TOML_BYTES = 4 * 2**20

#: Longest experiment name (bytes of UTF-8): it names the results folder, with room for what goes in it.
MAX_NAME_BYTES = 200


def _check_name(name: str, where: str) -> None:
    """An experiment's name names its results folder: one plain folder name, never a path out of the results.

    ``../../escaped``, ``/etc``, ``a/b``, ``.``, ``..``, a hidden name, a control
    character or a name longer than :data:`MAX_NAME_BYTES` would write the
    run's outputs outside the results folder (or outside a campaign's ``--out``).
    """
    if not name.strip():
        raise ConfigError(f"{where}: an empty name; it names the results folder")
    if "/" in name or "\\" in name or os.sep in name or (os.altsep and os.altsep in name):
        raise ConfigError(f"{where}: must be a plain folder name (no '/' or '\\'): it names the results folder")
    if name in (".", "..") or name.startswith("."):
        raise ConfigError(f"{where}: must not start with '.': it names the results folder")
    if not name.isprintable():
        raise ConfigError(f"{where}: holds control characters; it names the results folder")
    if len(name.encode()) > MAX_NAME_BYTES:
        raise ConfigError(f"{where}: longer than {MAX_NAME_BYTES} bytes; it names the results folder")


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
            if isinstance(kind, Pair):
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
    if "piv" in sections and "source" not in sections["piv"] and not video:
        raise ConfigError(f"{path}: [piv] source is missing (and there is no [video] source to default to)")
    if sweep is not None and "traverse" not in sweep:
        raise ConfigError(f"{path}: [sweep] traverse is missing (a CSV frame,y_offset_mm)")
    _check_together(path, sections, data)
    if "name" in sections.get("experiment", {}):
        _check_name(sections["experiment"]["name"], f"{path}: [experiment] name = {_toml_value(data['experiment']['name'])}")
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
    text = read_text(p, "experiment file", max_bytes=MAX_TOML_BYTES)  # a byte-order mark dropped; UTF-16, Latin-1 named
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    except RecursionError:
        raise ConfigError(f"{p}: not valid TOML (tables or arrays nested too deep)") from None
    except ValueError as exc:  # Python's limit on the digits of an integer (4300)
        why = "an integer of more than 4300 digits" if "digits" in str(exc) else str(exc).splitlines()[0]
        raise ConfigError(f"{p}: not valid TOML ({why})") from None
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
    s = printable(str(v).replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n"))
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
