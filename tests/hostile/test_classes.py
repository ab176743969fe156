"""Each class of issue 14 shown fixed, by a test named after it (docs/reliability.md; the issue's numbers).

1. An output can destroy an input     test_output_can_destroy_an_input_refused*
2. Two writers, one output            test_two_writers_one_output*
3. Lost frames shift time             test_lost_frames_keep_their_times* (test_class3_lost_frames_keep_their_times.py)
4. --resume can splice two sources    test_resume_cannot_splice_two_sources* (test_class4_resume_cannot_splice_two_sources.py)
5. Values checked for range           test_values_checked_for_range_*
6. Exit 0 with nothing useful         test_exit_0_with_nothing_useful_* (here, and in the extraction:
                                      test_class6_exit_0_with_nothing_useful_in_extraction.py)
7. Invalid JSON                       test_invalid_json_written_as_null*
8. Messages that point elsewhere      test_messages_point_at_what_the_user_wrote*
9. Hangs (found by this suite)        test_no_hang_*

The cases go through :func:`tests.hostile.contract.check_contract` (counted by class in the
summary) and assert more than the contract where the class promises more.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from profilometry.acquire import recorder
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.files import atomic_path, check_allocation, json_text, output_lock, write_json
from profilometry.io.experiment import load_experiment
from profilometry.io.profiles import read_profiles
from profilometry.io.rig import load_rig, save_rig
from tests.hostile.contract import case_dir, check_contract, measured_lateral, measured_master
from tests.hostile.test_experiment_keys import KEYS, _toml

ROOT = Path(__file__).resolve().parents[2]


def _strict_json(path: Path):
    return json.loads(Path(path).read_text(), parse_constant=lambda c: pytest.fail(f"{path}: invalid JSON constant {c}"))


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["MPLBACKEND"] = "Agg"
    return env


def _experiment(valid: Path, d: Path, changes: dict | None = None) -> Path:
    """The hostile suite's experiment (video and sweep) in ``d``, with ``{(section, key): toml_value}`` changed."""
    for name in ("dune.avi", "sweep.avi", "traverse.csv", "rig.json"):
        shutil.copy(valid / name, d / name)
    values = {k: k[2] for k in KEYS}
    for (sec, key), v in (changes or {}).items():
        full = next((k for k in KEYS if k[:2] == (sec, key)), (sec, key, v))
        values.pop(full, None)
        values[(sec, key, v)] = v
    exp = d / "experiment.toml"
    exp.write_text(_toml(values))
    return exp


def _run_inputs(d: Path) -> list[Path]:
    return [d / n for n in ("dune.avi", "sweep.avi", "traverse.csv", "rig.json", "experiment.toml")]


# -- 1. an output can destroy an input -----------------------------------------------------------------


def _spell(d: Path, target: Path, how: str) -> Path:
    """Another name of ``target``: a symlink, a hard link, a path through '..', or the name itself."""
    if how == "symlink":
        link = d / "link.h5"
        link.symlink_to(target)
        return link
    if how == "hardlink":
        link = d / "hard.h5"
        os.link(target, link)
        return link
    if how == "dotdot":
        (d / "sub").mkdir(exist_ok=True)
        return d / "sub" / ".." / target.name
    return target


@pytest.mark.parametrize("how", ["same", "symlink", "hardlink", "dotdot"])
@pytest.mark.parametrize("command,src,option", [
    ("master-curve", "profiles.h5", "-o"), ("master-curve", "profiles.h5", "--plot"),
    ("lateral", "sweep_profiles.h5", "-o"), ("lateral", "sweep_profiles.h5", "--tracks"),
])
def test_output_can_destroy_an_input_refused(valid, command, src, option, how):
    d = case_dir()
    prof = shutil.copy(valid / src, d / src)
    target = _spell(d, prof, how)
    argv = [command, str(prof), "--quiet", option, str(target)] + (["-o", str(d / "out.h5")] if option != "-o" else [])
    inputs = [prof] + ([target] if target != prof else [])
    status, err = check_contract(argv, klass="1 output destroys input", inputs=inputs, outputs=[], names=[option], folder=d)
    assert status == 2 and src in err.splitlines()[-1]
    assert not (d / "out.h5").exists()


