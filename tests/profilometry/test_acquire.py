import errno
import sys
import time

import cv2
import numpy as np
import pytest

import profilometry.acquire.serial_traverse as st_mod
from profilometry.acquire import recorder as acq
from profilometry.acquire import writers
from profilometry.acquire.live import LiveView, saturation_fraction, sparkline
from profilometry.acquire.recorder import record
from profilometry.acquire.serial_traverse import SerialTraverse, open_serial_traverse, parse_position_line, parse_serial_spec
from profilometry.acquire.timestamps import FrameLog, analyse_timestamps, dropped_before
from profilometry.acquire.traverse import join_traverse, read_traverse_log
from profilometry.acquire.writers import PngWriter, open_writer
from profilometry.app.cli import main
from profilometry.core.errors import ConfigError, InputError
from profilometry.core.geometry import Camera, Plane, look_at_pose
from profilometry.core.rig import Rig
from profilometry.io.experiment import load_experiment
from profilometry.io.frames import read_frames_csv
from profilometry.io.keyframes import key_frames
from profilometry.io.meta import parse_meta
from profilometry.io.rig import save_rig
from profilometry.synthetic.virtual_camera import DuneScene, bars_index, bars_pattern

BARS = "virtual:pattern=bars,width=64,height=48"


def _rig(path, size=(64, 48)):
    W, H = size
    rvec, tvec = look_at_pose((90.0, -80.0, 330.0), (85.0, 250.0, 20.0))
    cam = Camera([[100.0, 0, W / 2], [0, 100.0, H / 2], [0, 0, 1]], np.zeros(5), rvec, tvec, size)
    save_rig(Rig(cam, Plane([0, 1, 0], 250.0)), path)
    return path


# --------------------------------------------------------------------------- timestamps


def test_regular_and_jittered_timestamps_have_no_drops():
    rng = np.random.default_rng(1)
    t = np.arange(200) / 25.0 + rng.uniform(-0.008, 0.008, 200)  # +-0.2 period of jitter
    assert not dropped_before(t, 25.0).any()
    rep = analyse_timestamps(t, 25.0)
    assert rep.dropped == 0 and rep.frames == 200 and rep.fps_measured == pytest.approx(25.0, rel=1e-3)


@pytest.mark.parametrize("seed", range(5))
def test_drops_counted_exactly_from_gaps(seed):
    rng = np.random.default_rng(seed)
    slots = np.arange(300)
    keep = np.sort(rng.choice(slots[1:], size=220, replace=False))
    keep = np.concatenate([[0], keep])
    t = keep / 30.0 + rng.uniform(-0.2, 0.2, keep.size) / 30.0
    d = dropped_before(t, 30.0)
    np.testing.assert_array_equal(d[1:], np.diff(keep) - 1)
    rep = analyse_timestamps(t, 30.0)
    assert rep.dropped == keep[-1] + 1 - keep.size
    assert rep.dropped_at == tuple(int(i) for i in np.flatnonzero(np.diff(keep) > 1) + 1)


def test_late_but_not_dropped():
    t = np.array([0.0, 0.04, 0.095, 0.135])  # one gap of 1.375 periods
    rep = analyse_timestamps(t, 25.0)
    assert rep.dropped == 0 and rep.late == 1
    assert "no dropped frames" in rep.summary()


# --------------------------------------------------------------------------- traverse


def test_traverse_join_interpolates_and_marks_uncovered_frames(tmp_path):
    log = tmp_path / "trav.csv"
    log.write_text("time_s,position_mm\n1.0,100\n3.0,140\n2.0,120\n")  # unsorted on purpose
    lt, ly = read_traverse_log(log)
    np.testing.assert_array_equal(lt, [1.0, 2.0, 3.0])
    y = join_traverse([0.5, 1.0, 1.5, 2.9, 3.01, 4.0], lt, ly, zero_mm=100.0, tolerance_s=0.02)
    np.testing.assert_allclose(y[1:5], [0.0, 10.0, 38.0, 40.0])
    assert np.isnan(y[0]) and np.isnan(y[5])


@pytest.mark.parametrize(
    "text, match",
    [("a,b\n1,2\n", "needs a header"), ("t_s,y_mm\n1,x\n", "line 2"), ("t_s,y_mm\n", "no rows"), ("", "empty")],
)
def test_bad_traverse_logs_name_the_file(tmp_path, text, match):
    p = tmp_path / "log.csv"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as exc:
        read_traverse_log(p)
    assert str(p) in str(exc.value)


