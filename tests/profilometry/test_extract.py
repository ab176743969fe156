from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import profilometry.extract.batch as B
import profilometry.extract.driver as E
import profilometry.io.sources as sources
from profilometry.app.cli import main
from profilometry.app.extract_cli import parse_meta
from profilometry.core.errors import InputError
from profilometry.core.geometry import Camera, Plane, look_at_pose, pixels_to_normalized, project_points
from profilometry.core.rig import Rig
from profilometry.extract.baseline import plain_baseline
from profilometry.extract.driver import extract
from profilometry.extract.extractor import AUTO_SMOOTH_FRACTION, MAX_SMOOTH_MM, LineExtractor, auto_smooth_mm
from profilometry.io.frames import FrameClock, read_traverse
from profilometry.io.profiles import read_profiles
from profilometry.io.rig import save_rig
from profilometry.io.sources import Frame, ImageSequence, open_source
from profilometry.synthetic.laser import GrainTexture, LaserRenderer, wedge_height, write_frames, write_video
from tests.profilometry.conftest import rig_a, rig_b

X_GRID = np.arange(0.0, 120.01, 0.5)
DUNE = wedge_height(35.0, 0.6, front_radius=1.5)  # toe near x = 58 mm


_rig_a, _rig_b = rig_a, rig_b  # shared with the other extraction tests (tests/profilometry/conftest.py)


GRANULAR = dict(speckle_contrast=0.7, speckle_px=1.2, ambient=40.0, ambient_bgr=(0.9, 1.0, 1.15), read_noise=1.5,
                shot_noise=0.3, jpeg_quality=90, x_range=(0.0, 130.0))


def _render(rig, n, seed, **kw):
    rng = np.random.default_rng(seed)
    r = LaserRenderer(rig.camera, colour=rig.laser_colour, stripe_fwhm_px=4.0, power=180.0)
    tex = GrainTexture(rng, centre=(60.0, -300.0), contrast=0.3, extent_mm=650.0)
    opts = dict(GRANULAR)
    opts.update(kw)
    out = [r.render(rig.laser_plane, DUNE, rng=rng, texture=tex, table_angle=0.01 * i, **opts) for i in range(n)]
    return [f for f, _ in out], [t.height_on_grid(X_GRID) for _, t in out]


@pytest.fixture(scope="module")
def scene_a():
    return _render(_rig_a(), 4, 11, dropouts=[(75.0, 95.0)], blade_height=60.0)


def _rms(h, truth, margin_x=None):
    ok = np.isfinite(truth)
    if margin_x is not None:
        ok &= margin_x
    e = (h - truth)[ok]
    return float(np.sqrt(np.nanmean(e**2))), float(np.isfinite(h[ok]).mean())


def _rig_bench_crop():
    """The benchmark's camera (benchmarks/extract.py, 1600x1200, 0.67 mm of height per px) cropped to the 660x300
    pixels that see the line: the same geometry (principal point shifted), a CI-sized frame."""
    rvec, tvec = look_at_pose([150.0, -400.0, 450.0], [150.0, 200.0, 0.0])
    cam = Camera([[1400.0, 0, 800.0 - 470], [0, 1400.0, 600.0 - 330], [0, 0, 1]], (-0.1, 0.05, 0.0, 0.0, 0.0), rvec, tvec, (660, 300))
    return Rig(cam, Plane([0.0, 1.0, 0.0], 200.0), "red")