@pytest.mark.parametrize("case", ["compare -o master.h5", "lateral -o --master", "extract into its image folder",
                                  "two outputs one file"])
def test_output_can_destroy_an_input_refused_for_every_command(valid, case):
    d = case_dir()
    files = {n: Path(shutil.copy(valid / n, d / n)) for n in ("master.h5", "sweep_profiles.h5", "rig.json", "perpendicular_model.csv")}
    clip = shutil.copytree(valid / "clip", d / "clip")
    if case == "compare -o master.h5":
        argv, names = ["compare", str(files["master.h5"]), "--no-dem", "-q", "-o", str(files["master.h5"])], ["-o"]
    elif case == "lateral -o --master":
        argv, names = ["lateral", str(files["sweep_profiles.h5"]), "--master", str(files["master.h5"]), "-q",
                       "-o", str(files["master.h5"])], ["-o"]
    elif case == "extract into its image folder":
        argv, names = ["extract", str(clip), "--rig", str(files["rig.json"]), "--fps", "1", "-q", "-o", str(clip / "p.h5")], ["-o"]
    else:
        argv, names = ["master-curve", str(valid / "profiles.h5"), "-q", "--plot", str(d / "same.h5"), "-o", str(d / "same.h5")], ["-o"]
    status, _ = check_contract(argv, klass="1 output destroys input", inputs=[*files.values(), clip], outputs=[d / "same.h5"],
                               names=names, folder=d)
    assert status == 2


def test_output_can_destroy_an_input_refused_for_a_run(valid):
    """``run --out`` where the experiment's own rig.json lives: the run would write its rig.json over it."""
    d = case_dir()
    exp = _experiment(valid, d)
    status, err = check_contract(["run", str(exp), "--no-dem", "-q", "--out", str(d)], klass="1 output destroys input",
                                 inputs=_run_inputs(d), outputs=[], names=["--out"], folder=d)
    assert status == 2 and "rig.json" in err.splitlines()[-1] and "[calibration] rig" in err


def test_output_can_destroy_an_input_refused_for_a_run_inside_an_image_folder(valid):
    d = case_dir()
    exp = _experiment(valid, d)
    frames = shutil.copytree(valid / "clip", d / "frames")
    text = exp.read_text().replace('source = "dune.avi"', 'source = "frames"')
    exp.write_text(text)
    status, err = check_contract(["run", str(exp), "--no-dem", "-q", "--out", str(frames / "results")],
                                 klass="1 output destroys input", inputs=[*_run_inputs(d), frames], outputs=[], names=["--out"], folder=d)
    assert status == 2 and "[video] source" in err.splitlines()[-1]


# -- 2. two writers, one output ---------------------------------------------------------------------------


