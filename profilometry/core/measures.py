"""Measures of dune profiles: the one home of each rule (issue 13, point 3).

The experiment (:mod:`profilometry.analysis`), the continuum models
(:mod:`models.lateral`) and the DEM (:mod:`models.dem.analysis`) all measure
their profiles with these functions, so that what they report compares.
Pure functions on arrays; lengths in any one unit (mm for the experiment and
the models, radii for the DEM), scaled quantities dimensionless.

Rules
-----
Scaling and statistics (master curves, the paper's section 3.2)
    Each profile is scaled, ``s = x / H`` and ``h / H``, and interpolated
    linearly onto a common s grid, NaN where the profile has no data (a gap
    never becomes 0): :func:`resample_scaled`.  Mean, standard deviation
    (ddof = 1) and count are taken over the profiles that have data at each
    s: :func:`scaled_statistics`.
Layer level
    The level of the flat layer ahead of the front in a scaled curve: the
    median of the curve beyond its first value below 0.03, used when at least
    ten such values exist and it is itself within 0.03 of 0 (else 0):
    :func:`layer_level`.  It absorbs a small offset of the layer (a laser
    sheet's calibration error; the DEM's granular layer surface).
Steady runs
    A simulated run is compared with only when its data found a steady window
    (:func:`reached_steady`).
Tip and theta_M (table 1)
    The tip is where the fitted front meets the layer: the zero of a
    quadratic fitted to the front between 0.05 and 0.8 above the layer's
    level, the fitted points chosen by their s (a window placed by the
    previous pass's fit, three passes), never by their noisy values, so that
    its expectation does not move with the noise; its 1-sigma from the fit's
    residuals and their correlation; the first zero crossing when the front
    has fewer than five points (:func:`tip_fit`, :func:`tip_position`).
    theta_M is the angle of the straight line from the curve's value at the
    blade (1, by construction of H) to the tip (:func:`theta_from_tip`, its
    1-sigma :func:`theta_std_from_tip`).
Local slopes
    ``-d(h/H)/d(x/H)`` (positive for a dune that falls away from the blade)
    from quadratic fits over the first and the last quarter of the curve
    (0 < s <= s_tip / 4 with the point (0, 1) added, and
    3 s_tip / 4 < s <= s_tip), evaluated at s = 0 and at s = s_tip
    (:func:`local_slopes`).  :func:`master_measures` gives the tip, theta_M and
    both slopes of a curve at once.
Maximum of a lateral profile
    The largest maximum of a cubic fitted to the contiguous points around the
    largest value with ``H >= 0.9`` of it (a cubic follows the skewed, flat
    top of a spreading dune, whose arg-max wanders along the plateau and where
    a parabola is pulled towards the longer flank; a quadratic with fewer than
    six points, the largest value itself with fewer than five); on an exact,
    finely resolved profile (a model's) the parabola through the largest
    value and its two neighbours (``points=3``): :func:`profile_maximum`.
Edges at a threshold
    Walking outward from the maximum, the first points where H falls below
    the threshold, the crossing interpolated linearly; optionally (the
    experiment's measured profiles, whose thin edges hide in the laser's
    blind zone) the crossing of a quadratic, or a cubic where the data make
    its cubic term significant, fitted to the whole seen flank from 3 times
    the threshold up to 0.95 of the maximum (:func:`profile_edges`).  Where
    H stays above the threshold to the end of the data the edge is unknown
    (NaN), or, at the wall that ends a model's
    domain, the end itself (``at_end="end"``).
Depth at the blade from the whole cross-section
    The H for which ``H g(x / H)`` (g a known master shape) best fits every
    seen point of a cross-section, the flat layer beyond its tip included
    (least squares, golden-section search); 0 where the dune's tip lies
    within ``min_extent`` of the first seen point (the experiment: two pixels
    along the line, at least 1 mm) or the fit beats the bare layer by less
    than 5 noise standard deviations (:func:`shape_depths`).
"""

from __future__ import annotations

import math

import numpy as np

from profilometry.core.errors import ParameterError

__all__ = [
    "reached_steady",
    "resample_scaled",
    "scaled_statistics",
    "layer_level",
    "TIP_FRONT",
    "tip_fit",
    "tip_position",
    "theta_from_tip",
    "theta_std_from_tip",
    "local_slopes",
    "master_measures",
    "profile_maximum",
    "profile_edges",
    "shape_depths",
]


