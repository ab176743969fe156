"""Class 11 (issue 32): outputs are plain files, and what is there stays until a complete one replaces it.

* an output that exists and is not a regular file (a character device such as ``/dev/null``,
  a FIFO, a socket) is refused, never replaced;
* figures never go into an input folder or the folder of an input glob;
* the step cache stamps the files themselves, never a glob of their paths (a folder ``run[1]``);
* a full disk is one line naming the output, the older output intact, no crash of the HDF5
  library (a free-space check before each write of a file kept open; a failed write's file never closed);
* an unknown figure format is refused before any work; a command writing a result and its
  figure writes both or neither.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from profilometry.app.cli import main
from profilometry.app.steps import fingerprint
from profilometry.core.errors import InputError
from profilometry.core.files import check_output, lock_file, refuse_collisions
from tests.hostile.contract import CASES, case_dir, check_contract, sha

ROOT = Path(__file__).resolve().parents[2]


def _node(d: Path, kind: str) -> Path:
    p = d / f"node-{kind}.h5"
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "socket":
        s = socket.socket(socket.AF_UNIX)
        s.bind(str(p))
        s.close()
    elif kind == "char device":
        try:
            os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a null device of its own, never the system's
        except (PermissionError, OSError):
            pytest.skip("cannot make a device node here (not root)")
    return p


def _argv(valid: Path, d: Path, where: str, node: Path) -> list[str]:
    out = d / "master.h5"
    if where == "-o":
        return ["master-curve", str(valid / "profiles.h5"), "-o", str(node)]
    if where == "--plot":
        return ["master-curve", str(valid / "profiles.h5"), "-o", str(out), "--plot", str(node)]
    return ["lateral", str(valid / "sweep_profiles.h5"), "-o", str(d / "lateral.h5"), "--tracks", str(node)]


@pytest.mark.parametrize("kind", ["fifo", "socket", "char device"])
@pytest.mark.parametrize("where", ["-o", "--plot", "--tracks"])
def test_outputs_are_plain_files_a_device_fifo_or_socket_is_never_replaced(valid, kind, where):
    d = case_dir()
    node = _node(d, kind)
    before = os.lstat(node)
    status, err = check_contract(_argv(valid, d, where, node), klass="11 outputs are plain files", inputs=[valid / "profiles.h5"],
                                 outputs=[d / "master.h5", d / "lateral.h5"], names=[str(node)], folder=d)
    assert status == 2 and "not a regular file" in err.strip().splitlines()[-1], err
    now = os.lstat(node)
    assert stat.S_IFMT(now.st_mode) == stat.S_IFMT(before.st_mode) and now.st_ino == before.st_ino
    assert not lock_file(node).exists()


def test_outputs_are_plain_files_a_symlink_to_a_file_is_followed_and_dev_null_refused(tmp_path):
    target = tmp_path / "t.h5"
    target.write_bytes(b"x")
    (tmp_path / "link.h5").symlink_to(target)
    check_output(tmp_path / "link.h5")
    check_output(tmp_path / "missing.h5")
    with pytest.raises(InputError, match="character device"):
        check_output("/dev/null", "-o")


@pytest.mark.parametrize("pattern", ["*.jpg", "view_0*.jpg", "*.png", "*/view_00.jpg"])
@pytest.mark.parametrize("figures", ["{cal}/intrinsics", "{cal}/intrinsics/sub", "{cal}/intrinsics/../intrinsics"])
def test_outputs_are_plain_files_figures_never_go_into_an_input_globs_folder(valid, pattern, figures):
    d = case_dir()
    cal = d / "cal"
    shutil.copytree(ROOT / "sample_data" / "cal", cal)
    glob_in = str(cal / "intrinsics" / pattern) if not pattern.startswith("*/") else str(cal / pattern)
    fig = figures.format(cal=cal)
    status, err = check_contract(["calibrate", "--intrinsics", glob_in, "--figures", fig, "-o", str(d / "rig.json"), "--quiet"],
                                 klass="11 outputs are plain files", inputs=[cal], outputs=[d / "rig.json"], names=["--figures"],
                                 folder=d)
    assert status == 2, err


def test_outputs_are_plain_files_a_figures_folder_beside_the_input_glob_is_accepted(tmp_path):
    (tmp_path / "cal" / "intrinsics").mkdir(parents=True)
    (tmp_path / "cal" / "intrinsics" / "a.png").write_bytes(b"x")
    refuse_collisions([("--intrinsics", str(tmp_path / "cal" / "intrinsics" / "*.png"))], [],
                      output_folders=[("--figures", str(tmp_path / "cal" / "figures"))])


@pytest.mark.parametrize("folder", ["run[1]", "run[12]", "a*b", "what?", "[x]"])
def test_outputs_are_plain_files_the_step_cache_stamps_files_not_globs_of_their_paths(tmp_path, folder):
    CASES["11 outputs are plain files"] += 1
    d = tmp_path / folder
    d.mkdir()
    video = d / "dune.avi"
    video.write_bytes(b"first recording" * 100)
    fp1 = fingerprint({"a": 1}, [str(video), str(d)])
    st = video.stat()
    other = tmp_path / "other.avi"
    other.write_bytes(b"other recording" * 100)  # same size
    os.replace(other, video)
    os.utime(video, ns=(st.st_atime_ns, st.st_mtime_ns))  # even the same modification time
    assert fingerprint({"a": 1}, [str(video), str(d)]) != fp1
    assert fingerprint({"a": 1}, [str(video)]) == fingerprint({"a": 1}, [str(video)])


def test_outputs_are_plain_files_a_glob_that_names_nothing_is_still_expanded(tmp_path):
    (tmp_path / "a_1.png").write_bytes(b"1")
    fp1 = fingerprint({}, [str(tmp_path / "a_*.png")])
    (tmp_path / "a_2.png").write_bytes(b"2")
    assert fingerprint({}, [str(tmp_path / "a_*.png")]) != fp1


# -- a full disk ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("free", [0, 200_000, 1_100_000])
def test_outputs_are_plain_files_a_full_disk_during_extract_is_one_line(valid, monkeypatch, free):
    """The free-space check before each write of the extraction's open file (monkeypatched free space)."""
    CASES["11 outputs are plain files"] += 1
    import profilometry.core.files as files

    d = case_dir()
    out = d / "profiles.h5"
    out.write_bytes(b"older output")
    monkeypatch.setattr(files, "free_space", lambda path: free)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        status = main(["extract", str(valid / "clip"), "--rig", str(valid / "rig.json"), "--fps", "25", "-o", str(out), "--quiet"])
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    assert status == 2 and len(lines) == 1 and str(out) in lines[0] and "disk is full" in lines[0], err.getvalue()
    assert out.read_bytes() == b"older output"
    assert not lock_file(out).exists()