def _holder(path: Path) -> subprocess.Popen:
    """Another process holding the lock of ``path`` (as a running profilometry command would)."""
    code = ("import sys, time\nfrom profilometry.core.files import output_lock\n"
            "with output_lock(sys.argv[1]):\n    print('held', flush=True)\n    time.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, text=True, env=_env())
    assert proc.stdout.readline().strip() == "held"
    return proc


def _release(proc: subprocess.Popen) -> None:
    proc.kill()
    proc.wait()
    proc.stdout.close()


def test_two_writers_one_output_the_second_is_refused_naming_the_first(valid):
    d = case_dir()
    prof = shutil.copy(valid / "profiles.h5", d / "profiles.h5")
    out = d / "master.h5"
    holder = _holder(out)
    try:
        status, err = check_contract(["master-curve", str(prof), "-q", "-o", str(out)], klass="2 two writers",
                                     inputs=[prof], outputs=[out], names=["master.h5"], folder=d)
        assert status == 2
        assert err.splitlines()[-1].endswith(f"master.h5: being written by another profilometry process (pid {holder.pid})")
    finally:
        _release(holder)
    # the lock of a killed holder is free again (the kernel released it; its stale lock file is taken over)
    status, _ = check_contract(["master-curve", str(prof), "-q", "-o", str(out)], klass="2 two writers", inputs=[prof],
                               outputs=[out], names=["master.h5"], folder=d, measured=measured_master)
    assert status == 0


def test_two_writers_one_output_a_run_locks_its_folder(valid):
    d = case_dir()
    exp = _experiment(valid, d)
    out = d / "out"
    holder = _holder(out)
    try:
        status, err = check_contract(["run", str(exp), "--no-dem", "-q", "--out", str(out)], klass="2 two writers",
                                     inputs=_run_inputs(d), outputs=[], names=["out"], folder=d)
        assert status == 2 and f"being written by another profilometry process (pid {holder.pid})" in err
    finally:
        _release(holder)


def test_two_writers_one_output_two_extractions_at_once(valid):
    """The issue's case: two real processes extract into the same file at the same moment."""
    d = case_dir()
    rig = shutil.copy(valid / "rig.json", d / "rig.json")
    clip = shutil.copytree(valid / "clip", d / "clip")
    out = d / "profiles.h5"
    argv = [sys.executable, "-m", "profilometry", "extract", str(clip), "--rig", str(rig), "--fps", "1", "-q", "-o", str(out)]
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env()) for _ in range(2)]
    results = [(p.pid, *p.communicate(timeout=300), p.returncode) for p in procs]
    codes = [rc for *_, rc in results]
    assert set(codes) <= {0, 2} and 0 in codes, results
    for pid, _, err, rc in results:
        if rc == 2:
            other = next(q for q, *_ in results if q != pid)
            assert err.strip().splitlines()[-1].endswith(f"being written by another profilometry process (pid {other})"), err
    assert np.isfinite(read_profiles(out).h).any()
    assert sorted(p.name for p in d.iterdir()) == ["clip", "profiles.h5", "rig.json"]  # no temporary, partial or lock file


def test_two_writers_one_output_temporary_names_are_unique(tmp_path):
    out = tmp_path / "a.h5"
    with atomic_path(out) as t1:
        t1.write_text("1")
        with atomic_path(tmp_path / "b.h5") as t2:
            assert t1 != t2 and t1.name.startswith(".a.h5.") and ".part" in t1.name
    seen = set()
    for _ in range(20):
        with atomic_path(out) as t:
            seen.add(t.name)
            t.write_text("x")
    assert len(seen) == 20 and sorted(p.name for p in tmp_path.iterdir()) == ["a.h5", "b.h5"]


def test_two_writers_one_output_a_corrupt_step_output_runs_the_step_again(valid):
    """The step cache trusts an output only while it reads back: a truncated master.h5 is made again."""
    from profilometry.app.pipeline import run_experiment

    demo = valid / "demo"
    master = demo / "master.h5"
    master.write_bytes(master.read_bytes()[:1000])
    res = run_experiment(ROOT / "sample_data" / "experiment.toml", out_dir=demo, quiet=True, with_dem=False)
    assert "master-curve" not in res.skipped and "extract-video" in res.skipped
    with h5py.File(master, "r") as f:
        assert np.isfinite(f.attrs["theta_M_deg"])


# -- 5. values checked for range ------------------------------------------------------------------------


def _rig_with(valid: Path, d: Path, change) -> Path:
    doc = json.loads((valid / "rig.json").read_text())
    change(doc)
    p = d / "rig.json"
    p.write_text(json.dumps(doc))
    return p


