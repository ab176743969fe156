"""The ``profilometry`` console script: a thin dispatcher over subcommand modules.

Each subcommand lives in its own module that defines two functions::

    def add_arguments(parser: argparse.ArgumentParser) -> None: ...
    def run(args: argparse.Namespace) -> int: ...

and may declare ``FLAGS = {"python_parameter": "--flag", ...}`` (below),
``FILES = {"python_parameter": "dest"}`` (a parameter whose value was read from
the file the argument ``dest`` names: its errors name that file) and ``PATHS``::

    PATHS = {"inputs": ["profiles", "master"],       # dests of files, folders or globs read
             "outputs": ["output", "plot"],          # dests of files written
             "output_folders": ["plot_dir"]}         # dests of folders written into

Before ``run()`` the dispatcher refuses an output that is an input, lies in an
input folder or matches an input glob (any spelling: ``..``, symlinks, hard
links) or that two outputs share (:func:`profilometry.core.files.refuse_collisions`),
an output file that is an existing folder, and takes the lock of every output
file (:func:`profilometry.core.files.output_lock`) for the whole command: a
second process writing the same output exits 2 naming the first one's pid.

Only the module of the command being run is imported, so ``profilometry
--help`` is fast and a broken optional part cannot break the others.  Every
subparser gets ``--quiet`` (no progress bars, no chatter).

Errors: :class:`InputError` (and missing files) print one line ``profilometry
CMD: error: ...`` on stderr and exit with status 2; anything else is an
internal error, status 1.  A :class:`ParameterError` names the library
function's parameter (``x_range: need X0 < X1``); here it is re-worded to the
option the user typed (``--x-range: need X0 < X1``) by :func:`flag_namer`:
the module's ``FLAGS`` first, then the option whose argparse ``dest`` is the
parameter's name, then that name without a unit suffix (``dx_mm`` -> ``--dx``,
``yaw_deg`` -> ``--yaw``).  An error already re-worded below (an
``experiment.toml`` key named by the pipeline) keeps its words.

Reporting: library code logs on module loggers (``logging.getLogger(__name__)``
under ``profilometry``, ``calibration`` and ``models``); :func:`main` installs
one stderr handler on those for the duration of the command: INFO and above as
plain lines, warnings as ``profilometry CMD: warning: ...``; ``--quiet`` leaves
the error line only (as ``calibrate --quiet`` always did: a failed command says one line).  Progress bars (:func:`profilometry.core.files.progress`) are
not logging: ``quiet`` arguments turn them off.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib
import logging
import os
import re
import shlex
import sys
import traceback
from collections.abc import Callable, Iterator, Mapping

import lazy_loader as lazy

from profilometry import __version__
from profilometry.core.errors import InputError, ParameterError, printable, reword
from profilometry.core.files import (
    all_or_nothing,
    check_figure,
    check_output,
    final_name,
    must_end_without_exit_handlers,
    output_lock,
    refuse_collisions,
)

# loaded when a command runs, not for --help (h5py)
h5 = lazy.load("profilometry.io.h5", suppress_warning=True)

__all__ = ["main", "COMMANDS", "LOGGERS", "flag_namer"]

#: Loggers of the library packages: the command line shows their records on stderr.
LOGGERS = ("profilometry", "calibration", "models")

#: Unit suffixes of parameter names that options leave out (``dx_mm`` is ``--dx``), longest first.
UNIT_SUFFIXES = ("_mm_s2", "_mm_s", "_rad_s", "_g_cm3", "_mm3", "_mm", "_deg", "_px", "_s")

#: (name, module, one-line help)
COMMANDS: list[tuple[str, str, str]] = [
    ("calibrate", "profilometry.app.calibrate_cli", "camera intrinsics, world frame and laser sheet from square boards -> rig.json"),
    ("extract", "profilometry.app.extract_cli", "laser line in a video or image folder -> heights h(x, t) in profiles.h5"),
    ("master-curve", "profilometry.app.master_cli", "scaled perpendicular profiles, mean and std band, theta_M -> master.h5"),
    ("lateral", "profilometry.app.lateral_cli", "lateral profiles H(y, t) from traverse sweeps and edge tracks -> lateral.h5"),
    ("surface", "profilometry.app.surface_cli", "the dune's surface h(x, y) per traverse sweep, its volume and mass check -> surface.h5"),
    ("piv", "profilometry.app.piv_cli", "surface velocity of the grains by PIV (frame pairs, world mm/s) -> piv.h5"),
    ("model", "profilometry.app.model_cli", "depth-averaged continuum models (perpendicular mu(I) profile, lateral spreading)"),
    ("dem", "profilometry.app.dem_cli", "DEM of the planar bulldozer on LAMMPS"),
    ("compare", "profilometry.app.compare_cli", "experiment against continuum model and DEM, with figures"),
    ("run", "profilometry.app.pipeline_cli", "the whole chain for one or more experiment.toml files"),
    ("demo", "profilometry.app.demo_cli", "the whole chain on the bundled sample data"),
    ("acquire", "profilometry.app.acquire_cli", "record an experiment from a camera with timestamps and metadata"),
    ("info", "profilometry.app.info_cli", "what an output file is, where it came from, its key numbers with uncertainties"),
]


#: Values that start with '-' and are still values: numbers and pairs of numbers (``--z-range -5,150``, the
#: form the help shows), ``-inf`` and ``-nan``.  No option of the package looks like one.
NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d)[\d.,eE+-]*$|^-(inf|infinity|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2.

    A word such as ``-5,150`` or ``-1e-3`` is a value, not an option (:data:`NEGATIVE_VALUE`).
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_VALUE

    def _get_values(self, action, arg_strings):
        # ``--every=--``: Python 3.11's argparse drops the '--' and hands the option an empty list; it is a value
        if action.nargs is None and arg_strings == ["--"]:
            value = self._get_value(action, "--")
            self._check_value(action, value)
            return value
        return super()._get_values(action, arg_strings)

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def _top_parser() -> argparse.ArgumentParser:

    lines = "\n".join(f"  {name:<13} {text}" for name, _, text in COMMANDS)
    p = _Parser(
        prog="profilometry",
        description="Laser profilometry of bulldozed granular dunes.",
        epilog=f"commands:\n{lines}\n\nRun 'profilometry COMMAND --help' for a command's options.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"profilometry {__version__}")
    p.add_argument("command", nargs="?", help=argparse.SUPPRESS)
    return p


def build_parser(name: str) -> tuple[argparse.ArgumentParser, object | None]:
    """Return the parser of subcommand ``name`` and its module (None if not built yet)."""
    entry = {n: (m, t) for n, m, t in COMMANDS}[name]
    modname, text = entry
    parser = _Parser(prog=f"profilometry {name}", description=text)
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bars, progress messages or warnings on stderr")
    try:
        module = importlib.import_module(modname)
    except ModuleNotFoundError as exc:
        if exc.name and (exc.name == modname or modname.startswith(exc.name + ".")):
            return parser, None
        raise
    module.add_arguments(parser)
    return parser, module


def _actions(parser: argparse.ArgumentParser, args: argparse.Namespace | None) -> Iterator[argparse.Action]:
    """The parser's actions, and those of the sub-command chosen in ``args`` (all of them without ``args``)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            chosen = getattr(args, action.dest, None) if args is not None else None
            subs = [action.choices[chosen]] if chosen in action.choices else list(action.choices.values())
            for sub in subs:
                yield from _actions(sub, args)
        else:
            yield action


