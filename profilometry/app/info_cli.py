"""``profilometry info FILE``: what an output file is, where it came from, its key numbers with uncertainties.

Any output of the package (``profiles.h5``, ``master.h5``, ``lateral.h5``,
``piv.h5``, DEM files, ``rig.json``) is described in a few lines:

* **what**: its format and kind, whether its seal still matches (HDF5
  outputs carry the SHA-256 of their own bytes and an HMAC of them under
  their maker's key, :func:`profilometry.io.h5.seal`: ``intact``, ``intact,
  sealed elsewhere``, ``damaged``...);
* **where from**: the software and time that made it, the command line and
  experiment file, its source and rig, each with its recorded SHA-256 and
  whether that file still exists and still has those bytes (``matches``,
  ``CHANGED``, ``missing``);
* **key numbers**: the scalar results of the file with their uncertainties
  where the file gives them (``NAME_std``, ``NAME_std_stat``,
  ``NAME_std_sys`` attributes; ``v_std`` variables, docs/spec.md §8).

An HDF5 file not written by the package is said to be one (its variables are
listed) and exits 0; a file that is neither HDF5 nor a rig file exits 2.
What the file says is data: every line is printed escaped
(:func:`profilometry.core.errors.printable`), ``--json`` is valid JSON (NaN as
null), and a recorded path under ``/proc``, ``/sys`` or ``/dev`` or a glob that
matches no image is never read.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
from pathlib import Path

import numpy as np

from profilometry.core.errors import InputError, printable
from profilometry.core.files import json_text, read_text, require_file
from profilometry.io.h5 import Dataset, file_sha256, read_dataset, seal_state
from profilometry.io.sources import open_source, source_sha256

__all__ = ["add_arguments", "run", "file_info", "format_info", "KINDS"]

PATHS = {"inputs": ["file"]}

#: format -> what the file holds
KINDS = {
    "profilometry-profiles/1": "height profiles h(time, x) of the laser line (docs/spec.md §4)",
    "profilometry-master/1": "master curve h/H against x/H with theta_M (docs/spec.md §5)",
    "profilometry-lateral/1": "lateral profiles H(sweep, y) with edge tracks (docs/spec.md §6)",
    "profilometry-piv/1": "surface velocity fields by PIV (docs/spec.md §8)",
    "profilometry-surface/1": "swept surface h(sweep, y, x) with each sweep's volume and mass check (docs/spec.md §8)",
    "profilometry-dem/1": "DEM result of the planar bulldozer (dimensionless)",
    "profilometry-rig/1": "rig: camera, world pose and laser sheet (docs/spec.md §3)",
}

#: format -> the scalar attributes shown as key numbers (with NAME_std... where present)
_NUMBERS = {
    "profilometry-master/1": ("theta_M_deg", "s_tip", "slope_blade", "slope_front", "H_mean_mm", "froude", "window_start_s",
                              "window_end_s"),
    "profilometry-lateral/1": ("H0_mm", "t0_s", "C", "mu", "y0_mm", "volume_mm3", "edge_mm"),
    "profilometry-piv/1": ("window_px", "overlap_px", "dt_frames", "passes", "fps"),
    "profilometry-dem/1": ("speed", "froude", "H", "s_tip", "theta_deg", "slope_blade", "slope_front", "M_w", "mu_x", "mu_z",
                           "particles", "A_X", "p_X", "A_Y", "p_Y", "Y_ratio", "mu_eff"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``info``."""
    parser.add_argument("file", help="an output file of the package (profiles.h5, master.h5, lateral.h5, piv.h5, a DEM file, rig.json)")
    parser.add_argument("--json", action="store_true", help="print the description as JSON")


def run(args: argparse.Namespace) -> int:
    """Run ``info``; returns the exit status."""
    info = file_info(args.file)
    print(json_text(info, indent=2) if args.json else format_info(info))  # valid JSON: NaN is null
    return 0


# ----------------------------------------------------------------------------------------------
#: Most files of a recorded glob or folder source that ``info`` hashes to check it (a recording has thousands).
MAX_SOURCE_FILES = 200_000