def test_accuracy_target_on_the_benchmark_scene(tmp_path):
    """Issue 4's target: <= 0.15 mm RMS over the visible line, >= 95 % covered, dropouts NaN, on rendered MJPG frames
    with speckle (contrast 0.7), grain texture and tinted ambient light at ~0.6 mm of height per px of line shift."""
    rig = _rig_bench_crop()
    u, v = project_points(rig.camera, [[150.0, 200.0, 0.0], [150.0, 200.0, 1.0]]).T
    assert 0.55 < 1 / np.hypot(u[1] - u[0], v[1] - v[0]) < 0.75  # mm of height per px
    x = np.arange(0.0, 300.01, 0.5)
    rng = np.random.default_rng(0)
    r = LaserRenderer(rig.camera, colour="red", stripe_fwhm_px=4.0, power=180.0)
    tex = GrainTexture(rng, centre=(150.0, -300.0), contrast=0.3)
    dune = wedge_height(60.0, 0.6, front_radius=3.0)
    frames, truths = [], []
    for i in range(4):
        f, t = r.render(rig.laser_plane, dune, rng=rng, texture=tex, table_angle=0.01 * i, speckle_contrast=0.7, speckle_px=1.2,
                        ambient=40.0, ambient_bgr=(0.9, 1.0, 1.15), read_noise=1.5, shot_noise=0.3, x_range=(0.0, 320.0),
                        blade_height=80.0, dropouts=[(150.0, 170.0)])
        frames.append(f)
        truths.append(t.height_on_grid(x))
    video = write_video(tmp_path / "bench.avi", frames, fps=30.0)  # MJPG, as the benchmark
    decoded = [fr.image for fr in open_source(video).frames()]
    ex = LineExtractor(rig, x)
    ex.prepare(decoded[0])
    keep = ~((x > 145) & (x < 175))  # the dropout and its ends (the stripe's caps, JPEG's chroma blocks)
    hs = [ex.process(f)[0] for f in decoded]
    err = np.concatenate([(h - t)[np.isfinite(t) & keep] for h, t in zip(hs, truths)])
    rms = float(np.sqrt(np.nanmean(err**2)))
    base = np.concatenate([(plain_baseline(f, rig, x)[0] - t)[np.isfinite(t) & keep & (x >= 5)] for f, t in zip(decoded, truths)])
    assert np.mean(np.isfinite(err)) >= 0.95
    assert rms <= 0.15, rms
    assert rms < 0.5 * float(np.sqrt(np.nanmean(base**2)))
    for h in hs:
        assert np.isnan(h[(x > 155) & (x < 165)]).all()


def test_accuracy_against_plain_baseline(scene_a):
    """A second scene (640x480, JPEG quality 90, a sharper toe, another rig): much better than the plain baseline."""
    rig = _rig_a()
    frames, truths = scene_a
    ex = LineExtractor(rig, X_GRID)
    ex.prepare(frames[0])
    keep = ~((X_GRID > 73) & (X_GRID < 97))  # dropout ends: the stripe's caps and JPEG's chroma blocks blur them
    ours = [_rms(ex.process(f)[0], t, keep) for f, t in zip(frames, truths)]
    base = [_rms(plain_baseline(f, rig, X_GRID)[0], t, keep) for f, t in zip(frames, truths)]
    rms_ours = np.sqrt(np.mean([r**2 for r, _ in ours]))
    rms_base = np.sqrt(np.mean([r**2 for r, _ in base]))
    assert min(c for _, c in ours) >= 0.95
    assert rms_ours < 0.2 and rms_ours < 0.3 * rms_base, (rms_ours, rms_base)
    for f in frames:  # dropouts are NaN
        h = ex.process(f)[0]
        assert np.isnan(h[(X_GRID > 80) & (X_GRID < 90)]).all()


def test_second_geometry_rows_green_tilted_sheet():
    rig = _rig_b()
    frames, truths = _render(rig, 2, 12)
    ex = LineExtractor(rig, X_GRID)
    assert ex.band().axis == 1  # searched per row
    ex.prepare(frames[0])
    for f, t in zip(frames, truths):
        rms, cov = _rms(ex.process(f)[0], t)
        assert cov >= 0.95 and rms < 0.3, (rms, cov)


@pytest.mark.parametrize("colour", ["blue", "white"])
def test_other_laser_colours(colour):
    """The rig's laser colour picks the signal: a blue line (its channel's excess) and a white one (grey level,
    local background removed) on the same speckled granular scene; measured 0.18 and 0.17 mm RMS (red: 0.18)."""
    r0 = _rig_a()
    rig = Rig(r0.camera, r0.laser_plane, colour)
    frames, truths = _render(rig, 2, 21)
    ex = LineExtractor(rig, X_GRID)
    ex.prepare(frames[0])
    for f, t in zip(frames, truths):
        rms, cov = _rms(ex.process(f)[0], t)
        assert cov >= 0.95 and rms < 0.25, (rms, cov)