def flag_namer(parser: argparse.ArgumentParser, flags: Mapping[str, str] | None = None,
               args: argparse.Namespace | None = None, files: Mapping[str, str] | None = None) -> Callable[[str], str | None]:
    """Python parameter name -> the option of ``parser`` that sets it (None if none does).

    ``files`` (a module's ``FILES``: parameter -> dest) first: a parameter whose
    value was read from a file is named by that file as the user gave it (from
    ``args``).  Then ``flags`` (a module's ``FLAGS``); then the option whose
    ``dest`` is the name; then the name without a unit suffix
    (:data:`UNIT_SUFFIXES`).  An option is shown by its first long form
    (``--laser-colour``), a positional argument by its name.

    Examples
    --------
    >>> p = argparse.ArgumentParser()
    >>> _ = p.add_argument("--dx", type=float)
    >>> _ = p.add_argument("--origin")
    >>> name = flag_namer(p, {"origin_xy": "--origin"})
    >>> name("dx_mm"), name("dx"), name("origin_xy"), name("threads")
    ('--dx', '--dx', '--origin', None)
    """
    shown: dict[str, str] = {}
    for a in _actions(parser, args):
        if a.dest in (argparse.SUPPRESS, "help", "version"):
            continue
        longs = [o for o in a.option_strings if o.startswith("--")]
        shown.setdefault(a.dest, longs[0] if longs else (a.option_strings[0] if a.option_strings else a.dest))
    flags = dict(flags or {})
    files = dict(files or {})

    def name(param: str) -> str | None:
        if param in files and args is not None and getattr(args, files[param], None):
            return str(getattr(args, files[param]))
        if param in flags:
            return flags[param]
        if param in shown:
            return shown[param]
        for suffix in UNIT_SUFFIXES:
            if param.endswith(suffix) and param[: -len(suffix)] in shown:
                return shown[param[: -len(suffix)]]
        return None

    return name


