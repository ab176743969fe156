import numpy as np

from profilometry.core.colours import laser_bgr
from profilometry.extract.signal import laser_signal, local_background, reference_background, remove_local_background


def _scene(rng, colour="red", H=60, W=80, line_row=30.0):
    v = np.arange(H)[:, None] * np.ones((1, W))
    albedo = np.clip(0.6 + 0.2 * rng.standard_normal((H, W)), 0.1, 1)
    ambient = 60.0 * (1 + 0.5 * np.linspace(-1, 1, W))[None, :] * albedo  # grey light with a gradient
    stripe = 120.0 * np.exp(-0.5 * ((v - line_row) / 1.7) ** 2) * albedo
    rad = ambient[..., None] + stripe[..., None] * laser_bgr(colour)[None, None, :]
    return np.clip(np.rint(rad), 0, 255).astype(np.uint8)


def test_colour_excess_drops_grey_texture_and_gradient():
    rng = np.random.default_rng(0)
    for colour, ch in (("red", 2), ("green", 1)):
        img = _scene(rng, colour)
        s = laser_signal(img, colour)
        assert s.dtype == np.float32 and s.shape == img.shape[:2]
        off = np.r_[0:20, 40:60]
        assert s[off].max() <= 2.0  # grey texture and gradient are gone
        assert s[30].mean() > 40  # the line stays
        # the raw channel alone keeps the texture
        assert img[off, :, ch].std() > 5


def test_local_background_removes_tinted_ambient():
    rng = np.random.default_rng(1)
    H, W = 60, 80
    bg = (20 + 10 * np.linspace(0, 1, H))[:, None] * np.ones((1, W)) + rng.uniform(0, 3, (H, W))
    v = np.arange(H)[:, None]
    line = 100 * np.exp(-0.5 * ((v - 25) / 1.5) ** 2) * np.ones((1, W))
    s = (bg + line).astype(np.float32)
    out = remove_local_background(s, axis=0, length=15)
    assert np.abs(out[np.r_[0:15, 35:60]]).mean() < 2.0
    np.testing.assert_allclose(out[25], line[25], atol=6)
    lb = local_background(s, axis=0, length=15)
    assert (lb <= s + 1e-4).all()


def test_reference_background_has_no_line():
    rng = np.random.default_rng(2)
    ref = _scene(rng, "red")
    ref[10:14, 20:30, 2] = 200  # a fixed red object (wider than the line is thick... across rows)
    bg = reference_background(ref, "red", axis=0, length=11)
    assert bg[30].max() < 5  # its laser line is removed
    assert laser_signal(ref, "red")[30].mean() > 40


def test_grey_frames_and_white():
    img = np.full((10, 12), 7, np.uint8)
    assert laser_signal(img, "red").max() == 7
    col = np.dstack([img, img, img])
    assert laser_signal(col, "white").max() == 7 and laser_signal(col, "red").max() == 0
