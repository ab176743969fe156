"""Re-run only what changed: fingerprints of a step's inputs, kept beside its outputs."""

from __future__ import annotations

import glob
import hashlib
import json
import os
from pathlib import Path

__all__ = ["fingerprint", "StepCache"]


def _file_stamp(path: str) -> list:
    st = os.stat(path)
    return [os.path.abspath(path), st.st_size, st.st_mtime_ns]


def fingerprint(params: dict, files: list[str | os.PathLike] = ()) -> str:
    """SHA-256 of a step's parameters and of its input files (path, size, mtime).

    Globs among ``files`` are expanded; folders contribute every file inside.
    """
    stamps = []
    for f in files:
        f = os.fspath(f)
        paths = sorted(glob.glob(f)) if any(c in f for c in "*?[") else [f]
        for p in paths:
            if os.path.isdir(p):
                for q in sorted(Path(p).rglob("*")):
                    if q.is_file():
                        stamps.append(_file_stamp(str(q)))
            elif os.path.exists(p):
                stamps.append(_file_stamp(p))
            else:
                stamps.append([os.path.abspath(p), None])
    blob = json.dumps({"params": params, "files": stamps}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


class StepCache:
    """A small JSON file ``{step: fingerprint}`` in an output folder."""

    def __init__(self, folder: str | os.PathLike):
        self.path = Path(folder) / ".steps.json"
        try:
            self.state = json.loads(self.path.read_text())
        except (OSError, json.JSONDecodeError):
            self.state = {}

    def fresh(self, step: str, fp: str, outputs: list[str | os.PathLike]) -> bool:
        """True when ``step`` ran with the same fingerprint and all its outputs exist."""
        return self.state.get(step) == fp and all(Path(o).exists() for o in outputs)

    def done(self, step: str, fp: str) -> None:
        self.state[step] = fp
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.state, indent=1))
        os.replace(tmp, self.path)

    def forget(self, step: str) -> None:
        self.state.pop(step, None)
