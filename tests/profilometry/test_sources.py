import cv2
import numpy as np
import pytest
import simplejpeg

import profilometry.io.sources as sources
from profilometry.core.errors import InputError
from profilometry.io.sources import decode_jpeg, decode_jpeg_rows, frame_times, open_source
from profilometry.synthetic.laser import write_video


def _frames(n, rng, shape=(24, 32, 3)):
    return [rng.integers(0, 255, shape, dtype=np.uint8) for _ in range(n)]


def test_folder_natural_order_and_undecodable(tmp_path, capsys):
    rng = np.random.default_rng(0)
    for i, f in enumerate(_frames(3, rng)):
        cv2.imwrite(str(tmp_path / f"img{i * 5}.png"), f)  # img0, img5, img10
    (tmp_path / "img7.png").write_bytes(b"not an image")
    (tmp_path / "notes.txt").write_text("ignored")
    src = open_source(tmp_path)
    assert src.count == 4 and src.fps is None
    got = list(src.frames())
    assert [f.name for f in got] == ["img0.png", "img5.png", "img7.png", "img10.png"]
    assert got[2].image is None and all(g.image is not None for k, g in enumerate(got) if k != 2)
    assert src.failed == [2]
    assert [f.index for f in src.frames(start=2)] == [2, 3]


def test_glob_and_errors(tmp_path):
    rng = np.random.default_rng(1)
    for i, f in enumerate(_frames(2, rng)):
        cv2.imwrite(str(tmp_path / f"a_{i}.png"), f)
    cv2.imwrite(str(tmp_path / "b_0.png"), _frames(1, rng)[0])
    src = open_source(str(tmp_path / "a_*.png"))
    assert src.count == 2
    with pytest.raises(InputError, match="no files match"):
        open_source(str(tmp_path / "zzz_*.png"))
    with pytest.raises(InputError, match="not found"):
        open_source(tmp_path / "missing.avi")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no images"):
        open_source(tmp_path / "empty")
    (tmp_path / "bad.avi").write_bytes(b"garbage" * 10)
    with pytest.raises(InputError, match="cannot open"):
        open_source(tmp_path / "bad.avi")


def test_video_frames_rate_and_seek(tmp_path):
    frames = [np.full((32, 48, 3), 10 * i, np.uint8) for i in range(6)]
    p = write_video(tmp_path / "v.avi", frames, fps=30.0)
    src = open_source(p)
    assert src.count == 6 and src.fps == pytest.approx(30.0)
    got = list(src.frames())
    assert [f.index for f in got] == list(range(6)) and got[3].image.shape == (32, 48, 3)
    assert abs(int(got[3].image.mean()) - 30) <= 2
    later = list(src.frames(start=4))
    assert [f.index for f in later] == [4, 5] and abs(int(later[0].image.mean()) - 40) <= 2
    np.testing.assert_allclose(frame_times([0, 30, 60], fps=30.0, t0=1.0), [-1.0, 0.0, 1.0])
    with pytest.raises(InputError, match="--fps"):
        frame_times([0], fps=0)


def _acquired_folder(tmp_path, rng, times, numbers):
    """A recording like ``profilometry acquire``'s: RUN_DIR/frames/000000.png ... and RUN_DIR/frames.csv."""
    run = tmp_path / "run"
    (run / "frames").mkdir(parents=True)
    rows = ["frame,t_capture_s,dropped,t_host_s"]
    for k, (i, t) in enumerate(zip(numbers, times)):
        cv2.imwrite(str(run / "frames" / f"{i:06d}.png"), _frames(1, rng)[0])
        rows.append(f"{i},{t:.6f},{0 if k == 0 else 1},{t + 0.001:.6f}")
    (run / "frames.csv").write_text("\n".join(rows) + "\n")
    return run


def test_frames_log_gives_the_times(tmp_path):
    """Dropped frames leave gaps in time: the log's t_capture_s, not index / fps."""
    rng = np.random.default_rng(1)
    t = np.array([0.0, 0.1, 0.3, 0.4, 0.7])  # frames dropped before the 3rd and the 5th
    run = _acquired_folder(tmp_path, rng, t, range(5))
    src = open_source(run / "frames")
    np.testing.assert_allclose(src.times, t)
    assert src.fps == pytest.approx(10.0) and src.times_from.endswith("frames.csv")
    # the log inside the folder works too, and a folder without a log has no times
    (run / "frames.csv").rename(run / "frames" / "frames.csv")
    np.testing.assert_allclose(open_source(run / "frames").times, t)
    (run / "frames" / "frames.csv").unlink()
    assert open_source(run / "frames").times is None