#: Folders of the kernel's and devices' files: a path recorded in a file that lies there is never read
#: (``/proc/kmsg`` blocks, ``/dev/zero`` never ends).
_SYSTEM = ("/proc", "/sys", "/dev")


def _system_path(p: Path) -> bool:
    real = os.path.realpath(p)
    return any(real == s or real.startswith(s + "/") for s in _SYSTEM)


def _check(recorded: str | None, path: str | None, base: Path, *, source: bool = False) -> dict:
    """The state of an input: its recorded hash against the file's bytes now."""
    out = {"path": path or None, "sha256": recorded or None, "state": "not recorded"}
    if not path:
        return out
    p = Path(path)
    if not p.is_absolute() and not p.exists() and (base / p).exists():
        p = base / p
    if _system_path(p):
        out["state"] = "not checked (a system path)"
        return out
    try:
        if p.is_file():
            now = file_sha256(p)
        elif source and (p.is_dir() or glob.has_magic(str(p))):
            src = open_source(p)  # image files only: a glob of '/' does not hash the file system
            paths = getattr(src, "paths", None) or [getattr(src, "path", p)]
            if len(paths) > MAX_SOURCE_FILES or any(_system_path(Path(q)) for q in paths):
                out["state"] = f"not checked (more than {MAX_SOURCE_FILES} files or system files)"
                return out
            now = source_sha256(src)
        else:
            out["state"] = "missing"
            return out
    except (OSError, InputError):
        out["state"] = "unreadable"
        return out
    out["state"] = "no hash recorded" if not recorded else ("matches" if now == recorded else "CHANGED since the file was made")
    return out


def _number(attrs: dict, name: str) -> dict | None:
    v = attrs.get(name)
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        return None
    d = {"name": name, "value": float(v)}
    for part, key in (("std", f"{name}_std"), ("stat", f"{name}_std_stat"), ("sys", f"{name}_std_sys")):
        w = attrs.get(key)
        if isinstance(w, int | float | np.floating) and not isinstance(w, bool):
            d[part] = float(w)
    return d


