"""Machine-vision acquisition (issue 30): frame ids, features, triggers, the writer's queue, and Basler's emulated camera.

The tests of the first part need no SDK (a fake camera that numbers its
frames); those of the second use pypylon's emulated camera (``pylon:emulation``,
the test extras install pypylon), fed in its image-file mode with the virtual
rig's rendered laser frames, so that a recording made through the SDK is
extracted by the chain and checked against the rig's truth.
"""

import importlib.util
import json
import logging
import threading
import time
import tomllib

import cv2
import numpy as np
import pytest

from profilometry.acquire import writers
from profilometry.acquire.cameras import Camera, Captured, open_camera
from profilometry.acquire.pylon_camera import features_from_toml, parse_feature
from profilometry.acquire.recorder import record
from profilometry.acquire.timestamps import FrameLog, analyse_timestamps, ids_missing_before
from profilometry.app.cli import main
from profilometry.core.errors import InputError, ParameterError
from profilometry.io.experiment import load_experiment
from profilometry.io.frames import read_frames_csv
from profilometry.io.profiles import read_profiles
from profilometry.synthetic.virtual_camera import DuneScene

# --------------------------------------------------------------------------- frame ids (no SDK)


def test_ids_missing_before_counts_gaps_and_16_bit_wraps():
    np.testing.assert_array_equal(ids_missing_before([7, 8, 9, 12, 13, 20]), [0, 0, 0, 2, 0, 6])
    np.testing.assert_array_equal(ids_missing_before([65533, 65535, 1, 3]), [0, 1, 0, 1])  # GigE 1.x ids skip 0
    with pytest.raises(ParameterError, match="went from 9 to 4"):
        ids_missing_before([8, 9, 4])
    assert ids_missing_before([5]).tolist() == [0]


class IdCamera(Camera):
    """A camera that numbers its frames (``ids``), with host times ``t_host`` and, optionally, device ticks (ns)."""

    kind = "pylon"
    frame_ids = True

    def __init__(self, ids, t_host, ticks=None, *, shape=(8, 8), free_running=True, pace_s=0.0):
        self.ids, self.t_host, self.ticks = list(ids), list(t_host), ticks
        self.shape, self.free_running, self.pace_s = shape, free_running, pace_s

    def frames(self, *, clock=time.monotonic):
        for k, (i, th) in enumerate(zip(self.ids, self.t_host)):
            if self.pace_s:
                time.sleep(self.pace_s)
            ts = int(self.ticks[k]) if self.ticks is not None else 0
            yield Captured(np.full(self.shape, i % 256, np.uint8), th, ts / 1e9 if ts else float("nan"), i, ts)


def _open_sink(tmp_path, writer=None, maxsize=8):
    log = FrameLog(tmp_path / "frames.csv", device=True)

    def open_sink(first):
        return writers.WriterSink(writer or writers.PngWriter(tmp_path / "frames"), log, maxsize)

    return open_sink, log


def test_drops_come_from_the_ids_not_from_a_jittery_host_clock(tmp_path):
    ids = [0, 1, 2, 5, 6, 7]
    t_host = [0.0, 0.04, 0.15, 0.20, 0.24, 0.28]  # frame 2 arrived 2.75 periods late, but nothing was lost there
    open_sink, log = _open_sink(tmp_path)
    res = record(IdCamera(ids, t_host), open_sink, fps=25.0)
    log.close()
    fc = read_frames_csv(tmp_path / "frames.csv")
    np.testing.assert_array_equal(fc["block_id"], ids)
    np.testing.assert_array_equal(fc["dropped"], [0, 0, 0, 2, 0, 0])
    np.testing.assert_allclose(fc["t_host_s"], t_host, atol=1e-6)
    assert res.clock == "host" and analyse_timestamps(res.t_capture_s, 25.0, dropped=res.dropped).dropped == 2


