"""The report of one experiment: ``summary.md`` and ``numbers.json``, written from what the steps measured.

:func:`write_summary` lays the key numbers (with their uncertainties), the
comparisons, the models' parameters and the figures out in Markdown;
:func:`write_numbers` writes the same numbers for scripts.  Nothing here
computes: the numbers come from :mod:`profilometry.app.results` and the files the steps wrote.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from models.perpendicular import FRONT_BAND
from profilometry.app.results import ComparisonResult, ExperimentNumbers
from profilometry.core.files import atomic_path, software_string, write_json
from profilometry.io.experiment import Experiment
from profilometry.io.lateral import read_lateral
from profilometry.io.surface import read_surface

__all__ = ["write_summary", "write_numbers", "model_section", "surface_summary", "figure17_lines", "compared_curves_lines", "fmt",
           "SUMMARY_ROWS", "MODEL_ROWS", "FIGURE17_FILE"]


#: The run's figure 17 (the paper's number: the rotating model from three initial shapes against the edge tracks).
FIGURE17_FILE = "figure17_three_shapes.png"


def fmt(v, spec=".3g") -> str:
    """A number of a report: ``format(v, spec)``, a dash for None or NaN, ``str`` for the rest."""
    if v is None:
        return "—"
    if isinstance(v, float):
        return "—" if not np.isfinite(v) else format(v, spec)
    return str(v)


#: The rows of summary.md: (label, field of ExperimentNumbers.as_dict(), format, field of its uncertainty)
SUMMARY_ROWS = [
    ("θ_M (deg)", "theta_M_deg", ".2f", "theta_M_deg_std"), ("s_tip = x_tip/H", "s_tip", ".3g", "s_tip_std"),
    ("slope at the blade", "slope_blade", ".3g", "slope_blade_std"), ("slope at the front", "slope_front", ".3g", "slope_front_std"),
    ("H at the blade, mean of the master profiles (mm)", "H_mean_mm", ".3g", "H_mean_mm_std"),
    ("Froude number", "froude", ".3g", None),
    ("profiles in the master curve", "n_profiles", ".3g", None),
    ("last complete sweep: time (s)", "lateral_time_s", ".3g", None),
    ("  y− (mm)", "lateral_y_minus_mm", ".4g", "lateral_y_minus_mm_std"), ("  y+ (mm)", "lateral_y_plus_mm", ".4g", "lateral_y_plus_mm_std"),
    ("  y_max (mm)", "lateral_y_max_mm", ".4g", "lateral_y_max_mm_std"), ("  H_max (mm)", "lateral_H_max_mm", ".3g", "lateral_H_max_mm_std"),
    ("H0 = √(2μV/y0) (mm)", "H0_mm", ".3g", "H0_mm_std"), ("t0 = μ y0/(Ω H0) (s)", "t0_scale_s", ".3g", "t0_scale_s_std"),
    ("C = μδ/H0", "C", ".3g", "C_std"),
    ("fitted μ", "fit_mu", ".3g", "fit_mu_err"), ("fitted δ (mm)", "fit_delta_mm", ".3g", "fit_delta_err_mm"),
    ("intrinsics RMS (px)", "intrinsics_rms_px", ".3g", None), ("table RMS (px)", "table_rms_px", ".3g", None),
    ("laser-sheet RMS (mm)", "laser_plane_rms_mm", ".3g", None), ("laser points", "laser_points", ".3g", None),
    ("height per pixel of line shift, median over the field (mm)", "height_mm_per_px_median", ".3g", None),
    ("mm per pixel along the line, median over the field", "along_mm_per_px_median", ".3g", None),
    ("smallest angle of the camera rays to the sheet (deg)", "ray_sheet_angle_deg_min", ".3g", None),
    ("master curve vs μ(I) model, RMS of h/H", "gap_model", ".3g", None),
    ("master curve vs DEM with the layer at the experiment's Fr, RMS of h/H", "gap_dem", ".3g", None),
    ("y+ vs rotating model, RMS (mm)", "gap_y_plus_mm", ".3g", None), ("H_max vs rotating model, RMS (mm)", "gap_H_max_mm", ".3g", None),
]


def compared_curves_lines(comparison: ComparisonResult | None) -> list[str]:
    """``summary.md``'s list of the curves the master curve was compared with, each labelled with how it was taken:
    the DEM interpolated in Fr between the runs that bracket the experiment's, or the nearest run."""
    gaps = comparison.curve_gaps if comparison is not None else {}
    if not gaps:
        return []
    theta = f" (θ_M {comparison.theta_M_deg:.2f}°)" if comparison.theta_M_deg is not None else ""
    return ["", f"The master curve{theta} against (RMS of h/H on the common s range; each DEM curve with its grains' material):"] + [
        f"- {label}: {fmt(v, '.3g')}" for label, v in gaps.items() if isinstance(v, int | float)]


