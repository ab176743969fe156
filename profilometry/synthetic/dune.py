"""The dune model of synthetic experiments on the rotating bulldozer, with its truth.

The surface (world mm, seconds, docs/spec.md §1) is

    h(x, y, t) = H(y, t) * g(x / H(y, t); t)          for 0 <= x <= X(y, t),   0 elsewhere,

with ``X = H / mu`` the dune's front.  The perpendicular shape ``g`` is a
function of ``u = s * mu_eff`` (``s = x / H``) with ``g(0) = 1`` and
``g(1) = 0``::

    g = 1 - u + b u (1 - u) + c u (1 - u) (1 - 2 u)

A linear trend, a quadratic bend ``b > 0`` that makes the curve flatter at the
blade and steeper at the front (as in the paper's figures 6 and 7), and an optional
antisymmetric cubic ``c`` (an S shape, as at higher Froude numbers).  In the
quasi-steady phase ``mu_eff = mu``, so the master curve's tip is exactly
``s_tip = 1 / mu`` and theta_M (straight line from the blade to the tip) is
exactly ``atan(mu)``; the local slopes ``-dg/ds`` are ``mu (1 - b - c)`` at
the blade and ``mu (1 + b - c)`` at the front.

Lateral profile.  After the collision at t = 0, a rapid adjustment lasts
``T_i = R0 / (r0 Omega)`` (paper section 3.1), with ``R0`` the radius of the
initial conical pile of volume ``V = m / rho`` and slope theta_start.  During
it the lateral profile keeps its initial width (half-width ``Y_i = R0``,
centred on ``y0``), its amplitude rises linearly from ``a0`` to 1 and the
perpendicular shape relaxes linearly from a steeper, more bent one to the
master shape (``mu_eff = mu (1 + ra_slope w)``, ``b_eff = b + ra_bend w``,
``w = 1 - t / T_i``).  For ``t >= T_i`` (slow lateral spreading) the lateral
profile is the parabola of the paper's planar similarity solution (section 4.2.1),

    H(y, t) = H_max(t) (1 - (y - y_c)^2 / Y^2)      for |y - y_c| < Y,

spreading as ``Y = Y_i (1 + (t - T_i) / t_q)^alpha`` (``alpha = 2/5`` like the
planar similarity solution, ``t_q`` the paper's ``t0 = mu y0 / (Omega H0)``)
and drifting outward at the basal speed along the blade ``Omega delta``:
``y_c = y0 + Omega delta (t - T_i)``.  ``H_max`` conserves the volume
``integral h dx dy = V`` exactly (with the bent shape), so the edges, the
maximum and the depth at the blade are all known in closed form.

A laser traverse sweeps the sheet back and forth along y (:func:`traverse_frames`);
:func:`synthetic_profiles` samples the model into a
:class:`~profilometry.io.profiles.ProfileSet` with noise, a blind zone at the
blade and dropouts, as the extraction would produce it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from models.lateral import edge_positions, maximum_position, rotating_model
from profilometry.core.materials import get_material
from profilometry.core.scales import advection_number, depth_scale, time_scale
from profilometry.core.types import ProfileSet

__all__ = ["DuneModel", "master_shape", "traverse_frames", "fixed_frames", "synthetic_profiles"]


def master_shape(s, *, mu: float, bend: float = 0.0, s_bend: float = 0.0) -> np.ndarray:
    """The perpendicular shape ``g(s)`` of the dune (h/H against x/H).

    Parameters
    ----------
    s : array_like
        Scaled distance from the blade x/H (dimensionless).
    mu : float
        Leading-order slope; the tip is at ``s = 1 / mu``.
    bend, s_bend : float
        Quadratic bend ``b`` and cubic S coefficient ``c`` (see the module docstring).

    Returns
    -------
    ndarray
        ``g(s)``, shape of ``s``; 1 at s = 0, 0 at and beyond the tip and for s < 0.
    """
    u = np.asarray(s, dtype=np.float64) * mu
    g = 1.0 - u + bend * u * (1.0 - u) + s_bend * u * (1.0 - u) * (1.0 - 2.0 * u)
    return np.where((u >= 0.0) & (u <= 1.0), g, 0.0)


@dataclass
class DuneModel:
    """A synthetic bulldozing experiment with known truth (mm, s, g, rad/s).

    Parameters
    ----------
    material : str
        A table-1 material (see :func:`profilometry.core.materials.get_material`);
        gives the density (V = m / rho), theta_start (initial pile) and, by
        default, ``mu = tan(theta_M)``.
    mass_g : float
        Mass of the initial pile, g.
    r0_mm : float
        Radius of the pile's centre on the table, mm (the pile hits the blade at ``y0 = r0``).
    omega_rad_s : float
        Rotation rate of the table, rad/s.
    delta_mm : float
        Offset of the blade face from the rotation axis, mm.
    mu : float, optional
        Leading-order perpendicular slope (default ``tan(theta_M)`` of the material).
    bend, s_bend : float
        Shape coefficients ``b`` (0 <= b <= 0.5) and ``c`` (|c| <= 0.3) of the master curve.
    a0 : float
        Depth at the blade at t = 0 as a fraction of its value at the end of the rapid adjustment.
    ra_slope, ra_bend : float
        Extra relative slope and extra bend of the shape at t = 0 (relaxing linearly to 0 at T_i).
    alpha : float
        Exponent of the lateral spreading ``Y ~ (1 + (t - T_i)/t_q)^alpha``.
    lateral : str
        ``"similarity"``: the parabolic profile above.  ``"model"``: the lateral
        profile is the paper's rotating-bulldozer model (eq.
        advectiondiffusion, :func:`models.lateral.rotating_model`) started at
        t = 0 from the slope-limited rearranged sandpile of the pile's volume
        (times the rising amplitude of the rapid adjustment before ``T_i``), so
        that a fit of the model recovers ``mu`` and ``delta``.  (The model conserves the volume of a linear wedge,
        ``V = integral H^2 dy / 2 mu``, not that of the bent shape.)
    lateral_t_end_s : float
        Last time the ``"model"`` profile is computed for (held constant after), s.
    """

    material: str = "ballotini_1mm"
    mass_g: float = 1000.0
    r0_mm: float = 250.0
    omega_rad_s: float = 0.05
    delta_mm: float = 20.0
    mu: float | None = None
    bend: float = 0.15
    s_bend: float = 0.0
    a0: float = 0.4
    ra_slope: float = 0.5
    ra_bend: float = 0.25
    alpha: float = 0.4
    lateral: str = "similarity"
    lateral_t_end_s: float = 120.0
    _mat: object = field(init=False, repr=False)
    _table: object = field(init=False, repr=False, default=None, compare=False)

    def __post_init__(self):
        self._mat = get_material(self.material)
        self.material = self._mat.key
        if self.mu is None:
            self.mu = self._mat.mu_M
        for name in ("mass_g", "r0_mm", "omega_rad_s", "mu"):
            v = float(getattr(self, name))
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name}: must be positive and finite, got {v!r}")
            setattr(self, name, v)
        if not 0.0 <= self.bend <= 0.5:
            raise ValueError(f"bend: must lie in [0, 0.5], got {self.bend!r}")
        if abs(self.s_bend) > 0.3:
            raise ValueError(f"s_bend: must lie in [-0.3, 0.3], got {self.s_bend!r}")
        if not 0.0 < self.a0 <= 1.0:
            raise ValueError(f"a0: must lie in (0, 1], got {self.a0!r}")
        if self.bend + self.ra_bend > 0.7 or self.ra_slope < 0 or self.ra_bend < 0:
            raise ValueError("ra_slope, ra_bend: must be >= 0 with bend + ra_bend <= 0.7")
        if self.lateral not in ("similarity", "model"):
            raise ValueError(f"lateral: must be 'similarity' or 'model', got {self.lateral!r}")

    # ---- scalar truth -------------------------------------------------
    @property
    def y0_mm(self) -> float:
        """Lateral position where the pile's centre hits the blade, mm (= r0)."""
        return self.r0_mm

    @property
    def volume_mm3(self) -> float:
        """Volume of the pile ``V = m / rho`` (rho the mean of table 1's densities), mm^3."""
        return self._mat.volume_mm3(self.mass_g)

    @property
    def R0_mm(self) -> float:
        """Radius of the initial conical pile with slope theta_start, mm."""
        tan_s = math.tan(math.radians(self._mat.theta_start_deg))
        return (3.0 * self.volume_mm3 / (math.pi * tan_s)) ** (1.0 / 3.0)

    @property
    def T_i(self) -> float:
        """Duration of the rapid adjustment ``R0 / (r0 Omega)``, s."""
        return self.R0_mm / (self.r0_mm * self.omega_rad_s)

    @property
    def T_rot(self) -> float:
        """Rotation period ``2 pi / Omega``, s."""
        return 2.0 * math.pi / self.omega_rad_s

    @property
    def H0_mm(self) -> float:
        """The paper's depth scale ``sqrt(2 mu V / y0)``, mm (:func:`profilometry.core.scales.depth_scale`)."""
        return depth_scale(mu=self.mu, volume_mm3=self.volume_mm3, y0_mm=self.y0_mm)

    @property
    def t0_s(self) -> float:
        """The paper's time scale ``mu y0 / (Omega H0)``, s (also the spreading time t_q)."""
        return time_scale(mu=self.mu, y0_mm=self.y0_mm, omega_rad_s=self.omega_rad_s, H0_mm=self.H0_mm)

    @property
    def C(self) -> float:
        """The paper's advection parameter ``mu delta / H0``."""
        return advection_number(mu=self.mu, delta_mm=self.delta_mm, H0_mm=self.H0_mm)

    @property
    def theta_M_deg(self) -> float:
        """Angle of the straight line from the master curve at the blade to its tip, degrees."""
        return math.degrees(math.atan(self.mu))

    @property
    def s_tip(self) -> float:
        """Tip of the master curve in x/H units, ``1 / mu``."""
        return 1.0 / self.mu

    @property
    def slope_blade(self) -> float:
        """Local slope ``-d(h/H)/d(x/H)`` of the master curve at the blade."""
        return self.mu * (1.0 - self.bend - self.s_bend)

    @property
    def slope_front(self) -> float:
        """Local slope ``-d(h/H)/d(x/H)`` of the master curve at the front (h -> 0)."""
        return self.mu * (1.0 + self.bend - self.s_bend)

    @property
    def _shape_integral(self) -> float:
        # integral of g(u) du over [0, 1]
        return 0.5 + self.bend / 6.0

    def quasi_steady_window(self) -> tuple[float, float]:
        """The true quasi-steady phase ``(T_i, T_i + T_rot)``, s.

        In this model the scaled shape is exactly the master curve for all
        t >= T_i; the window is closed one rotation later, a span over which
        the paper's master curves (10-15 profiles every 4 s) fit easily.
        """
        return (self.T_i, self.T_i + self.T_rot)

    # ---- time-dependent truth ------------------------------------------
    def _w(self, t):
        t = np.asarray(t, dtype=np.float64)
        return np.clip(1.0 - t / self.T_i, 0.0, 1.0)

    def _lateral_params(self, t):
        """(y_c, Y, H_max) at times ``t`` (arrays)."""
        t = np.asarray(t, dtype=np.float64)
        Yi = self.R0_mm
        G = self._shape_integral
        late = np.maximum(t - self.T_i, 0.0)
        Y = Yi * (1.0 + late / self.t0_s) ** self.alpha
        yc = self.y0_mm + self.omega_rad_s * self.delta_mm * late
        Hmax = np.sqrt(15.0 * self.mu * self.volume_mm3 / (16.0 * G * Y))
        amp = np.where(t < self.T_i, self.a0 + (1.0 - self.a0) * np.clip(t / self.T_i, 0.0, 1.0), 1.0)
        Hmax = np.where(t < 0.0, 0.0, Hmax * amp)
        return yc, Y, Hmax

    def shape_params(self, t) -> tuple[np.ndarray, np.ndarray, float]:
        """(mu_eff, b_eff, c) of the perpendicular shape at times ``t``."""
        w = self._w(t)
        return self.mu * (1.0 + self.ra_slope * w), self.bend + self.ra_bend * w, self.s_bend

    def _model_table(self):
        """(times, y grid, H snapshots) of the rotating model from t = 0 (computed once)."""
        if self._table is None:

            span = max(self.lateral_t_end_s, 1e-6)
            times = np.linspace(0.0, span, 241)
            lat = rotating_model(mu=self.mu, omega_rad_s=self.omega_rad_s, delta_mm=self.delta_mm,
                                 volume_mm3=self.volume_mm3, y0_mm=self.y0_mm, times_s=times, initial="limited-sandpile")
            self._table = (lat.time, lat.y, np.where(lat.H > 2.0 * lat.attrs.get("film_mm", 0.0), lat.H, 0.0))
        return self._table

    def _amplitude(self, t):
        t = np.asarray(t, dtype=np.float64)
        amp = np.where(t < self.T_i, self.a0 + (1.0 - self.a0) * np.clip(t / self.T_i, 0.0, 1.0), 1.0)
        return np.where(t < 0.0, 0.0, amp)

    def _model_depth(self, y, t):

        tt, yy, HH = self._model_table()
        y, t = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(t, dtype=np.float64))
        f = RegularGridInterpolator((tt, yy), HH, bounds_error=False, fill_value=0.0)
        tau = np.clip(t, 0.0, tt[-1])
        return self._amplitude(t) * f(np.stack([tau.ravel(), y.ravel()], axis=1)).reshape(y.shape)

    def _model_profiles(self, t):
        """y grid (ny,) and H(y, t) (nt, ny) at the times ``t`` (1-D)."""
        _, yy, _ = self._model_table()
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        return yy, self._model_depth(yy[None, :], t[:, None])

    def depth_at_blade(self, y, t) -> np.ndarray:
        """``H(y, t) = h(0, y, t)``, mm; arrays broadcast; 0 outside the dune."""
        if self.lateral == "model":
            return self._model_depth(y, t)
        y = np.asarray(y, dtype=np.float64)
        yc, Y, Hmax = self._lateral_params(t)
        r = (y - yc) / Y
        return np.where(np.abs(r) < 1.0, Hmax * (1.0 - r * r), 0.0)

    def max_depth(self, t) -> np.ndarray:
        """``H_max(t)``, mm."""
        if self.lateral == "model":

            yy, H = self._model_profiles(t)
            return maximum_position(yy, H)[1].reshape(np.shape(t))
        return self._lateral_params(t)[2]

    def y_max(self, t) -> np.ndarray:
        """Position of the maximum depth along the blade, mm."""
        if self.lateral == "model":

            yy, H = self._model_profiles(t)
            return maximum_position(yy, H)[0].reshape(np.shape(t))
        return np.broadcast_to(self._lateral_params(t)[0], np.shape(t)).astype(np.float64)

    def edges(self, t, *, threshold: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Inner and outer edges ``(y_-, y_+)`` where H falls to ``threshold`` mm (NaN if H_max <= threshold)."""
        if self.lateral == "model":

            yy, H = self._model_profiles(t)
            lo, hi = edge_positions(yy, H, max(threshold, 1e-9))
            return np.asarray(lo).reshape(np.shape(t)), np.asarray(hi).reshape(np.shape(t))
        yc, Y, Hmax = self._lateral_params(t)
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(Hmax > threshold, 1.0 - threshold / np.where(Hmax > 0, Hmax, 1.0), np.nan)
        dy = Y * np.sqrt(frac)
        return yc - dy, yc + dy

    def height(self, x, y, t) -> np.ndarray:
        """Surface height ``h(x, y, t)`` above the layer, mm; arrays broadcast (0 where no dune)."""
        x = np.asarray(x, dtype=np.float64)
        H = self.depth_at_blade(y, t)
        mu_eff, b_eff, c = self.shape_params(t)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(H > 0, x / np.where(H > 0, H, 1.0), -1.0)
        u = s * mu_eff
        g = 1.0 - u + b_eff * u * (1.0 - u) + c * u * (1.0 - u) * (1.0 - 2.0 * u)
        return np.where((u >= 0.0) & (u <= 1.0) & (H > 0), H * g, 0.0)

    def surface(self, t: float):
        """The surface at a fixed time as a plain function ``h(x, y)`` of numpy arrays (for renderers)."""
        t = float(t)

        def h(x, y):
            return self.height(x, y, t)

        return h

    def truth_master_curve(self, s) -> np.ndarray:
        """The true master curve g(s) of the quasi-steady phase (h/H against x/H)."""
        return master_shape(s, mu=self.mu, bend=self.bend, s_bend=self.s_bend)

    def metadata(self) -> dict:
        """Experiment metadata as written in profiles.h5 attributes (docs/spec.md §4)."""
        return {
            "material": self.material,
            "mass_g": self.mass_g,
            "r0_mm": self.r0_mm,
            "y0_mm": self.y0_mm,
            "omega_rad_s": self.omega_rad_s,
            "delta_mm": self.delta_mm,
        }

    def to_dict(self) -> dict:
        """The parameters and the derived truth, JSON-ready."""
        qs = self.quasi_steady_window()
        return {
            "model": "profilometry.synthetic.dune.DuneModel",
            **self.metadata(),
            "mu": self.mu,
            "bend": self.bend,
            "s_bend": self.s_bend,
            "a0": self.a0,
            "ra_slope": self.ra_slope,
            "ra_bend": self.ra_bend,
            "alpha": self.alpha,
            "lateral": self.lateral,
            "volume_mm3": self.volume_mm3,
            "R0_mm": self.R0_mm,
            "T_i_s": self.T_i,
            "T_rot_s": self.T_rot,
            "H0_mm": self.H0_mm,
            "t0_s": self.t0_s,
            "C": self.C,
            "theta_M_deg": self.theta_M_deg,
            "s_tip": self.s_tip,
            "slope_blade": self.slope_blade,
            "slope_front": self.slope_front,
            "quasi_steady_window_s": [qs[0], qs[1]],
        }


def fixed_frames(t_start: float, t_end: float, *, fps: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame times and positions of a laser held at ``y`` (mm) from ``t_start`` to ``t_end`` (s)."""
    if fps <= 0:
        raise ValueError(f"fps: must be positive, got {fps!r}")
    t = np.arange(t_start, t_end + 0.5 / fps, 1.0 / fps)
    return t, np.full(t.shape, float(y))


def traverse_frames(
    t_start: float,
    *,
    y_start: float,
    y_end: float,
    speed_mm_s: float,
    fps: float,
    n_sweeps: int,
    pause_s: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A traverse sweeping the laser back and forth between ``y_start`` and ``y_end``.

    Parameters
    ----------
    t_start : float
        Time of the first frame, s.
    y_start, y_end : float
        Ends of the sweep along y, mm (the first sweep goes from ``y_start`` to ``y_end``).
    speed_mm_s : float
        Traverse speed, mm/s.
    fps : float
        Frame rate, 1/s.
    n_sweeps : int
        Number of one-way sweeps.
    pause_s : float
        Rest at each end between sweeps (frames still recorded, y constant), s.

    Returns
    -------
    times, y : ndarray of shape (n,)
        Frame times (s) and laser positions (mm).
    """
    if speed_mm_s <= 0 or fps <= 0 or n_sweeps < 1:
        raise ValueError("speed_mm_s, fps: must be positive; n_sweeps: at least 1")
    length = abs(y_end - y_start)
    n_move = max(int(round(length / speed_mm_s * fps)), 1)
    n_pause = int(round(pause_s * fps))
    ys = []
    a, b = float(y_start), float(y_end)
    for k in range(n_sweeps):
        ys.append(np.linspace(a, b, n_move + 1))
        if n_pause and k < n_sweeps - 1:
            ys.append(np.full(n_pause, b))
        a, b = b, a
    y = np.concatenate(ys)
    t = t_start + np.arange(len(y)) / fps
    return t, y


def synthetic_profiles(
    model: DuneModel,
    times,
    ys,
    *,
    x=None,
    noise_mm: float = 0.3,
    blade_gap_mm: float = 3.0,
    dropout_fraction: float = 0.0,
    rng: np.random.Generator,
):
    """Sample the model into a :class:`~profilometry.io.profiles.ProfileSet` as extraction would.

    Parameters
    ----------
    model : DuneModel
    times, ys : array_like of shape (n,)
        Frame times (s) and laser positions along y (mm).
    x : ndarray of shape (nx,), optional
        Uniform x grid, mm (default 0 to 300 mm every 0.5 mm).
    noise_mm : float
        Standard deviation of Gaussian noise added to h, mm.
    blade_gap_mm : float
        Blind zone at the blade: h is NaN for x below a per-frame limit drawn
        uniformly in [blade_gap_mm, 1.5 blade_gap_mm].
    dropout_fraction : float
        Fraction of frames with one missing stretch (NaN) of 5-20 mm somewhere along the line.
    rng : numpy.random.Generator

    Returns
    -------
    ProfileSet
        With the model's metadata and its truth (``to_dict``) as JSON in ``attrs["truth"]``.
    """


    times = np.asarray(times, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    if x is None:
        x = np.arange(0.0, 300.0 + 1e-9, 0.5)
    x = np.asarray(x, dtype=np.float64)
    h = model.height(x[None, :], ys[:, None], times[:, None])
    h = h + noise_mm * rng.standard_normal(h.shape)
    gap = blade_gap_mm * (1.0 + 0.5 * rng.random(len(times)))
    h[x[None, :] < gap[:, None]] = np.nan
    if dropout_fraction > 0:
        for k in np.flatnonzero(rng.random(len(times)) < dropout_fraction):
            start = rng.uniform(x[0] + 10.0, x[-1] - 20.0)
            length = rng.uniform(5.0, 20.0)
            h[k, (x >= start) & (x <= start + length)] = np.nan
    amp = np.where(np.isfinite(h), 120.0, np.nan)
    attrs = {"source": "synthetic: profilometry.synthetic.dune.DuneModel", **model.metadata(), "truth": json.dumps(model.to_dict())}
    return ProfileSet(x=x, time=times, h=h.astype(np.float32), y=ys, amplitude=amp.astype(np.float32), attrs=attrs)
