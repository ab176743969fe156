"""Thin wrapper that runs LAMMPS: as a subprocess (``lmp`` or ``mpirun -np N lmp``) or in process.

The same input runs on a cluster::

    mpirun -np 64 lmp -in in.slot -log log.lammps

(see :mod:`models.dem` for a job script).  Runs write restart files
(``restart.slot.a``/``.b`` alternately and ``restart.slot.final``);
``resume=True`` continues from the newest one into new output parts
(``series.N.txt``, ``dump.N.slot``).
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import json
import math
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from models.dem import inputs as I
from models.dem.analysis import analyse_slot, copies_rms_offset
from models.dem.params import SlotParams
from models.dem.parse import iter_dump
from profilometry.core.errors import InputError
from profilometry.core.files import progress

__all__ = ["load_run_params", "last_frame", "spread_setup", "run_spread", "slot_data_text", "lammps_version", "lmp_executable", "run_lammps", "run_in_process", "preload_mpi", "SlotRun", "run_slot",
           "newest_restart", "settle_slot", "settled_restart", "decorrelate_copies", "check_band"]

_THERMO_STEP = re.compile(r"^\s*(\d+)\s+\d+\s+[-+0-9.eE]+\s+[-+0-9.eE]+\s*$")


def lammps_version() -> str:
    """The installed LAMMPS version, e.g. ``"lammps 2025.7.22"`` (``"unknown"`` if not installed)."""
    try:
        return f"lammps {importlib.metadata.version('lammps')}"
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def lmp_executable() -> str:
    """Path of the ``lmp`` executable: beside the running Python first, then on PATH.

    Raises
    ------
    InputError
        If there is none (install the ``dem`` extra: ``pip install 'lammps[mpi]'``).
    """
    here = Path(sys.executable).parent / "lmp"
    if here.exists():
        return str(here)
    found = shutil.which("lmp")
    if found:
        return found
    raise InputError("lmp: LAMMPS not found (install the dem extra: pip install 'profilometry[dem]')")


def _mpirun() -> str:
    here = Path(sys.executable).parent / "mpirun"
    if here.exists():
        return str(here)
    found = shutil.which("mpirun")
    if not found:
        raise InputError("--np: mpirun not found")
    return found


def run_lammps(input_text: str, workdir: str | os.PathLike, *, files: dict[str, str] | None = None, np: int = 1,
               input_name: str = "in.lammps", log_name: str = "log.lammps", total_steps: int | None = None,
               quiet: bool = False, desc: str = "lammps", extra_env: dict | None = None) -> Path:
    """Write ``files`` and the input into ``workdir`` and run LAMMPS there as a subprocess.

    Parameters
    ----------
    input_text : str
    workdir : path-like
        Created if missing.
    files : dict of str to str, optional
        Extra files to write first (data files).
    np : int
        MPI ranks (``mpirun -np np lmp``; 1 runs ``lmp`` directly).
    total_steps : int, optional
        For the progress bar (thermo lines on LAMMPS' stdout give the step).

    Returns
    -------
    pathlib.Path
        The log file.

    Raises
    ------
    RuntimeError
        If LAMMPS fails (with the last lines of its output).
    """
    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    for name, text in (files or {}).items():
        (wd / name).write_text(text)
    (wd / input_name).write_text(input_text)
    cmd = [lmp_executable(), "-in", input_name, "-log", log_name, "-nocite"]
    if np > 1:
        cmd = [_mpirun(), "-np", str(np)] + cmd
    env = dict(os.environ, OMP_NUM_THREADS="1", **(extra_env or {}))
    tail: list[str] = []
    bar = None if quiet or not total_steps else progress(None, total=total_steps, desc=desc, unit="step")
    last = 0
    with subprocess.Popen(cmd, cwd=wd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env) as proc:
        assert proc.stdout is not None
        for line in proc.stdout:
            tail.append(line)
            del tail[:-30]
            if bar is not None:
                m = _THERMO_STEP.match(line)
                if m:
                    step = int(m.group(1))
                    if step > last:
                        bar.update(min(step, total_steps) - min(last, total_steps))
                        last = step
        rc = proc.wait()
    if bar is not None:
        bar.close()
    if rc != 0:
        raise RuntimeError(f"LAMMPS failed (exit {rc}) in {wd}:\n" + "".join(tail[-15:]))
    return wd / log_name


def preload_mpi() -> None:
    """Load MPICH's ``libmpi.so.12`` with RTLD_GLOBAL so that ``import lammps`` works in process."""
    try:
        files = importlib.metadata.files("mpich") or []
    except importlib.metadata.PackageNotFoundError:
        return
    for f in files:
        if str(f).endswith("libmpi.so.12"):
            ctypes.CDLL(str(f.locate()), mode=ctypes.RTLD_GLOBAL)
            return


def run_in_process(input_text: str, workdir: str | os.PathLike, *, files: dict[str, str] | None = None) -> Path:
    """Run an input with the ``lammps`` Python module in this process (one rank; tests).

    Returns the log file.  The working directory is changed for the run and restored.
    """
    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    for name, text in (files or {}).items():
        (wd / name).write_text(text)
    preload_mpi()
    import lammps

    old = os.getcwd()
    os.chdir(wd)
    try:
        lmp = lammps.lammps(cmdargs=["-log", "log.lammps", "-screen", "none", "-nocite"])
        try:
            for line in input_text.splitlines():
                lmp.command(line)
        finally:
            lmp.close()
    finally:
        os.chdir(old)
    return wd / "log.lammps"


def newest_restart(workdir: str | os.PathLike, prefix: str = "restart.slot") -> Path | None:
    """The newest of ``{prefix}.final``, ``.a``, ``.b`` in ``workdir`` (None if none)."""
    wd = Path(workdir)
    cands = [wd / f"{prefix}.{s}" for s in ("final", "a", "b")]
    cands = [c for c in cands if c.exists()]
    return max(cands, key=lambda c: c.stat().st_mtime_ns) if cands else None


@dataclass
class SlotRun:
    """Where a slot run put its outputs (lists: one entry per part, oldest first)."""

    workdir: Path
    series: list
    dumps: list
    logs: list
    params: SlotParams
    lammps: str


def _parts(wd: Path) -> int:
    return len(sorted(wd.glob("series.*.txt")))


def slot_data_text(p: SlotParams) -> str:
    """The data file of a fresh slot run (initial mobile particles, base and blade grids)."""
    box = I.slot_box(p)
    return I.data_file_text(box, {
        I.MOBILE: I.initial_positions(p),
        I.BASE: I.base_grid(box),
        I.BLADE: I.blade_grid(box, bottom=p.gap if p.layer else 0.0, top=p.blade_height),
    })


SETTLE_DIR = "settle"
SETTLED = "restart.settle.final"


def settled_restart(workdir: str | os.PathLike) -> Path | None:
    """The settled state of a run folder (``settle/restart.settle.final``), None if it was not settled."""
    f = Path(workdir) / SETTLE_DIR / SETTLED
    return f if f.exists() else None


def settle_slot(p: SlotParams, workdir: str | os.PathLike, *, steps: int, np: int = 1, in_process: bool = False,
                quiet: bool = False) -> Path:
    """Settle the initial packing of ``p`` under gravity with the base at rest (``workdir/settle/``).

    The loose lattice of :func:`models.dem.inputs.initial_positions` falls and packs for ``steps``
    steps; the settled state (``settle/restart.settle.final``) is what the run then starts from
    (its clock reset to 0).  Returns that restart file.
    """
    wd = Path(workdir) / SETTLE_DIR
    wd.mkdir(parents=True, exist_ok=True)
    q = p.replace(steps=steps, sample_every=min(p.sample_every, steps))
    try:
        files = {"slot.data": slot_data_text(q)}
    except ValueError as exc:
        raise InputError(f"--{exc}") from None
    text = I.slot_input_text(q, settle=True, series_file="series.settle.txt", restart_prefix="restart.settle",
                             restart_every=10 ** 9, tiled=np > 1, balance_every=q.sample_every if np > 1 else 0)
    if in_process:
        run_in_process(text, wd, files=files)
        (wd / "log.lammps").replace(wd / "log.settle.lammps")
    else:
        run_lammps(text, wd, files=files, np=np, input_name="in.settle", log_name="log.settle.lammps",
                   total_steps=steps, quiet=quiet, desc="settle")
    return wd / SETTLED


def run_slot(p: SlotParams, workdir: str | os.PathLike, *, np: int = 1, resume: bool = False,
             start_from: str | os.PathLike | None = None, in_process: bool = False, quiet: bool = False,
             tiled: bool | None = None, settle_steps: int = 0, restart_every: int | None = None) -> SlotRun:
    """Run (or resume) a narrow-slot simulation in ``workdir``.

    Parameters
    ----------
    p : SlotParams
    workdir : path-like
    np : int
        MPI ranks (``comm_style tiled`` with ``fix balance`` when > 1).
    resume : bool
        Continue from the newest restart file in ``workdir`` up to ``p.steps``.
    start_from : path-like, optional
        A restart file of another run (e.g. another speed) to start from; its
        clock is reset to 0 and the base starts moving from where it is.
    in_process : bool
        Run with the ``lammps`` module in this process (one rank).
    settle_steps : int
        A fresh run first settles its initial packing for this many steps with the base at rest
        (:func:`settle_slot`) and starts from the settled state, clock reset to 0 (0: no settling).
        A resume that finds no restart file of the run yet starts from the settled state.
    restart_every : int, optional
        Steps between restart files (``restart.slot.a``/``.b`` alternately; default a tenth of the run).

    Returns
    -------
    SlotRun
    """
    p.validate()
    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    k = _parts(wd)
    info = wd / "run.json"
    meta = json.loads(info.read_text()) if info.exists() else {}
    if resume and newest_restart(wd) is None and settled_restart(wd) is not None:
        resume, start_from = False, settled_restart(wd)  # stopped before its first restart file: start again
    elif not resume:
        meta = {}
    meta.setdefault("settle_steps", settle_steps)
    meta.setdefault("parts", [])
    if not resume:
        for old in list(wd.glob("series.*.txt")) + list(wd.glob("dump.*.slot")) + list(wd.glob("restart.slot.*")):
            old.unlink()
        k, meta["parts"] = 0, []
        if start_from is None and settle_steps > 0:
            start_from = settle_slot(p, wd, steps=settle_steps, np=np, in_process=in_process, quiet=quiet)
    restart = None
    files = {}
    if resume:
        restart = newest_restart(wd)
        if restart is None:
            raise InputError(f"--resume: no restart file in {wd}")
    if not resume and start_from is not None:
        restart = Path(start_from)
        if not restart.exists():
            raise InputError(f"{restart}: restart file not found")
    elif not resume:
        try:
            files["slot.data"] = slot_data_text(p)
        except ValueError as exc:
            raise InputError(f"--{exc}") from None
    (wd / "params.json").write_text(json.dumps(p.as_dict(), indent=1))
    tiled = (np > 1) if tiled is None else tiled
    text = I.slot_input_text(p, restart_file=str(restart.resolve()) if restart else None,
                             reset_time=start_from is not None and not resume,
                             dump_file=f"dump.{k}.slot", series_file=f"series.{k}.txt",
                             tiled=tiled, balance_every=p.sample_every if tiled else 0, restart_every=restart_every)
    meta["parts"].append({"part": k, "ranks": np, "restart_every": restart_every, "started_from": str(restart.resolve()) if restart else None})
    info.write_text(json.dumps(meta, indent=1))
    log = f"log.{k}.lammps"
    if in_process:
        run_in_process(text, wd, files=files)
        (wd / "log.lammps").replace(wd / log)
    else:
        run_lammps(text, wd, files=files, np=np, input_name=f"in.{k}.slot", log_name=log, total_steps=p.steps,
                   quiet=quiet, desc=f"slot U={p.speed:g}")
    n = _parts(wd)
    return SlotRun(wd, [wd / f"series.{j}.txt" for j in range(n)], [wd / f"dump.{j}.slot" for j in range(n)],
                   [wd / f"log.{j}.lammps" for j in range(n)], p, lammps_version())


def load_run_params(workdir: str | os.PathLike) -> SlotParams:
    """The :class:`SlotParams` of a run folder (its ``params.json``)."""
    f = Path(workdir) / "params.json"
    if not f.exists():
        raise InputError(f"{f}: not found (not a slot run folder?)")
    try:
        return SlotParams.from_dict(json.loads(f.read_text()))
    except (ValueError, TypeError) as exc:
        raise InputError(f"{f}: bad parameters ({exc})") from None


def last_frame(workdir: str | os.PathLike):
    """The last complete frame of the newest dump part in a slot run folder."""

    wd = Path(workdir)
    dumps = sorted(wd.glob("dump.*.slot"), key=lambda f: int(f.name.split(".")[1]))
    for f in reversed(dumps):
        fr = None
        for fr in iter_dump(f):  # noqa: B007 - the last frame of the dump
            pass
        if fr is not None:
            return fr
    raise InputError(f"{wd}: no dump frames (run the slot first)")


def _by_id(fr) -> np.ndarray:
    """``x y z vx vz`` of a dump frame, rows in the order of the atom ids."""
    o = np.argsort(fr["id"])
    return np.column_stack([fr["x"], fr["y"], fr["z"], fr["vx"], fr["vz"]])[o]


def decorrelate_copies(slot_dir: str | os.PathLike, slot: SlotParams, workdir: str | os.PathLike, *, copies: int,
                       steps: int, noise: float = 0.05, seed: int = 0, ranks: int = 1, in_process: bool = False,
                       quiet: bool = False) -> tuple[np.ndarray, float, float]:
    """Evolve ``copies`` side-by-side copies of an evolved slot before the half-cone is cut (the paper's stage).

    The slot's last frame, replicated along y (:func:`models.dem.inputs.replicate_y`), runs as one
    wide slot (base moving, as before) for ``steps`` steps from velocities perturbed by a Gaussian of
    standard deviation ``noise`` (sqrt(g r); ``seed``), so that the copies stop being identical
    (``workdir/decorrelate/``).

    Returns
    -------
    positions : ndarray of shape (n, 5)
        ``x y z vx vz`` of the wide slot's last frame, copy-major (the order of the ids).
    before, after : float
        :func:`models.dem.analysis.copies_rms_offset` of the copies before (0) and after (radii).
    """
    pos = _by_id(last_frame(slot_dir))
    n = len(pos)
    W = slot.width
    big = I.replicate_y(pos, W, copies)
    before = copies_rms_offset(np.arange(1, len(big) + 1), big, n_per_copy=n, width=W)
    wide = slot.replace(ny=slot.ny * copies, particles=int(len(big)), steps=steps, sample_every=max(1, steps // 2))
    box = I.slot_box(wide)
    rng = np.random.default_rng(seed)
    vel = np.column_stack([big[:, 3], np.zeros(len(big)), big[:, 4]]) + rng.normal(0.0, noise, (len(big), 3))
    data = I.data_file_text(box, {
        I.MOBILE: big[:, :3], I.BASE: I.base_grid(box),
        I.BLADE: I.blade_grid(box, bottom=slot.gap if slot.layer else 0.0, top=slot.blade_height),
    }, velocities={I.MOBILE: vel}, title="profilometry DEM: slot copies, decorrelating")
    wd = Path(workdir) / "decorrelate"
    for old in list(wd.glob("dump.*.slot")) + list(wd.glob("series.*.txt")):
        old.unlink()
    text = I.slot_input_text(wide, data_file="wide.data", dump_file="dump.0.slot", series_file="series.0.txt",
                             restart_prefix="restart.decorrelate", restart_every=10 ** 9, tiled=ranks > 1,
                             balance_every=wide.sample_every if ranks > 1 else 0)
    if in_process:
        run_in_process(text, wd, files={"wide.data": data})
    else:
        run_lammps(text, wd, files={"wide.data": data}, np=ranks, input_name="in.decorrelate", log_name="log.decorrelate.lammps",
                   total_steps=steps, quiet=quiet, desc="decorrelate")
    evolved = _by_id(last_frame(wd))
    if len(evolved) != len(big):
        raise RuntimeError(f"{wd}: {len(big) - len(evolved)} grains lost while decorrelating")
    after = copies_rms_offset(np.arange(1, len(evolved) + 1), evolved, n_per_copy=n, width=W)
    return evolved, before, after


def check_band(res, slot: SlotParams, band: int, copies: int) -> None:
    """Refuse (:class:`InputError` naming ``--decorrelate-copies``) a band of decorrelated copies that cannot be used.

    ``band`` of the ``copies`` must lie in [2, copies]; fewer than all only without a layer (the
    layer covers the whole domain) and when the band holds the half-cone cut from ``res`` (the slot's
    :func:`models.dem.analysis.analyse_slot`): ``band`` slot widths at least its diameter plus two widths.
    """
    if not 2 <= band <= copies:
        raise InputError(f"--decorrelate-copies must lie in [2, --copies ({copies})], got {band}")
    if band == copies:
        return
    if slot.layer:
        raise InputError("--decorrelate-copies: a run with a layer needs all its copies decorrelated (the layer "
                         "covers the whole domain)")
    h_cut = np.where(res.x >= 0, np.nan_to_num(res.h, nan=0.0), 0.0)
    above = res.x[h_cut > 1.0]
    X, W = (float(above.max()) if len(above) else 0.0), slot.width
    if band * W < 2.0 * X + 2.0 * W:
        raise InputError(f"--decorrelate-copies: {band} copies ({band * W:.0f} radii) do not hold the half-cone "
                         f"(radius {X:.0f} radii): use at least {math.ceil((2.0 * X + 2.0 * W) / W)}")


def spread_setup(slot_dir: str | os.PathLike, slot: SlotParams, *, copies: int, steps: int, sample_every: int,
                 speed: float | None = None, blade_height: float | None = None, wide: np.ndarray | None = None,
                 band_copies: int | None = None, slot_result=None):
    """Build the spreading set-up from an evolved slot run: returns ``(params, data_text, kept, y_centre)``.

    ``copies`` copies of the slot's last frame side by side along y (or ``wide``, the copies
    already evolved by :func:`decorrelate_copies`, ``x y z vx vz`` per grain: ``band_copies``
    of them, default all, placed in the middle of the ``copies`` wide domain, which must hold
    the half-cone); the
    steady mid-line profile of the slot (from :func:`models.dem.analysis.analyse_slot`)
    rotated about (0, y_centre) cuts a half-cone mound against the blade
    (:func:`models.dem.inputs.half_cone_clip`); velocities are kept (v_y = 0).
    ``blade_height`` (radii above the plane; default: the slot's) may be lowered
    to save immobile particles: it must stay well above the mound.
    """

    res = analyse_slot(slot_dir, slot) if slot_result is None else slot_result
    W = slot.width
    if wide is None:
        fr = last_frame(slot_dir)
        pos = np.column_stack([fr["x"], fr["y"], fr["z"], fr["vx"], fr["vz"]])
        big = I.replicate_y(pos, W, copies)
    else:
        big = np.array(wide, dtype=float, copy=True)
        band = copies if band_copies is None else int(band_copies)
        check_band(res, slot, band, copies)
        # the evolved band of copies (periodic over its own width), centred in the wider domain
        big[:, 1] = big[:, 1] % (band * W) + (copies - band) * W / 2.0
    yc = copies * W / 2.0
    m = res.x >= 0
    keep = I.half_cone_clip(big, res.x[m], res.h[m], res.attrs["h_layer"] if slot.layer else 0.0, y_centre=yc)
    big = big[keep]
    p = slot.replace(ny=slot.ny * copies, particles=int(len(big)), steps=steps, sample_every=sample_every,
                     speed=speed if speed is not None else slot.speed,
                     blade_height=blade_height if blade_height is not None else slot.blade_height)
    box = I.slot_box(p)
    vel = np.column_stack([big[:, 3], np.zeros(len(big)), big[:, 4]])
    text = I.data_file_text(box, {
        I.MOBILE: big[:, :3], I.BASE: I.base_grid(box),
        I.BLADE: I.blade_grid(box, bottom=slot.gap if slot.layer else 0.0, top=p.blade_height),
    }, velocities={I.MOBILE: vel}, title="profilometry DEM lateral spreading")
    return p, text, res, yc


def _decorrelated(wd: Path, steps: int, band: int) -> bool:
    """Whether ``wd`` holds a finished decorrelation of ``band`` copies over ``steps`` steps (``decorrelate.json``)."""
    try:
        info = json.loads((wd / "decorrelate.json").read_text())
    except (OSError, ValueError):
        return False
    return (isinstance(info, dict) and info.get("decorrelate_steps") == steps and info.get("decorrelate_copies", band) == band
            and (wd / "decorrelate" / "dump.0.slot").exists())


def run_spread(slot_dir: str | os.PathLike, slot: SlotParams, workdir: str | os.PathLike, *, copies: int,
               steps: int, sample_every: int, speed: float | None = None, np: int = 1, quiet: bool = False,
               resume: bool = False, blade_height: float | None = None, decorrelate_steps: int = 0,
               decorrelate_copies_n: int | None = None, restart_every: int | None = None, in_process: bool = False):
    """Set up (from ``slot_dir``) and run a lateral-spreading simulation in ``workdir``.

    ``decorrelate_steps`` > 0 first evolves the side-by-side copies (:func:`decorrelate_copies`):
    ``decorrelate_copies_n`` of them (default all ``copies``; fewer is cheaper when the half-cone
    covers only the middle of the domain, as at the paper's size), placed in the middle of the domain;
    the RMS offsets of the copies before and after go to ``workdir/decorrelate.json``.
    ``restart_every``: steps between restart files (default a tenth of the run), from which
    ``resume`` continues.  A set-up started again (not resumed) over a finished decorrelation of
    the same steps and copies reuses it.

    Returns ``(SlotRun, slot_result, y_centre)``.
    """
    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    wide = None
    band = copies if decorrelate_copies_n is None else int(decorrelate_copies_n)
    res = analyse_slot(slot_dir, slot)
    check_band(res, slot, band, copies)  # before hours of decorrelation
    if decorrelate_steps > 0 and not resume and _decorrelated(wd, decorrelate_steps, band):
        wide = _by_id(last_frame(wd / "decorrelate"))  # a set-up started again: the same decorrelation, already run
    elif decorrelate_steps > 0 and not resume:
        wide, before, after = decorrelate_copies(slot_dir, slot, wd, copies=band, steps=decorrelate_steps, ranks=np,
                                                 in_process=in_process, quiet=quiet)
        (wd / "decorrelate.json").write_text(json.dumps({"decorrelate_steps": decorrelate_steps,
                                                         "decorrelate_copies": band,
                                                         "copies_rms_offset_before": before,
                                                         "copies_rms_offset_after": after}, indent=1))
    if resume and decorrelate_steps > 0:
        wide = _by_id(last_frame(wd / "decorrelate"))
    p, text, res, yc = spread_setup(slot_dir, slot, copies=copies, steps=steps, sample_every=sample_every, speed=speed,
                                    blade_height=blade_height, wide=wide, band_copies=band if wide is not None else None,
                                    slot_result=res)
    if resume:
        return run_slot(p, wd, np=np, resume=True, quiet=quiet, restart_every=restart_every), res, yc
    for old in list(wd.glob("series.*.txt")) + list(wd.glob("dump.*.slot")) + list(wd.glob("restart.slot.*")):
        old.unlink()
    tiled = np > 1
    k = 0
    (wd / "params.json").write_text(json.dumps(p.as_dict(), indent=1))
    inp = I.slot_input_text(p, dump_file=f"dump.{k}.slot", series_file=f"series.{k}.txt", tiled=tiled,
                            balance_every=p.sample_every if tiled else 0, restart_every=restart_every)
    if in_process:
        run_in_process(inp, wd, files={"slot.data": text})
        (wd / "log.lammps").replace(wd / f"log.{k}.lammps")
    else:
        run_lammps(inp, wd, files={"slot.data": text}, np=np, input_name=f"in.{k}.slot", log_name=f"log.{k}.lammps",
                   total_steps=p.steps, quiet=quiet, desc="spread")
    return SlotRun(wd, [wd / "series.0.txt"], [wd / "dump.0.slot"], [wd / "log.0.lammps"], p, lammps_version()), res, yc