def test_outputs_are_plain_files_a_full_disk_keeps_the_older_output(valid, monkeypatch):
    """An HDF5 write failing as h5py reports it (errno only in its text): one line, the older output kept."""
    import profilometry.io.h5 as h5io

    d = case_dir()
    out = d / "master.h5"
    shutil.copy(valid / "master.h5", out)

    def full(*a, **k):
        raise OSError("Can't synchronously write data (file write failed: time = now, filename = 'x', file descriptor = 4, "
                      "errno = 28, error message = 'No space left on device', buf = 0x0, total write size = 17536)")

    monkeypatch.setattr(h5io, "write_h5_layout", full)
    status, err = check_contract(["master-curve", str(valid / "profiles.h5"), "-o", str(out)], klass="11 outputs are plain files",
                                 inputs=[valid / "profiles.h5"], outputs=[out], names=[str(out)], folder=d)
    assert status == 2 and "No space left on device" in err.strip().splitlines()[-1] and "older" in err, err


@pytest.fixture
def tiny_disk():
    """A 4 MiB tmpfs (root only: skipped elsewhere), unmounted afterwards."""
    d = case_dir() / "disk"
    d.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(d)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


def _fill(disk: Path, leave: int) -> None:
    st = os.statvfs(disk)
    free = st.f_bavail * st.f_frsize
    with open(disk / "fill", "wb") as fh:
        fh.write(b"\0" * max(free - leave, 0))


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.mark.parametrize("leave", [100_000, 1_500_000])
def test_outputs_are_plain_files_a_really_full_disk_never_crashes_the_hdf5_library(valid, tiny_disk, leave):
    """Extraction onto a real full disk, the free-space check switched off (a disk another process fills meanwhile):
    a write fails inside the HDF5 library; the process still ends with its one line and exit 2, no SIGSEGV."""
    CASES["11 outputs are plain files"] += 1
    _fill(tiny_disk, leave)
    out = tiny_disk / "profiles.h5"
    code = ("import sys, profilometry.io.profiles as p; p.check_free_space = lambda *a, **k: None; "
            "from profilometry.app.cli import main; sys.argv = ['profilometry'] + sys.argv[1:]; sys.exit(main())")
    r = subprocess.run([sys.executable, "-c", code, "extract", str(valid / "dune.avi"), "--rig", str(valid / "rig.json"), "-o", str(out),
                        "--quiet"], capture_output=True, text=True, env=_env(), timeout=300)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(lines) == 1, r.stderr[-3000:]
    assert lines[-1].startswith("profilometry extract: error: ") and str(out) in lines[-1], r.stderr[-3000:]
    assert not out.exists() and not lock_file(out).exists()


