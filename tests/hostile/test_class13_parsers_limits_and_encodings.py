"""Class 13 (issue 32): every parser's limits are exit 2 with one line; text files in any encoding are read or named.

* TOML, CSV and rig JSON with a UTF-8 byte-order mark (Excel's "CSV UTF-8", Notepad) are read;
  Latin-1, UTF-16 and UTF-32 text is named with what to do;
* TOML or JSON nested 1000 deep, a NUL in a TOML string, a 5000-digit integer, control
  characters in ``--meta``: exit 2, one line naming the file or option;
* output piped to ``head`` (a closed pipe): a quiet end, no BrokenPipeError;
* ``info`` on a file whose recorded ``source`` is a glob of ``/`` or a kernel file does not
  read the file system;
* errors name the option the user gave (``--mass``, ``--t-end``, ``--speed``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

from profilometry.io.experiment import load_experiment
from profilometry.io.frames import read_traverse
from profilometry.io.rig import load_rig
from tests.hostile.contract import CASES, case_dir, check_contract, measured_profiles
from tests.hostile.test_experiment_keys import KEYS, _toml

ROOT = Path(__file__).resolve().parents[2]
KLASS = "13 parsers and encodings"

ENCODINGS = {"utf-16": "UTF-16", "utf-16-be": "not UTF-8", "utf-32": "UTF-32", "latin-1": "not UTF-8", "cp1252": "not UTF-8"}


def _experiment_text() -> str:
    # a name with a letter outside ASCII, so that Latin-1 and Windows text differ from UTF-8
    return _toml({k: k[2] for k in KEYS}).replace('name = "hostile"', 'name = "sable fin é"')


def _copy_inputs(valid: Path, d: Path) -> None:
    for n in ("dune.avi", "sweep.avi", "traverse.csv", "rig.json"):
        shutil.copy(valid / n, d / n)


def test_parsers_a_toml_with_a_byte_order_mark_loads(valid):
    d = case_dir()
    _copy_inputs(valid, d)
    exp = d / "experiment.toml"
    exp.write_bytes(b"\xef\xbb\xbf" + _experiment_text().encode())
    assert load_experiment(exp).name == "sable fin é"


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
def test_parsers_a_toml_in_another_encoding_is_named(valid, encoding):
    d = case_dir()
    _copy_inputs(valid, d)
    exp = d / "experiment.toml"
    exp.write_bytes(_experiment_text().encode(encoding))
    status, err = check_contract(["run", str(exp), "--no-dem", "--quiet", "--out", str(d / "out")], klass=KLASS,
                                 inputs=[exp], outputs=[], names=["experiment.toml"], folder=d)
    last = err.strip().splitlines()[-1]
    assert status == 2 and ENCODINGS[encoding].split()[-1] in last and "UTF-8" in last, err


@pytest.mark.parametrize("kind", ["traverse", "frames log", "rig"])
def test_parsers_csv_and_json_with_a_byte_order_mark_are_read(valid, kind):
    CASES[KLASS] += 1
    d = case_dir()
    if kind == "traverse":
        p = d / "traverse.csv"
        p.write_bytes(b"\xef\xbb\xbf" + (valid / "traverse.csv").read_bytes())
        frames, _ = read_traverse(p)
        assert len(frames) > 0
    elif kind == "frames log":
        folder = d / "frames"
        shutil.copytree(valid / "clip", folder)
        (folder / "frames.csv").write_bytes(b"\xef\xbb\xbfframe,t_capture_s\r\n36,0\r\n37,0.04\r\n38,0.08\r\n39,0.12\r\n")
        out = d / "p.h5"
        status, err = check_contract(["extract", str(folder), "--rig", str(valid / "rig.json"), "-o", str(out), "--quiet"], klass=KLASS,
                                     inputs=[folder], outputs=[out], names=["frames"], folder=d, measured=measured_profiles)
        assert status == 0, err
    else:
        p = d / "rig.json"
        p.write_bytes(b"\xef\xbb\xbf" + (valid / "rig.json").read_bytes())
        assert load_rig(p).camera is not None


@pytest.mark.parametrize("encoding", ["utf-16", "latin-1"])
def test_parsers_a_traverse_csv_in_another_encoding_is_named(valid, encoding):
    d = case_dir()
    p = d / "traverse.csv"
    p.write_bytes(("# é relevé\n" + (valid / "traverse.csv").read_text()).encode(encoding))
    out = d / "p.h5"
    status, err = check_contract(["extract", str(valid / "sweep.avi"), "--rig", str(valid / "rig.json"), "--traverse", str(p), "-o",
                                  str(out), "--quiet"], klass=KLASS, inputs=[p], outputs=[out], names=[str(p)], folder=d)
    assert status == 2 and "UTF-8" in err, err


TOML_POISON = {
    "nested arrays": "[experiment]\nnotes = \"x\"\n[camera]\ndeep = " + "[" * 1000 + "]" * 1000 + "\n",
    "nested tables": "[camera]\ndeep = " + "{a = " * 1000 + "1" + "}" * 1000 + "\n",
    "NUL in a string": '[experiment]\nname = "a\\u0000b"\n',
    "NUL in a path": '[experiment]\nname = "a"\n[video]\nsource = "dune\\u0000.avi"\n',
    "5000-digit integer": "[experiment]\nmass_g = " + "9" * 5000 + "\n",
    "5000-digit integer, free section": "[camera]\nexposure = " + "1" * 5000 + "\n",
    "raw NUL byte": "[experiment]\nname = \"a\x00b\"\n",
    "control characters in a path": '[experiment]\nname = "a"\n[video]\nsource = "dune\\u001b[2J.avi"\n',
}


@pytest.mark.parametrize("what", sorted(TOML_POISON))
def test_parsers_toml_limits_are_one_line(valid, what):
    d = case_dir()
    _copy_inputs(valid, d)
    exp = d / "experiment.toml"
    exp.write_text(TOML_POISON[what] + ('[video]\nsource = "dune.avi"\n' if "[video]" not in TOML_POISON[what] else ""))
    status, err = check_contract(["run", str(exp), "--no-dem", "--quiet", "--out", str(d / "out")], klass=KLASS, inputs=[exp],
                                 outputs=[], names=["experiment.toml"], folder=d)
    assert status == 2 and "\x1b" not in err, err


RIG_POISON = {
    "nested 1000 deep": "[" * 1000 + "]" * 1000,
    "nested objects": '{"a": ' * 1000 + "1" + "}" * 1000,
    "5000-digit integer": '{"format": "profilometry-rig/1", "image_size": [' + "9" * 5000 + ", 480]}",
    "NUL byte": '{"format": "profilometry-rig/1"\x00}',
    "UTF-16": "utf-16",
    "a JSON list": "[1, 2, 3]",
}


@pytest.mark.parametrize("what", sorted(RIG_POISON))
def test_parsers_rig_json_limits_are_one_line(valid, what):
    d = case_dir()
    rig = d / "rig.json"
    if RIG_POISON[what] == "utf-16":
        rig.write_bytes((valid / "rig.json").read_text().encode("utf-16"))
    else:
        rig.write_text(RIG_POISON[what])
    out = d / "p.h5"
    status, err = check_contract(["extract", str(valid / "clip"), "--fps", "25", "--rig", str(rig), "-o", str(out), "--quiet"],
                                 klass=KLASS, inputs=[rig], outputs=[out], names=[str(rig)], folder=d)
    assert status == 2, err


@pytest.mark.parametrize("value", ["a\x00b", "a\x1b[2Jb", "line\nbreak", "bell\x07", "9" * 5000])
def test_parsers_control_characters_in_meta_are_one_line(valid, value):
    d = case_dir()
    out = d / "p.h5"
    status, err = check_contract(["extract", str(valid / "clip"), "--fps", "25", "--rig", str(valid / "rig.json"), "-o", str(out),
                                  "--quiet", "--meta", f"note={value}"], klass=KLASS, inputs=[valid / "clip"], outputs=[out],
                                 names=["--meta"], folder=d, measured=measured_profiles)
    assert "\x1b" not in err
    if value != "9" * 5000:
        assert status == 2, err


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.mark.parametrize("argv", [["info", "{v}/lateral.h5"], ["info", "{v}/profiles.h5", "--json"], ["--help"], ["extract", "--help"]])
def test_parsers_output_piped_to_head_ends_quietly(valid, argv):
    CASES[KLASS] += 1
    argv = [a.format(v=valid) for a in argv]
    p = subprocess.Popen([sys.executable, "-m", "profilometry.app.cli", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env())
    p.stdout.read(1)  # 'head -c 1'
    p.stdout.close()
    _, err = p.communicate(timeout=120)
    assert b"Traceback" not in err and b"BrokenPipe" not in err, err.decode()[-2000:]
    assert p.returncode in (0, 2, 120), err.decode()[-2000:]


@pytest.mark.parametrize("source", ["/*/*", "/*", "/proc/kmsg", "/dev/zero", "/proc/self/fd/0", "/sys/*/*"])
def test_parsers_info_does_not_read_the_file_system_a_file_names(valid, source):
    d = case_dir()
    p = d / "profiles.h5"
    shutil.copy(valid / "profiles.h5", p)
    with h5py.File(p, "a") as f:
        f.attrs["source"] = source
        f.attrs["rig_file"] = "/proc/kmsg"
        f.attrs["experiment"] = "/dev/zero"
    t = time.monotonic()
    status, err = check_contract(["info", str(p)], klass=KLASS, inputs=[p], outputs=[], names=[str(p)], folder=d)
    assert status == 0 and time.monotonic() - t < 30, err


@pytest.mark.parametrize("argv, flag", [
    (["model", "figures", "--which", "17", "--t-end", "1e7", "--out", "{d}/figs"], "--t-end"),
    (["model", "figures", "--which", "17", "--mass", "1e12", "--out", "{d}/figs"], "--mass"),
    (["model", "lateral", "--geometry", "planar", "--mu", "0.5", "--ub", "1", "--width", "100", "--mass", "1e12", "--density", "1.5",
      "--t-end", "10", "-o", "{d}/lm.h5"], "--mass"),
    (["dem", "slot", "--speed", "1e9", "-o", "{d}/slot.h5", "--workdir", "{d}/w"], "--speed"),
    (["acquire", "--camera", "virtual:", "--width", "100000", "--height", "100000", "--frames", "2", "-o", "{d}/acq"], "--width"),
    (["piv", "{v}/dune.avi", "--rig", "{v}/rig.json", "--step", "1e-7", "-o", "{d}/piv.h5"], "--step"),
    (["piv", "{v}/dune.avi", "--rig", "{v}/rig.json", "--x-range", "-1e5,1e5", "--y-range", "-1e5,1e5", "-o", "{d}/piv.h5"], "--x-range"),
])
def test_parsers_errors_name_the_option_the_user_gave(valid, argv, flag):
    d = case_dir()
    argv = [a.format(d=d, v=valid) for a in argv] + ["--quiet"]
    status, err = check_contract(argv, klass=KLASS, inputs=[valid / "dune.avi"], outputs=[], names=[flag], folder=d)
    assert status == 2, err
    assert not (d / "figs").exists() or not any((d / "figs").iterdir())


def test_parsers_a_scheduler_without_dask_is_one_line(valid, monkeypatch):
    d = case_dir()
    _copy_inputs(valid, d)
    exp = d / "experiment.toml"
    exp.write_text(_toml({k: k[2] for k in KEYS}))
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if dask.distributed were not installed
    status, err = check_contract(["run", str(exp), "--no-dem", "--quiet", "--scheduler", "local", "--out", str(d / "out")], klass=KLASS,
                                 inputs=[exp], outputs=[], names=["--scheduler"], folder=d)
    assert status == 2, err