# --------------------------------------------------------------------------- metadata


def test_meta_parsed_by_the_schema_and_rejected_like_the_toml(tmp_path):
    m = parse_meta(["name=run 1", "mass_g=1000", "omega_rad_s=0.05", "material=aquarium_sand"], toml_path=tmp_path / "experiment.toml")
    assert m == {"name": "run 1", "mass_g": 1000.0, "omega_rad_s": 0.05, "material": "aquarium_sand"}
    with pytest.raises(ConfigError, match=r"experiment\.toml: \[experiment\] omega_rads: unknown key \(did you mean 'omega_rad_s'\?\)"):
        parse_meta(["omega_rads=0.05"], toml_path=tmp_path / "experiment.toml")
    with pytest.raises(ConfigError, match=r'\[experiment\] mass_g = "heavy": must be a number'):
        parse_meta(["mass_g=heavy"], toml_path=tmp_path / "experiment.toml")
    with pytest.raises(InputError, match="key=value"):
        parse_meta(["mass_g"])


# --------------------------------------------------------------------------- writers


def test_png_writer_is_lossless_and_leaves_no_partial_file(tmp_path, monkeypatch):
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    w = PngWriter(tmp_path / "frames")
    w.write(0, img)
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "frames" / "000000.png"), cv2.IMREAD_UNCHANGED), img)

    real_open = open

    def full_disk(path, mode="r", *a, **k):
        if "w" in mode and str(path).endswith(".part"):
            fh = real_open(path, mode, *a, **k)
            fh.close()
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_open(path, mode, *a, **k)

    monkeypatch.setattr("builtins.open", full_disk)
    with pytest.raises(OSError):
        w.write(1, img)
    monkeypatch.undo()
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == ["000000.png"]


def test_ffv1_writer_is_lossless_and_falls_back_to_png(tmp_path, monkeypatch):
    rng = np.random.default_rng(4)
    frames = [rng.integers(0, 256, (24, 32, 3), dtype=np.uint8) for _ in range(15)]
    w, src = open_writer(tmp_path / "a", "ffv1", fps=25.0, size=(32, 24))
    assert src == "video.mkv" and w.kind == "ffv1"
    for i, f in enumerate(frames):
        w.write(i, f)
    w.close()
    cap = cv2.VideoCapture(str(tmp_path / "a" / "video.mkv"))
    back = [cap.read()[1] for _ in range(15)]
    cap.release()
    for a, b in zip(frames, back):
        np.testing.assert_array_equal(a, b)
    # every frame a key frame: a damaged frame loses only itself
    assert key_frames(tmp_path / "a" / "video.mkv", 25.0) is None

    def unavailable(*a, **k):
        raise writers.WriterUnavailable("no FFV1 encoder here")

    monkeypatch.setattr(writers, "Ffv1Writer", unavailable)
    said = []
    w, src = open_writer(tmp_path / "b", "ffv1", fps=25.0, size=(32, 24), warn=said.append)
    assert src == "frames" and w.kind == "png" and "no FFV1 encoder" in said[0] and "PNG" in said[0]


# --------------------------------------------------------------------------- capture loop


class ListSource:
    """A VideoCapture-like source over a list of frames with given timestamps (ms)."""

    def __init__(self, frames, stamps_ms):
        self.frames, self.stamps, self.i = list(frames), list(stamps_ms), -1

    def read(self):
        if self.i + 1 >= len(self.frames):
            return False, None
        self.i += 1
        return True, self.frames[self.i]

    def get(self, prop):
        return self.stamps[self.i] if prop == cv2.CAP_PROP_POS_MSEC else -1.0


def _sink_factory(tmp_path, writer=None):
    log = FrameLog(tmp_path / "frames.csv")
    holder = {}

    def open_sink(first):
        holder["sink"] = writers.WriterSink(writer or PngWriter(tmp_path / "frames"), log, 8)
        return holder["sink"]

    return open_sink, log


