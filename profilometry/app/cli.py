"""The ``profilometry`` console script: a thin dispatcher over subcommand modules.

Each subcommand lives in its own module that defines two functions::

    def add_arguments(parser: argparse.ArgumentParser) -> None: ...
    def run(args: argparse.Namespace) -> int: ...

Only the module of the command being run is imported, so ``profilometry
--help`` is fast and a broken optional part cannot break the others.  Every
subparser gets ``--quiet`` (no progress bars).  Errors: :class:`InputError`
(and missing files) print one line ``profilometry CMD: error: ...`` on stderr
and exit with status 2; anything else is an internal error, status 1.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback

from profilometry import __version__
from profilometry.core.errors import InputError

__all__ = ["main", "COMMANDS"]

#: (name, module, one-line help)
COMMANDS: list[tuple[str, str, str]] = [
    ("calibrate", "profilometry.app.calibrate_cli", "camera intrinsics, world frame and laser sheet from square boards -> rig.json"),
    ("extract", "profilometry.app.extract_cli", "laser line in a video or image folder -> heights h(x, t) in profiles.h5"),
    ("master-curve", "profilometry.app.master_cli", "scaled perpendicular profiles, mean and std band, theta_M -> master.h5"),
    ("lateral", "profilometry.app.lateral_cli", "lateral profiles H(y, t) from traverse sweeps and edge tracks -> lateral.h5"),
    ("piv", "profilometry.app.piv_cli", "surface velocity of the grains by PIV (frame pairs, world mm/s) -> piv.h5"),
    ("model", "profilometry.app.model_cli", "depth-averaged continuum models (perpendicular mu(I) profile, lateral spreading)"),
    ("dem", "profilometry.app.dem_cli", "DEM of the planar bulldozer on LAMMPS"),
    ("compare", "profilometry.app.compare_cli", "experiment against continuum model and DEM, with figures"),
    ("run", "profilometry.app.pipeline_cli", "the whole chain for one or more experiment.toml files"),
    ("demo", "profilometry.app.demo_cli", "the whole chain on the bundled sample data"),
    ("acquire", "profilometry.app.acquire_cli", "record an experiment from a camera with timestamps and metadata"),
]


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2."""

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
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bars or chatter on stderr")
    try:
        module = importlib.import_module(modname)
    except ModuleNotFoundError as exc:
        if exc.name and (exc.name == modname or modname.startswith(exc.name + ".")):
            return parser, None
        raise
    module.add_arguments(parser)
    return parser, module


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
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
    try:
        parser, module = build_parser(name)
        if module is None:
            parser.parse_known_args(rest)  # still answers --help
            print(f"profilometry {name}: error: this command is not built yet", file=sys.stderr)
            return 2
        args = parser.parse_args(rest)
        status = module.run(args)
        return int(status or 0)
    except InputError as exc:
        print(f"profilometry {name}: error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"profilometry {name}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"profilometry {name}: interrupted", file=sys.stderr)
        return 130
    except SystemExit as exc:  # argparse --help / errors
        return int(exc.code or 0) if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except Exception:  # pragma: no cover - reported as an internal error
        traceback.print_exc()
        print(f"profilometry {name}: internal error (please report it with the traceback above)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
