"""Issue 14, class 3: lost frames shift time.

Bytes damaged inside an MJPG AVI (a frame's data, its chunk header, its index entry, with and
without the file's index) must lose only the frames they hit: each lost frame is a row of NaN
at its own time, and every other row is the very row of the undamaged video at its true time.
The frames' numbers come from the container (the AVI index, a walk of its chunks, or the
frames' timestamps where OpenCV reads the video), never from counting the frames that decoded.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from profilometry.io import sources
from tests.hostile.conftest import write_clip
from tests.hostile.contract import case_dir, check_contract, examples, measured_profiles

#: frames of the clip, its frame rate (s^-1) and the frames the damage hits
N_FRAMES, FPS, HIT = 14, 2.0, (5, 9, 10)


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    return write_clip(tmp_path_factory.mktemp("class3") / "clip.avi", first=28, n=N_FRAMES, fps=FPS)


def _chunk_headers(data: bytes) -> list[int]:
    """Positions of the frames' chunk headers (``00dc`` + size) in the ``movi`` list, found independently of the library."""
    pos, end = data.index(b"movi") + 4, data.index(b"idx1")
    heads = []
    while pos + 8 <= end:
        size = int.from_bytes(data[pos + 4:pos + 8], "little")
        if data[pos:pos + 4] == b"00dc":
            heads.append(pos)
        pos += 8 + size + (size & 1)
    assert len(heads) == N_FRAMES
    return heads


def _damage(data: bytes, how: str) -> tuple[bytes, set[int]]:
    """The clip's bytes damaged ``how``; the frames that are lost (their rows must be NaN)."""
    d = bytearray(data)
    heads = _chunk_headers(data)
    if how in ("frame bytes", "frame bytes, read by OpenCV"):
        for k in HIT:  # the JPEG's markers and tables: undecodable by libjpeg and FFmpeg alike
            d[heads[k] + 8:heads[k] + 8 + 1024] = bytes(1024)
        return bytes(d), set(HIT)
    if how == "chunk header":
        for k in HIT:  # the index still says where the frame is: nothing lost
            d[heads[k]:heads[k] + 8] = b"\xff" * 8
        return bytes(d), set()
    if how == "index entry":
        idx1 = data.index(b"idx1") + 8
        for k in HIT:
            d[idx1 + 16 * k:idx1 + 16 * k + 4] = b"\x9a\x07zq"
        return bytes(d), set(HIT)
    if how == "chunk header, no index":  # a recording cut before its index was written, with damaged headers
        d = d[:data.index(b"idx1")]
        for k in HIT:
            d[heads[k]:heads[k] + 8] = bytes(8)
        return bytes(d), set(HIT)
    raise AssertionError(how)


def _extract(video: Path, rig: Path, d: Path, threads: int) -> Path:
    out = d / "profiles.h5"
    status, text = check_contract(["extract", str(video), "--rig", str(rig), "--threads", str(threads), "--quiet", "-o", str(out)],
                                  klass="3 lost frames", inputs=[video, rig], outputs=[out], names=[video.name], folder=d,
                                  measured=measured_profiles)
    assert status == 0, text
    return out