def test_record_uses_camera_stamps_and_flags_drops(tmp_path):
    frames = [np.full((8, 8), i, np.uint8) for i in range(6)]
    stamps = [1000.0, 1040.0, 1080.0, 1200.0, 1240.0, 1280.0]  # frames 3, 4 of the schedule missing
    open_sink, log = _sink_factory(tmp_path)
    res = record(ListSource(frames, stamps), open_sink, fps=25.0, end_is_normal=True)
    log.close()
    assert res.complete and res.clock == "camera" and res.stopped == "end of the source"
    fc = read_frames_csv(tmp_path / "frames.csv")
    np.testing.assert_array_equal(fc["frame"], np.arange(6))
    np.testing.assert_allclose(fc["t_capture_s"], [0, 0.04, 0.08, 0.2, 0.24, 0.28], atol=1e-9)
    np.testing.assert_array_equal(fc["dropped"], [0, 0, 0, 2, 0, 0])


def test_record_stops_at_the_duration_and_on_a_lost_camera(tmp_path):
    frames = [np.zeros((8, 8), np.uint8)] * 30
    open_sink, log = _sink_factory(tmp_path)
    res = record(ListSource(frames, [40.0 * i for i in range(30)]), open_sink, fps=25.0, duration_s=0.4)
    log.close()
    assert len(res.frames) == 10 and res.complete and "duration" in res.stopped
    open_sink, log = _sink_factory(tmp_path / "b")
    res = record(ListSource(frames[:5], [40.0 * i for i in range(5)]), open_sink, fps=25.0, duration_s=10.0, end_is_normal=False)
    log.close()
    assert len(res.frames) == 5 and not res.complete and "disconnected" in res.stopped


def test_record_stops_cleanly_when_the_disk_fills(tmp_path):
    class FullAfter(PngWriter):
        def write(self, index, frame):
            if index >= 4:
                raise OSError(errno.ENOSPC, "No space left on device")
            super().write(index, frame)

    frames = [np.full((8, 8), i, np.uint8) for i in range(20)]
    open_sink, log = _sink_factory(tmp_path, FullAfter(tmp_path / "frames"))
    res = record(ListSource(frames, [40.0 * i for i in range(20)]), open_sink, fps=25.0)
    log.close()
    assert not res.complete and res.stopped.startswith("disk full") and res.frames == [0, 1, 2, 3]
    fc = read_frames_csv(tmp_path / "frames.csv")
    np.testing.assert_array_equal(fc["frame"], [0, 1, 2, 3])
    for i in range(4):
        assert cv2.imread(str(tmp_path / "frames" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)[0, 0] == i
    assert not list((tmp_path / "frames").glob("*.part"))


def test_record_disk_space_guard(tmp_path):
    frames = [np.zeros((8, 8), np.uint8)] * 10
    free = iter([10**9, 10**9, 10**9] + [10] * 20)
    open_sink, log = _sink_factory(tmp_path)
    res = record(ListSource(frames, [40.0 * i for i in range(10)]), open_sink, fps=25.0, free_bytes=lambda: next(free), min_free_bytes=1000)
    log.close()
    assert len(res.frames) == 3 and not res.complete and "disk nearly full" in res.stopped


# --------------------------------------------------------------------------- live view


def test_sparkline_and_quality_indicators():
    s = sparkline([0, 1, 2, 3, np.nan, 5], width=6)
    assert len(s) == 6 and s[4] == "·" and s[0] == " " and s[5] == "█"
    assert sparkline([0, 1, 3, np.nan], width=4, ascii_only=True) == " -@_"
    img = np.full((40, 50, 3), 10, np.uint8)
    img[20, :25, 2] = 255  # saturated half
    img[21, 25:40, 2] = 150
    found, sat = saturation_fraction(img, "red")
    assert found == pytest.approx(40 / 50) and sat == pytest.approx(25 / 40)


def test_live_view_prints_heights_and_warns_on_saturation():
    import io

    out = io.StringIO()
    x = np.arange(0.0, 100.0, 1.0)

    def fake_extract(frame, rig):
        return x, np.where(x < 80, 40.0 - 0.5 * x, np.nan)

    lv = LiveView(2, extract=fake_extract, stream=out)
    img = np.full((40, 50, 3), 10, np.uint8)
    img[20, :, 2] = 255
    for i in range(3):
        lv(i, i / 25.0, img)
        time.sleep(0.05)
    lv.close()
    lines = [ln for ln in out.getvalue().splitlines() if ln.startswith("live")]
    assert len(lines) == 2  # frames 0 and 2
    assert "max   40.0 mm at x=0 mm" in lines[0] and "line  80%" in lines[0] and "saturated" in lines[0]


# --------------------------------------------------------------------------- serial traverse


def test_serial_protocol_lines():
    assert parse_position_line(b"123.5\r\n") == 123.5
    assert parse_position_line("Y -4.25") == -4.25
    assert parse_position_line("POS=1e2 mm") == 100.0
    assert parse_position_line("y_mm: 7") == 7.0
    assert parse_position_line("OK") is None and parse_position_line("") is None
    assert parse_serial_spec("/dev/ttyUSB0@115200,poll=?") == ("/dev/ttyUSB0", 115200, "?")
    assert parse_serial_spec("loop://") == ("loop://", 9600, None)
    with pytest.raises(InputError, match="baud"):
        parse_serial_spec("/dev/ttyS0@fast")


def test_serial_traverse_reads_and_polls_a_port():
    class FakePort:
        def __init__(self):
            self.lines = [b"hello\n", b"10.0\n", b"", b"Y 11.5\n"]
            self.sent = []
            self.closed = False

        def readline(self):
            time.sleep(0.005)
            return self.lines.pop(0) if self.lines else b""

        def write(self, data):
            self.sent.append(data)

        def close(self):
            self.closed = True

    port = FakePort()
    ticks = iter(np.arange(0.0, 1000.0, 0.01))
    st = SerialTraverse(port, poll="?", clock=lambda: float(next(ticks)))
    st.start()
    deadline = time.monotonic() + 5
    while len(st.samples()[1]) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    st.stop()
    t, y = st.samples()
    np.testing.assert_array_equal(y, [10.0, 11.5])
    assert np.all(np.diff(t) > 0) and st.ignored == 1 and port.closed and port.sent[0] == b"?\n"


def test_missing_pyserial_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "serial", None)
    with pytest.raises(InputError, match="needs pyserial"):
        open_serial_traverse("/dev/ttyUSB0")