def _finite(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return a[np.isfinite(a)]


def _span(a, unit: str) -> str:
    f = _finite(a)
    return f"{f.min():.4g} to {f.max():.4g} {unit}" if f.size else "none finite"


def _median_std(ds: Dataset, name: str) -> str | None:
    """The median 1-sigma of variable ``name`` from its ``ancillary_variables`` (None without one)."""
    names = str(ds.var_attrs.get(name, {}).get("ancillary_variables", "")).split()
    parts = []
    for a in names:
        if a in ds and a.startswith(name + "_std"):
            f = _finite(ds[a])
            if f.size:
                parts.append(f"{a} {np.median(f):.3g}")
    return ", ".join(parts) or None


def _facts(fmt: str, ds: Dataset) -> list[str]:
    """Lines of counts and ranges of a package file."""
    a = ds.attrs
    if fmt == "profilometry-profiles/1":
        h = np.asarray(ds["h"], dtype=np.float64)
        seen = float(np.isfinite(h).mean()) if h.size else 0.0
        lines = [f"{len(ds['time'])} frames, time {_span(ds['time'], 's')}; x {_span(ds['x'], 'mm')} ({len(ds['x'])} points); "
                 f"y {_span(ds['y'], 'mm')}",
                 f"heights seen at {100 * seen:.1f} % of the points; h {_span(h, 'mm')}"]
        sig = _median_std(ds, "h")
        if sig:
            lines.append(f"median 1-sigma of h: {sig} mm")
        if "material" in a:
            lines.append(f"material {a['material']}")
        return lines
    if fmt == "profilometry-master/1":
        return [f"{len(ds['H'])} profiles, H {_span(ds['H'], 'mm')}, time {_span(ds['time'], 's')}; "
                f"s {_span(ds['s'], '')}; material {a.get('material', 'unknown')}"]
    if fmt == "profilometry-lateral/1":
        return [f"{a.get('kind', 'experiment')} lateral profiles: {len(ds['time'])} sweeps, time {_span(ds['time'], 's')}; y {_span(ds['y'], 'mm')}; "
                f"H_max {_span(ds['H_max'], 'mm')}"]
    if fmt == "profilometry-piv/1":
        valid = np.asarray(ds["valid"]).astype(bool)
        speed = _finite(np.where(valid, ds["speed"], np.nan))
        med = f"{np.median(speed):.4g} mm/s" if speed.size else "none valid"
        return [f"{len(ds['time'])} frame pairs on {len(ds['y'])} x {len(ds['x'])} points (y x x); "
                f"{100 * valid.mean() if valid.size else 0:.1f} % valid vectors; median speed {med}"]
    if fmt == "profilometry-surface/1":
        complete = np.asarray(a.get("complete", []), dtype=bool).reshape(-1)
        lines = [f"{len(ds['time'])} sweeps on {len(ds['y'])} x {len(ds['x'])} points (y x x), y {_span(ds['y'], 'mm')}, "
                 f"x {_span(ds['x'], 'mm')}"]
        for k, (t, v) in enumerate(zip(np.asarray(ds["time"], float), np.asarray(ds["volume_mm3"], float))):
            full = "complete" if k < len(complete) and complete[k] else "partial (did not cross both edges)"
            lines.append(f"sweep {k}: t = {t:.4g} s, volume {v / 1000.0:.4g} cm3, mass at table 1's densities "
                         f"{float(np.asarray(ds['mass_loose_g'])[k]):.4g}-{float(np.asarray(ds['mass_compacted_g'])[k]):.4g} g; {full}")
        return lines
    if fmt == "profilometry-dem/1":
        return [f"{a.get('kind', '?')} run {a.get('run_name', '')}".rstrip() + f"; variables {', '.join(ds.data_vars)}"]
    return []


def _last_sweep(ds: Dataset) -> list[dict]:
    """The tracks of the last sweep that crossed both edges, with their 1-sigma variables (``y_max_std``...)."""
    both = np.flatnonzero(np.isfinite(np.asarray(ds["y_minus"], float)) & np.isfinite(np.asarray(ds["y_plus"], float)))
    if not len(both):
        return []
    k = int(both[-1])
    values = {f"{t}_mm": float(np.asarray(ds[t])[k]) for t in ("y_minus", "y_plus", "y_max", "H_max")}
    for t in ("y_minus", "y_plus", "y_max", "H_max"):
        for part in ("_std", "_std_stat", "_std_sys"):
            if f"{t}{part}" in ds:
                values[f"{t}_mm{part}"] = float(np.asarray(ds[f"{t}{part}"])[k])
    out = []
    for t in ("y_minus", "y_plus", "y_max", "H_max"):
        n = _number(values, f"{t}_mm")
        n["name"] = f"{t}_mm (sweep {k}, t = {float(np.asarray(ds['time'])[k]):.4g} s)"
        out.append(n)
    return out


def _rig_info(p: Path, d: dict) -> dict:
    q = d.get("quality") or {}
    numbers = [{"name": k, "value": float(v)} for k, v in q.items() if isinstance(v, int | float) and not isinstance(v, bool)]
    return {"file": str(p), "format": d.get("format"), "kind": KINDS["profilometry-rig/1"], "package": True,
            "software": d.get("software"), "created": d.get("created"), "facts": [
                f"image {d.get('image_size')}, laser colour {d.get('laser_colour')}, board {d.get('board')}"],
            "inputs": {}, "numbers": numbers, "sha256": file_sha256(p)}


def file_info(path: str | os.PathLike) -> dict:
    """What ``path`` is, where it came from and its key numbers (module docstring).

    Returns
    -------
    dict
        ``file``, ``format``, ``kind``, ``package`` (bool), ``seal``,
        ``software``, ``created``, ``command``, ``inputs`` (``source``,
        ``rig``, ``experiment``: each ``path``, ``sha256``, ``state``),
        ``facts`` (lines), ``numbers`` (``name``, ``value`` and ``std``,
        ``stat``, ``sys`` where given), ``variables`` (name -> units).

    Raises
    ------
    InputError
        If the file is missing, empty, neither HDF5 nor a rig file, or damaged.
    """
    p = require_file(path, "file")
    with open(p, "rb") as fh:
        head = fh.read(4096)
    if head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"{"):
        try:
            d = json.loads(read_text(p, "rig file"))
        except (ValueError, RecursionError, InputError):
            d = None
        if isinstance(d, dict) and d.get("format") == "profilometry-rig/1":
            return _rig_info(p, d)
        raise InputError(f"{p}: a JSON file, not an output of profilometry that info describes (HDF5 outputs, rig.json)")
    ds = read_dataset(p)  # InputError (exit 2) for a file that is not HDF5, truncated or damaged
    a = ds.attrs
    fmt = str(a.get("format", "")) or None
    package = fmt in KINDS
    base = p.parent
    inputs = {}
    if "source" in a or "source_sha256" in a:
        inputs["source"] = _check(a.get("source_sha256"), str(a.get("source", "")) or None, base, source=True)
    if "rig_sha256" in a or "rig_file" in a:
        inputs["rig"] = _check(a.get("rig_sha256"), str(a.get("rig_file", "")) or None, base)
    if "experiment" in a:
        inputs["experiment"] = _check(a.get("experiment_sha256"), str(a["experiment"]), base)
    numbers = [n for n in (_number(a, k) for k in _NUMBERS.get(fmt, ())) if n is not None]
    if fmt == "profilometry-lateral/1":
        numbers = _last_sweep(ds) + numbers
    if not package:
        kind = (f"an HDF5 file not written by profilometry (format {fmt!r})" if fmt
                else "an HDF5 file not written by profilometry (no format attribute)")
    else:
        kind = KINDS[fmt]
    variables = {n: str(ds.var_attrs.get(n, {}).get("units", "?")) for n in [*ds.coords, *ds.data_vars]}
    return {"file": str(p), "format": fmt, "kind": kind, "package": package, "seal": seal_state(p),
            "software": a.get("software"), "created": a.get("created"), "command": a.get("command"), "inputs": inputs,
            "facts": _facts(fmt, ds) if package else [], "numbers": numbers, "variables": variables}