class _Stderr(logging.StreamHandler):
    """A handler writing to whatever ``sys.stderr`` is when a record comes (pytest's capture included)."""

    @property
    def stream(self):  # type: ignore[override]
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:
        pass


class _OneLine(logging.Formatter):
    """Plain lines for progress; ``profilometry CMD: warning: ...`` for warnings and errors."""

    def __init__(self, prog: str):
        super().__init__()
        self.prog = prog

    def format(self, record: logging.LogRecord) -> str:
        msg = printable(" ".join(record.getMessage().split("\n")))  # text from a file never starts a line or sends an escape
        if record.levelno >= logging.WARNING:
            return f"{self.prog}: {record.levelname.lower()}: {msg}"
        return msg


def _quiet_library_destructors(unraisable) -> None:
    """``sys.unraisablehook`` for a command: h5py's objects that cannot be closed (a full disk) are not reported.

    On a failed write, h5py reports every object it then fails to free as an ignored exception with a
    traceback; the command's one error line says what happened.  Anything else is reported as usual.
    """
    if "h5py" in type(unraisable.object).__module__ or "h5py" in repr(unraisable.object):
        logging.getLogger("profilometry").debug("ignored in %r: %s", unraisable.object, unraisable.exc_value)
        return
    sys.__unraisablehook__(unraisable)


def _start_logging(prog: str, quiet: bool) -> Callable[[], None]:
    """Install the command's stderr handler on :data:`LOGGERS`; returns the function that removes it."""
    handler = _Stderr()
    saved_hook = sys.unraisablehook
    sys.unraisablehook = _quiet_library_destructors
    handler.setFormatter(_OneLine(prog))
    saved = []
    for name in LOGGERS:
        log = logging.getLogger(name)
        saved.append((log, log.level))
        log.addHandler(handler)
        log.setLevel(logging.ERROR if quiet else logging.INFO)

    def stop() -> None:
        sys.unraisablehook = saved_hook
        for log, level in saved:
            log.removeHandler(handler)
            log.setLevel(level)

    return stop


def _values(args: argparse.Namespace, dest: str) -> list[str]:
    v = getattr(args, dest, None)
    if v is None or v is argparse.SUPPRESS:
        return []
    return [os.fspath(x) for x in (v if isinstance(v, (list, tuple)) else [v]) if x is not None]


def _option_label(parser: argparse.ArgumentParser, args: argparse.Namespace, dest: str) -> str:
    """How the dest is shown in messages: its option strings (``-o/--output``) or a positional's name."""
    for a in _actions(parser, args):
        if a.dest == dest:
            return "/".join(a.option_strings) if a.option_strings else dest
    return dest


def guard_paths(parser: argparse.ArgumentParser, module, args: argparse.Namespace, stack: contextlib.ExitStack) -> None:
    """Refuse outputs that are inputs (or folders, or shared) and lock the outputs, per the module's ``PATHS``."""
    paths = getattr(module, "PATHS", None) or {}
    label = lambda dest: _option_label(parser, args, dest)  # noqa: E731
    inputs = [(label(d), v) for d in paths.get("inputs", ()) for v in _values(args, d)]
    outputs = [(label(d), v) for d in paths.get("outputs", ()) for v in _values(args, d)]
    folders = [(label(d), v) for d in paths.get("output_folders", ()) for v in _values(args, d)]
    for name, path in inputs + outputs + folders:
        if not path.strip():
            raise InputError(f"{name}: an empty path; give a file or folder name")
    for name, out in outputs:
        if os.path.isdir(out):
            raise InputError(f"{name}: {out} is a folder; give a file name")
        check_output(out, name)  # a device, FIFO or socket is never replaced (-o /dev/null as root)
    for name, folder in folders:
        if os.path.exists(folder) and not os.path.isdir(folder):
            raise InputError(f"{name}: {folder} exists and is not a folder")
    refuse_collisions(inputs, outputs, output_folders=folders)
    for dest in paths.get("figures", ()):
        for v in _values(args, dest):
            check_figure(v, label(dest))  # an unknown format fails now, not after the work
    for _, out in outputs:
        stack.enter_context(output_lock(out))


