"""Class 10 (issue 32): inputs are data, never directions.

A file from someone else's folder must not reach beyond itself:

* an experiment's ``name`` names its results folder, never a path out of it;
* an HDF5 input whose variable is an external link, keeps its bytes in external raw
  files or is a virtual dataset is refused, naming the variable, before any data is read;
* a file whose seal was recomputed by someone else (integrity, not origin) is read in the
  child process like any other file not written by this user's profilometry;
* text from a file (attributes) is printed escaped: no fake lines, no terminal escapes.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from profilometry.app.cli import main
from profilometry.core.errors import InputError, printable
from profilometry.io import h5 as h5io
from profilometry.io.experiment import load_experiment
from tests.hostile.contract import CASES, case_dir, check_contract
from tests.hostile.test_experiment_keys import KEYS, _toml

#: names that would put a run's outputs outside its results folder (or hide them, or print escapes)
BAD_NAMES = ["../../escaped", "../escaped", "/tmp/escaped-absolute", "a/../../escaped", "sub/dir", "..", ".", ".hidden",
             "back\\slash", "ctl\x1b[2Jname", "new\nline", "x" * 300, " "]


def _experiment_named(valid: Path, d: Path, name_toml: str) -> Path:
    for n in ("dune.avi", "sweep.avi", "traverse.csv", "rig.json"):
        shutil.copy(valid / n, d / n)
    text = _toml({k: k[2] for k in KEYS}).replace('name = "hostile"', f"name = {name_toml}")
    exp = d / "sub" / "experiment.toml"
    exp.parent.mkdir()
    for n in ("dune.avi", "sweep.avi", "traverse.csv", "rig.json"):
        shutil.move(d / n, exp.parent / n)
    exp.write_text(text)
    return exp


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.mark.parametrize("name", BAD_NAMES)
def test_inputs_are_data_an_experiment_name_cannot_leave_the_results_folder(valid, name):
    d = case_dir()
    exp = _experiment_named(valid, d, json.dumps(name))  # a JSON string is a TOML basic string
    around = d.parent
    before = _tree(around)
    inputs = [exp.parent / n for n in ("dune.avi", "sweep.avi", "traverse.csv", "rig.json", "experiment.toml")]
    # no --out: the default results folder is beside the experiment, named by it
    status, err = check_contract(["run", str(exp), "--no-dem", "--quiet"], klass="10 inputs are data", inputs=inputs, outputs=[],
                                 names=["name"], folder=d)
    assert status == 2, err
    assert "\x1b" not in err and "\n" not in err.strip()
    assert _tree(around) == before, f"written outside: {_tree(around) - before}"
    assert not Path("/tmp/escaped-absolute").exists()


def test_inputs_are_data_a_plain_name_still_loads(tmp_path):
    exp = tmp_path / "e.toml"
    exp.write_text('[experiment]\nname = "sand m1000 (2nd try) é"\n[calibration]\nrig = "rig.json"\n[video]\nsource = "dune.avi"\n')
    assert load_experiment(exp).name == "sand m1000 (2nd try) é"


# -- HDF5 inputs that point outside themselves -----------------------------------------------------------------
SECRET = b"SECRET-PASSWORD-" * 64  # 1024 bytes: read as float32 'heights' if followed


def _outside(valid: Path, d: Path, how: str) -> Path:
    """The demo's profiles file with its ``h`` replaced by a variable whose data lies outside the file."""
    secret = d / "private.bin"
    secret.write_bytes(SECRET)
    src_h5 = d / "private.h5"
    with h5py.File(src_h5, "w") as f:
        f["data"] = np.frombuffer(SECRET, dtype=np.float32)[:256].reshape(16, 16)
    p = d / "profiles.h5"
    shutil.copy(valid / "profiles.h5", p)
    with h5py.File(p, "a") as f:
        shape, attrs = f["h"].shape, dict(f["h"].attrs)
        del f["h"]
        if how == "external link":
            f["h"] = h5py.ExternalLink(str(src_h5), "/data")
        elif how == "external raw file":
            f.create_dataset("h", shape=(16, 16), dtype="f4", external=[(str(secret), 0, 1024)])
        elif how == "virtual dataset":
            layout = h5py.VirtualLayout(shape=(16, 16), dtype="f4")
            layout[:] = h5py.VirtualSource(str(src_h5), "data", shape=(16, 16))
            f.create_virtual_dataset("h", layout)
        else:  # pragma: no cover
            raise ValueError(how)
        if how != "external link":
            for k, v in attrs.items():
                if k not in ("DIMENSION_LIST",):
                    f["h"].attrs[k] = v
        assert shape  # the original had one
    return p