# --------------------------------------------------------------------------- the driver and the CLI


def test_virtual_recording_has_no_drops_and_a_loadable_experiment(tmp_path, capsys):
    rig = _rig(tmp_path / "rig.json")
    out = tmp_path / "run"
    status = main(["acquire", "--camera", BARS, "--duration", "2", "--rig", str(rig), "--quiet",
                   "--meta", "name=bars", "material=aquarium_sand", "mass_g=1000", "-o", str(out)])
    err = capsys.readouterr().err
    assert status == 0, err
    assert "no dropped frames" in err
    fc = read_frames_csv(out / "frames.csv")
    assert len(fc["frame"]) == 50 and not fc["dropped"].any()
    np.testing.assert_allclose(fc["t_capture_s"], np.arange(50) / 25.0, atol=1e-9)
    stored = [bars_index(cv2.imread(str(out / "frames" / f"{i:06d}.png"))) for i in range(50)]
    assert stored == list(range(50))
    exp = load_experiment(out / "experiment.toml")
    assert exp.get("video", "source") == str((out / "frames").resolve())
    assert exp.get("calibration", "rig") == str((out / "rig.json").resolve())
    assert exp.get("experiment", "mass_g") == 1000.0 and exp.get("experiment", "fps") == 25.0
    a = exp.sections["acquisition"]
    assert a["complete"] is True and a["frames"] == 50 and a["dropped"] == 0 and a["timestamps"] == "camera"
    assert exp.sections["camera"]["width"] == 64
    assert (out / "camera.json").is_file() and (out / "rig.json").read_text() == rig.read_text()


def test_slow_writer_drops_are_reported_exactly(tmp_path):
    seen = {}

    class Slow:
        def __init__(self, sink):
            self.sink = sink

        def put(self, index, frame, row):
            if index == 5:
                time.sleep(0.5)  # the disk stalls: the camera's 4 buffers overflow
            self.sink.put(index, frame, row)
            seen.setdefault("slots", []).append(bars_index(frame))

        def close(self):
            return self.sink.close()

        @property
        def written(self):
            return self.sink.written

    res = acq.acquire(BARS, tmp_path / "run", max_frames=30, quiet=True, _open_sink_hook=Slow)
    slots = np.asarray(seen["slots"])
    truly_missing = np.diff(slots) - 1
    assert truly_missing.sum() >= 5  # the stall really lost frames
    fc = read_frames_csv(tmp_path / "run" / "frames.csv")
    np.testing.assert_array_equal(fc["dropped"][1:], truly_missing)
    assert res.timing.dropped == truly_missing.sum()
    np.testing.assert_allclose(fc["t_capture_s"], (slots - slots[0]) / 25.0, atol=1e-9)
    exp = load_experiment_like(tmp_path / "run" / "experiment.toml")
    assert exp["acquisition"]["dropped"] == res.timing.dropped
    assert exp["acquisition"]["camera_dropped"] == res.timing.dropped