@pytest.mark.parametrize("check", ["free space checked", "the write fails"])
def test_outputs_are_plain_files_master_curve_on_a_really_full_disk(valid, tiny_disk, check):
    CASES["11 outputs are plain files"] += 1
    out = tiny_disk / "master.h5"
    shutil.copy(valid / "master.h5", out)
    before = sha(out)
    _fill(tiny_disk, 50_000)
    off = "import profilometry.io.h5 as h; h.check_free_space = lambda *a, **k: None; " if check == "the write fails" else ""
    code = f"import sys; {off}from profilometry.app.cli import main; sys.argv = ['profilometry'] + sys.argv[1:]; sys.exit(main())"
    r = subprocess.run([sys.executable, "-c", code, "master-curve", str(valid / "profiles.h5"), "-o", str(out)],
                       capture_output=True, text=True, env=_env(), timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-3000:]
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith(f"profilometry master-curve: error: {out}: ")
    assert ("disk is full" if check == "free space checked" else "No space left on device") in last, last
    assert sha(out) == before
    assert sorted(p.name for p in tiny_disk.iterdir()) == ["fill", "master.h5"]


# -- figures: their format checked first; a result and its figure together --------------------------------------
@pytest.mark.parametrize("argv", [
    ["master-curve", "{v}/profiles.h5", "-o", "{d}/m.h5", "--plot", "{d}/m.xyz"],
    ["master-curve", "{v}/profiles.h5", "-o", "{d}/m.h5", "--series-plot", "{d}/s.docx"],
    ["surface", "{v}/sweep_profiles.h5", "-o", "{d}/m.h5", "--plot", "{d}/s.h5"],
    ["lateral", "{v}/sweep_profiles.h5", "-o", "{d}/m.h5", "--plot", "{d}/l.txt"],
    ["model", "fit-mu-i", "{v}/master.h5", "-o", "{d}/m.h5", "--figure", "{d}/f.mp4"],
])
def test_outputs_are_plain_files_an_unknown_figure_format_is_refused_before_the_work(valid, argv):
    d = case_dir()
    argv = [a.format(v=valid, d=d) for a in argv]
    flag = next(a for a in argv if a in ("--plot", "--series-plot", "--figure"))
    status, err = check_contract(argv, klass="11 outputs are plain files", inputs=[valid], outputs=[d / "m.h5"], names=[flag], folder=d)
    assert status == 2 and "unknown figure format" in err, err


@pytest.mark.parametrize("failure", ["disk full", "internal error"])
def test_outputs_are_plain_files_fit_mu_i_writes_its_result_and_figure_together_or_neither(valid, monkeypatch, failure):
    CASES["11 outputs are plain files"] += 1
    from profilometry.app import model_cli

    d = case_dir()
    fit, png = d / "fit.json", d / "fit.png"

    def broken(path, *a, **k):
        from profilometry.core.files import atomic_path

        with atomic_path(path) as tmp:
            tmp.write_bytes(b"half a figure")
            if failure == "disk full":
                raise OSError(28, "No space left on device", str(tmp))
            raise RuntimeError("a bug in the figure")

    monkeypatch.setattr(model_cli.figures, "figure_mu_i_fit", broken)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        status = main(["model", "fit-mu-i", str(valid / "master.h5"), "-o", str(fit), "--figure", str(png), "--quiet"])
    assert status == (2 if failure == "disk full" else 1), err.getvalue()
    assert sorted(p.name for p in d.iterdir()) == [], "half an output set left"


def test_outputs_are_plain_files_fit_mu_i_with_its_figure_runs(valid):
    d = case_dir()
    status, err = check_contract(["model", "fit-mu-i", str(valid / "master.h5"), "-o", str(d / "fit.json"), "--figure", str(d / "fit.png"),
                                  "--quiet"], klass="11 outputs are plain files", inputs=[valid / "master.h5"],
                                 outputs=[d / "fit.json", d / "fit.png"], names=["master.h5"], folder=d)
    assert status == 0, err


@pytest.mark.parametrize("length", [230, 238, 245, 250])
def test_outputs_are_plain_files_a_long_legal_name_is_not_refused_for_its_temporary_names(valid, length):
    d = case_dir()
    out = d / ("m" * (length - 3) + ".h5")
    status, err = check_contract(["master-curve", str(valid / "profiles.h5"), "-o", str(out), "--quiet"],
                                 klass="11 outputs are plain files", inputs=[valid / "profiles.h5"], outputs=[out], names=["mmm"],
                                 folder=d)
    assert status == 0, err