HOW = ["external link", "external raw file", "virtual dataset"]


@pytest.mark.parametrize("how", HOW)
@pytest.mark.parametrize("command", ["info", "master-curve", "surface"])
def test_inputs_are_data_hdf5_variables_stored_outside_the_file_are_refused(valid, how, command):
    d = case_dir()
    p = _outside(valid, d, how)
    out = d / "out.h5"
    argv = {"info": ["info", str(p)], "master-curve": ["master-curve", str(p), "-o", str(out)],
            "surface": ["surface", str(p), "-o", str(out)]}[command]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        status, err = check_contract(argv, klass="10 inputs are data", inputs=[p, d / "private.bin", d / "private.h5"],
                                     outputs=[] if command == "info" else [out], names=[str(p)], folder=d)
    assert status == 2, err
    last = err.strip().splitlines()[-1]
    assert "variable h" in last and ("external" in last or "virtual" in last), last
    assert "SECRET" not in buf.getvalue() + err


def test_inputs_are_data_outside_storage_is_seen_on_the_open_file(valid):
    d = case_dir()
    for how in HOW:
        p = _outside(valid, d, how)
        with h5py.File(p, "r") as f:
            assert "variable h" in h5io.outside_storage(f)
        with pytest.raises(InputError, match="variable h"):
            h5io.read_dataset(p)
    with h5py.File(valid / "profiles.h5", "r") as f:
        assert h5io.outside_storage(f) is None


# -- a forged seal ---------------------------------------------------------------------------------------------
def _forge(p: Path, kind: str) -> None:
    """Recompute a seal over ``p``'s bytes as someone without this user's key can."""
    body = p.read_bytes()[h5io.USERBLOCK:]
    digest = hashlib.sha256(body).hexdigest()
    if kind == "old":
        text = f"profilometry-seal/1 sha256 {len(body)} {digest}\n".encode()
    elif kind == "other key":
        mac = hashlib.sha256(b"not the key" + body).hexdigest()
        text = f"profilometry-seal/2 {len(body)} sha256={digest} hmac-sha256={mac}\n".encode()
    else:  # the HMAC field copied from another file of the same user
        text = f"profilometry-seal/2 {len(body)} sha256={digest} hmac-sha256={'0' * 64}\n".encode()
    with open(p, "r+b") as fh:
        fh.write(text.ljust(h5io.USERBLOCK, b"\0"))


@pytest.mark.parametrize("kind", ["old", "other key", "zeros"])
def test_inputs_are_data_a_forged_seal_is_read_in_the_child(valid, kind, monkeypatch):
    CASES["10 inputs are data"] += 1
    d = case_dir()
    p = d / "master.h5"
    shutil.copy(valid / "master.h5", p)
    with h5py.File(p, "a") as f:  # the bytes someone else chose (here: an edit; in the attack, bytes that crash the library)
        f.attrs["note"] = "edited"
    _forge(p, kind)
    assert h5io.seal_state(p) == "intact, sealed elsewhere"
    children = []
    real = h5io._in_child
    monkeypatch.setattr(h5io, "_in_child", lambda fn, q: children.append(q) or real(fn, q))
    ds = h5io.read_dataset(p)
    assert children == [p] and ds.attrs["note"] == "edited"
    assert not h5io.readable_hdf5(p) or children == [p, p]


