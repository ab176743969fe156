"""The key numbers of one experiment, by field.

``numbers.json``, ``summary.md``, ``compare.json`` and the campaign table are
written from these dataclasses, never from figure legends: a curve's label is
display text (:attr:`ComparisonResult.curve_gaps`), the numbers have names.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from profilometry.core.files import json_safe

__all__ = ["CalibrationNumbers", "Scales", "MasterNumbers", "LateralNumbers", "FitNumbers", "ComparisonResult", "ExperimentNumbers",
           "json_ready"]


def json_ready(obj):
    """``obj`` with every non-finite number replaced by None (docs/spec.md §8: JSON outputs are valid JSON).

    :func:`profilometry.core.files.json_safe`, the one rule of every JSON writer (numpy scalars included).
    """
    return json_safe(obj)


def _number(v) -> float | None:
    """A float from a number (numpy scalars included), None from anything else."""
    if v is None or isinstance(v, (bool, str)):
        return None
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def _present(obj) -> dict:
    """The fields of a dataclass that are not None, in declaration order."""
    return {f.name: getattr(obj, f.name) for f in fields(obj) if getattr(obj, f.name) is not None}


@dataclass
class CalibrationNumbers:
    """Quality of the rig (``rig.json``'s ``quality``)."""

    intrinsics_rms_px: float | None = None
    intrinsics_views: int | None = None
    table_rms_px: float | None = None
    laser_plane_rms_mm: float | None = None
    laser_points: int | None = None
    laser_poses: int | None = None
    laser_max_board_angle_deg: float | None = None
    #: the set-up's sensitivity over the field (calibration.quality.sensitivity)
    height_mm_per_px_median: float | None = None
    along_mm_per_px_median: float | None = None
    ray_sheet_angle_deg_min: float | None = None
    #: the calibration's verdict without ground truth (good / usable / redo) and its reason
    verdict: str | None = None
    verdict_reason: str | None = None

    @classmethod
    def from_quality(cls, quality: dict) -> CalibrationNumbers:
        """The quality figures of a rig: numbers, and the verdict as text (those not given are None)."""
        out = {}
        for f in fields(cls):
            v = quality.get(f.name)
            if f.name in ("verdict", "verdict_reason"):
                out[f.name] = str(v) if v is not None else None
            else:
                out[f.name] = v if isinstance(v, (int, float)) and not isinstance(v, bool) else None
        return cls(**out)


@dataclass
class Scales:
    """The rescaling of section 4.2.2 of the paper: H0 = sqrt(2 mu V / y0), t0 = mu y0 / (Omega H0), C = mu delta / H0."""

    H0_mm: float | None = None
    t0_scale_s: float | None = None
    C: float | None = None
    #: 1-sigma of each (systematic: table 1's theta_M error and density range, core.scales.paper_scales_std)
    H0_mm_std: float | None = None
    t0_scale_s_std: float | None = None
    C_std: float | None = None
    H0_mm_std_sys: float | None = None
    t0_scale_s_std_sys: float | None = None
    C_std_sys: float | None = None

    def updated(self, **given) -> Scales:
        """These scales with the given ones (not None) in their place (keywords: the field names)."""
        return replace(self, **{k: v for k, v in given.items() if v is not None})


@dataclass
class MasterNumbers:
    """The master curve's key numbers (``master.h5`` attributes, docs/spec.md §5)."""

    theta_M_deg: float | None = None
    s_tip: float | None = None
    slope_blade: float | None = None
    slope_front: float | None = None
    froude: float | None = None
    n_profiles: int | None = None
    #: 1-sigma of the results (total, statistical, systematic; master.h5's NAME_std attributes, docs/spec.md §8)
    theta_M_deg_std: float | None = None
    theta_M_deg_std_stat: float | None = None
    theta_M_deg_std_sys: float | None = None
    s_tip_std: float | None = None
    s_tip_std_stat: float | None = None
    s_tip_std_sys: float | None = None
    slope_blade_std: float | None = None
    slope_blade_std_stat: float | None = None
    slope_blade_std_sys: float | None = None
    slope_front_std: float | None = None
    slope_front_std_stat: float | None = None
    slope_front_std_sys: float | None = None
    H_mean_mm: float | None = None
    H_mean_mm_std: float | None = None
    H_mean_mm_std_stat: float | None = None
    H_mean_mm_std_sys: float | None = None

    @classmethod
    def from_master(cls, mc) -> MasterNumbers:
        a = mc.attrs
        stds = {f"{n}{suf}": _number(a.get(f"{n}{suf}")) for n in ("theta_M_deg", "s_tip", "slope_blade", "slope_front", "H_mean_mm")
                for suf in ("_std", "_std_stat", "_std_sys")}
        return cls(theta_M_deg=_number(a.get("theta_M_deg")), s_tip=_number(a.get("s_tip")), slope_blade=_number(a.get("slope_blade")),
                   slope_front=_number(a.get("slope_front")), froude=_number(a.get("froude")), n_profiles=len(mc.H),
                   H_mean_mm=_number(a.get("H_mean_mm")), **stds)


_TRACKS = ("y_minus", "y_plus", "y_max", "H_max")


@dataclass
class LateralNumbers:
    """The lateral tracks of the last sweep that crossed both edges (``lateral.h5``), with their 1-sigma, mm."""

    lateral_time_s: float | None = None
    lateral_y_minus_mm: float | None = None
    lateral_y_plus_mm: float | None = None
    lateral_y_max_mm: float | None = None
    lateral_H_max_mm: float | None = None
    lateral_y_minus_mm_std: float | None = None
    lateral_y_minus_mm_std_stat: float | None = None
    lateral_y_minus_mm_std_sys: float | None = None
    lateral_y_plus_mm_std: float | None = None
    lateral_y_plus_mm_std_stat: float | None = None
    lateral_y_plus_mm_std_sys: float | None = None
    lateral_y_max_mm_std: float | None = None
    lateral_y_max_mm_std_stat: float | None = None
    lateral_y_max_mm_std_sys: float | None = None
    lateral_H_max_mm_std: float | None = None
    lateral_H_max_mm_std_stat: float | None = None
    lateral_H_max_mm_std_sys: float | None = None

    @classmethod
    def from_lateral(cls, lat) -> LateralNumbers | None:
        """From a :class:`~profilometry.core.types.LateralSet`; None when no sweep crossed both edges."""
        done = np.flatnonzero(np.isfinite(lat.y_minus) & np.isfinite(lat.y_plus))
        if not len(done):
            return None
        k = int(done[-1])
        kw = {"lateral_time_s": _number(lat.time[k])}
        for t in _TRACKS:
            kw[f"lateral_{t}_mm"] = _number(getattr(lat, t)[k])
            for part in ("_std", "_std_stat", "_std_sys"):
                if f"{t}{part}" in lat.std:
                    kw[f"lateral_{t}_mm{part}"] = _number(lat.std[f"{t}{part}"][k])
        return cls(**kw)


@dataclass
class FitNumbers:
    """The rotating-bulldozer model fitted to the edge tracks (``fit.json``).

    A value the tracks do not determine (:mod:`models.estimate`) is None with
    its reason in ``mu_undetermined`` / ``delta_undetermined``.
    """

    mu: float | None
    mu_err: float | None
    delta_mm: float | None
    delta_err_mm: float | None
    mu_undetermined: str | None = None
    delta_undetermined: str | None = None

    @classmethod
    def from_json(cls, d: dict) -> FitNumbers | None:
        """From ``fit.json``; None when the fit failed (``{"error": ...}``)."""
        if "mu" not in d:
            return None
        return cls(d["mu"], d["mu_err"], d["delta_mm"], d["delta_err_mm"], d.get("mu_undetermined"), d.get("delta_mm_undetermined"))

    def as_dict(self) -> dict:
        """The ``fit_*`` keys of ``numbers.json``: ``fit_mu``, ``fit_mu_err``, ``fit_delta_mm``, ``fit_delta_err_mm`` and,
        for a value the tracks do not determine (None), ``fit_mu_undetermined`` / ``fit_delta_mm_undetermined``: the reason."""
        out = {"fit_mu": self.mu, "fit_mu_err": self.mu_err, "fit_delta_mm": self.delta_mm, "fit_delta_err_mm": self.delta_err_mm}
        if self.mu_undetermined:
            out["fit_mu_undetermined"] = self.mu_undetermined
        if self.delta_undetermined:
            out["fit_delta_mm_undetermined"] = self.delta_undetermined
        return out


@dataclass
class ComparisonResult:
    """An experiment against the continuum models and the DEM (``compare.json``).

    Attributes
    ----------
    theta_M_deg, froude, H_median_mm : float or None
        Of the experiment's master curve (None without one).
    gap_model : float or None
        RMS gap of h/H between the master curve and the μ(I) perpendicular model.
    gap_dem : float or None
        RMS gap of h/H to the bundled DEM run with a layer nearest in Froude number.
    curve_gaps : dict
        Every compared curve's gap under its figure label (display only).
    gap_y_minus_mm, gap_y_plus_mm, gap_y_max_mm, gap_H_max_mm : float or None
        RMS differences of the edge tracks and H_max against the rotating-bulldozer model, mm.
    """

    theta_M_deg: float | None = None
    froude: float | None = None
    H_median_mm: float | None = None
    gap_model: float | None = None
    gap_dem: float | None = None
    curve_gaps: dict = field(default_factory=dict)
    gap_y_minus_mm: float | None = None
    gap_y_plus_mm: float | None = None
    gap_y_max_mm: float | None = None
    gap_H_max_mm: float | None = None
    has_master: bool = False
    has_lateral: bool = False

    _TRACKS = ("y_minus", "y_plus", "y_max", "H_max")

    def to_json(self) -> dict:
        """The ``compare.json`` mapping (non-finite numbers as null)."""
        out: dict = {}
        if self.has_master:
            out["master"] = {"theta_M_deg": self.theta_M_deg, "froude": self.froude, "H_median_mm": self.H_median_mm,
                             "gap_model": self.gap_model, "gap_dem": self.gap_dem, "rms_gap_h_over_H": dict(self.curve_gaps)}
        if self.has_lateral:
            out["lateral"] = {f"{t}_rms_mm": getattr(self, f"gap_{t}_mm") for t in self._TRACKS}
        return json_ready(out)

    @classmethod
    def from_json(cls, d: dict) -> ComparisonResult:
        """Back from :meth:`to_json`'s mapping."""
        m, lat = d.get("master"), d.get("lateral")
        out = cls(has_master=m is not None, has_lateral=lat is not None)
        if m is not None:
            out.theta_M_deg, out.froude, out.H_median_mm = m.get("theta_M_deg"), m.get("froude"), m.get("H_median_mm")
            out.gap_model, out.gap_dem = m.get("gap_model"), m.get("gap_dem")
            out.curve_gaps = dict(m.get("rms_gap_h_over_H", {}))
        for t in cls._TRACKS:
            setattr(out, f"gap_{t}_mm", (lat or {}).get(f"{t}_rms_mm"))
        return out


@dataclass
class ExperimentNumbers:
    """Everything ``numbers.json`` and ``summary.md`` report about one experiment."""

    calibration: CalibrationNumbers = field(default_factory=CalibrationNumbers)
    scales: Scales = field(default_factory=Scales)
    master: MasterNumbers | None = None
    lateral: LateralNumbers | None = None
    fit: FitNumbers | None = None
    comparison: ComparisonResult | None = None

    def as_dict(self) -> dict:
        """Flat ``{name: value}`` (the keys of ``numbers.json`` and the campaign table); None left out."""
        out = {**_present(self.calibration), **_present(self.scales)}
        if self.master is not None:
            out.update(_present(self.master))
        if self.lateral is not None:
            out.update(_present(self.lateral))
        if self.fit is not None:
            out.update(self.fit.as_dict())
        c = self.comparison
        if c is not None:
            for name in ("gap_model", "gap_dem", "gap_y_plus_mm", "gap_H_max_mm"):
                if getattr(c, name) is not None:
                    out[name] = getattr(c, name)
        return out