def _sheet_through_camera(doc):
    rig = load_rig_dict(doc)
    c = rig.camera.centre
    n = np.asarray(doc["laser_plane"]["normal"], float)
    doc["laser_plane"]["d"] = float(n @ c)


def load_rig_dict(doc):
    from profilometry.core.rig import rig_from_dict

    return rig_from_dict(doc, "rig.json")


RIG_CHANGES = {
    "zero focal length": (lambda doc: doc["camera_matrix"][0].__setitem__(0, 0.0), "focal lengths"),
    "principal point outside": (lambda doc: doc["camera_matrix"][1].__setitem__(2, 5000.0), "principal point"),
    "NaN distortion": (lambda doc: doc["dist_coeffs"].__setitem__(1, math.nan), "dist_coeffs"),
    "zero normal": (lambda doc: doc["laser_plane"].__setitem__("normal", [0.0, 0.0, 0.0]), "laser_plane.normal"),
    "sheet through the camera": (_sheet_through_camera, "camera centre"),
    "negative image size": (lambda doc: doc.__setitem__("image_size", [-640, 480]), "image_size"),
    "boolean focal length": (lambda doc: doc["camera_matrix"][1].__setitem__(1, True), "camera_matrix"),
    "sheet parallel to the table": (lambda doc: doc["laser_plane"].__setitem__("normal", [0.0, 0.0, 1.0]), "laser_plane"),
}


@pytest.mark.parametrize("name", sorted(RIG_CHANGES))
def test_values_checked_for_range_rig(valid, name):
    d = case_dir()
    change, key = RIG_CHANGES[name]
    rig = _rig_with(valid, d, change)
    with pytest.raises(InputError) as exc:
        load_rig(rig)
    assert str(exc.value).startswith(f"{rig}: ") and key in str(exc.value)
    clip = shutil.copytree(valid / "clip", d / "clip")
    status, _ = check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", "-q", "-o", str(d / "p.h5")],
                               klass="5 values in range", inputs=[rig, clip], outputs=[d / "p.h5"], names=["rig.json"], folder=d)
    assert status == 2


@pytest.mark.parametrize("key,value", [
    (("experiment", "mass_g"), "-250.0"), (("experiment", "mass_g"), "nan"), (("experiment", "mass_g"), "1e300"),
    (("experiment", "r0_mm"), "inf"), (("experiment", "omega_rad_s"), "1e300"), (("experiment", "delta_mm"), "-5.0"),
    (("experiment", "t0_s"), "1e300"), (("experiment", "fps"), "0.0"), (("video", "dx_mm"), "1e-9"),
    (("video", "x_range_mm"), "[150.0, 0.0]"), (("analysis", "master_count"), "0"), (("experiment", "material"), '"unobtainium"'),
    (("analysis", "method"), '"bogus"'), (("experiment", "y0_mm"), "-1.0"),
])
def test_values_checked_for_range_experiment(valid, key, value):
    d = case_dir()
    exp = _experiment(valid, d, {key: value})
    t = time.perf_counter()
    status, err = check_contract(["run", str(exp), "--no-dem", "-q", "--out", str(d / "out")], klass="5 values in range",
                                 inputs=_run_inputs(d), outputs=[], names=[f"[{key[0]}] {key[1]}"], folder=d)
    assert status == 2 and str(exp) in err.splitlines()[-1]
    assert time.perf_counter() - t < 10, "a bad value must fail at load, before any step"
    assert not (d / "out").exists()


def _poison_profiles(path: Path, how: str) -> None:
    with h5py.File(path, "r+") as f:
        if how == "x not increasing":
            f["x"][...] = f["x"][...][::-1]
        elif how == "time infinite":
            t = f["time"][...]
            t[3] = np.inf
            f["time"][...] = t
        elif how == "h of another shape":
            h = f["h"][...]
            del f["h"]
            f["h"] = h[:, :10]
        elif how == "y missing":
            del f["y"]
        elif how == "no format":
            del f.attrs["format"]