def test_inputs_are_data_this_users_seal_is_read_in_process_and_another_keys_is_not(valid, monkeypatch):
    d = case_dir()
    p = d / "master.h5"
    shutil.copy(valid / "master.h5", p)
    assert h5io.seal_state(p) == "intact"
    children = []
    monkeypatch.setattr(h5io, "_in_child", lambda fn, q: children.append(q) or fn(q))
    h5io.read_dataset(p)
    assert children == []
    monkeypatch.setattr(h5io, "_KEY", [os.urandom(32)])  # another user's (or machine's) key
    assert h5io.seal_state(p) == "intact, sealed elsewhere"
    h5io.read_dataset(p)
    assert children == [p]


def test_inputs_are_data_a_key_file_others_can_read_is_not_trusted(tmp_path, monkeypatch):
    key = tmp_path / "seal.key"
    key.write_bytes(os.urandom(32))
    key.chmod(0o644)
    assert h5io._read_key(key) is None
    key.chmod(0o600)
    assert h5io._read_key(key) == key.read_bytes()
    monkeypatch.setenv(h5io.SEAL_KEY_ENV, str(tmp_path / "new" / "seal.key"))
    monkeypatch.setattr(h5io, "_KEY", [])
    made = h5io._seal_key()
    assert (tmp_path / "new" / "seal.key").read_bytes() == made and ((tmp_path / "new" / "seal.key").stat().st_mode & 0o077) == 0


# -- text from files printed escaped -------------------------------------------------------------------------
INJECTIONS = {
    "fake line": "x\n  key numbers: theta_M_deg = 45 ± 0 (forged)",
    "carriage return": "ok\r  seal intact",
    "window title": "\x1b]0;owned\x07",
    "hidden text": "\x1b[8mhidden\x1b[0m",
    "clear screen": "\x1b[2J\x1b[H",
    "right-to-left": "abc\u202edcba",
    "line separator": "a\u2028b",
    "bell and backspace": "a\x07\x08\x08b",
}


@pytest.mark.parametrize("what", sorted(INJECTIONS))
@pytest.mark.parametrize("attr", ["software", "command", "source", "material"])
def test_inputs_are_data_info_prints_text_from_files_escaped(valid, what, attr):
    CASES["10 inputs are data"] += 1
    d = case_dir()
    p = d / "profiles.h5"
    shutil.copy(valid / "profiles.h5", p)
    with h5py.File(p, "a") as f:
        f.attrs[attr] = INJECTIONS[what]
    plain = io.StringIO()
    with contextlib.redirect_stdout(plain), contextlib.redirect_stderr(io.StringIO()):
        assert main(["info", str(valid / "profiles.h5")]) == 0
    for argv in (["info", str(p)], ["info", str(p), "--json"]):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            assert main(argv) == 0, err.getvalue()
        text = out.getvalue()
        assert not any(c in text for c in "\x1b\x07\r\x00\u202e\u2028"), repr(text)
        if argv[-1] == "--json":
            assert json.loads(text)["file"] == str(p)
        else:
            lines = text.splitlines()
            assert not any(ln.startswith("  key numbers") and "forged" in ln for ln in lines), text
            assert len(lines) == len(plain.getvalue().splitlines()), text  # no line added


def test_inputs_are_data_printable_escapes_what_a_terminal_obeys():
    for text in INJECTIONS.values():
        shown = printable(text)
        assert shown.isprintable() and "\n" not in shown
    assert printable("plain é ± text") == "plain é ± text"


def test_inputs_are_data_an_error_line_from_a_file_is_one_escaped_line(valid):
    d = case_dir()
    exp = d / "e.toml"
    exp.write_text('[experiment]\nname = "x"\n[video]\nsource = "a\\u001b]0;t\\u0007\\nprofilometry: ok"\n')
    status, err = check_contract(["run", str(exp), "--quiet", "--no-dem"], klass="10 inputs are data", inputs=[exp], outputs=[],
                                 names=["source", "e.toml"], folder=d)
    assert status == 2 and "\x1b" not in err and "\x07" not in err
    assert len([ln for ln in err.splitlines() if ln.strip()]) == 1, err
