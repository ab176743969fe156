"""Pure parsing of LAMMPS outputs: text dumps, ``fix ave/time`` series, log performance lines."""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

__all__ = ["Frame", "parse_dump_text", "iter_dump", "parse_series_text", "parse_performance", "parse_loop_time",
           "parse_section_times", "parse_throughput"]


@dataclass
class Frame:
    """One dump frame.

    Attributes
    ----------
    step : int
    box : ndarray of shape (3, 2)
        (lo, hi) per axis.
    columns : dict of str to ndarray of shape (n,)
        Per-atom columns by name (``id`` as int64).
    """

    step: int
    box: np.ndarray
    columns: dict

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0


def _frames_from_lines(lines: list[str]) -> Iterator[Frame]:
    i, n_lines = 0, len(lines)
    while i < n_lines:
        if not lines[i].startswith("ITEM: TIMESTEP"):
            i += 1
            continue
        step = int(lines[i + 1])
        if not lines[i + 2].startswith("ITEM: NUMBER OF ATOMS"):
            raise ValueError(f"dump: bad frame header at line {i + 3}")
        n = int(lines[i + 3])
        if not lines[i + 4].startswith("ITEM: BOX BOUNDS"):
            raise ValueError(f"dump: no BOX BOUNDS at line {i + 5}")
        box = np.array([[float(v) for v in lines[i + 5 + k].split()[:2]] for k in range(3)])
        header = lines[i + 8]
        if not header.startswith("ITEM: ATOMS"):
            raise ValueError(f"dump: no ATOMS header at line {i + 9}")
        names = header.split()[2:]
        body = lines[i + 9: i + 9 + n]
        if len(body) < n:
            return  # a frame being written: ignore
        vals = " ".join(body).split()
        if len(vals) != n * len(names):
            return  # a truncated last frame (a run still writing): ignore
        arr = np.array(vals, dtype=float).reshape(n, len(names)) if n else np.zeros((0, len(names)))
        cols = {name: arr[:, k] for k, name in enumerate(names)}
        if "id" in cols:
            cols["id"] = cols["id"].astype(np.int64)
        yield Frame(step, box, cols)
        i += 9 + n


def parse_dump_text(text: str) -> list[Frame]:
    """All frames of a LAMMPS text dump (``dump custom``).

    A truncated last frame (a run still writing) is dropped.

    Raises
    ------
    ValueError
        On a malformed header.
    """
    return list(_frames_from_lines(text.splitlines()))


def iter_dump(path: str | os.PathLike, *, every: int = 1, min_step: int = -1) -> Iterator[Frame]:
    """Frames of a dump file, read frame by frame (every ``every``-th frame at step >= ``min_step``)."""
    with open(path) as f:
        k = 0
        while True:
            head = [f.readline() for _ in range(9)]
            if not head[0]:
                return
            if not head[0].startswith("ITEM: TIMESTEP") or len(head[8]) == 0:
                return
            n = int(head[3])
            step = int(head[1])
            body = [f.readline() for _ in range(n)]
            if len(body) < n or (n and not body[-1].endswith("\n")):
                return
            if step >= min_step and k % every == 0:
                yield from _frames_from_lines(head + body)
            if step >= min_step:
                k += 1


def parse_series_text(text: str) -> np.ndarray:
    """Rows of a ``fix ave/time`` file (comment lines skipped).

    Returns
    -------
    ndarray of shape (n, k)
        Column 0 is the step.
    """
    rows = [line.split() for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        return np.zeros((0, 0))
    width = len(rows[0])
    return np.array([r for r in rows if len(r) == width], dtype=float)


_PERF = re.compile(r"Performance:.*?([0-9.eE+-]+)\s+timesteps/s(?:,\s*([0-9.eE+-]+)\s+([kMG]?)atom-step/s)?")
_LOOP = re.compile(r"Loop time of\s+([0-9.eE+-]+)\s+on\s+(\d+)\s+procs\s+for\s+(\d+)\s+steps\s+with\s+(\d+)\s+atoms")


def parse_performance(text: str) -> list[dict]:
    """``Performance:`` lines of a log: ``timesteps_per_s`` and ``atom_steps_per_s``."""
    scale = {"": 1.0, "k": 1e3, "M": 1e6, "G": 1e9}
    out = []
    for m in _PERF.finditer(text):
        d = {"timesteps_per_s": float(m.group(1))}
        if m.group(2):
            d["atom_steps_per_s"] = float(m.group(2)) * scale[m.group(3)]
        out.append(d)
    return out


def parse_loop_time(text: str) -> list[dict]:
    """``Loop time of T on P procs for S steps with N atoms`` lines as dicts."""
    return [{"seconds": float(m.group(1)), "procs": int(m.group(2)), "steps": int(m.group(3)), "atoms": int(m.group(4))}
            for m in _LOOP.finditer(text)]


_SECTION = re.compile(r"^(Pair|Neigh|Comm|Output|Modify|Other)\s*\|\s*([0-9.eE+-]+)?\s*\|\s*([0-9.eE+-]+)\s*\|", re.M)


def parse_section_times(text: str) -> dict:
    """The last ``MPI task timing breakdown`` of a log: average seconds per section (Pair, Output, ...)."""
    out = {}
    for m in _SECTION.finditer(text):
        out[m.group(1)] = float(m.group(3))
    return out


_GRID = re.compile(r"^\s*(\d+) by (\d+) by (\d+) MPI processor grid", re.M)
_THERMO = re.compile(r"^\s*Step\s+Atoms\s+KinEng\s+CPU\s*$")


def parse_throughput(text: str) -> dict:
    """Steps, wall seconds, atoms and MPI ranks of one log, finished or still running.

    A finished run has a ``Loop time of T on P procs for S steps with N atoms``
    line; a run still going (or stopped) is read from its thermo lines
    (``step atoms ke cpu``, CPU being the seconds since the run began).
    Several runs in one log are summed.

    Returns
    -------
    dict
        ``steps``, ``seconds``, ``atoms`` (of the last run), ``ranks``,
        ``atom_steps_per_s`` (``steps * atoms / seconds``; NaN when nothing
        ran) and ``finished`` (bool).
    """
    loops = parse_loop_time(text)
    grid = _GRID.search(text)
    ranks = int(np.prod([int(g) for g in grid.groups()])) if grid else None
    if loops:
        steps, secs = sum(x["steps"] for x in loops), sum(x["seconds"] for x in loops)
        atoms, ranks, finished = loops[-1]["atoms"], loops[-1]["procs"], True
    else:
        rows, on = [], False
        for line in text.splitlines():
            if _THERMO.match(line):
                on = True
                continue
            if on:
                parts = line.split()
                try:
                    rows.append([float(v) for v in parts[:4]]) if len(parts) >= 4 else None
                except ValueError:
                    on = False
        if len(rows) < 2:
            return {"steps": 0, "seconds": 0.0, "atoms": 0, "ranks": ranks or 1, "atom_steps_per_s": float("nan"),
                    "finished": False}
        a = np.asarray(rows)
        steps, secs, atoms, finished = int(a[-1, 0] - a[0, 0]), float(a[-1, 3] - a[0, 3]), int(a[-1, 1]), False
    rate = steps * atoms / secs if secs > 0 else float("nan")
    return {"steps": int(steps), "seconds": float(secs), "atoms": int(atoms), "ranks": int(ranks or 1),
            "atom_steps_per_s": float(rate), "finished": finished}