@pytest.mark.parametrize("how", ["x not increasing", "time infinite", "h of another shape", "y missing", "no format"])
def test_values_checked_for_range_hdf5_inputs(valid, how):
    d = case_dir()
    prof = Path(shutil.copy(valid / "profiles.h5", d / "profiles.h5"))
    _poison_profiles(prof, how)
    status, err = check_contract(["master-curve", str(prof), "-q", "-o", str(d / "m.h5")], klass="5 values in range",
                                 inputs=[prof], outputs=[d / "m.h5"], names=["profiles.h5"], folder=d)
    assert status == 2 and err.splitlines()[-1].startswith(f"profilometry master-curve: error: {prof}: ")


@pytest.mark.parametrize("content,problem", [
    (bytes(range(256)), "binary"), (b"", "empty"), (b"a,b\n1,2\n3,4\n", "header"), (b"x_mm,h_mm\n0,nan\n1,2\n", "finite"),
    (b"x_mm,h_mm\n0,1\n", "rows"), (b"x_mm,h_mm\n0,one\n1,2\n", "not numbers"),
])
def test_values_checked_for_range_csv(valid, content, problem):
    d = case_dir()
    master = shutil.copy(valid / "master.h5", d / "master.h5")
    csv = d / "perpendicular_model.csv"
    csv.write_bytes(content)
    status, err = check_contract(["compare", str(master), "--perpendicular", str(csv), "--no-dem", "-q", "-o", str(d / "c.json")],
                                 klass="5 values in range", inputs=[master, csv], outputs=[d / "c.json"],
                                 names=["perpendicular_model.csv"], folder=d)
    assert status == 2 and problem in err.splitlines()[-1]


@pytest.mark.parametrize("argv,option", [
    (["model", "perpendicular", "--H", "50", "--speed", "12.5", "--points", "100000000"], "--points"),
    (["master-curve", "{profiles}", "--ds", "1e-12"], "--ds"),
    (["lateral", "{sweep}", "--dy", "1e-9"], "--dy"),
    (["model", "lateral", "--geometry", "rotating", "--mu", "0.5", "--omega", "50", "--volume", "1e5", "--y0", "250",
      "--t-end", "1e4"], "--t-end"),
])
def test_values_checked_for_range_memory(valid, argv, option):
    d = case_dir()
    argv = [a.format(profiles=valid / "profiles.h5", sweep=valid / "sweep_profiles.h5") for a in argv]
    out = d / ("out.csv" if argv[:2] == ["model", "perpendicular"] else "out.h5")
    status, err = check_contract([*argv, "-q", "-o", str(out)], klass="5 values in range", inputs=[], outputs=[out],
                                 names=[option], folder=d)
    assert status == 2
    assert "memory" in err or "cells" in err or "grid" in err


def test_values_checked_for_range_allocation_names_the_size():
    with pytest.raises(ParameterError) as exc:
        check_allocation(1e30, "n", what="a grid of 1e29 points")
    assert exc.value.param == "n" and "a grid of 1e29 points would need" in str(exc.value) and "available" in str(exc.value)
    check_allocation(1000, "n")


@pytest.mark.parametrize("option,value", [("--H", "1e308"), ("--speed", "1e308"), ("--d", "1e308"), ("--g", "1e308"), ("--b", "1e300")])
def test_values_checked_for_range_models(option, value):
    d = case_dir()
    base = {"--H": "50", "--speed": "12.5", option: value}
    out = d / "p.csv"
    status, err = check_contract(["model", "perpendicular", *[f"{k}={v}" for k, v in base.items()], "-q", "-o", str(out)],
                                 klass="5 values in range", inputs=[], outputs=[out], names=[option], folder=d)
    assert status == 2


# -- 6. exit 0 with nothing useful -----------------------------------------------------------------------