def test_frames_log_unlisted_frame_and_bad_log(tmp_path, capsys):
    rng = np.random.default_rng(2)
    run = _acquired_folder(tmp_path, rng, [0.0, 0.1, 0.2], range(3))
    cv2.imwrite(str(run / "frames" / "000003.png"), _frames(1, rng)[0])  # written just before a crash: no row
    src = open_source(run / "frames")
    np.testing.assert_allclose(src.times, [0.0, 0.1, 0.2, 0.3])
    assert "not listed" in capsys.readouterr().err
    (run / "frames.csv").write_text("frame,t_capture_s,dropped\n0,abc,0\n1,0.1,0\n")
    with pytest.raises(InputError, match="frames.csv"):
        open_source(run / "frames")


@pytest.mark.parametrize("simplejpeg", [True, False])
def test_video_frames_decoded_in_workers_match_opencv(tmp_path, monkeypatch, simplejpeg):
    """encoded=True hands out the MJPG frames' JPEG bytes; decoding them (simplejpeg's fast mode when installed,
    else cv2.imdecode) gives the frame that OpenCV's reader gives, to within the decoders' rounding."""

    if not simplejpeg:
        monkeypatch.setattr(sources, "_simplejpeg", None)
    rng = np.random.default_rng(3)
    base = cv2.GaussianBlur(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), (0, 0), 2.0)
    video = write_video(tmp_path / "v.avi", [base, base[::-1].copy()], fps=5.0)
    plain = [fr.image for fr in open_source(video).frames()]
    src = open_source(video)
    src.encoded = True
    frames = list(src.frames())
    assert all(fr.image is None and fr.encoded is not None for fr in frames)
    for fr, ref in zip(frames, plain):
        img = fr.decoded()
        assert img.shape == ref.shape and img.dtype == np.uint8
        assert np.abs(img.astype(int) - ref).mean() < 3.0  # decoders differ in chroma upsampling and rounding
    assert decode_jpeg(np.frombuffer(b"not a jpeg", np.uint8)) is None


@pytest.mark.parametrize("subsampling", ["444", "422", "420", "411"])
def test_decoding_only_the_top_rows_is_exact(subsampling):
    """decode_jpeg_rows: the top rows are the very pixels of a whole decode, whatever the chroma subsampling."""


    rng = np.random.default_rng(8)
    img = cv2.GaussianBlur(rng.integers(0, 255, (120, 200, 3), dtype=np.uint8), (0, 0), 1.5)
    data = np.frombuffer(simplejpeg.encode_jpeg(img, quality=85, colorspace="BGR", colorsubsampling=subsampling),
                         np.uint8)
    whole = decode_jpeg(data)
    for rows in (1, 7, 8, 9, 16, 17, 63, 100):
        top = decode_jpeg_rows(data, rows)
        assert top.shape == whole.shape and top.dtype == np.uint8
        np.testing.assert_array_equal(top[:rows], whole[:rows])
        mcu = 16 if subsampling == "420" else 8
        covered = -(-rows // mcu) * mcu
        assert not top[covered:].any()  # the rows below were not decoded
    assert decode_jpeg_rows(data, 113) is None  # the last MCU row: nothing to save
    buf = np.full(whole.shape, 7, np.uint8)  # a reused buffer: decoded into, the rows below left alone
    assert decode_jpeg_rows(data, 40, out=buf) is buf
    np.testing.assert_array_equal(buf[:40], whole[:40])
    assert (buf[64:] == 7).all()
    assert decode_jpeg_rows(data, 40, out=np.empty((10, 10, 3), np.uint8)) is None  # wrong size: declined


def test_decoding_the_top_rows_with_restart_markers():

    rng = np.random.default_rng(1)
    img = cv2.GaussianBlur(rng.integers(0, 255, (120, 200, 3), dtype=np.uint8), (0, 0), 1.5)
    ok, data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_RST_INTERVAL, 3])
    np.testing.assert_array_equal(decode_jpeg_rows(data, 40)[:40], decode_jpeg(data)[:40])


def test_decoding_the_top_rows_declines_what_it_cannot_do():

    rng = np.random.default_rng(9)
    img = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    ok, prog = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    assert ok and decode_jpeg_rows(prog, 8) is None  # progressive: coded in passes over the whole image
    assert decode_jpeg_rows(np.frombuffer(b"not a jpeg", np.uint8), 8) is None
    ok, seq = cv2.imencode(".jpg", img)
    assert decode_jpeg_rows(seq[:100], 8) is None  # cut inside the header
