import cv2
import numpy as np
import pytest

from profilometry.errors import InputError
from profilometry.sources import frame_times, open_source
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
    rng = np.random.default_rng(2)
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