def _nan_rows(path: Path, fraction: float) -> None:
    with h5py.File(path, "r+") as f:
        h = f["h"][...]
        h[: int(round(fraction * len(h)))] = np.nan
        f["h"][...] = h


@pytest.mark.parametrize("command,src,measured", [("master-curve", "profiles.h5", measured_master),
                                                  ("lateral", "sweep_profiles.h5", measured_lateral)])
def test_exit_0_with_nothing_useful_all_nan_profiles_is_exit_2(valid, command, src, measured):
    d = case_dir()
    prof = Path(shutil.copy(valid / src, d / src))
    _nan_rows(prof, 1.0)
    out = d / "out.h5"
    status, err = check_contract([command, str(prof), "-q", "-o", str(out)], klass="6 nothing useful", inputs=[prof],
                                 outputs=[out], names=[src], folder=d, measured=measured)
    assert status == 2 and "measurable depth" in err.splitlines()[-1]


def test_exit_0_with_nothing_useful_a_partial_result_says_what_is_missing(valid):
    d = case_dir()
    prof = Path(shutil.copy(valid / "sweep_profiles.h5", d / "sweep_profiles.h5"))
    with h5py.File(prof, "r+") as f:  # the second half of the frames unseen: the later sweeps measure nothing
        h = f["h"][...]
        h[len(h) // 2:] = np.nan
        f["h"][...] = h
    out = d / "lateral.h5"
    status, err = check_contract(["lateral", str(prof), "-o", str(out)], klass="6 nothing useful", inputs=[prof], outputs=[out],
                                 names=["sweep_profiles.h5"], folder=d, measured=measured_lateral)
    assert status == 0 and "warning:" in err and "no measurable depth" in err


def test_exit_0_with_nothing_useful_no_complete_sweep_is_a_warning(valid):
    d = case_dir()
    prof = shutil.copy(valid / "sweep_profiles.h5", d / "sweep_profiles.h5")
    out = d / "lateral.h5"
    status, err = check_contract(["lateral", str(prof), "--edge", "500", "-o", str(out)], klass="6 nothing useful", inputs=[prof],
                                 outputs=[out], names=["--edge"], folder=d)
    if status == 0:
        assert "warning: no sweep crossed both edges" in err


def test_exit_0_with_nothing_useful_t0_after_the_last_frame(valid):
    """t = 0 (contact) after the video's end: nothing of the experiment was filmed; the key is named."""
    d = case_dir()
    exp = _experiment(valid, d, {("experiment", "t0_s"): "5000.0"})
    status, err = check_contract(["run", str(exp), "--no-dem", "-q", "--out", str(d / "out")], klass="6 nothing useful",
                                 inputs=_run_inputs(d), outputs=[], names=["t0_s"], folder=d)
    assert status == 2 and "leaves no frame" in err.splitlines()[-1] and "[experiment] t0_s = 5000.0" in err


# -- 7. invalid JSON -------------------------------------------------------------------------------------


def test_invalid_json_written_as_null(valid, tmp_path):
    obj = {"a": math.nan, "b": [np.float32("inf"), -math.inf, np.float64(2.5)], "c": np.array([1.0, np.nan]), "d": np.int64(3)}
    p = write_json(tmp_path / "x.json", obj)
    assert _strict_json(p) == {"a": None, "b": [None, None, 2.5], "c": [1.0, None], "d": 3}
    assert "NaN" not in json_text({"x": np.nan}) and "Infinity" not in json_text({"x": np.float32(np.inf)})
    # a compare whose model shares no s range with the master curve: its gap is not a number
    d = case_dir()
    master = shutil.copy(valid / "master.h5", d / "master.h5")
    csv = d / "far.csv"
    csv.write_text("x_mm,h_mm\n" + "\n".join(f"{1e5 + k},{10.0 - k}" for k in range(5)) + "\n")
    out = d / "compare.json"
    status, _ = check_contract(["compare", str(master), "--perpendicular", str(csv), "--no-dem", "-q", "-o", str(out)],
                               klass="7 invalid JSON", inputs=[master, csv], outputs=[out], names=["far.csv"], folder=d)
    assert status == 0 and _strict_json(out)["master"]["gap_model"] is None
    # a rig whose quality figure could not be measured
    rig = load_rig(valid / "rig.json")
    rig.quality["laser_plane_rms_mm"] = math.nan
    saved = save_rig(rig, tmp_path / "rig.json")
    assert _strict_json(saved)["quality"]["laser_plane_rms_mm"] is None
    # the demo's own JSON files
    for name in ("numbers.json", "compare.json", "fit.json", ".steps.json"):
        _strict_json(valid / "demo" / name)


def test_invalid_json_written_as_null_by_acquire(tmp_path, monkeypatch):
    """A camera that reports NaN or infinite settings (unsupported properties): camera.json is still JSON, with null."""
    reported = recorder.camera_settings
    monkeypatch.setattr(recorder, "camera_settings", lambda cap: {**reported(cap), "gain": float("nan"), "exposure": float("-inf")})
    recorder.acquire("virtual:pattern=bars,width=64,height=48", tmp_path / "run", max_frames=3, quiet=True)
    doc = _strict_json(tmp_path / "run" / "camera.json")
    assert doc["reported"]["gain"] is None and doc["reported"]["exposure"] is None and doc["reported"]["width"] == 64


# -- 8. messages that point at what the user wrote -------------------------------------------------------


@pytest.mark.parametrize("damage,words", [
    (lambda b: b[: len(b) // 2], "not a complete HDF5 file (truncated?)"),
    (lambda b: b"", "empty file, not HDF5"),
    (lambda b: bytes(range(256)) * 8, "not an HDF5 file"),
])
def test_messages_point_at_what_the_user_wrote_hdf5(valid, damage, words):
    d = case_dir()
    prof = d / "profiles.h5"
    prof.write_bytes(damage((valid / "profiles.h5").read_bytes()))
    status, err = check_contract(["master-curve", str(prof), "-q", "-o", str(d / "m.h5")], klass="8 messages",
                                 inputs=[prof], outputs=[d / "m.h5"], names=["profiles.h5"], folder=d)
    assert status == 2 and err.splitlines()[-1] == f"profilometry master-curve: error: {prof}: {words}"
    assert "synchronously" not in err and "eof" not in err


@pytest.mark.parametrize("option", ["--z-range", "--x-range"])
def test_messages_point_at_what_the_user_wrote_negative_pairs_are_values(valid, option):
    """``--z-range -5,150`` (the form the help shows) is a value, not an unknown option."""
    d = case_dir()
    rig = shutil.copy(valid / "rig.json", d / "rig.json")
    clip = shutil.copytree(valid / "clip", d / "clip")
    out = d / "p.h5"
    status, err = check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", option, "-5,150", "-q", "-o", str(out)],
                                 klass="8 messages", inputs=[rig, clip], outputs=[out], names=[option], folder=d)
    assert "expected one argument" not in err
    assert status == 0


def test_messages_point_at_what_the_user_wrote_never_a_temporary_file(monkeypatch, tmp_path):
    """A full disk while writing: the output is named, not its hidden temporary file."""
    real = np.savetxt

    def full_disk(fname, *a, **k):
        real(fname, *a, **k)
        raise OSError(errno.ENOSPC, "No space left on device", str(fname))

    monkeypatch.setattr(np, "savetxt", full_disk)
    out = tmp_path / "perp.csv"
    status, err = check_contract(["model", "perpendicular", "--H", "50", "--speed", "12.5", "-q", "-o", str(out)],
                                 klass="8 messages", inputs=[], outputs=[out], names=["perp.csv"], folder=tmp_path)
    assert status == 2 and err.splitlines()[-1] == f"profilometry model: error: {out}: No space left on device (nothing written)"
    assert ".part" not in err and os.listdir(tmp_path) == []


def test_messages_point_at_what_the_user_wrote_a_toml_value_by_its_key(valid):
    d = case_dir()
    exp = _experiment(valid, d, {("video", "dx_mm"): "400.0"})
    status, err = check_contract(["run", str(exp), "--no-dem", "-q", "--out", str(d / "out")], klass="8 messages",
                                 inputs=_run_inputs(d), outputs=[], names=["[video] dx_mm"], folder=d)
    last = err.splitlines()[-1]
    assert status == 2 and last.startswith(f"profilometry run: error: {exp}: [video] dx_mm = 400.0: ") and "--dx" not in last


def test_messages_point_at_what_the_user_wrote_data_by_its_file(valid):
    d = case_dir()
    prof = Path(shutil.copy(valid / "profiles.h5", d / "profiles.h5"))
    with h5py.File(prof, "r+") as f:
        f["y"][...] = np.nan
    status, err = check_contract(["master-curve", str(prof), "-q", "-o", str(d / "m.h5")], klass="8 messages",
                                 inputs=[prof], outputs=[d / "m.h5"], names=["profiles.h5"], folder=d)
    assert status == 2 and err.splitlines()[-1] == f"profilometry master-curve: error: {prof}: no frame has a finite y position"


# -- 9. hangs --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("key", [("experiment", "t0_s"), ("experiment", "r0_mm"), ("experiment", "omega_rad_s")])
def test_no_hang_on_a_poisoned_experiment(valid, key):
    d = case_dir()
    exp = _experiment(valid, d, {key: "1e300"})
    t = time.perf_counter()
    status, err = check_contract(["run", str(exp), "--no-dem", "-q", "--out", str(d / "out")], klass="9 hangs",
                                 inputs=_run_inputs(d), outputs=[], names=[key[1]], folder=d)
    assert status == 2 and time.perf_counter() - t < 10


def test_no_hang_in_the_automatic_window_with_a_huge_rotation_rate(valid):
    """Omega = 1e300 in the file's attributes: the window's spacing 0.2/Omega is 2e-301 s; the selection stays O(profiles)."""
    d = case_dir()
    prof = Path(shutil.copy(valid / "profiles.h5", d / "profiles.h5"))
    with h5py.File(prof, "r+") as f:
        f.attrs["omega_rad_s"] = 1e300
    out = d / "m.h5"
    t = time.perf_counter()
    check_contract(["master-curve", str(prof), "-q", "-o", str(out)], klass="9 hangs", inputs=[prof], outputs=[out],
                   names=["profiles.h5"], folder=d, measured=measured_master)
    assert time.perf_counter() - t < 30


def test_no_hang_in_the_lateral_model_grid():
    from models.lateral import rotating_model

    t = time.perf_counter()
    with pytest.raises(ParameterError) as exc:
        rotating_model(mu=0.5, omega_rad_s=1e3, delta_mm=0.0, volume_mm3=1e5, y0_mm=250.0, t_end_s=1e6)
    assert exc.value.param == "t_end_s" and time.perf_counter() - t < 5


def test_no_hang_experiment_bounds_are_loaded_fast(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text('[experiment]\nt0_s = 1e300\n[calibration]\nrig = "r.json"\n[video]\nsource = "a.avi"\n')
    with pytest.raises(InputError, match=r"\[experiment\] t0_s = 1e\+300: must be <= 1e\+06"):
        load_experiment(p)


def test_output_lock_is_reentrant_and_released(tmp_path):
    out = tmp_path / "x.h5"
    with output_lock(out):
        with output_lock(tmp_path / "." / "x.h5"):
            assert (tmp_path / ".x.h5.lock").read_text().strip() == str(os.getpid())
        assert (tmp_path / ".x.h5.lock").exists()
    assert not (tmp_path / ".x.h5.lock").exists()