def load_experiment_like(path):
    import tomllib

    return tomllib.loads(path.read_text())


def test_ffv1_recording_of_a_video_file_with_a_traverse(tmp_path, capsys):
    src = tmp_path / "in.mkv"
    render = bars_pattern(64, 48)
    vw = cv2.VideoWriter(str(src), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), 25.0, (64, 48), True)
    for k in range(12):
        vw.write(render(k))
    vw.release()
    log = tmp_path / "traverse_log.csv"
    log.write_text("t_s,y_mm\n0.0,200.0\n0.44,244.0\n")
    out = tmp_path / "run"
    status = main(["acquire", "--camera", str(src), "--format", "ffv1", "--traverse", str(log), "--traverse-clock", "run",
                   "--traverse-zero", "200", "--quiet", "-o", str(out)])
    assert status == 0, capsys.readouterr().err
    cap = cv2.VideoCapture(str(out / "video.mkv"))
    got = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        got.append(bars_index(f))
    cap.release()
    assert got == list(range(12))
    lines = (out / "traverse.csv").read_text().splitlines()
    assert lines[0] == "frame,y_offset_mm" and len(lines) == 13
    offs = np.array([float(ln.split(",")[1]) for ln in lines[1:]])
    np.testing.assert_allclose(offs, 100.0 * np.arange(12) / 25.0, atol=1e-6)
    exp = load_experiment_like(out / "experiment.toml")
    assert exp["video"] == {"source": "video.mkv", "traverse": "traverse.csv"} and exp["acquisition"]["complete"]