def _error(name: str, text: str) -> None:
    """The one error line, its text escaped (a file name or value from a file never starts a line or sends an escape)."""
    with contextlib.suppress(OSError):
        print(f"profilometry {name}: error: {printable(text)}", file=sys.stderr)


def _flush_stdout() -> None:
    """Flush stdout inside the command's handlers (a closed pipe is then a BrokenPipeError there, not at exit)."""
    if sys.stdout is not None:
        sys.stdout.flush()


def _internal_error(name: str) -> int:
    traceback.print_exc()
    print(f"profilometry {name}: internal error (please report it with the traceback above)", file=sys.stderr)
    return 1


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status.

    Run as the console script (``argv`` None), a process whose HDF5 library was left
    broken by a failed write (a full disk) ends with :func:`os._exit` after its error
    line: the library's exit handlers would crash it (SIGSEGV).
    """
    if argv is None:
        status = _main(list(sys.argv[1:]))
        if must_end_without_exit_handlers():
            with contextlib.suppress(OSError, ValueError):
                sys.stdout.flush()
                sys.stderr.flush()
            os._exit(status)
        return status
    return _main(list(argv))


def _main(argv: list[str]) -> int:
    names = [n for n, _, _ in COMMANDS]
    if not argv or argv[0] not in names:
        top = _top_parser()
        try:
            if argv and not argv[0].startswith("-"):
                top.error(f"unknown command {argv[0]!r} (choose from {', '.join(names)})")
            top.parse_args(argv)
        except SystemExit as exc:
            return int(exc.code or 0)
        top.print_help()
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    parser = module = args = None
    stop_logging = None
    try:
        parser, module = build_parser(name)
        if module is None:
            parser.parse_known_args(rest)  # still answers --help
            print(f"profilometry {name}: error: this command is not built yet", file=sys.stderr)
            return 2
        args = parser.parse_args(rest)
        stop_logging = _start_logging(f"profilometry {name}", bool(getattr(args, "quiet", False)))
        with contextlib.ExitStack() as held:
            held.enter_context(h5.recording_provenance(command=shlex.join(["profilometry", *argv])))
            guard_paths(parser, module, args, held)
            if getattr(module, "ALL_OR_NOTHING", False):
                held.enter_context(all_or_nothing())  # its outputs appear together, or none of them
            status = module.run(args)
            _flush_stdout()
        return int(status or 0)
    except InputError as exc:
        if isinstance(exc, ParameterError) and parser is not None:
            exc = reword(exc, flag_namer(parser, getattr(module, "FLAGS", None), args, getattr(module, "FILES", None)))
        _error(name, str(exc))
        return 2
    except BrokenPipeError:
        # stdout piped to ``head``, which has read what it wanted: a quiet end, as ``cat`` has
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:
        if not getattr(exc, "filename", None):
            if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
                _error(name, f"{os.strerror(exc.errno)}: the output was not written (older outputs kept)")
                return 2
            return _internal_error(name)
        # a hidden temporary file of an output is shown as the output
        _error(name, f"{final_name(exc.filename)}: {exc.strerror or 'cannot read or write the file'}")
        return 2
    except RecursionError:
        _error(name, "an input is nested too deep to be read (a crafted or damaged file?)")
        return 2
    except KeyboardInterrupt:
        print(f"profilometry {name}: interrupted", file=sys.stderr)
        return 130
    except SystemExit as exc:  # argparse --help / errors
        return int(exc.code or 0) if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except Exception:  # pragma: no cover - reported as an internal error
        return _internal_error(name)
    finally:
        if stop_logging is not None:
            stop_logging()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