def surface_summary(path: Path, mass_g: float | None) -> list[str]:
    """Lines of ``summary.md``: each sweep's volume, the mass it implies with table 1's densities, against the weighed mass."""
    surf = read_surface(path)
    m = f"{mass_g:.4g} g" if mass_g else "not given"
    lines = ["## Volume and mass check", "",
             f"Volume under the measured surface times table 1's loose–compacted densities, against the pile's mass ({m}). "
             "A partial sweep did not cross both edges of the dune: its volume is that of the part seen.", "",
             "| sweep | t (s) | V (cm³) | mass at loose–compacted density (g) | mass within | coverage |", "|---|---|---|---|---|---|"]
    for k in range(len(surf.time)):
        lo, hi = surf.mass_loose_g[k], surf.mass_compacted_g[k]
        rng = f"{lo:.4g}–{hi:.4g}" if np.isfinite(lo) and np.isfinite(hi) else "— (no table-1 material)"
        if not surf.complete[k] or not (mass_g and np.isfinite(lo)):
            within = "—"
        else:
            within = "yes" if lo <= mass_g <= hi else f"no ({100.0 * (mass_g / (0.5 * (lo + hi)) - 1.0):+.1f} % from the mid-range)"
        lines.append(f"| {k} | {fmt(float(surf.time[k]), '.1f')} | {fmt(float(surf.volume_mm3[k]) / 1000.0, '.4g')} | {rng} | {within} | "
                     f"{'complete' if surf.complete[k] else '**partial**'} |")
    return lines + [""]


def figure17_lines(par: dict | None) -> list[str]:
    """The caption of figure 17 in ``summary.md``: its parameters and where each came from."""
    if not par:
        return []
    o = par["origin"]
    return [f"Figure 17 (`{FIGURE17_FILE}`): the rotating model from three initial shapes (triangle, rearranged and "
            f"slope-limited sandpile) against the edge tracks: μ = {par['mu']:.3g}, δ = {par['delta_mm']:.3g} mm ({o['delta_mm']}), "
            f"μ_s = {par['mu_s']:.3g} ({o['mu_s']}), Ω = {par['omega_rad_s']:.3g} rad/s, y0 = {par['y0_mm']:.4g} mm, "
            f"table radius {par['table_radius_mm']:.4g} mm ({o['table_radius_mm']}).", ""]


#: The model parameters stated in summary.md: (label, key of perpendicular_model.json, unit).
MODEL_ROWS = (("b (layer depth)", "b_mm", "layer_mm", " mm"), ("μ1", "mu1_deg", "mu1_deg", "°"), ("μ2", "mu2_deg", "mu2_deg", "°"),
              ("I0", "I0", "I0", ""), ("d (grain diameter)", "d_mm", "d_mm", " mm"))


