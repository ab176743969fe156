"""Re-run only what changed: fingerprints of a step's inputs, kept beside its outputs.

A step is marked done only once every output it wrote reads back as what it
claims to be (:func:`readable`: an HDF5 file opens and holds something, JSON
parses, a CSV has a header and a row, a PNG has its signature); an output that
no longer reads (truncated, overwritten, half-copied) makes the step run again.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
from pathlib import Path

from profilometry.core.files import json_safe, write_json
from profilometry.io.h5 import readable_hdf5

__all__ = ["fingerprint", "readable", "StepCache"]


def _file_stamp(path: str) -> list:
    st = os.stat(path)
    return [os.path.abspath(path), os.path.realpath(path), st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns]


def fingerprint(params: dict, files: list[str | os.PathLike] = ()) -> str:
    """SHA-256 of a step's parameters and of its input files (path, real path, size, mtime, inode, ctime).

    A path that names a file or folder is that file or folder, whatever characters its
    name holds (a folder ``run[2]`` is not a glob); only a path that names nothing is
    expanded as a glob.  Folders contribute every file inside.  A file replaced by
    another (copied over, renamed onto, a symlink turned) changes its stamp.
    """
    stamps = []
    for f in files:
        f = os.fspath(f)
        paths = sorted(glob.glob(f)) if not os.path.lexists(f) and glob.has_magic(f) else [f]
        for p in paths:
            if os.path.isdir(p):
                for q in sorted(Path(p).rglob("*")):
                    if q.is_file():
                        stamps.append(_file_stamp(str(q)))
            elif os.path.exists(p):
                stamps.append(_file_stamp(p))
            else:
                stamps.append([os.path.abspath(p), None])
    blob = json.dumps(json_safe({"params": params, "files": stamps}), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


_PNG = b"\x89PNG\r\n\x1a\n"


def readable(path: str | os.PathLike) -> bool:
    """Whether an output file reads back as what its suffix says (False if missing or damaged)."""
    p = Path(path)
    try:
        if not p.is_file() or p.stat().st_size == 0:
            return False
        suffix = p.suffix.lower()
        if suffix == ".h5":
            return readable_hdf5(p)
        if suffix == ".json":
            json.loads(p.read_text(), parse_constant=_no_constant)
            return True
        if suffix in (".csv", ".md"):
            lines = [ln for ln in p.read_text().splitlines() if ln.strip()]
            return len(lines) >= (2 if suffix == ".csv" else 1)
        if suffix == ".png":
            with open(p, "rb") as fh:
                return fh.read(8) == _PNG
        return True
    except (OSError, ValueError, KeyError, RuntimeError, UnicodeDecodeError):
        return False


def _no_constant(name):
    raise ValueError(f"invalid JSON constant {name}")


class StepCache:
    """A small JSON file ``{step: fingerprint}`` in an output folder."""

    def __init__(self, folder: str | os.PathLike):
        self.path = Path(folder) / ".steps.json"
        try:
            state = json.loads(self.path.read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            state = {}
        self.state = state if isinstance(state, dict) else {}

    def fresh(self, step: str, fp: str, outputs: list[str | os.PathLike]) -> bool:
        """True when ``step`` ran with the same fingerprint and all its outputs still read back."""
        return self.state.get(step) == fp and all(readable(o) for o in outputs)

    def done(self, step: str, fp: str, outputs: list[str | os.PathLike] = ()) -> None:
        """Mark ``step`` done with fingerprint ``fp``, if every one of ``outputs`` reads back (else it stays to do)."""
        if not all(readable(o) for o in outputs):
            self.forget(step)
            return
        self.state[step] = fp
        write_json(self.path, self.state)

    def forget(self, step: str) -> None:
        """Mark ``step`` to do (on disk too, so that an interrupted step is not trusted)."""
        if self.state.pop(step, None) is not None:
            write_json(self.path, self.state)