def test_a_free_running_camera_clock_also_counts_drops(tmp_path):
    ids = [0, 1, 2, 3]
    ticks = [10**9 + k * 40_000_000 for k in (0, 1, 4, 5)]  # two exposures that never got an id
    open_sink, log = _open_sink(tmp_path)
    res = record(IdCamera(ids, [0.0, 0.04, 0.08, 0.12], ticks), open_sink, fps=25.0)
    log.close()
    fc = read_frames_csv(tmp_path / "frames.csv")
    assert res.clock == "camera"
    np.testing.assert_allclose(fc["t_capture_s"], [0.0, 0.04, 0.16, 0.20], atol=1e-9)
    np.testing.assert_array_equal(fc["dropped"], [0, 0, 2, 0])
    np.testing.assert_array_equal(fc["device_timestamp"], ticks)
    # under a hardware trigger the gaps in time are the lab's, not drops
    open_sink, log = _open_sink(tmp_path / "trig")
    record(IdCamera(ids, [0.0, 0.04, 0.08, 0.12], ticks, free_running=False), open_sink, fps=25.0)
    log.close()
    assert not read_frames_csv(tmp_path / "trig" / "frames.csv")["dropped"].any()


def test_a_slow_disk_drops_frames_with_a_warning_and_counts_them(tmp_path, caplog):
    class SlowDisk(writers.PngWriter):
        def write(self, index, frame):
            time.sleep(0.03)
            super().write(index, frame)

    n = 60
    open_sink, log = _open_sink(tmp_path, SlowDisk(tmp_path / "frames"), maxsize=2)
    cam = IdCamera(range(n), [k / 200.0 for k in range(n)], pace_s=0.005)  # 200 fps into a 33 fps disk
    with caplog.at_level(logging.WARNING, logger="profilometry.acquire"):
        res = record(cam, open_sink, fps=200.0, end_is_normal=True)
    log.close()
    fc = read_frames_csv(tmp_path / "frames.csv")
    stored = fc["block_id"]
    assert res.writer_dropped == n - len(stored) > 10
    np.testing.assert_array_equal(fc["frame"], np.arange(len(stored)))  # the stored frames are numbered without holes
    np.testing.assert_array_equal(fc["dropped"][1:], np.diff(stored) - 1)  # and each row says what is missing before it
    assert fc["dropped"].sum() == stored[-1] - (len(stored) - 1)
    for i, b in zip(fc["frame"], stored):
        assert cv2.imread(str(tmp_path / "frames" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)[0, 0] == b % 256
    assert any("the disk cannot keep up" in r.getMessage() for r in caplog.records)


# --------------------------------------------------------------------------- features (no SDK)


def test_parse_feature_and_features_from_toml(tmp_path):
    assert parse_feature("ExposureTime=2000") == ("ExposureTime", "2000")
    assert parse_feature(" PixelFormat = BayerRG8 ") == ("PixelFormat", "BayerRG8")
    for bad in ("ExposureTime", "=3", "Exposure Time=3", "Gain="):
        with pytest.raises(ParameterError, match="NAME=VALUE"):
            parse_feature(bad)
    toml = tmp_path / "experiment.toml"
    toml.write_text('[camera]\nkind = "pylon"\n\n[camera.features]\nWidth = 640\nExposureTime = 2000.5\n'
                    'AcquisitionFrameRateEnable = true\nPixelFormat = "Mono8"\n')
    assert features_from_toml(toml) == [("Width", "640"), ("ExposureTime", "2000.5"), ("AcquisitionFrameRateEnable", "1"),
                                        ("PixelFormat", "Mono8")]
    (tmp_path / "none.toml").write_text("[camera]\nkind = 'pylon'\n")
    with pytest.raises(InputError, match=r"none.toml: no \[camera.features\] table"):
        features_from_toml(tmp_path / "none.toml")
    (tmp_path / "list.toml").write_text("[camera.features]\nWidth = [1, 2]\n")
    with pytest.raises(InputError, match=r"list.toml: \[camera.features\] Width: must be a string, number or boolean"):
        features_from_toml(tmp_path / "list.toml")


def test_features_and_triggers_are_refused_for_other_cameras():
    with pytest.raises(ParameterError, match="machine-vision cameras"):
        open_camera("virtual:pattern=bars,width=64,height=48", features=[("Gain", "1")])
    with pytest.raises(ParameterError, match="machine-vision cameras"):
        open_camera("virtual:pattern=bars,width=64,height=48", trigger="Line1")


# --------------------------------------------------------------------------- Basler's emulated camera (pypylon)

needs_pylon = pytest.mark.skipif(importlib.util.find_spec("pypylon") is None, reason="pypylon (the test extras) runs the emulated camera")

SMALL = ["--feature", "Width=64", "--feature", "Height=48"]


@needs_pylon
def test_emulated_camera_features_are_set_read_back_and_recorded(tmp_path, capsys):
    out = tmp_path / "run"
    status = main(["acquire", "--camera", "pylon:emulation", "--frames", "10", "--fps", "50", *SMALL, "--feature", "ExposureTime=2000",
                   "--feature", "Gain=3", "--feature", "OffsetX=16", "--quiet", "-o", str(out)])
    err = capsys.readouterr().err
    assert status == 0, err
    assert "Basler Emulation" in err and "no dropped frames" in err
    cam = json.loads((out / "camera.json").read_text())
    assert cam["read_back"] == pytest.approx({"Width": 64, "Height": 48, "ExposureTime": 2000.0, "Gain": 3.0, "OffsetX": 16}, rel=1e-4)
    feats = cam["features"]
    assert len(feats) > 50 and feats["ExposureTime"] == 2000.0 and feats["OffsetX"] == 16 and feats["PixelFormat"] == "Mono8"
    assert feats["AcquisitionFrameRate"] == 50.0 and feats["DeviceVendorName"] == "Basler"
    assert cam["reported"]["width"] == 64 and cam["reported"]["serial"] == "0815-0000"
    fc = read_frames_csv(out / "frames.csv")
    np.testing.assert_array_equal(fc["block_id"], np.arange(10))
    assert not fc["dropped"].any() and "device_timestamp" in fc
    exp = tomllib.loads((out / "experiment.toml").read_text())
    assert exp["camera"]["features"]["Gain"] == pytest.approx(3.0, rel=1e-4) and exp["acquisition"]["drops_from"] == "frame ids"
    assert exp["acquisition"]["frames"] == 10 and exp["acquisition"]["dropped"] == 0 and exp["acquisition"]["writer_dropped"] == 0
    assert cv2.imread(str(out / "frames" / "000009.png"), cv2.IMREAD_UNCHANGED).shape == (48, 64)
    # the recording's experiment.toml sets up the next one the same way (--feature wins)
    again = tmp_path / "again"
    assert main(["acquire", "--camera", "pylon:emulation", "--frames", "2", "--features-from", str(out / "experiment.toml"),
                 "--feature", "Gain=1", "--quiet", "-o", str(again)]) == 0, capsys.readouterr().err
    back = json.loads((again / "camera.json").read_text())["read_back"]
    assert back == pytest.approx({"Width": 64, "Height": 48, "ExposureTime": 2000.0, "Gain": 1.0, "OffsetX": 16}, rel=1e-4)


@needs_pylon
@pytest.mark.parametrize("args,words", [
    (["--feature", "Width=99999"], "--feature: Width=99999: Value = 99999 must be equal or smaller than Max"),
    (["--feature", "Exposure=10"], "--feature: Exposure=10: the camera has no feature Exposure"),
    (["--feature", "PixelFormat=Rainbow8"], "--feature: PixelFormat=Rainbow8: Feature 'PixelFormat' : cannot convert"),
    (["--feature", "PixelFormat=Mono12"], "--feature: PixelFormat Mono12: a recording stores 8-bit frames"),
    (["--feature", "DeviceVendorName=Acme"], "--feature: DeviceVendorName=Acme: DeviceVendorName is not writable"),
    (["--trigger", "Line9x"], "--trigger: must be free, software or a line"),
    (["--features-from", "missing.toml"], "missing.toml: no such file"),
])
def test_bad_features_are_one_line_and_write_nothing(tmp_path, capsys, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    status = main(["acquire", "--camera", "pylon:emulation", "--frames", "2", *args, "-o", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and words in err[0], err
    assert not (tmp_path / "run").exists()


@needs_pylon
def test_software_trigger_with_the_live_view(tmp_path, capsys):
    out = tmp_path / "run"
    status = main(["acquire", "--camera", "pylon:emulation", "--trigger", "software", "--fps", "40", "--frames", "12", "--live", "4",
                   *SMALL, "--format", "ffv1", "--quiet", "-o", str(out)])
    err = capsys.readouterr().err
    assert status == 0, err
    assert any(ln.startswith("live") for ln in err.splitlines())  # (a busy live view skips frames, never the recording)
    fc = read_frames_csv(out / "frames.csv")
    np.testing.assert_array_equal(fc["block_id"], np.arange(12))
    assert fc["t_host_s"][-1] > 0.8 * 11 / 40.0  # paced by the trigger (0.275 s), not by the camera's 100 fps (0.11 s)
    exp = tomllib.loads((out / "experiment.toml").read_text())
    assert exp["camera"]["trigger_mode"] == "On" and exp["camera"]["trigger_source"] == "Software"
    assert exp["acquisition"]["software_triggers"] >= 12 and exp["video"]["source"] == "video.mkv"


@needs_pylon
def test_a_hardware_trigger_waits_for_its_line_until_stopped():
    cam, kind = open_camera("pylon:emulation", trigger="Line1", features=[("Width", "64"), ("Height", "48")])
    assert kind == "pylon" and not cam.free_running and cam.frame_ids
    s = cam.settings()
    assert s["trigger_mode"] == "On" and s["trigger_source"] == "Line1"
    threading.Timer(1.0, cam.release).start()  # the emulator has no line: nothing comes until the recording is stopped
    t0 = time.monotonic()
    got = list(cam.frames())
    assert got == [] and 0.9 < time.monotonic() - t0 < 10


@needs_pylon
@pytest.mark.parametrize("pixel_format", ["BayerRG8", "BayerBG8", "BayerGR8", "BayerGB8", "RGB8Packed"])
def test_colour_pixel_formats_come_out_as_bgr(tmp_path, pixel_format):
    """The emulator mosaics a smooth colour image in each Bayer layout: demosaiced, it is the image again (channels in BGR order)."""
    yy, xx = np.mgrid[0:48, 0:64]
    bgr = np.dstack([40 + 2 * xx, 60 + 3 * yy, 200 - 2 * xx]).astype(np.uint8)
    (tmp_path / "img").mkdir()
    cv2.imwrite(str(tmp_path / "img" / "a.png"), bgr)
    cam, _ = open_camera("pylon:emulation", features=[("Width", "64"), ("Height", "48"), ("PixelFormat", pixel_format),
                                                      ("TestImageSelector", "Off"), ("ImageFileMode", "On"),
                                                      ("ImageFilename", str(tmp_path / "img"))])
    try:
        frame = next(iter(cam.frames())).image
    finally:
        cam.release()
    assert frame.shape == (48, 64, 3)
    err = np.abs(frame[4:-4, 4:-4].astype(float) - bgr[4:-4, 4:-4]).mean(axis=(0, 1))
    assert np.all(err < 4.0), err  # swapped red and blue would be off by 100 grey levels


def _render_rig_frames(tmp_path, n, capsys):
    """The virtual rig's laser frames at 640x480 (the dune 3 s after the collision), recorded as PNG with its rig and truth."""
    virt = tmp_path / "virt"
    assert main(["acquire", "--camera", "virtual:fps=25,t_start_s=3", "--frames", str(n), "--quiet", "-o", str(virt)]) == 0, \
        capsys.readouterr().err
    return virt


def _through_the_emulator(tmp_path, virt, frames, capsys, *extra):
    """Record ``frames`` frames through pypylon's emulated camera showing the rendered frames (round and round).

    The emulator is given them as BMP files (lossless too), which it reads fast enough to keep its 25 fps.
    """
    shown = tmp_path / "shown"
    shown.mkdir()
    for png in sorted((virt / "frames").glob("*.png")):
        cv2.imwrite(str(shown / f"{png.stem}.bmp"), cv2.imread(str(png)))
    emu = tmp_path / "emu"
    status = main(["acquire", "--camera", "pylon:emulation", "--fps", "25", "--frames", str(frames), "--format", "ffv1",
                   "--rig", str(virt / "rig.json"), "--feature", "Width=640", "--feature", "Height=480",
                   "--feature", "PixelFormat=BGR8Packed", "--feature", "TestImageSelector=Off", "--feature", "ImageFileMode=On",
                   "--feature", f"ImageFilename={shown}", *extra, "--quiet", "-o", str(emu)])
    err = capsys.readouterr().err
    assert status == 0, err
    return emu, err


def _check_against_the_rig(tmp_path, virt, emu, n_rendered, frames, capsys, *, every=1):
    fc = read_frames_csv(emu / "frames.csv")
    np.testing.assert_array_equal(fc["block_id"], np.arange(frames))
    assert not fc["dropped"].any()
    exp = tomllib.loads((emu / "experiment.toml").read_text())
    assert exp["acquisition"]["dropped"] == 0 and exp["acquisition"]["frames"] == frames
    if frames >= 100:
        assert exp["acquisition"]["fps_measured"] > 0.9 * 25, exp["acquisition"]  # the camera kept its rate
    assert load_experiment(emu / "experiment.toml").get("video", "source") == str((emu / "video.mkv").resolve())  # what 'run' reads
    # what the SDK delivered is what the rig rendered, bit for bit (integers, lossless all the way)
    rendered = [cv2.imread(str(virt / "frames" / f"{k:06d}.png")) for k in range(n_rendered)]
    cap = cv2.VideoCapture(str(emu / "video.mkv"))
    for k in range(frames):
        ok, f = cap.read()
        assert ok and np.array_equal(f, rendered[k % n_rendered]), k
    cap.release()
    # the chain: profilometry extract on the recording, heights against the dune's true surface on the sheet
    prof = tmp_path / "profiles.h5"
    assert main(["extract", str(emu / "video.mkv"), "--rig", str(emu / "rig.json"), "--fps", "25", "--quiet", "-o", str(prof)]) == 0, \
        capsys.readouterr().err
    ps = read_profiles(prof)
    assert ps.h.shape[0] == frames
    scene = DuneScene(json.loads((virt / "virtual_truth.json").read_text())["virtual_config"])
    errs = []
    for k in range(0, frames, every):
        true = scene.dune.surface(scene.time_of(k % n_rendered))(ps.x, np.full_like(ps.x, scene.sheet.d))
        e = ps.h[k] - true
        assert np.isfinite(e).mean() > 0.7, k  # the line is seen along most of the profile
        errs.append(e[np.isfinite(e)])
    e = np.concatenate(errs)
    rms = float(np.sqrt(np.mean(e**2)))
    assert rms < 0.2 and np.median(np.abs(e)) < 0.1, (rms, float(np.median(np.abs(e))))
    return rms


@needs_pylon
def test_a_recording_through_the_sdk_extracts_to_the_rig_truth(tmp_path, capsys):
    """Three rendered frames, shown twice over by the emulated camera: ids, bits and heights (RMS < 0.2 mm)."""
    virt = _render_rig_frames(tmp_path, 3, capsys)
    emu, err = _through_the_emulator(tmp_path, virt, 6, capsys, "--live", "3")
    live = [ln for ln in err.splitlines() if ln.startswith("live")]
    assert live and all(" max " in ln for ln in live), err  # the live view extracts heights with the rig while running free
    _check_against_the_rig(tmp_path, virt, emu, 3, 6, capsys)


@needs_pylon
@pytest.mark.slow
def test_500_frames_through_the_sdk_with_none_dropped(tmp_path, capsys):
    """Issue 30's check: 500 frames of the virtual rig through the emulated camera, 0 dropped, heights within 0.2 mm."""
    virt = _render_rig_frames(tmp_path, 25, capsys)
    emu, _ = _through_the_emulator(tmp_path, virt, 500, capsys)
    rms = _check_against_the_rig(tmp_path, virt, emu, 25, 500, capsys, every=5)
    print(f"500 frames through the SDK: heights rms {rms:.3f} mm against the rig's truth")