def model_section(out: Path) -> list[str]:
    """The comparison section of ``summary.md``: the models' parameters, where each came from, and what they predict."""
    lines: list[str] = []
    perp = out / "perpendicular_model.json"
    if perp.exists():
        m = json.loads(perp.read_text())
        origin = m.get("origin", {})
        lines += ["## Comparison with the models", "", "Perpendicular μ(I) model, eq. (B.10):", "",
                  "| parameter | value | from |", "|---|---|---|"]
        for label, key, okey, unit in MODEL_ROWS:
            lines.append(f"| {label} | {fmt(m.get(key), '.4g')}{unit} | {origin.get(okey, '—')} |")
        front = ("overturns: the front is vertical at h = " + fmt(m.get("front_h_mm"), ".3g") + " mm"
                 if m.get("overturned") else f"front angle {fmt(m.get('front_angle_deg'), '.3g')}° over its lowest "
                 f"{FRONT_BAND * 100:g} % of H")
        lines += ["", f"At H = {fmt(m.get('H_mm'), '.3g')} mm, |U_b| = {fmt(m.get('speed_mm_s'), '.4g')} mm/s "
                  f"(Fr = {fmt(m.get('froude'), '.3g')}, √(g b) = {fmt(m.get('sqrt_g_b_mm_s'), '.4g')} mm/s): {front}; "
                  f"front at x = {fmt(m.get('front_x_mm'), '.4g')} mm.", ""]
    lat = out / "lateral_model.h5"
    if lat.exists():
        a = read_lateral(lat).attrs
        if "table_radius_mm" in a:
            lines += [f"Rotating lateral model: table radius {fmt(float(a['table_radius_mm']), '.4g')} mm "
                      f"({a.get('table_radius_origin', '—')}); volume lost over the rim by t = "
                      f"{fmt(float(a.get('t_lost_s', math.nan)), '.3g')} s: {fmt(float(a.get('volume_lost_mm3', math.nan)), '.3g')} mm³ "
                      f"of {fmt(float(a.get('volume_mm3', math.nan)), '.3g')} mm³.", ""]
    return lines


def write_summary(out: Path, exp: Experiment, numbers: ExperimentNumbers, figures: list[str], *, mass_g: float | None = None,
                  missing=(), piv: dict | None = None, figure17: dict | None = None) -> Path:
    """``out/summary.md``: the key numbers and the figures of one experiment.

    ``mass_g``: the pile's weighed mass (the volume and mass check of the sweeps);
    ``missing``: what was not computed and why; ``piv``:
    :func:`~profilometry.analysis.piv.driver.piv_numbers`, a line of its own;
    ``figure17``: :func:`~profilometry.app.pipeline.figure17_parameters`, the caption of figure 17.
    """

    flat = numbers.as_dict()
    lines = [f"# {exp.name}", "", f"Experiment file: `{exp.path}`  ", f"Made by {software_string()}.", "",
             "| quantity | value ± 1σ (statistical, systematic) |", "|---|---|"]
    for label, key, spec, err in SUMMARY_ROWS:
        if key not in flat:
            continue
        value = fmt(flat[key], spec)
        if flat.get(key + "_undetermined"):
            value = f"undetermined ({flat[key + '_undetermined']})"
        elif err is not None and err in flat and isinstance(flat[err], float) and np.isfinite(flat[err]):
            value += f" ± {fmt(flat[err], '.2g')}"
            parts = [f"{what} {fmt(flat[err + '_' + what], '.2g')}" for what in ("stat", "sys") if err + "_" + what in flat]
            if parts:
                value += f" ({', '.join(parts)})"
        lines.append(f"| {label} | {value} |")
    lines += compared_curves_lines(numbers.comparison)
    if (out / "surface.h5").exists() and "sweep" in exp.sections:
        lines += [""] + surface_summary(out / "surface.h5", mass_g)
    if flat.get("verdict"):
        lines += ["", f"Calibration verdict (without ground truth): **{flat['verdict']}**, {flat.get('verdict_reason') or ''}"]
    if piv:
        lines += ["", f"Surface velocity (PIV, `piv.h5`): {piv['piv_pairs']} pairs, mean speed {fmt(piv['piv_mean_speed_mm_s'])} mm/s "
                      f"(median {fmt(piv['piv_median_speed_mm_s'])}) over the valid nodes, {100 * piv['piv_valid_fraction']:.0f} % of the nodes valid"]
    lines.append("")
    lines += model_section(out)
    if (out / FIGURE17_FILE).exists():
        lines += figure17_lines(figure17)
    if missing:
        lines += ["Not computed:", ""] + [f"- {m}" for m in missing] + [""]
    for f in figures:
        if (out / f).exists():
            lines += [f"![{f}]({f})", ""]
    lines.append("Files: " + ", ".join(f"`{p.name}`" for p in sorted(out.iterdir()) if p.is_file() and not p.name.startswith(".")))
    path = out / "summary.md"
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return path


def write_numbers(out: Path, name: str, parameters: dict, numbers: ExperimentNumbers, piv: dict | None = None) -> Path:
    """``out/numbers.json``: the experiment's name, its physical parameters, the key numbers and the PIV numbers, one flat object."""
    return write_json(out / "numbers.json", {"name": name, **parameters, **numbers.as_dict(), **(piv or {})})