def test_refuses_a_non_empty_run_dir_and_bad_cameras(tmp_path, capsys):
    out = tmp_path / "old"
    out.mkdir()
    (out / "frames.csv").write_text("precious\n")
    assert main(["acquire", "--camera", BARS, "--frames", "2", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not empty" in err and str(out) in err
    assert (out / "frames.csv").read_text() == "precious\n"
    assert main(["acquire", "--camera", str(tmp_path / "nope.avi"), "-o", str(tmp_path / "r1")]) == 2
    assert "--camera" in capsys.readouterr().err
    notvideo = tmp_path / "notes.txt"
    notvideo.write_text("not a video")
    assert main(["acquire", "--camera", str(notvideo), "-o", str(tmp_path / "r2")]) == 2
    assert "cannot open" in capsys.readouterr().err
    assert main(["acquire", "--camera", "virtual:fsp=3", "-o", str(tmp_path / "r3")]) == 2
    assert "unknown option" in capsys.readouterr().err
    assert main(["acquire", "--camera", BARS, "--meta", "omega_rads=1", "-o", str(tmp_path / "r4")]) == 2
    assert "[experiment] omega_rads: unknown key" in capsys.readouterr().err
    for r in ("r1", "r2", "r3", "r4"):
        assert not (tmp_path / r).exists()  # nothing written for a refused recording


def _start_recording(out):
    import subprocess

    cmd = [sys.executable, "-m", "profilometry.app.cli", "acquire", "--camera", BARS, "--duration", "60", "--quiet", "-o", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        log = out / "frames.csv"
        if log.is_file() and len(log.read_text().splitlines()) > 10:
            return proc
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("the recording did not start")


@pytest.mark.parametrize("how", ["term", "kill"])
def test_a_stopped_or_killed_recording_keeps_every_logged_frame(tmp_path, how):
    import signal
    import tomllib

    out = tmp_path / "run"
    proc = _start_recording(out)
    proc.send_signal(signal.SIGTERM if how == "term" else signal.SIGKILL)
    _, err = proc.communicate(timeout=30)
    fc = read_frames_csv(out / "frames.csv")
    n = len(fc["frame"])
    assert n >= 10
    np.testing.assert_array_equal(fc["frame"], np.arange(n))
    for i in fc["frame"]:
        img = cv2.imread(str(out / "frames" / f"{i:06d}.png"))
        assert img is not None and bars_index(img) == i
    exp = tomllib.loads((out / "experiment.toml").read_text())
    assert exp["video"]["source"] == "frames"
    if how == "term":
        assert proc.returncode == 130 and "stopped early (interrupted)" in err
        assert exp["acquisition"]["complete"] is False and exp["acquisition"]["stopped"] == "interrupted"
        assert exp["acquisition"]["frames"] == n == len(list((out / "frames").glob("*.png")))
    else:
        assert exp["acquisition"]["complete"] is False  # the file written before the first frame
        assert len(list((out / "frames").glob("*.png"))) >= n  # a frame may be on disk before its row


def test_live_view_extracts_the_virtual_dune_with_its_rig():
    import io


    scene = DuneScene({"width": 320, "height": 240, "t_start_s": 12.0})
    out = io.StringIO()
    lv = LiveView(1, rig=scene.rig, stream=out)
    lv(0, 0.0, scene(0))
    lv.close()
    line = [ln for ln in out.getvalue().splitlines() if ln.startswith("live")][0]
    H = float(scene.dune.depth_at_blade(scene.sheet.d, 12.0))
    h_max = float(line.split("max")[1].split("mm")[0])
    assert abs(h_max - H) < 1.5, line
    found = float(line.split("line")[-1].split("%")[0])
    assert found > 90, line


def test_profilometry_run_on_a_virtual_recording_recovers_theta_M(tmp_path, capsys):
    """Record the virtual rig, then the whole chain: theta_M within 0.3 deg of the dune's truth.

    A fast table (0.8 rad/s: T_i = 0.55 s) and 5 fps keep the rendering short.
    The master-curve window is given in [analysis], as an operator would.
    """
    import json

    rec, res = tmp_path / "rec", tmp_path / "res"
    cam = "virtual:fps=5,omega_rad_s=0.8,t_start_s=-0.2,x_max_mm=240"
    assert main(["acquire", "--camera", cam, "--duration", "4", "--quiet", "--meta", "name=e2e", "-o", str(rec)]) == 0
    assert "no dropped frames" in capsys.readouterr().err
    with open(rec / "experiment.toml", "a") as fh:
        fh.write("\n[analysis]\nmaster_start_s = 1.0\nmaster_count = 8\nmaster_every_s = 0.4\n")
    assert main(["run", str(rec / "experiment.toml"), "--out", str(res), "--no-dem", "--quiet"]) == 0, capsys.readouterr().err
    got = json.loads((res / "numbers.json").read_text())["theta_M_deg"]
    truth = json.loads((rec / "virtual_truth.json").read_text())["dune"]["theta_M_deg"]
    assert abs(got - truth) < 0.3, (got, truth)


def test_serial_traverse_positions_are_joined_to_frames_by_time(tmp_path, monkeypatch):

    class MovingTraverse:
        """A controller reporting a traverse moving at 50 mm/s from 100 mm, every 10 ms."""

        def __init__(self):
            self.t0 = time.monotonic()

        def readline(self):
            time.sleep(0.01)
            return f"Y {100.0 + 50.0 * (time.monotonic() - self.t0):.3f}\n".encode()

        def write(self, data):
            pass

    port = MovingTraverse()
    monkeypatch.setattr(st_mod, "open_serial_traverse", lambda spec: SerialTraverse(port))
    res = acq.acquire(BARS, tmp_path / "run", max_frames=20, traverse="serial:/dev/fake", traverse_zero_mm=100.0, quiet=True)
    assert res.traverse == "traverse.csv"
    rows = [ln.split(",") for ln in (tmp_path / "run" / "traverse.csv").read_text().splitlines()[1:]]
    frames = np.array([int(r[0]) for r in rows])
    offs = np.array([float(r[1]) for r in rows])
    np.testing.assert_array_equal(frames, np.arange(20))
    # the offset grows at 50 mm/s with the frames' host times (a frame period is 2 mm)
    expected = offs[0] + 50.0 * res.record.t_host_s
    assert np.max(np.abs(offs - expected)) < 1.5
    assert offs[-1] - offs[0] == pytest.approx(50.0 * 19 / 25.0, abs=1.5)
