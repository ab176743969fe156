import cv2
import numpy as np
import pytest

from profilometry.extract.line import METHODS, detect_line, estimate_sigma


def _stripe(centres, *, H=80, sigma=1.8, amp=150.0, rng=None, noise=0.0, clip=None):
    """Image (H, W) with a Gaussian stripe whose centre in column j is centres[j] (box-filtered in v)."""
    v = np.arange(H)[:, None]
    sub = (np.arange(5) + 0.5) / 5 - 0.5
    img = np.mean([amp * np.exp(-0.5 * ((v + s - centres[None, :]) / sigma) ** 2) for s in sub], axis=0)
    if noise:
        img = img + noise * rng.standard_normal(img.shape)
    if clip is not None:
        img = np.minimum(img, clip)
    return np.clip(img, 0, None).astype(np.float32)


def _path(W=300):
    j = np.arange(W)
    return 40.0 + 0.12 * (j - 150) + 3.0 * np.sin(j / 25.0)


@pytest.mark.parametrize("method", METHODS)
def test_subpixel_centre_on_clean_stripe(method):
    c = _path()
    fit = detect_line(_stripe(c), method=method, smooth_px=1.8, saturation=None)
    err = np.abs(fit.pos[5:-5] - c[5:-5])
    tol = {"com": 0.03, "gauss": 0.05, "steger": 0.03}[method]
    assert np.isfinite(fit.pos[5:-5]).all() and err.max() < tol, err.max()


@pytest.mark.parametrize("method", METHODS)
def test_noise_saturation_gaps_and_second_peaks(method):
    rng = np.random.default_rng(4)
    c = _path()
    img = _stripe(c, amp=600.0, clip=255.0, rng=rng, noise=2.0)  # flat tops
    img[:, 100:120] = np.clip(2.0 * rng.standard_normal((80, 20)), 0, None)  # a gap (dropout)
    img[5:9, 200:206] = 255.0  # a bright reflection far from the line
    fit = detect_line(img, method=method, smooth_px=1.8, saturation=250.0)
    assert np.isnan(fit.pos[102:118]).all() and np.isnan(fit.amplitude[102:118]).all()
    ok = np.r_[5:95, 125:295]  # Steger smooths along the line: keep clear of the gap ends
    err = np.abs(fit.pos[ok] - c[ok])
    assert np.isfinite(fit.pos[ok]).mean() > 0.98
    assert np.nanmax(err) < 0.25, np.nanmax(err)  # the reflection was not taken
    assert np.nanmedian(err) < 0.06


def test_search_band_limits_the_search():
    c = _path()
    img = _stripe(c)
    img += _stripe(np.full(300, 70.0), amp=250.0)  # a brighter line outside the band
    lo = np.full(300, 20)
    hi = np.full(300, 60)
    fit = detect_line(img, lo=lo, hi=hi, method="com")
    assert np.nanmax(np.abs(fit.pos[5:-5] - c[5:-5])) < 0.1


def test_estimate_sigma():

    img = _stripe(_path(), sigma=2.0)
    sm = cv2.GaussianBlur(img, (0, 0), 1.5)
    idx = np.argmax(sm, axis=0)
    s = estimate_sigma(sm, idx, np.ones(300, bool), 1.5)
    assert s == pytest.approx(2.0, rel=0.1)


def test_bad_method():
    with pytest.raises(ValueError, match="method"):
        detect_line(np.zeros((10, 10), np.float32), method="magic")