def test_cli_end_to_end_video(tmp_path, scene_a, capsys):
    xr = pytest.importorskip("xarray")
    rig = _rig_a()
    frames, truths = scene_a
    video = write_video(tmp_path / "run.avi", frames, fps=20.0)
    rig_path = save_rig(rig, tmp_path / "rig.json")
    out = tmp_path / "profiles.h5"
    code = main(["extract", str(video), "--rig", str(rig_path), "-o", str(out), "--x-range", "0,120", "--dx", "0.5",
                 "--t0", "0.1", "--meta", "material=sand", "mass_g=1000", "omega_rad_s=0.05", "--quiet"])
    assert code == 0
    assert not (tmp_path / "profiles.h5.partial").exists()
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds["h"].dims == ("time", "x") and ds["h"].dtype == np.float32
    np.testing.assert_allclose(ds["time"].values, np.arange(4) / 20.0 - 0.1)
    np.testing.assert_allclose(ds["y"].values, 200.0)
    assert ds.attrs["format"] == "profilometry-profiles/1" and ds.attrs["material"] == "sand"
    assert ds.attrs["mass_g"] == 1000 and ds.attrs["omega_rad_s"] == pytest.approx(0.05)
    assert '"laser_colour": "red"' in ds.attrs["rig"] and ds.attrs["source"] == str(video)
    ds.close()
    p = read_profiles(out)
    rms = np.sqrt(np.nanmean([(p.h[i] - truths[i])[np.isfinite(truths[i]) & ((X_GRID < 73) | (X_GRID > 97))] ** 2 for i in range(4)]))
    assert rms < 0.35  # MJPG recompression on top of the frames' own JPEG
    assert np.isnan(p.amplitude[:, (X_GRID > 80) & (X_GRID < 90)]).all()  # MJPG's chroma blocks blur the dropout's ends
    assert np.nanmedian(p.amplitude) > 50


