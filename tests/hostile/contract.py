"""The contract of the hostile-input suite: valid inputs of every command, mutated, and the contract checked.

The contract (docs/reliability.md): a command given any input either exits 0 with a
readable result, or exits 2 with one error line that names the file, option or TOML key
at fault (warnings may come before it). Never a traceback or exit 1, never a changed
input, never a half-written output or a leftover temporary file.

The valid inputs are made once per session by running the demo (``profilometry demo``)
into a temporary folder; every case copies what it needs into its own folder.
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import hashlib
import io
import json
import os
import resource
import shutil
import signal
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest

from profilometry.app.cli import main

#: Address space a case may add to the test process (bytes): a command that tries to allocate
#: a grid of 10^12 points meets MemoryError here instead of the kernel's OOM killer.
CASE_MEMORY = 6 * 2**30


@contextlib.contextmanager
def memory_limit(extra: int = CASE_MEMORY):
    """Lower the soft address-space limit to the current size plus ``extra`` for the block."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    with open("/proc/self/statm") as fh:
        now = int(fh.read().split()[0]) * resource.getpagesize()
    limit = now + extra if hard == resource.RLIM_INFINITY else min(hard, now + extra)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


#: ``HOSTILE_SCALE=10 pytest tests/hostile``: ten times the generated cases (a soak run; CI runs the default 1).
SCALE = max(1, int(os.environ.get("HOSTILE_SCALE", "1")))


def examples(n: int) -> int:
    """Generated cases of a test: ``n`` times :data:`SCALE`."""
    return n * SCALE


#: Cases run per class of hostile input (printed at the end of the session).
CASES: collections.Counter = collections.Counter()


def sha(path: Path) -> str:
    """Hash of a file, or of every file under a folder (names included)."""
    h = hashlib.sha256()
    path = Path(path)
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for p in files:
        h.update(str(p.relative_to(path) if path.is_dir() else p.name).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


_BASE = Path(tempfile.mkdtemp(prefix="hostile-"))
atexit.register(shutil.rmtree, _BASE, ignore_errors=True)


def case_dir() -> Path:
    """A fresh folder for one generated case (hypothesis runs many cases per test function)."""
    return Path(tempfile.mkdtemp(dir=_BASE))


#: Seconds a case may take: a command that hangs on a hostile value breaks the contract.
CASE_SECONDS = 120


class Hung(BaseException):
    """Raised in a case that ran past CASE_SECONDS (a BaseException: the CLI's handlers let it through)."""


@contextlib.contextmanager
def time_limit(seconds: float = CASE_SECONDS):
    def _alarm(signum, frame):
        raise Hung(f"still running after {seconds} s")

    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


#: Marks of temporary and lock files (profilometry.core.files: ``.NAME.<random>.part.EXT``, ``.NAME.lock``;
#: the extraction's ``NAME.partial``): none may be left behind by a case.
TEMP_MARKERS = (".part", ".tmp", ".lock", "~")


def _leftovers(folder: Path, before: set[str]) -> list[str]:
    now = {str(p) for p in folder.rglob("*") if p.is_file()}
    return sorted(p for p in now - before if any(m in Path(p).name for m in TEMP_MARKERS) or Path(p).name.startswith(".tmp"))


def _readable(path: Path) -> None:
    """An output the command says it wrote must open as what it claims to be."""
    suffix = path.suffix.lower()
    if suffix == ".h5":
        with h5py.File(path, "r") as f:
            assert len(f.keys()) > 0, f"{path}: empty HDF5"
    elif suffix == ".json":
        json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"{path}: invalid JSON constant {c}"))
    elif suffix == ".csv":
        assert path.read_text().strip(), f"{path}: empty CSV"


def measured_profiles(path: Path) -> bool:
    """A profiles file with at least one height measured."""
    with h5py.File(path, "r") as f:
        return bool(np.isfinite(f["h"][...]).any())


def measured_master(path: Path) -> bool:
    """A master curve with a finite theta_M."""
    with h5py.File(path, "r") as f:
        return bool(np.isfinite(float(f.attrs.get("theta_M_deg", np.nan))))


def measured_lateral(path: Path) -> bool:
    """Lateral profiles with at least one depth measured."""
    with h5py.File(path, "r") as f:
        return bool(np.isfinite(f["H"][...]).any())


def check_contract(argv: list[str], *, klass: str, inputs: list[Path], outputs: list[Path], names: list[str],
                   folder: Path, measured=None) -> tuple[int, str]:
    """Run ``profilometry ARGV`` in process and assert the contract; returns (status, stderr).

    Parameters
    ----------
    argv : list of str
        The command line after ``profilometry``.
    klass : str
        The class of hostile input (counted for the summary).
    inputs : list of Path
        Files or folders the command reads: they must be unchanged afterwards.
    outputs : list of Path
        Files the command is asked to write: complete and readable after exit 0; after exit 2,
        absent or unchanged.
    measured : callable, optional
        ``measured(output) -> bool`` for the first output after exit 0: exit 0 with nothing
        measured breaks the contract.
    names : list of str
        What an error line may name to point at the fault (a file name, an option, a key):
        the last stderr line of an exit 2 must contain one of them.
    folder : Path
        The case's folder: no temporary files may be left in it.
    """
    CASES[klass] += 1
    before = {p: sha(p) for p in inputs if p.exists()}
    out_before = {p: sha(p) for p in outputs if p.exists()}
    files_before = {str(p) for p in folder.rglob("*") if p.is_file()}
    err, out = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), memory_limit(), time_limit():
            status = main(argv)
    except Hung as exc:
        pytest.fail(f"profilometry {' '.join(argv)}: hung ({exc})\n--- stderr ---\n{err.getvalue()[-3000:]}")
    text = err.getvalue()
    shown = f"profilometry {' '.join(argv)}\n--- stderr ---\n{text[-3000:]}"
    assert "Traceback" not in text, shown
    assert status in (0, 2), f"exit {status}\n{shown}"
    for p, h in before.items():
        assert p.exists() and sha(p) == h, f"input changed: {p}\n{shown}"
    assert not _leftovers(folder, files_before), f"temporary files left: {_leftovers(folder, files_before)}\n{shown}"
    if status == 2:
        lines = [ln for ln in text.splitlines() if ln.strip()]
        assert lines, f"exit 2 without a message\n{shown}"
        last = lines[-1]
        assert "error:" in last, shown
        assert any(n in last for n in names), f"the error names none of {names}\n{shown}"
        for p in outputs:
            if p in out_before:
                assert sha(p) == out_before[p], f"older output destroyed: {p}\n{shown}"
            else:
                assert not p.exists(), f"half-written output: {p}\n{shown}"
    else:
        for p in outputs:
            if p not in inputs:
                assert p.exists(), f"exit 0 but no {p}\n{shown}"
                _readable(p)
        if measured is not None and outputs:
            assert measured(outputs[0]), f"exit 0 with nothing measured in {outputs[0]}\n{shown}"
    return status, text
