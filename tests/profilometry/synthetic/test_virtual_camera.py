import cv2
import numpy as np
import pytest

from profilometry.core.errors import InputError
from profilometry.core.geometry import project_points
from profilometry.synthetic.virtual_camera import (
    DuneScene,
    VirtualCamera,
    bars_index,
    bars_pattern,
    open_virtual,
    parse_virtual_options,
)


class FakeClock:
    """A clock that only moves when the camera sleeps or the test says so."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        self.t += max(dt, 0.0)


def _camera(n=None, buffer=4, fps=25.0, clock=None):
    clock = clock or FakeClock()
    cam = VirtualCamera(bars_pattern(32, 24), fps=fps, n_frames=n, size=(32, 24), buffer_frames=buffer, prerender=0, clock=clock, sleep=clock.sleep)
    return cam, clock


def test_paced_frames_carry_their_index_and_exposure_time():
    cam, clock = _camera(n=10)
    try:
        slots, stamps = [], []
        for _ in range(10):
            ok, frame = cam.read()
            assert ok and frame.shape == (24, 32, 3)
            slots.append(bars_index(frame))
            stamps.append(cam.get(cv2.CAP_PROP_POS_MSEC))
        assert slots == list(range(10))
        np.testing.assert_allclose(stamps, 40.0 * np.arange(10))
        # paced: ten frames at 25 fps took 9 periods of (fake) time
        assert clock.t == pytest.approx(100.0 + 9 / 25.0)
        assert cam.read() == (False, None)  # the end of a finite stream
        assert cam.dropped_slots == []
    finally:
        cam.release()


def test_a_stalled_consumer_loses_exactly_the_frames_exposed_into_full_buffers():
    cam, clock = _camera(buffer=3)
    try:
        assert bars_index(cam.read()[1]) == 0
        clock.t += 10 / 25.0 + 1e-6  # the application stalls for 10 periods: slots 1..10 exposed
        got = [bars_index(cam.read()[1]) for _ in range(5)]
        # three buffers held slots 1, 2, 3; slots 4..10 were dropped (newest dropped, as V4L2 does)
        assert got == [1, 2, 3, 11, 12]
        assert cam.dropped_slots == list(range(4, 11))
        assert cam.get(cv2.CAP_PROP_POS_MSEC) == pytest.approx(12 * 40.0)
    finally:
        cam.release()


def test_reported_properties():
    cam, _ = _camera(n=5, buffer=2, fps=30.0)
    try:
        assert cam.isOpened() and cam.getBackendName() == "virtual"
        assert cam.get(cv2.CAP_PROP_FPS) == 30.0
        assert (cam.get(cv2.CAP_PROP_FRAME_WIDTH), cam.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (32.0, 24.0)
        assert cam.get(cv2.CAP_PROP_FRAME_COUNT) == 5.0 and cam.get(cv2.CAP_PROP_BUFFERSIZE) == 2.0
        assert cam.get(cv2.CAP_PROP_GAIN) == -1.0  # unsupported, as OpenCV reports it
        assert cam.set(cv2.CAP_PROP_FPS, 10) is False
    finally:
        cam.release()
    assert not cam.isOpened() and cam.read() == (False, None)


def test_render_errors_reach_the_reader():
    def bad(k):
        raise ValueError("boom")

    clock = FakeClock()
    cam = VirtualCamera(bad, fps=25, n_frames=3, size=(8, 8), prerender=0, clock=clock, sleep=clock.sleep)
    try:
        with pytest.raises(RuntimeError, match="boom"):
            cam.read()
    finally:
        cam.release()


def test_prerender_completes_before_the_clock_starts():
    clock = FakeClock()
    rendered = []

    def render(k):
        rendered.append(k)
        return np.zeros((4, 4), np.uint8)

    cam = VirtualCamera(render, fps=25, n_frames=6, size=(4, 4), prerender=6, clock=clock, sleep=clock.sleep)
    try:
        ok, _ = cam.read()
        assert ok and rendered == list(range(6)) and cam.render_waits == 0
    finally:
        cam.release()


def test_options_parse_and_route_dune_keys():
    c = parse_virtual_options("fps=30,frames=12,pattern=bars,material=aquarium_sand,mass_g=500,texture=true")
    assert c["fps"] == 30 and c["frames"] == 12 and c["pattern"] == "bars" and c["texture"] is True
    assert c["dune"] == {"material": "aquarium_sand", "mass_g": 500}
    with pytest.raises(InputError, match="unknown option 'fsp'"):
        parse_virtual_options("fsp=25")
    with pytest.raises(InputError, match="key=value"):
        parse_virtual_options("fps")


def test_open_virtual_bars_and_precedence(tmp_path):
    cfg = tmp_path / "v.json"
    cfg.write_text('{"fps": 10, "width": 40, "height": 30, "pattern": "bars", "frames": 3}')
    cam = open_virtual("width=48", config=cfg, overrides={"fps": 20.0})
    try:
        assert cam.fps == 20.0 and cam.size == (48, 30) and cam.n_frames == 3 and cam.prerender == 3
        assert cam.read()[1].shape == (30, 48, 3)
    finally:
        cam.release()
    bad = tmp_path / "bad.json"
    bad.write_text('{"fsp": 10}')
    with pytest.raises(InputError, match="unknown key"):
        open_virtual("", config=bad)


def test_dune_scene_draws_the_line_where_its_rig_projects_the_surface():
    scene = DuneScene({"width": 320, "height": 240, "speckle": 0.0, "read_noise": 0.0, "t_start_s": 12.0, "fps": 25.0})
    frame = scene(0)
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    dune, t = scene.dune, scene.time_of(0)
    assert t == 12.0 and scene.rig.laser_colour == "red"
    y0 = scene.sheet.d
    for x in (10.0, 60.0, 120.0, 180.0):
        z = float(dune.height(x, y0, t))
        u, v = project_points(scene.rig.camera, [[x, y0, z]])[0]
        col = frame[:, int(round(u)), 2].astype(float)
        assert abs(np.argmax(col) - v) <= 1.5, (x, np.argmax(col), v)
    md = scene.metadata()
    assert md["t0_s"] == -12.0 and md["material"] == dune.material
    assert scene.truth()["dune"]["theta_M_deg"] == pytest.approx(dune.theta_M_deg)