def _value(n: dict) -> str:
    v = n["value"]
    if not math.isfinite(v):
        return f"{n['name']} = not measured"
    text = f"{n['name']} = {v:.4g}"
    if "std" in n and math.isfinite(n["std"]):
        text += f" ± {n['std']:.2g}"
        parts = [f"{k} {n[k]:.2g}" for k in ("stat", "sys") if k in n and math.isfinite(n[k])]
        if parts:
            text += f" ({', '.join(parts)})"
    return text


def format_info(info: dict) -> str:
    """The text ``profilometry info`` prints for :func:`file_info`'s result."""
    lines = [f"{info['file']}: {info['kind']}"]
    if info.get("format"):
        lines.append(f"  format: {info['format']}" + (f"; seal {info['seal']}" if info.get("seal") else ""))
    made = " on ".join(str(x) for x in (info.get("software"), info.get("created")) if x)
    if made:
        lines.append(f"  made by: {made}")
    if info.get("command"):
        lines.append(f"  command: {info['command']}")
    for name, c in info.get("inputs", {}).items():
        sha = f"sha256 {c['sha256'][:12]}…" if c.get("sha256") else "no sha256"
        lines.append(f"  {name}: {c.get('path') or '(no file recorded)'} ({sha}: {c['state']})")
    lines += [f"  {f}" for f in info.get("facts", [])]
    if info.get("numbers"):
        lines.append("  key numbers (value ± 1-sigma (statistical, systematic) where the file gives it):")
        lines += [f"    {_value(n)}" for n in info["numbers"]]
    if info.get("variables") and not info.get("package"):
        lines.append("  variables: " + ", ".join(f"{k} [{u}]" for k, u in info["variables"].items()))
    # what the file says is data: a newline or an escape sequence in an attribute is shown, never obeyed
    return "\n".join(printable(ln) for ln in lines)
