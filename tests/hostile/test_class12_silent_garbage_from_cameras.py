"""Class 12 (issue 32): what cameras and phones write is honoured or refused with a message, never silent garbage.

* a JPEG frame with an EXIF orientation tag, an MP4 with a display-rotation matrix: refused
  (the decoder would turn the pixels the rig was calibrated on);
* macOS ``._frame_*.png`` resource forks (and other hidden files) beside the frames: ignored;
* an AVI whose header gives 0 frames per second: named (FFmpeg would assume 25);
* ``frames.csv`` times that go back or repeat: named;
* 12-bit (or 10-bit) data in 16-bit PNGs: named (decoded to 8 bits it keeps 4 of its bits);
* an image header of 30 000 x 30 000 pixels: refused before decoding;
* ``info --json``: valid JSON (NaN as null); a boolean ``h`` refused; ``--meta`` cannot replace the
  recorded provenance.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import struct
import zlib
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from PIL import Image

from profilometry.app.cli import main
from profilometry.io.h5 import file_sha256
from profilometry.io.sources import open_source
from tests.hostile.conftest import write_clip
from tests.hostile.contract import CASES, case_dir, check_contract, measured_profiles

KLASS = "12 camera tags"


def _frames(valid: Path) -> list[np.ndarray]:
    return [cv2.imread(str(p)) for p in sorted((valid / "clip").glob("*.png"))]


def _extract(valid: Path, d: Path, source: Path, *extra: str, names: list[str], inputs=None) -> tuple[int, str]:
    out = d / "profiles.h5"
    return check_contract(["extract", str(source), "--rig", str(valid / "rig.json"), "-o", str(out), "--quiet", *extra], klass=KLASS,
                          inputs=inputs or [source], outputs=[out], names=names, folder=d, measured=measured_profiles)


@pytest.mark.parametrize("orientation", [2, 3, 4, 5, 6, 7, 8])
def test_camera_tags_a_jpeg_orientation_tag_is_refused(valid, orientation):
    d = case_dir()
    folder = d / "frames"
    folder.mkdir()
    for k, img in enumerate(_frames(valid)):
        exif = Image.Exif()
        exif[0x0112] = orientation
        Image.fromarray(img[:, :, ::-1]).save(folder / f"frame_{36 + k:03d}.jpg", quality=95, exif=exif)
    status, err = _extract(valid, d, folder, "--fps", "25", names=["frame_036.jpg"])
    assert status == 2 and "orientation" in err.strip().splitlines()[-1], err


def test_camera_tags_a_jpeg_orientation_of_1_reads(valid):
    d = case_dir()
    folder = d / "frames"
    folder.mkdir()
    for k, img in enumerate(_frames(valid)):
        exif = Image.Exif()
        exif[0x0112] = 1
        Image.fromarray(img[:, :, ::-1]).save(folder / f"frame_{36 + k:03d}.jpg", quality=95, exif=exif)
    status, err = _extract(valid, d, folder, "--fps", "25", names=["frame"])
    assert status == 0, err


def _mp4(valid: Path, path: Path, matrix: tuple[int, ...] | None) -> Path:
    frames = _frames(valid)
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (w, h))
    if not vw.isOpened():
        pytest.skip("no MPEG-4 writer in this OpenCV")
    for img in frames * 2:
        vw.write(img)
    vw.release()
    if matrix is not None:
        b = bytearray(path.read_bytes())
        i = b.find(b"tkhd") + 4
        off = i + 4 + (20 if b[i] == 0 else 32) + 8 + 8  # version/flags, times, track id, duration, reserved, layer...
        b[off:off + 36] = struct.pack(">9i", *matrix)
        path.write_bytes(bytes(b))
    return path


ONE, W = 0x10000, 0x40000000
ROTATIONS = {90: (0, ONE, 0, -ONE, 0, 0, 0, 0, W), 180: (-ONE, 0, 0, 0, -ONE, 0, 0, 0, W), 270: (0, -ONE, 0, ONE, 0, 0, 0, 0, W)}


@pytest.mark.parametrize("degrees", sorted(ROTATIONS))
def test_camera_tags_an_mp4_rotation_tag_is_refused(valid, degrees):
    d = case_dir()
    video = _mp4(valid, d / "phone.mp4", ROTATIONS[degrees])
    if round(cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_ORIENTATION_META)) % 360 == 0:
        pytest.skip("this OpenCV does not read the display matrix")
    status, err = _extract(valid, d, video, names=["phone.mp4"])
    assert status == 2 and "rotation" in err.strip().splitlines()[-1], err


def test_camera_tags_an_mp4_without_rotation_opens(valid):
    d = case_dir()
    src = open_source(_mp4(valid, d / "plain.mp4", None))
    assert src.fps == pytest.approx(25.0)


@pytest.mark.parametrize("junk", [["._frame_036.png"], ["._frame_036.png", "._frame_037.png", ".DS_Store"], [".frame_038.png.x1.part.png"]])
def test_camera_tags_macos_resource_forks_beside_the_frames_are_ignored(valid, junk):
    d = case_dir()
    folder = d / "frames"
    shutil.copytree(valid / "clip", folder)
    for name in junk:
        (folder / name).write_bytes(b"\x00\x05\x16\x07\x00\x02\x00\x00Mac OS X        " + bytes(200))
    assert [p.name for p in open_source(folder).paths] == sorted(p.name for p in (valid / "clip").glob("*.png"))
    status, err = _extract(valid, d, folder, "--fps", "25", names=["frames"])
    assert status == 0, err
    with h5py.File(d / "profiles.h5") as f:
        assert np.allclose(np.diff(f["time"][()]), 1 / 25)


@pytest.mark.parametrize("rate, scale", [(0, 1), (25, 0), (0, 0)])
def test_camera_tags_an_avi_header_of_0_fps_is_named(valid, rate, scale):
    d = case_dir()
    video = write_clip(d / "zero.avi", first=36, n=6, fps=25.0)
    b = bytearray(video.read_bytes())
    i = b.find(b"strh")
    assert b[i + 8:i + 12] == b"vids"
    b[i + 8 + 20:i + 8 + 28] = struct.pack("<II", scale, rate)
    j = b.find(b"avih")
    b[j + 8:j + 12] = struct.pack("<I", 0)
    video.write_bytes(bytes(b))
    status, err = _extract(valid, d, video, names=["--fps"])
    assert status == 2 and "frames per second" in err, err
    status, err = _extract(valid, d, video, "--fps", "25", names=["zero.avi"])
    assert status == 0, err


@pytest.mark.parametrize("times", [[0.0, 0.04, 0.02, 0.12], [0.0, 0.04, 0.04, 0.12], [0.0, 0.04, 0.08, 0.0], [0.1, 0.0, 0.2, 0.3]])
def test_camera_tags_frames_csv_times_that_go_back_or_repeat_are_named(valid, times):
    d = case_dir()
    folder = d / "frames"
    shutil.copytree(valid / "clip", folder)
    log = folder / "frames.csv"
    log.write_text("frame,t_capture_s,dropped\n" + "".join(f"{36 + k},{t},0\n" for k, t in enumerate(times)))
    status, err = _extract(valid, d, folder, names=["frames.csv"], inputs=[folder])
    assert status == 2 and "t_capture_s" in err, err


def test_camera_tags_increasing_frames_csv_times_are_used(valid):
    d = case_dir()
    folder = d / "frames"
    shutil.copytree(valid / "clip", folder)
    (folder / "frames.csv").write_text("frame,t_capture_s,dropped\n36,0.0,0\n37,0.04,0\n38,0.12,1\n39,0.16,0\n")
    status, err = _extract(valid, d, folder, names=["frames"], inputs=[folder])
    assert status == 0, err
    with h5py.File(d / "profiles.h5") as f:
        assert np.allclose(np.diff(f["time"][()]), [0.04, 0.08, 0.04])


@pytest.mark.parametrize("bits", [10, 12])
def test_camera_tags_12_bit_data_in_16_bit_pngs_is_named(valid, bits):
    d = case_dir()
    folder = d / "frames"
    folder.mkdir()
    for k, img in enumerate(_frames(valid)):
        cv2.imwrite(str(folder / f"frame_{36 + k:03d}.png"), (img.astype(np.uint16) << (bits - 8)))
    status, err = _extract(valid, d, folder, "--fps", "25", names=["frame_036.png"])
    assert status == 2 and f"{bits}-bit data" in err, err


def test_camera_tags_full_range_16_bit_pngs_read(valid):
    d = case_dir()
    folder = d / "frames"
    folder.mkdir()
    for k, img in enumerate(_frames(valid)):
        cv2.imwrite(str(folder / f"frame_{36 + k:03d}.png"), img.astype(np.uint16) * 257)
    status, err = _extract(valid, d, folder, "--fps", "25", names=["frame"])
    assert status == 0, err


def _png_header(path: Path, width: int, height: int) -> Path:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    idat = zlib.compress(b"\0" * 4096)  # the start of the first rows only: a decoder would allocate the whole image first
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
                     + chunk(b"IDAT", idat) + chunk(b"IEND", b""))
    return path


def _jpeg_header(path: Path, width: int, height: int) -> Path:
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 17, 8, height, width, 3) + bytes([1, 0x22, 0, 2, 0x11, 1, 3, 0x11, 1])
    path.write_bytes(b"\xff\xd8" + sof + b"\xff\xd9")
    return path


@pytest.mark.parametrize("kind, size", [("png", (30000, 30000)), ("png", (65535, 65535)), ("png", (100000, 3000)),
                                        ("jpeg", (30000, 30000)), ("jpeg", (65535, 65535))])  # a JPEG side is at most 65535
def test_camera_tags_a_decompression_bomb_is_refused_by_its_header(valid, kind, size):
    d = case_dir()
    folder = d / "frames"
    folder.mkdir()
    (_png_header if kind == "png" else _jpeg_header)(folder / f"frame_000.{'png' if kind == 'png' else 'jpg'}", *size)
    status, err = _extract(valid, d, folder, "--fps", "25", names=["frame_000"])
    assert status == 2 and "pixels" in err, err


@pytest.mark.parametrize("name", ["profiles.h5", "master.h5", "sweep_profiles.h5", "lateral.h5", "lateral_model.h5", "rig.json"])
def test_camera_tags_info_json_is_valid_json(valid, name):
    CASES[KLASS] += 1
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(["info", str(valid / name), "--json"])
    assert status == 0, err.getvalue()
    json.loads(out.getvalue(), parse_constant=lambda c: pytest.fail(f"invalid JSON constant {c}"))


def test_camera_tags_info_json_of_a_nan_number_is_null(valid):
    d = case_dir()
    p = d / "master.h5"
    shutil.copy(valid / "master.h5", p)
    with h5py.File(p, "a") as f:
        f.attrs["theta_M_deg"] = np.nan
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["info", str(p), "--json"]) == 0
    got = json.loads(out.getvalue(), parse_constant=lambda c: pytest.fail(f"invalid JSON constant {c}"))
    assert any(n["name"] == "theta_M_deg" and n["value"] is None for n in got["numbers"]), got["numbers"]


@pytest.mark.parametrize("command", ["master-curve", "surface", "info"])
def test_camera_tags_a_boolean_h_is_not_heights(valid, command):
    d = case_dir()
    p = d / "profiles.h5"
    shutil.copy(valid / "sweep_profiles.h5" if command == "surface" else valid / "profiles.h5", p)
    with h5py.File(p, "a") as f:
        shape, attrs = f["h"].shape, {k: v for k, v in f["h"].attrs.items() if k != "DIMENSION_LIST"}
        del f["h"]
        f.create_dataset("h", data=np.ones(shape, dtype=bool))
        for k, v in attrs.items():
            f["h"].attrs[k] = v
    out = d / "out.h5"
    argv = ["info", str(p)] if command == "info" else [command, str(p), "-o", str(out)]
    with contextlib.redirect_stdout(io.StringIO()):
        status, err = check_contract(argv, klass=KLASS, inputs=[p], outputs=[] if command == "info" else [out], names=[str(p)], folder=d)
    if command != "info":
        assert status == 2 and "h must hold numbers" in err, err


@pytest.mark.parametrize("meta", ["source_sha256=" + "0" * 64, "source=elsewhere.avi", "rig_sha256=abc", "software=forged",
                                  "command=rm", "frames_log=x", "experiment_sha256=1", "note=a\x1b]0;title\x07", "note=two\nlines"])
def test_camera_tags_meta_cannot_replace_the_recorded_provenance(valid, meta):
    d = case_dir()
    status, err = _extract(valid, d, valid / "clip", "--fps", "25", "--meta", meta, names=["--meta"], inputs=[valid / "clip"])
    assert status == 2, err


def test_camera_tags_the_library_keeps_the_source_hash_whatever_meta_says(valid):
    from profilometry.extract.driver import extract

    d = case_dir()
    src = write_clip(d / "c.avi", first=36, n=4, fps=25.0)
    from profilometry.io.rig import load_rig

    extract(src, load_rig(valid / "rig.json"), d / "p.h5", meta={"source_sha256": "forged", "material": "glass"}, quiet=True)
    with h5py.File(d / "p.h5") as f:
        assert f.attrs["source_sha256"] == file_sha256(src) and f.attrs["material"] == "glass"
