"""Issue 14, class 4: ``--resume`` can splice two sources.

The partial file of an interrupted extraction is continued only by the very inputs it was
made from: the source's size, modification time and the SHA-256 of its first and last MB (a
folder: the names, sizes and times of its images), the rig and the options.  Another source
under the same name, even of the same length, is refused (exit 2 naming it and saying to drop
``--resume``).  A partial file that does not read back, or whose last write was cut short, is
started afresh (or continued after its last complete rows): the result is the uninterrupted
run's, sealed like every output.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

from profilometry.app.cli import main
from profilometry.core.errors import InputError
from profilometry.extract import driver
from profilometry.io.h5 import seal_state
from profilometry.io.profiles import ProfileWriter
from tests.hostile.conftest import write_clip
from tests.hostile.contract import case_dir, check_contract, measured_profiles
from tests.hostile.test_classes import _env

N_FRAMES, FPS, STOP = 12, 2.0, 7


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> dict:
    """Two MJPG clips of the same length from different parts of the sample video."""
    d = tmp_path_factory.mktemp("class4")
    return {"a": write_clip(d / "a.avi", first=28, n=N_FRAMES, fps=FPS), "b": write_clip(d / "b.avi", first=44, n=N_FRAMES, fps=FPS)}


def _argv(video: Path, rig: Path, out: Path, *extra) -> list[str]:
    return ["extract", str(video), "--rig", str(rig), "--quiet", "-o", str(out), *extra]


def _rows(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        return {k: f[k][...] for k in ("time", "h", "y", "amplitude")}


@pytest.fixture(scope="module")
def uninterrupted(valid, clips) -> dict:
    d = case_dir()
    out = d / "profiles.h5"
    assert main(_argv(shutil.copy(clips["a"], d / "clip.avi"), shutil.copy(valid / "rig.json", d / "rig.json"), out)) == 0
    return _rows(out)


def _interrupt(argv: list[str], out: Path, monkeypatch, stop: int = STOP) -> Path:
    """Run ``profilometry ARGV`` stopped by Ctrl-C at frame ``stop``; the partial file it leaves (``stop`` rows)."""
    until = driver._until

    def stop_at(frames, last):
        for fr in until(frames, last):
            if fr.index >= stop:
                raise KeyboardInterrupt
            yield fr

    with monkeypatch.context() as m:
        m.setattr(driver, "_until", stop_at)
        assert main(argv) == 130
    partial = out.with_name(out.name + ".partial")
    assert partial.exists() and not out.exists()
    with h5py.File(partial, "r") as f:
        assert f["time"].shape[0] == stop
    return partial


def _interrupted(valid, clips, monkeypatch, source: str = "a") -> tuple[Path, Path, Path, Path]:
    """An extraction of a clip stopped by Ctrl-C at frame STOP: (folder, video, rig, output); the partial file is left."""
    d = case_dir()
    video, rig, out = shutil.copy(clips[source], d / "clip.avi"), shutil.copy(valid / "rig.json", d / "rig.json"), d / "profiles.h5"
    _interrupt(_argv(video, rig, out), out, monkeypatch)
    return d, video, rig, out


def _assert_equal(out: Path, reference: dict) -> None:
    rows = _rows(out)
    for k, v in reference.items():
        np.testing.assert_array_equal(rows[k], v, err_msg=k)
    assert seal_state(out) == "intact"


def test_resume_cannot_splice_two_sources_another_video_of_the_same_length(valid, clips, monkeypatch):
    d, video, rig, out = _interrupted(valid, clips, monkeypatch)
    partial = out.with_name(out.name + ".partial")
    shutil.copy(clips["b"], video)  # another recording under the same name, as many frames
    assert cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FRAME_COUNT) == N_FRAMES
    status, err = check_contract(_argv(video, rig, out, "--resume"), klass="4 resume splices", inputs=[video, rig, partial],
                                 outputs=[out], names=["clip.avi"], folder=d)
    last = err.strip().splitlines()[-1]
    assert status == 2 and "--resume" in last and "clip.avi is not the source it was made from" in last and "drop --resume" in last
    # without --resume: the new video from its first frame
    status, _ = check_contract(_argv(video, rig, out), klass="4 resume splices", inputs=[video, rig], outputs=[out],
                               names=["clip.avi"], folder=d, measured=measured_profiles)
    assert status == 0 and not partial.exists()


@pytest.mark.parametrize("change", ["touched", "another rig", "another option"])
def test_resume_cannot_splice_two_sources_a_changed_input_is_named(valid, clips, monkeypatch, change):
    d, video, rig, out = _interrupted(valid, clips, monkeypatch)
    extra, words = ["--resume"], "clip.avi is not the source"
    if change == "touched":  # the same bytes, written again: the modification time tells
        st = video.stat()
        os.utime(video, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    elif change == "another rig":
        doc = json.loads(rig.read_text())
        doc["camera_matrix"][0][0] += 1.0  # a focal length 1 px longer: another calibration
        rig.write_text(json.dumps(doc))
        words = "the rig"
    else:
        extra.append("--dx=1")
        words = "the x grid"
    status, err = check_contract(_argv(video, rig, out, *extra), klass="4 resume splices", inputs=[video, rig],
                                 outputs=[out], names=["--resume"], folder=d)
    assert status == 2 and words in err.strip().splitlines()[-1], err


def test_resume_cannot_splice_two_sources_an_image_folder(valid, monkeypatch):
    """A folder: one image replaced by another under the same name is another source."""
    d = case_dir()
    clip, rig, out = shutil.copytree(valid / "clip", d / "clip"), shutil.copy(valid / "rig.json", d / "rig.json"), d / "out.h5"
    argv = ["extract", str(clip), "--rig", str(rig), "--fps", "1", "-q", "-o", str(out)]
    partial = _interrupt(argv, out, monkeypatch, stop=2)
    img = sorted(clip.glob("*.png"))[3]
    cv2.imwrite(str(img), np.ascontiguousarray(cv2.imread(str(img))[:, ::-1]))
    status, err = check_contract(argv + ["--resume"], klass="4 resume splices", inputs=[clip, rig, partial], outputs=[out],
                                 names=["clip"], folder=d)
    assert status == 2 and "is not the source it was made from" in err.strip().splitlines()[-1]


@pytest.mark.parametrize("damage", ["truncated", "not HDF5", "empty"])
def test_resume_cannot_splice_two_sources_a_damaged_partial_is_started_afresh(valid, clips, uninterrupted, monkeypatch, damage):
    d, video, rig, out = _interrupted(valid, clips, monkeypatch)
    partial = out.with_name(out.name + ".partial")
    data = partial.read_bytes()
    partial.write_bytes({"truncated": data[:len(data) // 2], "not HDF5": b"\x00disk full" * 100, "empty": b""}[damage])
    status, err = check_contract(_argv(video, rig, out, "--resume"), klass="4 resume splices", inputs=[video, rig],
                                 outputs=[out], names=["clip.avi"], folder=d, measured=measured_profiles)
    assert status == 0 and "starting afresh" in err and "warning" in err
    _assert_equal(out, uninterrupted)


def test_resume_cannot_splice_two_sources_rows_of_a_cut_write_are_done_again(valid, clips, uninterrupted, monkeypatch):
    """A write cut in the middle (a disk that filled up): the rows after the last complete write are extracted again."""
    d, video, rig, out = _interrupted(valid, clips, monkeypatch)
    partial = out.with_name(out.name + ".partial")
    with h5py.File(partial, "a") as f:
        f.attrs["rows_written"] = 3
        f["h"][4] = 999.0  # a row the cut write left half done
    assert main(_argv(video, rig, out, "--resume")) == 0
    _assert_equal(out, uninterrupted)


def test_resume_cannot_splice_two_sources_the_same_source_resumes_to_the_uninterrupted_result(valid, clips, uninterrupted,
                                                                                              monkeypatch, capsys):
    d, video, rig, out = _interrupted(valid, clips, monkeypatch)
    capsys.readouterr()
    assert main(["extract", str(video), "--rig", str(rig), "-o", str(out), "--resume"]) == 0
    assert f"resumed after {STOP}" in capsys.readouterr().err
    _assert_equal(out, uninterrupted)
    assert sorted(p.name for p in d.iterdir()) == ["clip.avi", "profiles.h5", "rig.json"]


def test_resume_cannot_splice_two_sources_the_partial_file_is_locked(tmp_path):
    """A library caller's writer takes the output's lock: a second process writing the same output is refused."""
    out = tmp_path / "p.h5"
    code = ("import sys, time\nfrom profilometry.io.profiles import ProfileWriter\n"
            "w = ProfileWriter(sys.argv[1], [0.0, 1.0])\nprint('held', flush=True)\ntime.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True, env=_env())
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(InputError, match=f"being written by another profilometry process \\(pid {proc.pid}\\)"):
            ProfileWriter(out, [0.0, 1.0], resume=True)
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()
    w = ProfileWriter(out, [0.0, 1.0])
    w.append([0.0], [[1.0, 2.0]], [0.0], [[5.0, 5.0]])
    assert w.finish() == out and seal_state(out) == "intact"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.h5"]
