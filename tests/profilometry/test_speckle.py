"""Issue 26: line centres under strong speckle from the stripe's energy across the blobs (extract.speckle)."""

import cv2
import numpy as np
import pytest

from profilometry.extract.line import subpixel_com
from profilometry.extract.speckle import along_line_centre, along_line_sigma_px


def _speckled_stripe(rng, *, W=600, H=48, sigma=2.0, contrast=0.45, grain=1.6, slope=0.04, curve=2e-5):
    """A red stripe of sigma ``sigma`` px under multiplicative speckle (redrawn), its true centre per column."""
    j = np.arange(W)
    centre = 16.0 + slope * j + curve * (j - W / 2) ** 2
    i = np.arange(H)[:, None]
    stripe = 180.0 * np.exp(-0.5 * ((i - centre[None, :]) / sigma) ** 2)
    re = cv2.GaussianBlur(rng.standard_normal((H, W)).astype(np.float32), (0, 0), grain)
    im = cv2.GaussianBlur(rng.standard_normal((H, W)).astype(np.float32), (0, 0), grain)
    inten = re * re + im * im
    speckle = (1.0 - contrast) + contrast * inten / inten.mean()
    S = np.clip(stripe * speckle + rng.normal(0.0, 1.0, (H, W)), 0, 255).astype(np.float32)
    return S, centre


@pytest.mark.parametrize("sigma, contrast, grain", [(1.0, 0.2, 1.0), (2.0, 0.45, 1.6), (3.0, 0.6, 2.5)])
def test_energy_across_the_blobs_beats_the_column_centre(sigma, contrast, grain):
    """The family's speckle (contrast 0.2-0.6, grains 1-2.5 px, stripe sigma 1-3 px): the centre error falls by a
    quarter or more against the per-column centre of mass, and the sloped, curved line is not biased."""
    rng = np.random.default_rng(5)
    err_col, err_new = [], []
    for _ in range(4):
        S, centre = _speckled_stripe(rng, sigma=sigma, contrast=contrast, grain=grain)
        idx = np.argmax(cv2.GaussianBlur(S, (0, 0), sigma), axis=0)
        half = max(3, int(np.ceil(3 * sigma)))
        col = subpixel_com(S, idx, half=half, recentre=1)
        new = along_line_centre(S, idx, col, sigma_px=along_line_sigma_px(sigma), half=half)
        inner = slice(20, -20)
        err_col.append((col - centre)[inner])
        err_new.append((new - centre)[inner])
    e_col, e_new = np.concatenate(err_col), np.concatenate(err_new)
    rms_col, rms_new = np.sqrt(np.mean(e_col**2)), np.sqrt(np.mean(e_new**2))
    assert rms_new < 0.75 * rms_col, (rms_col, rms_new)
    assert abs(e_new.mean() - e_col.mean()) < 0.02, (e_col.mean(), e_new.mean())  # no bias of its own (slope, curvature)


def test_a_stray_column_takes_no_part_and_nan_stays_nan():
    rng = np.random.default_rng(2)
    S, centre = _speckled_stripe(rng, contrast=0.0, slope=0.0, curve=0.0)
    idx = np.rint(centre).astype(int)
    pos = subpixel_com(S, idx, half=6)
    pos[100] += 5.0  # a column on another feature (the blade face's line, a reflection)
    pos[300:305] = np.nan
    out = along_line_centre(S, idx, pos, sigma_px=2.6, half=6)
    assert np.isnan(out[300:305]).all()
    assert out[100] == pos[100]  # kept as it was, for the later outlier stages
    np.testing.assert_allclose(out[90:100], centre[90:100], atol=0.02)  # and it does not pull its neighbours
    assert along_line_centre(S, idx, pos, sigma_px=0.0, half=6) is not None