def test_size_mismatch_and_bad_options(tmp_path, capsys):
    rig = _rig_a()
    rig_path = save_rig(rig, tmp_path / "rig.json")
    write_frames(tmp_path / "small", [np.zeros((48, 64, 3), np.uint8)])
    code = main(["extract", str(tmp_path / "small"), "--rig", str(rig_path), "-o", str(tmp_path / "o.h5"), "--fps", "10", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "small" in err and "64x48" in err and "640x480" in err
    assert not (tmp_path / "o.h5").exists()
    code = main(["extract", str(tmp_path / "small"), "--rig", str(rig_path), "-o", str(tmp_path / "o.h5"), "--quiet"])
    assert code == 2 and "--fps" in capsys.readouterr().err
    code = main(["extract", str(tmp_path / "small"), "--rig", str(rig_path), "-o", str(tmp_path / "o.h5"), "--fps", "1",
                 "--x-range", "5", "--quiet"])
    assert code == 2 and "--x-range" in capsys.readouterr().err
    with pytest.raises(InputError, match="--meta"):
        parse_meta(["novalue"])
    assert parse_meta(["a=1", "b=2.5", "c=x"]) == {"a": 1, "b": 2.5, "c": "x"}


class _Interrupting(ImageSequence):
    def __init__(self, name, paths, stop_after):
        super().__init__(name, paths)
        self.stop_after = stop_after

    def frames(self, start=0):
        for fr in super().frames(start):
            if fr.index >= self.stop_after:
                raise KeyboardInterrupt
            yield fr


def test_resume_traverse_and_undecodable(tmp_path, scene_a, capsys):
    rig = _rig_a()
    frames, _ = scene_a
    frames = frames + frames[:2]
    paths = write_frames(tmp_path / "frames", frames)
    paths[2].write_bytes(b"broken")  # an undecodable frame
    (tmp_path / "trav.csv").write_text("frame,y_offset_mm\n0,0\n5,10\n")
    trav = read_traverse(tmp_path / "trav.csv")
    kw = dict(fps=10.0, x_range=(0, 120), traverse=tmp_path / "trav.csv", quiet=True, chunk=2)
    full = extract(tmp_path / "frames", rig, tmp_path / "full.h5", **kw)
    assert full.frames == 6 and full.failed == [2]
    assert "frame 2" in capsys.readouterr().err
    out = tmp_path / "part.h5"
    with pytest.raises(KeyboardInterrupt):
        extract(_Interrupting(str(tmp_path / "frames"), paths, 5), rig, out, **kw)
    assert not out.exists() and (tmp_path / "part.h5.partial").exists()
    res = extract(_Interrupting(str(tmp_path / "frames"), paths, 99), rig, out, resume=True, **kw)
    assert res.resumed_from == 5 and res.frames == 6 and out.exists()
    a, b = read_profiles(tmp_path / "full.h5"), read_profiles(out)
    np.testing.assert_array_equal(a.h, b.h)
    np.testing.assert_allclose(b.time, np.arange(6) / 10.0)
    np.testing.assert_allclose(b.y, 200.0 + np.interp(np.arange(6), trav[0], trav[1]))
    assert np.isnan(b.h[2]).all() and np.isfinite(b.h[3]).mean() > 0.5
    # a partial file from other options is not resumed
    with pytest.raises(KeyboardInterrupt):
        extract(_Interrupting(str(tmp_path / "frames"), paths, 3), rig, out, **kw)
    with pytest.raises(InputError, match="other inputs"):
        extract(tmp_path / "frames", rig, out, resume=True, **dict(kw, dx=1.0))


def test_reference_removes_a_fixed_reflection():
    rig = _rig_a()
    frames, truths = _render(rig, 2, 13, speckle_contrast=0.3, jpeg_quality=None)
    ref, _ = _render(rig, 1, 14, speckle_contrast=0.3, jpeg_quality=None)
    ref = ref[0]
    # a small fixed red reflection just above the line on the flat layer (x ~ 100 mm), in every frame and the reference

    u, v = project_points(rig.camera, [[100.0, 200.0, 0.0]])[0]
    u, v = int(round(u)), int(round(v))
    patch = (slice(v - 10, v - 7), slice(u - 25, u + 25))
    for img in frames + [ref]:
        img[patch] = (40, 40, 255)
    near = np.abs(X_GRID - 100.0) < 2.5
    ex_plain = LineExtractor(rig, X_GRID, line_sigma_px=1.7)
    ex_ref = LineExtractor(rig, X_GRID, line_sigma_px=1.7, reference=ref)
    for f, t in zip(frames, truths):
        e_plain = np.nanmax(np.abs(ex_plain.process(f)[0] - t)[near])
        h_ref = ex_ref.process(f)[0]
        assert e_plain > 0.5  # without the reference the reflection pulls the line
        assert np.isfinite(h_ref[near]).all() and np.max(np.abs(h_ref - t)[near]) < 0.4


def test_frame_times_from_an_acquire_log(tmp_path, scene_a):
    """A folder recorded by ``profilometry acquire``: times from frames.csv (gaps where frames were dropped), no --fps."""
    rig = _rig_a()
    frames, _ = scene_a
    run = tmp_path / "run"
    write_frames(run / "frames", frames[:3], pattern="{:06d}.png")
    (run / "frames.csv").write_text("frame,t_capture_s,dropped,t_host_s\n0,0.000,0,0.0\n1,0.050,0,0.05\n2,0.150,1,0.15\n")
    res = extract(run / "frames", rig, tmp_path / "p.h5", x_range=(0, 120), quiet=True, t0=0.05, smooth_mm=10.0, smooth_degree=1)
    p = read_profiles(res.path)
    np.testing.assert_allclose(p.time, [-0.05, 0.0, 0.1])
    assert p.attrs["frame_times"].endswith("frames.csv")


def test_auto_smoothing_window_scales_with_the_dune():

    x = np.linspace(0.0, 300.0, 601)
    small = np.clip(20.0 - 0.43 * x, 0.0, None)  # front at 46.5 mm, a tenth of its height at 41.9 mm
    big = np.clip(60.0 - 0.43 * x, 0.0, None)  # front at 140 mm
    w_small = auto_smooth_mm(x, small)
    assert w_small == pytest.approx(AUTO_SMOOTH_FRACTION * 0.9 * 20.0 / 0.43, abs=0.6)
    assert auto_smooth_mm(x, big) == MAX_SMOOTH_MM
    assert auto_smooth_mm(x, 0.2 * np.sin(x)) == MAX_SMOOTH_MM  # the flat layer: smooth as much as allowed
    assert auto_smooth_mm(x, np.clip(3.0 - 0.43 * x, 0, None)) == 4.0  # never below 4 mm
    assert auto_smooth_mm(x[:5], small[:5]) == MAX_SMOOTH_MM  # too few points to tell


def test_worker_processes_give_the_same_profiles_as_threads(tmp_path, scene_a, monkeypatch):
    """Long sources run in worker processes (the per-profile work holds the GIL): same numbers, same order."""

    rig = _rig_a()
    frames, _ = scene_a
    video = write_video(tmp_path / "run.avi", frames * 3, fps=20.0)
    out_t = E.extract(video, rig, tmp_path / "t.h5", x_range=(0, 120), quiet=True, threads=2).path
    monkeypatch.setattr(B, "PROCESS_MIN_FRAMES", 1)
    out_p = E.extract(video, rig, tmp_path / "p.h5", x_range=(0, 120), quiet=True, threads=2).path
    a, b = read_profiles(out_t), read_profiles(out_p)
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_allclose(a.h, b.h, equal_nan=True)
    np.testing.assert_allclose(a.amplitude, b.amplitude, equal_nan=True)


@pytest.mark.parametrize("axis", [0, 1])
def test_undistortion_grid_matches_opencv(axis):
    # strong barrel distortion: the interpolated table must stay within 1e-3 px of the exact inversion

    rvec, tvec = look_at_pose([150.0, -400.0, 450.0], [150.0, 200.0, 0.0])
    K = np.array([[900.0, 0, 650.0], [0, 900.0, 470.0], [0, 0, 1]])
    cam = Camera(K, (-0.35, 0.15, 0.001, -0.001, -0.03), rvec, tvec, (1280, 960))
    ex = LineExtractor(Rig(cam, Plane([0.0, 1.0, 0.0], 200.0), "red"), np.arange(0.0, 300.0, 1.0))
    rng = np.random.default_rng(11)
    n_search, n_other = (960, 1280) if axis == 0 else (1280, 960)
    i = rng.uniform(0, n_search - 1, 4000)
    j = rng.integers(0, n_other, 4000)
    got = ex._undistort(axis, i, j)
    uv = np.column_stack([j, i]) if axis == 0 else np.column_stack([i, j])
    exact = pixels_to_normalized(cam, uv)
    err_px = np.abs(got - exact).max() * K[0, 0]
    assert err_px < 1e-3


def test_decoding_only_the_band_gives_the_same_profiles(tmp_path, scene_a, monkeypatch):
    """MJPG frames are decoded only down to the search band's last row: the same heights as whole frames."""

    rig = _rig_a()
    frames, _ = scene_a
    video = write_video(tmp_path / "run.avi", frames, fps=20.0)
    ex = LineExtractor(rig, np.arange(0.0, 120.1, 0.5))
    assert ex.rows_needed() < rig.camera.image_size[1]  # the band ends above the bottom: rows are saved
    fast = extract(video, rig, tmp_path / "fast.h5", x_range=(0, 120), quiet=True, threads=2).path
    monkeypatch.setattr(sources, "decode_jpeg_rows", lambda data, rows, out=None: None)  # whole frames only
    whole = extract(video, rig, tmp_path / "whole.h5", x_range=(0, 120), quiet=True, threads=2).path
    a, b = read_profiles(fast), read_profiles(whole)
    assert np.isfinite(a.h).mean() > 0.5
    np.testing.assert_array_equal(a.h, b.h)
    np.testing.assert_array_equal(a.amplitude, b.amplitude)


def test_long_source_in_a_daemonic_process_uses_threads(tmp_path, scene_a, monkeypatch):
    """A daemonic process (a Dask worker of a batch) may not start processes: extract falls back to threads."""

    video = write_video(tmp_path / "run.avi", scene_a[0], fps=20.0)
    monkeypatch.setattr(B, "PROCESS_MIN_FRAMES", 1)
    monkeypatch.setattr(B, "_in_daemon_process", lambda: True)

    def no_processes(*a, **k):
        raise AssertionError("a process pool was started")

    monkeypatch.setattr(B, "ProcessPoolExecutor", no_processes)
    res = E.extract(video, _rig_a(), tmp_path / "p.h5", x_range=(0, 120), quiet=True, threads=2)
    assert res.frames == len(scene_a[0])


class _ListSink:
    def __init__(self):
        self.rows = []

    def put(self, row):
        self.rows.append(row)


def test_batch_takes_any_iterable_of_frames_and_puts_rows_in_order(scene_a):
    """batch(frames, extractor, output): arrays or Frames, one output.put per frame in order, NaN rows for undecodable ones."""
    rig = _rig_a()
    frames, _ = scene_a
    ex = LineExtractor(rig, X_GRID)
    ex.prepare(frames[0])
    serial = _ListSink()
    assert B.batch(iter(frames), ex, serial, clock=FrameClock(10.0, t0=0.1), parallel="serial") == []
    assert [r.time for r in serial.rows] == pytest.approx(np.arange(4) / 10.0 - 0.1)
    for row, f in zip(serial.rows, frames):
        np.testing.assert_array_equal(row.h, ex.process(f)[0])
    threads = _ListSink()
    items = [Frame(0, frames[0], "a"), Frame(1, None, "broken"), Frame(2, frames[2], "c")]
    assert B.batch(items, ex, threads, offsets=B.TraverseOffsets(np.array([0, 2]), np.array([0.0, 4.0])), parallel="threads") == [1]
    assert [r.y for r in threads.rows] == pytest.approx([200.0, 202.0, 204.0])
    assert np.isnan(threads.rows[1].h).all() and np.isnan(threads.rows[1].amplitude).all()
    np.testing.assert_array_equal(threads.rows[0].h, serial.rows[0].h)


def test_worker_processes_compute_what_the_calling_thread_does(scene_a):
    """Frames handed to the worker processes (once started) give the very profiles of the calling thread."""
    rig = _rig_a()
    frames, _ = scene_a
    ex = LineExtractor(rig, X_GRID)
    ex.prepare(frames[0])
    pool = B._open_pool("processes", ex, 2, "test")
    try:
        assert pool.wait_ready(120)
        got = pool.submit([(Frame(i, f, f"f{i}"), 0.0) for i, f in enumerate(frames)]).result()
    finally:
        pool.shutdown()
    for (h, a, y, stat, sys), f in zip(got, frames):
        h0, a0, y0, stat0, sys0 = ex.measure(f)
        np.testing.assert_array_equal(h, h0)
        np.testing.assert_array_equal(a, a0)
        np.testing.assert_array_equal(stat, stat0)
        np.testing.assert_array_equal(sys, sys0)
        assert y == y0


class _ThreadsAsProcesses(ThreadPoolExecutor):
    """A stand-in for ProcessPoolExecutor (same initializer), to see whether batch starts one."""

    made: list = []

    def __init__(self, max_workers, mp_context=None, initializer=None, initargs=()):
        super().__init__(max_workers, initializer=initializer, initargs=initargs)
        _ThreadsAsProcesses.made.append(self)


def test_auto_starts_worker_processes_for_all_but_the_shortest_sources(scene_a, monkeypatch):
    """parallel="auto": worker processes for sources of PROCESS_MIN_FRAMES frames or more (a short clip too: the
    server started early pays the start-up once), threads for shorter ones; the same rows either way."""
    rig = _rig_a()
    frames = scene_a[0] * 3
    ex = LineExtractor(rig, X_GRID)
    ex.prepare(frames[0])
    monkeypatch.setattr(B, "ProcessPoolExecutor", _ThreadsAsProcesses)
    rows = {}
    for least, started in ((len(frames) + 1, False), (len(frames), True)):
        _ThreadsAsProcesses.made.clear()
        monkeypatch.setattr(B, "PROCESS_MIN_FRAMES", least)
        sink = _ListSink()
        assert B.batch(frames, ex, sink, workers=2, n_frames=len(frames)) == []
        assert bool(_ThreadsAsProcesses.made) == started
        rows[started] = sink.rows
    for a, b in zip(rows[False], rows[True]):
        np.testing.assert_array_equal(a.h, b.h)