def _curve(name_s: str, s, name_v: str, v) -> tuple[np.ndarray, np.ndarray]:
    """Two 1-D float arrays of the same length, or a ParameterError naming the offender."""
    s = np.asarray(s, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    if s.ndim != 1:
        raise ParameterError(name_s, f"must be 1-D, got shape {s.shape}")
    if v.shape != s.shape:
        raise ParameterError(name_v, f"must have the shape of {name_s} {s.shape}, got {v.shape}")
    return s, v


# ----------------------------------------------------------------------------------------------
# master curves: scaling and statistics
def resample_scaled(x, h, H, s_grid) -> np.ndarray:
    """Scaled profiles ``h / H`` at ``s = x / H`` on a common grid.

    Parameters
    ----------
    x : ndarray of shape (nx,)
        x grid, increasing (mm, or radii for the DEM).
    h : ndarray of shape (n, nx) or (nx,)
        Heights above the layer, same unit as ``x`` (NaN gaps).
    H : ndarray of shape (n,) or float
        Depth at the blade of each profile, same unit.
    s_grid : ndarray of shape (ns,)
        Common grid of x/H.

    Returns
    -------
    ndarray of shape (n, ns)
        ``h / H``; NaN outside a profile's data, next to its gaps, and for H <= 0.

    Raises
    ------
    ParameterError
        If the shapes of ``x``, ``h`` and ``H`` do not agree.
    """
    x = np.asarray(x, dtype=np.float64)
    h = np.atleast_2d(np.asarray(h, dtype=np.float64))
    if x.ndim != 1 or h.shape[1] != len(x):
        raise ParameterError("h", f"must have {len(x)} columns (the length of x), got shape {h.shape}")
    H = np.asarray(H, dtype=np.float64)
    if H.size != len(h):
        raise ParameterError("H", f"must have one value per profile ({len(h)}), got {H.size}")
    H = H.reshape(len(h))
    s_grid = np.asarray(s_grid, dtype=np.float64)
    out = np.full((len(h), len(s_grid)), np.nan)
    for k in range(len(h)):
        if not (np.isfinite(H[k]) and H[k] > 0):
            continue
        xq = s_grid * H[k]
        # interpolating an array with NaNs gives NaN next to gaps; outside the grid NaN too
        out[k] = np.interp(xq, x, h[k], left=np.nan, right=np.nan) / H[k]
    return out


def scaled_statistics(hs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, standard deviation (ddof = 1) and count over profiles, column by column.

    Parameters
    ----------
    hs : ndarray of shape (n, ns)
        Scaled profiles with NaN where a profile has no data.

    Returns
    -------
    mean, std : ndarray of shape (ns,)
        NaN where no profile (mean) or fewer than two (std) contribute.
    count : ndarray of shape (ns,), int
    """
    hs = np.atleast_2d(np.asarray(hs, dtype=np.float64))
    ok = np.isfinite(hs)
    count = ok.sum(axis=0)
    total = np.where(ok, hs, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
        dev = np.where(ok, hs - mean, 0.0)
        var = np.where(count > 1, (dev * dev).sum(axis=0) / np.maximum(count - 1, 1), np.nan)
    return mean, np.sqrt(var), count.astype(np.int64)


# ----------------------------------------------------------------------------------------------
# master curves: layer, tip, theta_M, slopes
def layer_level(mean, *, below: float = 0.03, min_points: int = 10) -> float:
    """Level of the flat layer ahead of the front in a scaled curve (0 if it cannot be told).

    A small error of the laser sheet's calibration lifts or lowers the whole
    layer by a fraction of a millimetre; the tip is where the dune meets the
    layer, not where the curve crosses an ideal zero.  The level is the median
    of the curve beyond its first value below ``below``, used only when at
    least ``min_points`` such values exist and it is itself within ``below`` of 0.

    Parameters
    ----------
    mean : ndarray of shape (ns,)
        Scaled curve h/H on an increasing s grid (NaN where no data).
    below : float
        Where the layer starts, and the largest level believed, in units of H.
    min_points : int
        Fewest values beyond the front for a level.

    Returns
    -------
    float
        The level, in units of H.
    """
    m = np.asarray(mean, dtype=np.float64)
    low = np.flatnonzero(np.isfinite(m) & (m < below))
    if len(low) == 0:
        return 0.0
    tail = m[low[0]:]
    tail = tail[np.isfinite(tail)]
    if len(tail) < min_points:
        return 0.0
    level = float(np.median(tail))
    return level if abs(level) < below else 0.0


#: levels (above the layer, units of H) between which the front is fitted for the tip
TIP_FRONT = (0.05, 0.8)
#: passes of the tip fit (each places the fitted window from the previous pass's line)
TIP_PASSES = 3


def _smooth(m: np.ndarray, width: int) -> np.ndarray:
    """Running mean of ``m`` over ``width`` samples, NaN-aware (NaN where no finite sample)."""
    if width <= 1:
        return m.copy()
    fin = np.isfinite(m)
    k = np.ones(int(width))
    num = np.convolve(np.where(fin, m, 0.0), k, mode="same")
    den = np.convolve(fin.astype(np.float64), k, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


def _correlation_sum(r: np.ndarray) -> np.ndarray:
    """Autocorrelation of residuals ``r`` up to the first lag where it falls to 0 (at most a quarter of them), lag 0 first."""
    r = r - r.mean()
    n = len(r)
    v = float(r @ r) / n
    if not v > 0:
        return np.ones(1)
    rho = [1.0]
    for k in range(1, max(n // 4, 1)):
        c = float(r[:-k] @ r[k:]) / n / v
        if c <= 0:
            break
        rho.append(c)
    return np.asarray(rho)


def _correlate(rho: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``R @ X`` for the correlation matrix R of a stationary series with autocorrelation ``rho`` (0 beyond its end), X (n, k)."""
    kernel = np.r_[rho[:0:-1], rho]
    return np.column_stack([np.convolve(X[:, j], kernel, mode="same") for j in range(X.shape[1])])


def tip_fit(s, mean, *, front=TIP_FRONT, below: float = 0.03, passes: int = TIP_PASSES) -> dict:
    """Tip of a master curve and its 1-sigma from a fit of the front: where the fitted front meets the layer.

    The front between ``front[0]`` and ``front[1]`` above the layer is
    fitted with a quadratic (least squares) and the tip is its zero nearest
    the front's lower end.  The fitted points are chosen by their *s*, never
    by their noisy values: a first pass takes the window where a running mean
    of the curve lies between the two levels; each later pass takes the
    window ``[t - front[1] / p, t - front[0] / p]`` of the previous pass's tip
    ``t`` and front slope ``p``, and the layer's level as the median of the
    curve beyond ``t`` (:func:`layer_level` in the first pass).  A rule that
    selects points by their value (``front[0] <= curve <= front[1]``, or the
    first crossing of the layer) keeps the points that noise lifts and drops
    those it lowers, so its tip grows with the noise (about 3 % at a noise of
    5 % of H); a window in s does not (tests/profilometry/test_tip.py).

    The 1-sigma propagates the residuals of the fit with their measured
    autocorrelation (up to its first zero) through the coefficients, and the
    level's (the median of the curve beyond the tip, ``pi / 2`` times the
    variance of its correlated mean) to the zero.

    Parameters
    ----------
    s, mean : ndarray of shape (ns,)
        The s grid (x/H, increasing) and the curve h/H (NaN where no data).
    front : (float, float)
        Levels above the layer between which the front is fitted, units of H.
    below : float
        Where the layer starts and the largest level believed (:func:`layer_level`).
    passes : int
        Passes of the fit (at least 1).

    Returns
    -------
    dict
        ``s_tip`` and ``s_tip_std`` (x/H), ``level`` (the layer, units of H),
        ``slope`` (``-d(h/H)/d(x/H)`` of the fit at the tip) and ``points``
        (fitted); NaN (0 points) where the curve has no descending front, and
        the first crossing of the layer (``s_tip_std`` NaN) where the front
        has fewer than five points.

    Raises
    ------
    ParameterError
        If the shapes differ or ``front`` is not an increasing pair.
    """
    s, m0 = _curve("s", s, "mean", mean)
    lo, hi = (float(v) for v in front)
    if not lo < hi:
        raise ParameterError("front", f"must be an increasing pair of levels, got {front!r}")
    out = {"s_tip": math.nan, "s_tip_std": math.nan, "level": math.nan, "slope": math.nan, "points": 0}
    fin = np.isfinite(m0)
    if fin.sum() < 2:
        return out
    level = layer_level(m0, below=below)
    m = m0 - level
    # first pass: a straight line through the front between the running mean's first crossings of 0.8 and 0.2
    # (high levels, far above the noise), which only places the window of the next passes
    ms = _smooth(m, max(3, int(round(0.02 * fin.sum()))))
    k0 = int(np.argmax(fin))
    okm = np.isfinite(ms)
    below0 = np.flatnonzero(okm[k0:] & (ms[k0:] <= 0.0))
    kc = k0 + int(below0[0]) if len(below0) else len(m)
    # the first crossing of the layer by linear interpolation (the rule for a front too short to fit)
    crossing = math.nan
    raw = np.flatnonzero(fin[1:] & fin[:-1] & (m[:-1] > 0) & (m[1:] <= 0))
    if len(raw):
        k = int(raw[0]) + 1
        crossing = float(s[k - 1] + (s[k] - s[k - 1]) * m[k - 1] / (m[k - 1] - m[k]))
    k_a = k0 + int(np.argmax(okm[k0:] & (ms[k0:] < 0.8)))
    k_b = k0 + int(np.argmax(okm[k0:] & (ms[k0:] < 0.2)))
    sel = np.zeros(len(m), bool)
    sel[k_a:k_b + 1] = True
    sel &= fin
    if sel.sum() >= 5 and ms[k_a] < 0.8 and ms[k_b] < 0.2:
        c1 = np.polynomial.polynomial.polyfit(s[sel], m[sel], 1)
        if c1[1] < 0:
            t0, p0 = -c1[0] / c1[1], -c1[1]
            sel = fin & (s >= t0 - hi / p0) & (s <= t0 - lo / p0)
        else:
            sel[:] = False
    else:
        # a short front: the points between the levels (before the first crossing)
        above = np.flatnonzero(okm[:kc] & (ms[:kc] > hi))
        k_hi = int(above[-1]) + 1 if len(above) else k0
        sel = np.zeros(len(m), bool)
        sel[k_hi:kc] = True
        sel &= fin & (m >= lo) & (m <= hi)
    tip, slope, cov, coef, lev_var, rho_tail = math.nan, math.nan, None, None, 0.0, np.ones(1)
    for p in range(max(int(passes), 1)):
        if sel.sum() < 5:
            break
        X = np.vander(s[sel], 3, increasing=True)
        coef, *_ = np.linalg.lstsq(X, m[sel], rcond=None)
        roots = np.roots(coef[::-1]) if abs(coef[2]) > 1e-14 * max(abs(coef[1]), 1e-300) else np.array([-coef[0] / coef[1]])
        roots = roots[np.isreal(roots)].real
        s_lo = s[sel][0]
        roots = np.sort(roots[roots >= s_lo])
        if len(roots):
            t = float(roots[0])
        elif coef[1] + 2 * coef[2] * s[sel][-1] < 0:
            # a parabola that never reaches the layer: the tangent at the front's lower end
            e = s[sel][-1]
            t = float(e - np.polyval(coef[::-1], e) / (coef[1] + 2 * coef[2] * e))
        else:
            break
        d = float(coef[1] + 2.0 * coef[2] * t)
        if not d < 0:
            break
        tip, slope = t, -d
        resid = m[sel] - X @ coef
        cov = (X, resid)
        if p == max(int(passes), 1) - 1:
            break
        # the next window: fixed in s by this pass's line, and the layer beyond this tip
        beyond = fin & (s > tip + hi / slope * 0.25)
        tail = m0[beyond]
        if len(tail) >= 10 and abs(float(np.median(tail))) < below:
            level = float(np.median(tail))
            rho_tail = _correlation_sum(tail - level)
            lev_var = 0.5 * math.pi * float(np.var(tail)) * float(2.0 * rho_tail.sum() - 1.0) / len(tail)
        m = m0 - level
        sel = fin & (s >= tip - hi / slope) & (s <= tip - lo / slope)
    if not math.isfinite(tip):
        out.update(s_tip=crossing, level=level)
        return out
    X, resid = cov
    n = len(resid)
    # the noise's correlation: the longer of the residuals' and the layer's (a long series, so a better estimate)
    rho = _correlation_sum(resid)
    if rho_tail.sum() > rho.sum():
        rho = rho_tail
    rho = rho[: (n + 1) // 2]  # the kernel no longer than the window
    XtX_inv = np.linalg.inv(X.T @ X)
    XtRX = X.T @ _correlate(rho, X)
    # the fit absorbs part of correlated noise: E[RSS] = sigma^2 (n - tr(hat R)), tr(hat R) = tr((X'X)^-1 X'RX)
    absorbed = float(np.trace(XtX_inv @ XtRX))
    sigma2 = float(resid @ resid) / max(n - absorbed, 1.0)
    C = sigma2 * XtX_inv @ XtRX @ XtX_inv
    g = -np.array([1.0, tip, tip * tip]) / (-slope)
    var = float(g @ C @ g) + lev_var / slope**2
    out.update(s_tip=tip, s_tip_std=math.sqrt(max(var, 0.0)), level=level, slope=slope, points=int(n))
    return out


def tip_position(s, mean, *, front=TIP_FRONT) -> float:
    """Tip of a master curve: where its fitted front meets the layer (:func:`tip_fit`).

    Parameters
    ----------
    s, mean : ndarray of shape (ns,)
        The s grid (x/H, increasing) and the curve h/H (NaN where no data).
    front : (float, float)
        Levels above the layer between which the front is fitted.

    Returns
    -------
    float
        s_tip; NaN if the curve has no descending front.

    Raises
    ------
    ParameterError
        If the shapes differ or ``front`` is not an increasing pair.
    """
    return float(tip_fit(s, mean, front=front)["s_tip"])


def theta_from_tip(s_tip: float, value_at_blade: float = 1.0) -> float:
    """theta_M in degrees: the straight line from (0, value_at_blade) to (s_tip, 0).

    Parameters
    ----------
    s_tip : float
        Tip of the master curve, x/H.
    value_at_blade : float
        The curve's value at s = 0 (1 by construction of H).

    Returns
    -------
    float
        Degrees; NaN unless ``s_tip`` is positive.
    """
    if not (np.isfinite(s_tip) and s_tip > 0):
        return math.nan
    return math.degrees(math.atan2(value_at_blade, s_tip))


def theta_std_from_tip(s_tip: float, s_tip_std: float, value_at_blade: float = 1.0) -> float:
    """1-sigma of theta_M (degrees) from that of the tip: ``|d theta / d s_tip| s_tip_std`` (:func:`theta_from_tip`).

    Parameters
    ----------
    s_tip, s_tip_std : float
        The tip and its 1-sigma, x/H.
    value_at_blade : float
        The curve's value at s = 0.

    Returns
    -------
    float
        Degrees; NaN unless both are finite and ``s_tip`` is positive.
    """
    if not (np.isfinite(s_tip) and s_tip > 0 and np.isfinite(s_tip_std)):
        return math.nan
    return math.degrees(value_at_blade / (s_tip**2 + value_at_blade**2) * abs(s_tip_std))


def local_slopes(s, mean, s_tip: float, *, fraction: float = 0.25) -> tuple[float, float]:
    """Local slopes ``-d(h/H)/d(x/H)`` of a master curve at the blade and at the front.

    Quadratic least-squares fits over ``0 < s <= fraction * s_tip`` (with the
    point (0, 1) added) and ``(1 - fraction) s_tip < s <= s_tip``, their
    derivatives taken at s = 0 and s = s_tip.

    Parameters
    ----------
    s, mean : ndarray of shape (ns,)
        The s grid and the curve h/H (NaN where no data).
    s_tip : float
        Tip (:func:`tip_position`).
    fraction : float
        Part of ``[0, s_tip]`` used at each end, in (0, 1).

    Returns
    -------
    slope_blade, slope_front : float
        Positive for a dune that falls away from the blade; NaN with fewer
        than four points in a window.
    """
    s, m = _curve("s", s, "mean", mean)
    if not 0 < fraction < 1:
        raise ParameterError("fraction", f"must lie in (0, 1), got {fraction!r}")
    if not (np.isfinite(s_tip) and s_tip > 0):
        return math.nan, math.nan
    fin = np.isfinite(m)
    out = []
    for lo, hi, at, extra in ((0.0, fraction * s_tip, 0.0, True), ((1 - fraction) * s_tip, s_tip, s_tip, False)):
        sel = fin & (s > lo) & (s <= hi)
        xs, ys = s[sel], m[sel]
        if extra:
            xs, ys = np.r_[0.0, xs], np.r_[1.0, ys]
        if len(xs) < 4:
            out.append(math.nan)
            continue
        c = np.polynomial.polynomial.polyfit(xs, ys, 2)
        out.append(float(-(c[1] + 2.0 * c[2] * at)))
    return out[0], out[1]


def master_measures(s, mean) -> dict:
    """The tip, theta_M and the local slopes of a master curve.

    Parameters
    ----------
    s, mean : ndarray of shape (ns,)
        The s grid (x/H) and the curve h/H (NaN where no data), 1 at the
        blade by construction.

    Returns
    -------
    dict
        ``s_tip`` (:func:`tip_fit`), ``theta_M_deg``
        (:func:`theta_from_tip`), ``slope_blade`` and ``slope_front``
        (:func:`local_slopes`), and the 1-sigma of the tip and of theta_M
        from the fit of the one curve, ``s_tip_fit_std`` and
        ``theta_M_fit_std_deg`` (:func:`theta_std_from_tip`; the scatter
        between profiles is not in them); NaN where the curve does not give them.
    """
    tip = tip_fit(s, mean)
    s_tip = float(tip["s_tip"])
    blade, front = local_slopes(s, mean, s_tip)
    return {"s_tip": s_tip, "theta_M_deg": theta_from_tip(s_tip, 1.0), "slope_blade": blade, "slope_front": front,
            "s_tip_fit_std": float(tip["s_tip_std"]), "theta_M_fit_std_deg": theta_std_from_tip(s_tip, float(tip["s_tip_std"]))}


# ----------------------------------------------------------------------------------------------
# lateral profiles: maximum and edges
def profile_maximum(y, H, *, top: float = 0.9, min_points: int = 5, points: int | None = None,
                    degree: int = 3) -> tuple[float, float]:
    """Position and value of the maximum of a profile, from a local fit around it.

    A polynomial of ``degree`` (3: it follows a skewed, flat top whose
    arg-max wanders along the plateau with the noise, where a parabola's
    vertex is pulled towards the longer flank) fitted by least squares to
    the contiguous finite points around the largest value with
    ``H >= top * max`` (the ``points`` nearest to it when given); its
    largest stationary maximum inside those points.  A quadratic when there
    are fewer than ``degree + 3`` points; with exactly three, the parabola
    through them.  The largest value itself when fewer than ``min_points``
    such points or when the fit has no maximum inside them.

    Parameters
    ----------
    y : ndarray of shape (ny,)
        Increasing grid (mm, or radii).
    H : ndarray of shape (ny,)
        Profile, same unit (NaN where no data).
    top : float
        Fraction of the largest value that a point of the fit must reach.
    min_points : int
        Fewest points for a fit (at least 3).
    points : int, optional
        At most this many points, centred on the largest value (odd).  A
        measured profile is noisy and is fitted over its top (the default);
        an exact, finely resolved profile (a model's) is refined by the
        parabola through the largest value and its neighbours
        (``points=3, min_points=3``).
    degree : int
        Degree of the local fit, 2 or 3.

    Returns
    -------
    y_max, H_max : float
        NaN for an all-NaN profile.

    Raises
    ------
    ParameterError
        If the shapes differ or ``top``, ``min_points``, ``points``, ``degree`` are out of range.
    """
    y, H = _curve("y", y, "H", H)
    if not 0 <= top <= 1:
        raise ParameterError("top", f"must lie in [0, 1], got {top!r}")
    if int(min_points) < 3:
        raise ParameterError("min_points", f"must be at least 3, got {min_points!r}")
    if points is not None and (int(points) < 3 or int(points) % 2 == 0):
        raise ParameterError("points", f"must be an odd number of at least 3, got {points!r}")
    if degree not in (2, 3):
        raise ParameterError("degree", f"must be 2 or 3, got {degree!r}")
    fin = np.isfinite(H)
    if not fin.any():
        return math.nan, math.nan
    k = int(np.nanargmax(H))
    hmax = H[k]
    if not hmax > 0:
        return float(y[k]), float(hmax)
    half = len(H) if points is None else (int(points) - 1) // 2
    lo = k
    while lo - 1 >= max(k - half, 0) and fin[lo - 1] and H[lo - 1] >= top * hmax:
        lo -= 1
    hi = k
    while hi + 1 < min(k + half + 1, len(H)) and fin[hi + 1] and H[hi + 1] >= top * hmax:
        hi += 1
    if hi - lo + 1 >= int(min_points):
        n = hi - lo + 1
        vertex = _local_maximum(y[lo : hi + 1], H[lo : hi + 1], degree if n >= degree + 3 else 2)
        if vertex is not None:
            return vertex
    return float(y[k]), float(hmax)


def _local_maximum(ys: np.ndarray, Hs: np.ndarray, degree: int) -> tuple[float, float] | None:
    """Largest maximum inside the points of the polynomial through (three points) or fitted to (more) them; None if none."""
    if len(ys) == 3:
        # the interpolating parabola, in Newton's divided differences (exact; no least-squares solve)
        x0, x1, x2 = ys
        f0, f1, f2 = Hs
        d01, d12 = (f1 - f0) / (x1 - x0), (f2 - f1) / (x2 - x1)
        c2 = (d12 - d01) / (x2 - x0)
        if not c2 < 0:
            return None
        xv = 0.5 * (x0 + x1) - d01 / (2 * c2)
        if not x0 <= xv <= x2:
            return None
        return float(xv), float(f0 + d01 * (xv - x0) + c2 * (xv - x0) * (xv - x1))
    P = np.polynomial.polynomial
    yc, scale = float(ys.mean()), float(max(ys[-1] - ys[0], 1e-300)) / 2.0
    u = (ys - yc) / scale
    c = P.polyfit(u, Hs, degree)
    d1, d2 = P.polyder(c), P.polyder(c, 2)
    roots = np.roots(d1[::-1]) if np.any(d1[1:]) else np.array([])
    roots = roots[np.isreal(roots)].real
    roots = roots[(roots >= u[0]) & (roots <= u[-1]) & (P.polyval(roots, d2) < 0)]
    if len(roots) == 0:
        return None
    vals = P.polyval(roots, c)
    j = int(np.argmax(vals))
    return float(yc + scale * roots[j]), float(vals[j])


def profile_edges(
    y,
    H,
    *,
    threshold: float,
    y_max: float | None = None,
    flank: tuple[float, float] | None = (3.0, 0.95),
    at_end: str = "nan",
) -> tuple[float, float]:
    """Inner and outer edges, where H falls below ``threshold`` on either side of the maximum.

    Walking outward from the maximum to the first point below the threshold
    gives the crossing by linear interpolation.  A small dune hides in the
    laser's blind zone at the blade (H < mu x_1 is not seen at all), so by
    default the crossing is taken on a polynomial fitted to the whole seen
    flank, ``flank[0] * threshold <= H <= flank[1] * H_max`` (a quadratic
    with six points or more, a cubic where eight points or more make its
    cubic term significant at :data:`FLANK_CUBIC_T` standard errors, else a
    straight line), extrapolated outward to the threshold; the plain crossing is used
    when fewer than three flank points exist, the polynomial does not reach
    the threshold outward, or ``flank`` is None (profiles without a blind
    zone: models, DEM).

    The whole flank, not only its foot: the extrapolation's error is the
    depth error at the threshold divided by the flank's slope, and on the
    long, shallow outer flank of a spreading, flat-topped dune (slopes of
    0.04-0.09) a quadratic through its foot alone (3 to 9 thresholds) turns
    the 0.05-0.1 mm noise of each depth into 1-4 mm of edge.  The whole
    flank has many more points; a parabolic profile is a quadratic over it,
    and a flat-topped one needs (and shows, significantly) the cubic term.  A
    cubic where the data do not ask for one only adds variance (on a noisy
    parabolic sweep, 1.3-1.5 mm of edge scatter became 2.8-4.9 mm with it).

    Parameters
    ----------
    y : ndarray of shape (ny,)
        Increasing grid (mm, or radii).
    H : ndarray of shape (ny,)
        Profile, same unit (NaN where no data: an edge behind a NaN is unknown).
    threshold : float
        Edge threshold, same unit.
    y_max : float, optional
        Where to start walking outward (default: the largest value).
    flank : (float, float) or None
        Range of H used for the flank fit: from ``flank[0]`` thresholds up to
        ``flank[1]`` times the largest value.
    at_end : {"nan", "end"}
        The edge where H stays above the threshold up to the end of the data:
        unknown (``"nan"``: the data stop there) or the last grid point
        (``"end"``: a model's domain ends at a wall).

    Returns
    -------
    y_minus, y_plus : float
        NaN where H never falls below the threshold before the data end
        (with ``at_end="nan"``) or the profile never reaches it.

    Raises
    ------
    ParameterError
        If the shapes differ, ``threshold`` is not finite, ``flank`` is not a
        pair or ``at_end`` is not one of the choices.
    """
    y, H = _curve("y", y, "H", H)
    if not np.isfinite(threshold):
        raise ParameterError("threshold", f"must be a finite number, got {threshold!r}")
    if flank is not None and len(flank) != 2:
        raise ParameterError("flank", f"must be a pair of levels or None, got {flank!r}")
    if at_end not in ("nan", "end"):
        raise ParameterError("at_end", f"must be 'nan' or 'end', got {at_end!r}")
    if not np.isfinite(H).any():
        return math.nan, math.nan
    k = int(np.nanargmax(H)) if y_max is None else int(np.clip(np.searchsorted(y, y_max), 0, len(y) - 1))
    if not np.isfinite(H[k]) or H[k] < threshold:
        k = int(np.nanargmax(H))
        if H[k] < threshold:
            return math.nan, math.nan
    hmax = float(np.nanmax(H))
    return (_walk(y, H, k, -1, threshold, flank, hmax, at_end), _walk(y, H, k, +1, threshold, flank, hmax, at_end))


def _walk(y, H, k, step, threshold, flank, hmax, at_end) -> float:
    """The edge on one side of ``k`` (``step`` -1: inner, +1: outer); see :func:`profile_edges`."""
    ahead = np.arange(k + step, len(H) if step > 0 else -1, step)
    stop = np.flatnonzero(~(H[ahead] >= threshold))  # the first point below the threshold, or NaN
    if len(stop) == 0:
        return float(y[ahead[-1] if len(ahead) else k]) if at_end == "end" else math.nan
    nxt = int(ahead[stop[0]])
    if not np.isfinite(H[nxt]):
        return math.nan
    j = nxt - step
    a, b = (j, nxt) if step > 0 else (nxt, j)  # the segment in increasing y
    crossing = float(y[a] + (H[a] - threshold) / (H[a] - H[b]) * (y[b] - y[a]))
    if flank is None:
        return crossing
    lo, hi = flank[0] * threshold, flank[1] * hmax
    # the flank: points between k and the crossing with lo <= H <= hi
    seg = np.arange(k, nxt + step, step)
    pick = seg[(H[seg] >= lo) & (H[seg] <= hi)]
    if hi > lo and len(pick) >= 3:
        yp = y[pick]
        yc, scale = float(np.mean(yp)), max(float(np.ptp(yp)) / 2.0, 1e-300)
        c = _flank_polynomial((yp - yc) / scale, H[pick])
        c[0] -= threshold
        roots = np.roots(c[::-1])
        roots = roots[np.abs(roots.imag) <= 1e-9 * np.maximum(1.0, np.abs(roots.real))].real * scale + yc
        # a root outward of the flank points, nearest to them
        edge_side = roots[(roots - yp[-1]) * step >= -1e-9 * scale]
        if len(edge_side):
            return float(edge_side[np.argmin(np.abs(edge_side - yp[-1]))])
    return crossing


#: t-statistic the cubic term of a flank fit must exceed to be kept (else the quadratic)
FLANK_CUBIC_T = 4.0


def _flank_polynomial(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Coefficients (increasing powers of u) of the flank's polynomial: a line below 6 points, a quadratic, or a cubic
    when 8 points or more make its cubic term significant (``|c3| > FLANK_CUBIC_T`` standard errors)."""
    n = len(u)
    if n < 6:
        return np.polynomial.polynomial.polyfit(u, v, 1)
    if n >= 8:
        V = np.vander(u, 4, increasing=True)
        c, *_ = np.linalg.lstsq(V, v, rcond=None)
        r = v - V @ c
        s2 = float(r @ r) / (n - 4)
        try:
            var3 = s2 * float(np.linalg.inv(V.T @ V)[3, 3])
        except np.linalg.LinAlgError:
            var3 = math.inf
        if abs(c[3]) > FLANK_CUBIC_T * math.sqrt(max(var3, 0.0)):
            return c
    return np.polynomial.polynomial.polyfit(u, v, 2)


# ----------------------------------------------------------------------------------------------
# depth at the blade from the whole cross-section
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def shape_depths(x, h, s, g, *, H_hi, min_extent: float = 1.0, n_sigma: float = 5.0, iterations: int = 40) -> np.ndarray:
    """Depth at the blade of each cross-section from a fit of the whole cross-section to a known shape.

    The cross-section is ``h(x) = H g(x / H)`` (the master-curve similarity);
    ``H`` is the value that minimises the squared residuals over every seen
    point with ``x <= 1.5 s_end H_hi`` (``s_end`` the end of the shape, where
    ``g`` reaches 0), found by golden-section search on ``[0, H_hi]``.  Unlike
    an extrapolation of the near-blade points, it uses the whole visible dune
    (and the flat layer beyond its tip), so it holds where the dune is only a
    few millimetres deep.  A dune whose tip ``s_end H`` lies less than
    ``min_extent`` beyond the first seen point is hidden in the blind zone at
    the blade, and one whose fit lowers the squared residuals of the bare
    layer (H = 0) by less than ``n_sigma**2`` times the line's noise variance
    (from its second differences) is not told from noise: their depth is 0
    (below anything measurable).

    Parameters
    ----------
    x : ndarray of shape (nx,)
        Increasing x grid (mm).
    h : ndarray of shape (n, nx)
        Cross-sections, same unit (NaN where not seen).
    s, g : ndarray of shape (ns,)
        The shape: increasing ``s = x / H`` from 0 and ``g(s) = h / H`` (1 at
        s = 0, 0 from its end on), finite.
    H_hi : ndarray of shape (n,) or float
        Upper end of the search for each cross-section (same unit; NaN: no fit).
    min_extent : float
        Smallest visible extent of the dune beyond the first seen point.
    n_sigma : float
        Significance of a visible dune, in noise standard deviations.
    iterations : int
        Golden-section steps (the bracket shrinks by 0.618 each).

    Returns
    -------
    ndarray of shape (n,)
        H; NaN for a cross-section with no seen point or no bound.

    Raises
    ------
    ParameterError
        If the shapes disagree or ``g`` is not a finite shape starting at s = 0.
    """
    x = np.asarray(x, dtype=np.float64)
    h = np.atleast_2d(np.asarray(h, dtype=np.float64))
    s, g = _curve("s", s, "g", g)
    if h.shape[1] != len(x):
        raise ParameterError("h", f"must have {len(x)} columns (the length of x), got shape {h.shape}")
    if len(s) < 2 or s[0] != 0 or not np.all(np.diff(s) > 0) or not np.isfinite(g).all():
        raise ParameterError("g", "must be a finite shape on an increasing s grid starting at 0")
    hi = np.broadcast_to(np.asarray(H_hi, dtype=np.float64), (len(h),)).copy()
    seen = np.isfinite(h)
    has = seen.any(axis=1) & np.isfinite(hi) & (hi > 0)
    out = np.full(len(h), np.nan)
    if not has.any():
        return out
    ends = np.flatnonzero(g > 0)
    s_end = float(s[min(ends[-1] + 1, len(s) - 1)]) if len(ends) else float(s[-1])
    rows = np.flatnonzero(has)
    hr, hir = h[rows], hi[rows]
    cols = x <= 1.5 * s_end * float(np.max(hir)) + 1e-9
    xc, hc = x[cols], hr[:, cols]
    use = np.isfinite(hc) & (xc[None, :] <= 1.5 * s_end * hir[:, None])
    hc = np.where(use, hc, 0.0)

    def cost(H):
        model = H[:, None] * np.interp(xc[None, :] / np.maximum(H, 1e-12)[:, None], s, g, right=0.0)
        return np.sum(np.where(use, (hc - model) ** 2, 0.0), axis=1)

    a, b = np.zeros(len(rows)), hir.copy()
    c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    fc, fd = cost(c), cost(d)
    for _ in range(int(iterations)):
        left = fc < fd
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        d_new = np.where(left, c, a + _GOLDEN * (b - a))
        c_new = np.where(left, b - _GOLDEN * (b - a), d)
        f_new = cost(np.where(left, c_new, d_new))
        fd, fc = np.where(left, fc, f_new), np.where(left, f_new, fd)
        c, d = c_new, d_new
    H = 0.5 * (a + b)
    # seen at all: the tip beyond the blind zone, and a fit better than the bare layer by
    # more than the noise allows (a likelihood ratio of n_sigma^2, the noise from second differences)
    x_first = np.array([xc[np.argmax(u)] if u.any() else np.inf for u in use])
    gain = cost(np.zeros(len(rows))) - cost(H)
    sigma2 = np.array([_noise(hr[k][np.isfinite(hr[k])]) for k in range(len(rows))]) ** 2
    visible = (s_end * H >= x_first + min_extent) & (gain > n_sigma**2 * np.maximum(sigma2, 1e-12))
    out[rows] = np.where(visible, H, 0.0)
    return out


def _noise(v: np.ndarray) -> float:
    """Robust standard deviation of a line's noise from its second differences (0 with fewer than 5 points)."""
    if len(v) < 5:
        return 0.0
    d2 = v[2:] - 2.0 * v[1:-1] + v[:-2]
    return 1.4826 * float(np.median(np.abs(d2))) / math.sqrt(6.0)


def reached_steady(attrs) -> bool:
    """Whether a simulated run reached a steady window: the rule of which runs a comparison may use.

    A run is used for comparisons only when its own data found a steady window
    (``attrs['steady_from_data']``, written by :func:`models.dem.analysis.steady_attrs`
    from :func:`models.dem.analysis.steady_window` on M_w(t)) of positive length
    (``attrs['steady_window_passes']``).  A run that never stopped trending (its
    averages over a fixed last fraction of the run are no steady values), or a
    file that does not say, is not.

    Parameters
    ----------
    attrs : mapping
        The run's file attributes.

    Returns
    -------
    bool
    """
    try:
        return bool(attrs.get("steady_from_data", False)) and float(attrs.get("steady_window_passes", 0.0)) > 0.0
    except (TypeError, ValueError):
        return False