def _rows(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        return {k: f[k][...] for k in ("time", "h", "y")}


_REFERENCES: dict = {}


def _reference(valid, clip, by_opencv: bool, threads: int) -> dict:
    """The undamaged clip's rows, decoded as the damaged one is (OpenCV's FFmpeg decoder differs from libjpeg's by a grey level)."""
    key = by_opencv and threads == 1
    if key not in _REFERENCES:
        d = case_dir()
        rig = shutil.copy(valid / "rig.json", d / "rig.json")
        _REFERENCES[key] = _rows(_extract(shutil.copy(clip, d / "clip.avi"), rig, d, threads=threads))
    return _REFERENCES[key]


CASES = [("frame bytes", 1), ("chunk header", 2), ("index entry", 2), ("chunk header, no index", 1),
         ("frame bytes, read by OpenCV", 1), ("frame bytes, read by OpenCV", 2)]


@pytest.mark.parametrize("how,threads", CASES)
def test_lost_frames_keep_their_times(valid, clip, how, threads, monkeypatch):
    by_opencv = how.endswith("read by OpenCV")
    if by_opencv:  # not through the AVI index: the frames' timestamps number them
        monkeypatch.setattr(sources, "avi_index", lambda path: None)
    reference = _reference(valid, clip, by_opencv, threads)
    d = case_dir()
    data, lost = _damage(clip.read_bytes(), how)
    video = d / "clip.avi"
    video.write_bytes(data)
    rows = _rows(_extract(video, shutil.copy(valid / "rig.json", d / "rig.json"), d, threads))
    # every frame has its row, at its own time
    np.testing.assert_array_equal(rows["time"], np.arange(N_FRAMES) / FPS)
    assert np.isfinite(reference["h"][list(HIT)]).any(), "the frames hit must have heights when undamaged"
    for k in range(N_FRAMES):
        if k in lost:
            assert np.isnan(rows["h"][k]).all(), f"frame {k} is lost: its row must be NaN"
        else:  # the very row of the undamaged video
            np.testing.assert_array_equal(rows["h"][k], reference["h"][k], err_msg=f"frame {k}")
            assert rows["y"][k] == reference["y"][k]


def test_lost_frames_keep_their_times_in_the_index(clip):
    """The index of the damaged file: frames in their places, the damaged entries marked lost."""
    idx = sources.avi_index(clip)
    assert idx is not None and idx.source == "idx1" and len(idx.offsets) == N_FRAMES and (idx.offsets > 0).all()
    heads = _chunk_headers(clip.read_bytes())
    np.testing.assert_array_equal(idx.offsets, np.asarray(heads) + 8)
    d = case_dir()
    for how in ("index entry", "chunk header, no index"):
        data, lost = _damage(clip.read_bytes(), how)
        (d / "v.avi").write_bytes(data)
        idx = sources.avi_index(d / "v.avi")
        assert len(idx.offsets) == N_FRAMES, how
        assert set(np.flatnonzero(idx.offsets < 0)) == lost, how
        keep = [k for k in range(N_FRAMES) if k not in lost]
        np.testing.assert_array_equal(idx.offsets[keep], np.asarray(heads)[keep] + 8, err_msg=how)
    # a recording cut in the middle of a frame: the frames before it, nothing invented after
    data = clip.read_bytes()
    (d / "cut.avi").write_bytes(data[:heads[7] + 100])
    idx = sources.avi_index(d / "cut.avi")
    assert len(idx.offsets) == 7 and (idx.offsets > 0).all()
    # ... killed before its RIFF and movi sizes were written (0)
    cut = bytearray(data[:heads[7] + 100])
    cut[4:8] = bytes(4)
    movi = cut.index(b"movi") - 8
    cut[movi + 4:movi + 8] = bytes(4)
    (d / "killed.avi").write_bytes(cut)
    idx = sources.avi_index(d / "killed.avi")
    np.testing.assert_array_equal(idx.offsets, np.asarray(heads[:7]) + 8)


def _u32(b, i: int) -> int:
    return int.from_bytes(b[i:i + 4], "little")


def _opendml(data: bytes) -> bytes:
    """The clip rewritten as an OpenDML AVI (an ``indx`` super index of one ``ix00`` chunk, no ``idx1``), as large recordings are.

    The ``indx`` goes at the end of the stream's ``strl`` list, taking its room from the ``JUNK``
    that ``cv2.VideoWriter`` leaves after the headers (so that no frame moves); the ``ix00`` is
    appended at the end; ``idx1`` becomes ``JUNK``.
    """
    d = bytearray(data)
    heads = _chunk_headers(data)
    entries = b"".join((h + 8).to_bytes(4, "little") + d[h + 4:h + 8] for h in heads)  # base offset 0: absolute
    ix = (b"ix00" + (24 + len(entries)).to_bytes(4, "little") + (2).to_bytes(2, "little") + bytes([0, 1])
          + len(heads).to_bytes(4, "little") + b"00dc" + bytes(8) + bytes(4) + entries)
    body = ((4).to_bytes(2, "little") + bytes([0, 0]) + (1).to_bytes(4, "little") + b"00dc" + bytes(12)
            + len(d).to_bytes(8, "little") + len(ix).to_bytes(4, "little") + len(heads).to_bytes(4, "little"))
    indx = b"indx" + len(body).to_bytes(4, "little") + body
    hdrl, strl = 12, d.index(b"strl") - 8
    junk = hdrl + 8 + _u32(d, hdrl + 4)
    assert d[junk:junk + 4] == b"JUNK" and _u32(d, junk + 4) > len(indx) + 8
    strl_end = strl + 8 + _u32(d, strl + 4)
    d[strl + 4:strl + 8] = (_u32(d, strl + 4) + len(indx)).to_bytes(4, "little")
    d[hdrl + 4:hdrl + 8] = (_u32(d, hdrl + 4) + len(indx)).to_bytes(4, "little")
    d[junk + 4:junk + 8] = (_u32(d, junk + 4) - len(indx)).to_bytes(4, "little")
    d[strl_end:strl_end] = indx
    del d[junk + len(indx) + 8 + _u32(d, junk + len(indx) + 4):junk + len(indx) + 8 + _u32(d, junk + len(indx) + 4) + len(indx)]
    assert d.index(b"movi") == data.index(b"movi")
    idx1 = d.index(b"idx1")
    d[idx1:idx1 + 4] = b"JUNK"
    d += ix
    d[4:8] = (len(d) - 8).to_bytes(4, "little")
    return bytes(d)


def test_lost_frames_keep_their_times_with_an_opendml_index(clip):
    d = case_dir()
    data = _opendml(clip.read_bytes())
    heads = np.asarray(_chunk_headers(clip.read_bytes()))
    (d / "odml.avi").write_bytes(data)
    idx = sources.avi_index(d / "odml.avi")
    assert idx.source == "OpenDML indx"
    np.testing.assert_array_equal(idx.offsets, heads + 8)
    # damaged chunk headers: nothing lost; a damaged ix00 chunk: its frames lost, in their places
    damaged = bytearray(data)
    for k in HIT:
        damaged[heads[k]:heads[k] + 8] = bytes(8)
    (d / "headers.avi").write_bytes(damaged)
    src = sources.VideoSource(d / "headers.avi")
    frames = list(src.frames())
    assert [f.index for f in frames] == list(range(N_FRAMES)) and all(f.image is not None for f in frames)
    damaged[data.rindex(b"ix00"):data.rindex(b"ix00") + 4] = b"\0\0\0\0"
    (d / "ix.avi").write_bytes(damaged)
    idx = sources.avi_index(d / "ix.avi")
    assert idx.source == "OpenDML indx" and len(idx.offsets) == N_FRAMES and (idx.offsets < 0).all()


#: generated damage: which frame's chunk or index entry, where in it, how many bytes, and what goes there
DAMAGE = st.tuples(st.sampled_from(["chunk", "index entry"]), st.integers(0, N_FRAMES - 1), st.floats(0.0, 1.0),
                   st.integers(1, 2048), st.sampled_from(["zeros", "ones", "noise"]))


@settings(max_examples=examples(25), deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(damage=DAMAGE)
def test_lost_frames_keep_their_times_whatever_the_damage(valid, clip, damage):
    """Bytes damaged anywhere in one frame's chunk (header included) or its index entry: every row at its time, the others intact."""
    where, k, at, n, fill = damage
    reference = _reference(valid, clip, False, 2)
    data = bytearray(clip.read_bytes())
    heads = _chunk_headers(bytes(data))
    if where == "chunk":
        start, stop = heads[k], heads[k] + 8 + int.from_bytes(data[heads[k] + 4:heads[k] + 8], "little")
    else:
        start = data.index(b"idx1") + 8 + 16 * k
        stop = start + 16
    a = start + int(at * (stop - start - 1))
    b = min(stop, a + n)
    rng = np.random.default_rng(a)
    data[a:b] = {"zeros": bytes(b - a), "ones": b"\xff" * (b - a), "noise": rng.integers(0, 256, b - a, dtype=np.uint8).tobytes()}[fill]
    d = case_dir()
    video = d / "clip.avi"
    video.write_bytes(bytes(data))
    rows = _rows(_extract(video, shutil.copy(valid / "rig.json", d / "rig.json"), d, threads=2))
    np.testing.assert_array_equal(rows["time"], np.arange(N_FRAMES) / FPS)
    if k == 0:  # the stripe's width is estimated on the first decodable frame: another frame, other rows
        return
    for j in range(N_FRAMES):
        if j != k:
            np.testing.assert_array_equal(rows["h"][j], reference["h"][j], err_msg=f"frame {j} (damage in frame {k}'s {where})")


@settings(max_examples=examples(15), deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(at=st.floats(0.0, 1.0), n=st.integers(1, 4096), seed=st.integers(0, 2**32 - 1))
def test_lost_frames_keep_their_times_damage_anywhere(valid, clip, at, n, seed):
    """Noise anywhere in the file (its headers too): the contract, and on exit 0 one row per frame at ``index / fps``."""
    data = bytearray(clip.read_bytes())
    a = int(at * (len(data) - 1))
    b = min(len(data), a + n)
    data[a:b] = np.random.default_rng(seed).integers(0, 256, b - a, dtype=np.uint8).tobytes()
    d = case_dir()
    video = d / "clip.avi"
    video.write_bytes(bytes(data))
    rig = shutil.copy(valid / "rig.json", d / "rig.json")
    out = d / "profiles.h5"
    status, _ = check_contract(["extract", str(video), "--rig", str(rig), "--quiet", "-o", str(out)], klass="3 lost frames",
                               inputs=[video, rig], outputs=[out], names=[video.name], folder=d, measured=measured_profiles)
    if status == 0:
        with h5py.File(out, "r") as f:
            t, fps = f["time"][...], float(f.attrs["fps"])
        np.testing.assert_allclose(t, np.arange(len(t)) / fps, rtol=0, atol=1e-9)
        assert len(t) <= N_FRAMES or fps != FPS
