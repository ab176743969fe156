"""PIV validation (signal to noise, global and normalized median tests) and the replacement of outliers.

Part of :mod:`profilometry.analysis.piv` (see there).
"""

from __future__ import annotations

import warnings

import numpy as np
from openpiv import filters as piv_filters
from openpiv import validation
from scipy.ndimage import distance_transform_edt

__all__ = ["normalized_median_test", "validate_displacements", "replace_outliers"]


def normalized_median_test(u: np.ndarray, v: np.ndarray, *, eps_px: float = 0.1, size: int = 1) -> np.ndarray:
    """Normalized median residual of every vector (Westerweel and Scarano 2005), as OpenPIV computes it.

    ``r = |u - u_m| / (r_m + eps)`` per component and ``sqrt(r_u^2 + r_v^2)``
    returned, with ``u_m`` the median over the (2 size + 1)^2 square (the
    vector included, as in ``openpiv.validation.local_norm_median_val``) and
    ``r_m`` the median of the neighbours' residuals from their own median
    (the vector excluded); NaN vectors are ignored.  The very formula of
    OpenPIV's function, vectorized (that one calls a Python function for
    every vector: 0.2 s for a thousand vectors); a vector is an outlier when
    the result exceeds the threshold (2 in the paper).

    Parameters
    ----------
    u, v : ndarray of shape (ny, nx)
    eps_px : float
        Noise floor ``eps`` of the normalization, px.
    size : int
        Half-width of the neighbourhood, vectors.

    Returns
    -------
    ndarray of shape (ny, nx) (NaN where the vector or all its neighbours are NaN)
    """
    k = 2 * size + 1
    centre = (k * k) // 2
    out = []
    for f in (u, v):
        f = np.asarray(f, dtype=np.float64)
        nb = np.lib.stride_tricks.sliding_window_view(np.pad(f, size, constant_values=np.nan), (k, k))
        nb = nb.reshape(f.shape + (k * k,))
        fm = _nanmedian_last(nb)
        others = nb.copy()
        others[..., centre] = np.nan
        om = _nanmedian_last(others)
        rm = _nanmedian_last(np.abs(others - om[..., None]))
        out.append(np.abs(f - fm) / (rm + eps_px))
    return np.sqrt(out[0] ** 2 + out[1] ** 2)


def _nanmedian_last(a: np.ndarray) -> np.ndarray:
    """``numpy.nanmedian`` along the last axis (NaN where all are NaN, without a warning)."""
    srt = np.sort(a, axis=-1)  # NaN last
    n = np.isfinite(a).sum(axis=-1)
    lo = np.take_along_axis(srt, np.maximum((n - 1) // 2, 0)[..., None], axis=-1)[..., 0]
    hi = np.take_along_axis(srt, np.minimum(n // 2, a.shape[-1] - 1)[..., None], axis=-1)[..., 0]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan)


def validate_displacements(u: np.ndarray, v: np.ndarray, s2n: np.ndarray, *, s2n_threshold: float = 1.2,
                           max_displacement_px: float = np.inf, std_threshold: float = 5.0, median_threshold: float = 2.0,
                           median_eps_px: float = 0.1) -> np.ndarray:
    """The standard PIV validation (OpenPIV's tests): True where a vector is an outlier.

    - signal to noise: ``openpiv.validation.sig2noise_val`` (peak-to-peak below ``s2n_threshold``);
    - global: a displacement longer than ``max_displacement_px``, and
      ``openpiv.validation.global_std`` (a component more than ``std_threshold``
      standard deviations from the field's mean);
    - local: the normalized median test of Westerweel and Scarano (2005) over
      the 3 x 3 neighbours (:func:`normalized_median_test`, the formula of
      ``openpiv.validation.local_norm_median_val``), residual above
      ``median_threshold`` with noise floor ``median_eps_px``.

    NaN vectors (masked windows) are outliers and are ignored by the
    neighbours' medians.  (OpenPIV's ``global_val`` is not used: it switches
    off every warning of the process.)

    Parameters
    ----------
    u, v : ndarray of shape (ny, nx), px
    s2n : ndarray of shape (ny, nx)

    Returns
    -------
    ndarray of bool, shape (ny, nx)
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    bad = ~(np.isfinite(u) & np.isfinite(v))
    bad |= validation.sig2noise_val(np.asarray(s2n, dtype=np.float64), threshold=s2n_threshold)
    with np.errstate(invalid="ignore"):
        bad |= np.hypot(u, v) > max_displacement_px
    un, vn = np.where(bad, np.nan, u), np.where(bad, np.nan, v)
    if (~bad).sum() >= 3:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN neighbourhoods
            bad |= validation.global_std(un, vn, std_threshold=std_threshold)
        un, vn = np.where(bad, np.nan, u), np.where(bad, np.nan, v)
        with np.errstate(invalid="ignore"):
            bad |= normalized_median_test(un, vn, eps_px=median_eps_px) > median_threshold
    return bad


def replace_outliers(u: np.ndarray, v: np.ndarray, bad: np.ndarray, off: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outliers replaced by the local mean of valid neighbours (``openpiv.filters.replace_outliers``).

    Masked windows (``off``) are given the nearest valid value first, so that
    the iterative replacement only works on the outliers; what it cannot reach
    takes the nearest value too.  The result has no NaN (a predictor field).
    """
    if (bad & ~off).all() or bad.all():
        return np.zeros_like(u), np.zeros_like(v)
    u = np.where(bad, np.nan, u)
    v = np.where(bad, np.nan, v)
    hole = bad & off
    if hole.any():
        _, (ii, jj) = distance_transform_edt(bad, return_indices=True)
        u[hole], v[hole] = u[ii[hole], jj[hole]], v[ii[hole], jj[hole]]
    flags = bad & ~off
    if flags.any():
        uf, vf = piv_filters.replace_outliers(u, v, flags, method="localmean", max_iter=10, tol=1e-3, kernel_size=2)
        u, v = np.asarray(np.ma.getdata(uf), dtype=np.float64), np.asarray(np.ma.getdata(vf), dtype=np.float64)
    hole = ~(np.isfinite(u) & np.isfinite(v))
    if hole.any():
        _, (ii, jj) = distance_transform_edt(hole, return_indices=True)
        u, v = u[ii, jj], v[ii, jj]
    return u, v
