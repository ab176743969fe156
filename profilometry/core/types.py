"""The data types every layer shares: profiles, master curves, lateral sets (docs/spec.md §§4-6).

Plain dataclasses of arrays in mm and s; their files are read and written by
:mod:`profilometry.io` and they are computed by :mod:`profilometry.analysis`,
:mod:`models` and :mod:`models.dem` alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ProfileSet", "MasterCurve", "LateralSet"]


@dataclass
class ProfileSet:
    """Height profiles along the laser line, one per frame.

    Attributes
    ----------
    x : ndarray of shape (nx,)
        World x in mm, uniform grid.
    time : ndarray of shape (nt,)
        Seconds since t = 0 (the pile touching the blade).
    h : ndarray of shape (nt, nx), float32
        Height above the layer in mm; NaN where the line was not seen.
    y : ndarray of shape (nt,)
        World y in mm where the sheet meets z = 0 at x = 0, per frame.
    amplitude : ndarray of shape (nt, nx), float32
        Stripe peak above background in grey levels (NaN where no line).
    attrs : dict
        Root attributes: ``source``, ``rig`` (JSON text), experiment metadata.
    h_std_stat, h_std_sys : ndarray of shape (nt, nx), float32, or None
        Statistical (the stripe centre's scatter, per frame) and systematic
        (the calibration's, correlated between frames) 1-sigma of ``h`` in mm
        (:mod:`profilometry.extract.uncertainty`); None when not known.
    """

    x: np.ndarray
    time: np.ndarray
    h: np.ndarray
    y: np.ndarray
    amplitude: np.ndarray
    attrs: dict = field(default_factory=dict)
    h_std_stat: np.ndarray | None = None
    h_std_sys: np.ndarray | None = None

    def __post_init__(self):
        self.x = np.asarray(self.x, dtype=np.float64)
        self.time = np.asarray(self.time, dtype=np.float64)
        self.h = np.asarray(self.h, dtype=np.float32).reshape(len(self.time), len(self.x))
        self.y = np.asarray(self.y, dtype=np.float64).reshape(len(self.time))
        self.amplitude = np.asarray(self.amplitude, dtype=np.float32).reshape(self.h.shape)
        for name in ("h_std_stat", "h_std_sys"):
            v = getattr(self, name)
            if v is not None:
                setattr(self, name, np.asarray(v, dtype=np.float32).reshape(self.h.shape))

    @property
    def h_std(self) -> np.ndarray | None:
        """Total 1-sigma of ``h`` (mm): the root sum of squares of the two parts (None when neither is known)."""
        if self.h_std_stat is None and self.h_std_sys is None:
            return None
        parts = [p.astype(np.float64) for p in (self.h_std_stat, self.h_std_sys) if p is not None]
        return np.sqrt(sum(p**2 for p in parts)).astype(np.float32)


@dataclass
class MasterCurve:
    """A master curve h/H against s = x/H with the profiles it was built from.

    Attributes
    ----------
    s : ndarray of shape (ns,)
        The x/H grid.
    mean, std : ndarray of shape (ns,)
        Mean and standard deviation of h/H over the profiles (NaN where no data).
    count : ndarray of shape (ns,), int
        Profiles contributing at each s.
    H : ndarray of shape (np,)
        Depth at the blade of each profile used, mm.
    time : ndarray of shape (np,)
        Time of each profile, s.
    y : ndarray of shape (np,)
        Lateral position of each profile, mm.
    froude : ndarray of shape (np,)
        Local Froude number of each profile (NaN when Omega is unknown).
    attrs : dict
        ``theta_M_deg``, ``s_tip``, ``slope_blade``, ``slope_front``, ``froude``
        (mean, when Omega is known), ``material`` and the selection used.
    scaled : ndarray of shape (np, ns), optional
        The scaled profiles on the s grid (kept in memory for figures; written as ``scaled``).
    mean_std_stat, mean_std_sys : ndarray of shape (ns,), optional
        The measurement's 1-sigma of ``mean`` (not the spread ``std`` of the
        profiles): statistical (bootstrap over the profiles, with the
        small-sample factor of analysis.master.bootstrap_std_factor) and systematic
        (the calibration's, through ``h_std_sys``).
    """

    s: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    count: np.ndarray
    H: np.ndarray
    time: np.ndarray
    y: np.ndarray
    froude: np.ndarray
    attrs: dict = field(default_factory=dict)
    scaled: np.ndarray | None = None
    mean_std_stat: np.ndarray | None = None
    mean_std_sys: np.ndarray | None = None

    @property
    def theta_M_deg(self) -> float:
        return float(self.attrs.get("theta_M_deg", np.nan))

    @property
    def s_tip(self) -> float:
        return float(self.attrs.get("s_tip", np.nan))


@dataclass
class LateralSet:
    """Lateral profiles H(y, t) along the blade and their edge tracks.

    Attributes
    ----------
    y : ndarray of shape (ny,)
        Position along the blade, mm.
    time : ndarray of shape (nsweep,)
        Time of each sweep (or model snapshot), s.
    H : ndarray of shape (nsweep, ny)
        Depth at the blade h(x=0, y, t), mm; NaN where not measured.
    y_minus, y_plus, y_max, H_max : ndarray of shape (nsweep,)
        Inner and outer edges (where H falls below the edge threshold, mm),
        the position of the maximum (mm) and the maximum depth (mm).
    attrs : dict
        ``edge_mm``, ``y0_mm`` and, where known, ``H0_mm``, ``t0_s``, ``C``,
        ``mu``, ``omega_rad_s``, ``delta_mm``, ``kind`` ("experiment"/"model").
    std : dict of str to ndarray of shape (nsweep,)
        1-sigma of the tracks, mm: ``NAME_std``, ``NAME_std_stat``,
        ``NAME_std_sys`` for NAME in y_minus, y_plus, y_max, H_max (empty
        when not known, e.g. a model).
    """

    y: np.ndarray
    time: np.ndarray
    H: np.ndarray
    y_minus: np.ndarray
    y_plus: np.ndarray
    y_max: np.ndarray
    H_max: np.ndarray
    attrs: dict = field(default_factory=dict)
    std: dict = field(default_factory=dict)

    def __post_init__(self):
        self.y = np.asarray(self.y, dtype=np.float64)
        self.time = np.asarray(self.time, dtype=np.float64)
        n = len(self.time)
        self.H = np.asarray(self.H, dtype=np.float64).reshape(n, len(self.y))
        for name in ("y_minus", "y_plus", "y_max", "H_max"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float64).reshape(n))
