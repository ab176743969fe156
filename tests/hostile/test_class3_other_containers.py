"""Issue 14, class 3, in containers other than AVI: MP4 and Matroska, intra-only and predicted codecs.

Bytes damaged inside three frames of a clip must lose only what they hit: each lost frame is a row
of NaN at its own time and every other row is the very row of the undamaged video.  With a codec
that predicts frames from earlier ones (MPEG-4 part 2, FFmpeg's default group of 12 frames) the
frames after a lost one up to the next key frame decode from a reference the decoder does not
have (FFmpeg conceals the loss: heights off by up to 2 mm); they must be NaN too, because the
container's key-frame table (:mod:`profilometry.io.keyframes`) says so.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

from profilometry.io import keyframes
from tests.hostile.conftest import SAMPLE
from tests.hostile.contract import case_dir, check_contract, measured_profiles

N_FRAMES, FPS, HIT = 14, 2.0, (5, 9, 10)
#: container, codec, where a frame's data starts (found without the package), the key frames FFmpeg writes
CLIPS = {
    "mp4 mpeg-4": ("clip.mp4", "mp4v", b"\x00\x00\x01\xb6", [0, 12]),
    "mkv mpeg-4": ("clip.mkv", "mp4v", b"\x00\x00\x01\xb6", [0, 12]),
    "mkv mjpeg": ("clip.mkv", "MJPG", b"\xff\xd8\xff", None),
}


def _write(path: Path, fourcc: str) -> Path:
    cap = cv2.VideoCapture(str(SAMPLE / "dune.avi"))
    frames = []
    for k in range(28 + N_FRAMES):
        ok, img = cap.read()
        assert ok
        if k >= 28:
            frames.append(img)
    cap.release()
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*fourcc), FPS, (w, h))
    assert vw.isOpened(), f"OpenCV's FFmpeg cannot write {fourcc} to {path.suffix}"
    for img in frames:
        vw.write(img)
    vw.release()
    return path


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("containers")
    out = {}
    for k, (name, fourcc, _, _) in CLIPS.items():
        (root / k.replace(" ", "_")).mkdir()
        out[k] = _write(root / k.replace(" ", "_") / name, fourcc)
    return out


def _starts(data: bytes, marker: bytes) -> list[int]:
    pos, out = 0, []
    while (pos := data.find(marker, pos)) >= 0:
        out.append(pos)
        pos += 1
    return out


def _extract(video: Path, rig: Path, d: Path) -> dict:
    out = d / "profiles.h5"
    status, text = check_contract(["extract", str(video), "--rig", str(rig), "--quiet", "-o", str(out)], klass="3 lost frames",
                                  inputs=[video, rig], outputs=[out], names=[video.name], folder=d, measured=measured_profiles)
    assert status == 0, text
    with h5py.File(out, "r") as f:
        return {k: f[k][...] for k in ("time", "h", "y")}, text


@pytest.mark.parametrize("kind", list(CLIPS))
def test_key_frames_from_the_container(clips, kind):
    expected = CLIPS[kind][3]
    got = keyframes.key_frames(clips[kind], FPS)
    if expected is None:
        assert got is None  # every frame a key frame: nothing to say
    else:
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(keyframes.key_frames(clips[kind], None), expected)


@pytest.mark.parametrize("kind", list(CLIPS))
def test_lost_frames_and_the_frames_that_depend_on_them_keep_their_times(valid, clips, kind):
    _, _, marker, keys = CLIPS[kind]
    d = case_dir()
    rig = shutil.copy(valid / "rig.json", d / "rig.json")
    reference, _ = _extract(shutil.copy(clips[kind], d / clips[kind].name), rig, d)
    data = bytearray(clips[kind].read_bytes())
    starts = _starts(bytes(data), marker)
    assert len(starts) == N_FRAMES
    for k in HIT:
        data[starts[k] + 4:starts[k] + 4 + 1024] = bytes(1024)
    d2 = case_dir()
    video = d2 / clips[kind].name
    video.write_bytes(bytes(data))
    rows, text = _extract(video, shutil.copy(valid / "rig.json", d2 / "rig.json"), d2)
    lost = set(HIT)
    if keys is not None:  # up to the next key frame after each loss
        for k in HIT:
            nxt = min([q for q in keys if q > k] + [N_FRAMES])
            lost |= set(range(k, nxt))
        assert "before the next key frame" in text
    np.testing.assert_array_equal(rows["time"], np.arange(N_FRAMES) / FPS)
    assert np.isfinite(reference["h"][list(lost)]).any()
    for k in range(N_FRAMES):
        if k in lost:
            assert np.isnan(rows["h"][k]).all(), f"frame {k} must be NaN"
        else:
            np.testing.assert_array_equal(rows["h"][k], reference["h"][k], err_msg=f"frame {k}")


@pytest.mark.parametrize("kind", ["mp4 mpeg-4", "mkv mpeg-4"])
def test_damaged_container_tables_never_raise(clips, kind):
    """Flipped bytes anywhere in the file: the key-frame table is read or None, never an exception."""
    data0 = clips[kind].read_bytes()
    d = case_dir()
    for seed in range(60):
        rng = np.random.default_rng(seed)
        data = bytearray(data0)
        n = len(data)
        # a third of the cases anywhere, a third in the first 4 kB (Matroska's tables), a third in the last (MP4's moov)
        lo, hi = ((0, n), (0, min(n, 4096)), (max(0, n - 4096), n))[seed % 3]
        for k in rng.integers(lo, hi, size=16):
            data[k] ^= 0xFF
        (d / clips[kind].name).write_bytes(bytes(data))
        got = keyframes.key_frames(d / clips[kind].name, FPS)
        assert got is None or (got.dtype == np.int64 and np.all(np.diff(got) > 0))
