"""The whole chain for one experiment, and campaigns of many.

:func:`run_experiment` takes an :class:`~profilometry.io.experiment.Experiment`
and writes, in its output folder, every file of docs/spec.md §§3-6 plus
figures and ``summary.md``::

    rig.json                 calibration (or a copy of the given rig)
    profiles.h5              heights at the fixed laser position          [video]
    master.h5, master.png    master curve with std band and theta_M
    depth_series.png         H(y0, t): rapid adjustment then slow spreading
    sweep_profiles.h5        heights along the traverse sweeps            [sweep]
    lateral.h5, lateral.png  lateral profiles H(y, t) and edge tracks
    surface.h5, surface.png  the surface h(x, y) per sweep, its volume and the mass check   [sweep]
    perpendicular_model.csv  the mu(I) perpendicular profile at the experiment's Froude number
    perpendicular_model.json its b, mu1, mu2, I0 (and where each came from), its front
    lateral_model.h5         the rotating-bulldozer model with the experiment's parameters
    figure17_three_shapes.png  the paper's figure 17 for this experiment: the rotating model from three initial
                             shapes against its edge tracks (with the table's rim)      [sweep]
    compare.json, compare_master.png, compare_lateral.png
    summary.md               the figures and a table of the key numbers

Each step records a fingerprint of its inputs (:mod:`profilometry.app.steps`):
re-running skips the steps whose inputs did not change.  :func:`run_many` runs
several experiments in parallel processes (or on a Dask cluster) and writes a
campaign table.

A library function that rejects a value from ``experiment.toml`` raises a
:class:`~profilometry.core.errors.ParameterError` under its own parameter's
name; each step calls it inside :meth:`Experiment.reworded
<profilometry.io.experiment.Experiment.reworded>`, which names the file, the
key and the value instead (``experiment.toml: [video] dx_mm = 400: ...``).
Progress goes to this module's logger; the key numbers are typed
(:mod:`profilometry.app.results`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import multiprocessing as mp
import traceback
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from calibration.boards import parse_board
from calibration.driver import calibrate, expand_paths
from models.figures import FIGURE17, figure_three_shapes
from models.fit import fit_rotating
from models.lateral import rotating_model_for_experiment
from models.perpendicular import perpendicular_profile_for, perpendicular_summary
from models.rheology import model_parameters
from profilometry.analysis.compare import dem_curves, lateral_gaps, master_gaps
from profilometry.analysis.lateral import lateral_profiles
from profilometry.analysis.master import depth_series, master_curve
from profilometry.analysis.piv.driver import compute_piv, piv_numbers
from profilometry.analysis.surface import surface_from_profiles
from profilometry.app.piv_cli import save_piv_figure
from profilometry.app.report import FIGURE17_FILE, write_numbers, write_summary
from profilometry.app.results import (
    CalibrationNumbers,
    ComparisonResult,
    ExperimentNumbers,
    FitNumbers,
    LateralNumbers,
    MasterNumbers,
    Scales,
)
from profilometry.app.steps import StepCache, fingerprint
from profilometry.core.errors import ConfigError, InputError, ParameterError, reword
from profilometry.core.files import atomic_path, output_lock, refuse_collisions, write_json
from profilometry.core.materials import get_material
from profilometry.core.scales import experiment_scales
from profilometry.core.types import LateralSet
from profilometry.extract.driver import extract
from profilometry.extract.line import METHODS
from profilometry.io.dem import load_bundled
from profilometry.io.experiment import Experiment, load_experiment
from profilometry.io.h5 import file_sha256, recording_provenance
from profilometry.io.lateral import read_lateral, write_lateral
from profilometry.io.master import read_master, write_master
from profilometry.io.piv import read_piv
from profilometry.io.profiles import read_profiles
from profilometry.io.rig import load_rig, save_rig
from profilometry.io.surface import write_surface
from profilometry.io.tables import read_table
from profilometry.plots.compare import plot_lateral_comparison, plot_master_comparison
from profilometry.plots.figures import plot_depth_series, plot_edge_tracks, plot_lateral, plot_master_curve, plot_master_curves
from profilometry.plots.surface import plot_surface

__all__ = ["run_experiment", "run_many", "ExperimentResult", "expand_experiment_paths", "compare_files", "write_campaign"]

logger = logging.getLogger(__name__)


@dataclass
class ExperimentResult:
    """What one run produced: its folder, its key numbers, and an error if it failed."""

    name: str
    out_dir: Path
    numbers: ExperimentNumbers | None = None
    files: dict = field(default_factory=dict)
    skipped: list = field(default_factory=list)
    missing: list = field(default_factory=list)
    error: str | None = None

    def flat_numbers(self) -> dict:
        """``{name: value}`` of the key numbers (empty for a failed run)."""
        return self.numbers.as_dict() if self.numbers is not None else {}


class _Run:
    """State shared by the steps of one experiment run."""

    def __init__(self, exp: Experiment, out_dir: Path, *, quiet: bool, force: bool):
        self.exp = exp
        self.out = out_dir
        self.quiet = quiet  # progress bars off
        self.force = force
        self.cache = StepCache(out_dir)
        self.result = ExperimentResult(exp.name, out_dir)

    def step(self, name: str, params: dict, inputs: list, outputs: list, fn) -> bool:
        """Run ``fn()`` unless its fingerprint is unchanged; returns True if it ran."""
        fp = fingerprint(params, inputs)
        if not self.force and self.cache.fresh(name, fp, outputs):
            self.result.skipped.append(name)
            logger.info("[%s] %s: up to date", self.exp.name, name)
            return False
        logger.info("[%s] %s ...", self.exp.name, name)
        self.cache.forget(name)
        fn()
        self.cache.done(name, fp, outputs)  # only once its outputs read back
        return True


@contextlib.contextmanager
def data_from(path, *params: str) -> Iterator[None]:
    """Re-word a :class:`ParameterError` about data (``ps``: the profile set) to the file the data came from."""
    try:
        yield
    except ParameterError as exc:
        raise reword(exc, {p: str(path) for p in params}) from None


#: Files and folders a run writes in its output folder (besides figures of the calibration in ``calibration/``).
RUN_OUTPUTS = ("rig.json", "profiles.h5", "profiles.h5.partial", "master.h5", "master.png", "depth_series.png",
               "sweep_profiles.h5", "sweep_profiles.h5.partial", "lateral.h5", "lateral.png", "edge_tracks.png",
               "surface.h5", "surface.png", "perpendicular_model.csv", "perpendicular_model.json", "lateral_model.h5", "fit.json",
               FIGURE17_FILE,
               "compare.json", "compare_master.png",
               "compare_lateral.png", "piv.h5", "piv.png", "numbers.json", "summary.md", ".steps.json")


def experiment_inputs(exp: Experiment) -> list[tuple[str, str]]:
    """``([section] key, path)`` of every file, folder or glob an experiment reads (its own file first)."""
    out = [("experiment file", str(exp.path))]
    keys = {"calibration": ("rig", "intrinsics", "table", "laser_on", "laser_off", "reference", "reference_off"),
            "video": ("source", "reference", "traverse"), "sweep": ("source", "reference", "traverse"), "piv": ("source",)}
    for sec, names in keys.items():
        for k in names:
            v = exp.get(sec, k)
            if v:
                out.append((f"[{sec}] {k}", str(v)))
    return out


def check_choices(exp: Experiment) -> None:
    """Keys whose choices the algorithms define (the file layer cannot know them): checked before any step runs."""
    method = exp.get("analysis", "method")
    if method is not None and method not in METHODS:
        raise ConfigError(f"{exp.describe('analysis', 'method')}: must be one of {', '.join(METHODS)}")
    model_parameters_of(exp)  # a mu(I) law that mixes a given angle with a default it contradicts


def check_run_paths(exp: Experiment, out: Path) -> None:
    """Refuse an output folder whose outputs would overwrite, or be written into, an input of the experiment.

    Raises :class:`ParameterError` under ``out_dir`` (the command line's ``--out``).
    """
    inputs = experiment_inputs(exp)
    files = [(name, out / name) for name in RUN_OUTPUTS]
    refuse_collisions(inputs, files, output_folders=[("out_dir", out), ("out_dir", out / "calibration")], param="out_dir")


def _material(exp: Experiment):

    name = exp.get("experiment", "material")
    return get_material(name) if name else None


def experiment_parameters(exp: Experiment) -> dict:
    """Physical parameters of an experiment: table-1 values overridden by the TOML."""
    mat = _material(exp)
    e = exp.sections.get("experiment", {})
    p = {
        "material": e.get("material", ""),
        "mass_g": e.get("mass_g"),
        "r0_mm": e.get("r0_mm"),
        "omega_rad_s": e.get("omega_rad_s"),
        "delta_mm": e.get("delta_mm", 0.0),
        "y0_mm": e.get("y0_mm", e.get("r0_mm")),
        "mu": e.get("mu", mat.mu_M if mat else None),
        "rho_g_cm3": e.get("rho_g_cm3", mat.rho_g_cm3 if mat else None),
        "d_mm": e.get("d_mm", getattr(mat, "d_mm", None) if mat else None),
    }
    sc = experiment_scales(mass_g=p["mass_g"], y0_mm=p["y0_mm"], material=mat, mu=e.get("mu"), rho_g_cm3=e.get("rho_g_cm3"),
                           omega_rad_s=p["omega_rad_s"], delta_mm=p["delta_mm"] or 0.0)
    p["volume_mm3"] = sc.get("volume_mm3")
    if "H0_mm" in sc:
        p["H0_mm"], p["C"], p["t0_scale_s"] = sc["H0_mm"], sc["C"], sc.get("t0_s")
    if "H0_mm_std" in sc:
        for part in ("_std", "_std_sys"):
            p["H0_mm" + part], p["C" + part], p["t0_scale_s" + part] = sc["H0_mm" + part], sc["C" + part], sc.get("t0_s" + part)
    return p


# ----------------------------------------------------------------------------------------------
# steps
def _step_rig(run: _Run) -> Path:
    cal = run.exp.sections.get("calibration", {})
    rig_path = run.out / "rig.json"
    if "rig" in cal:
        src = Path(cal["rig"])

        def copy():

            save_rig(load_rig(src), rig_path)

        run.step("rig", {"rig": str(src)}, [src], [rig_path], copy)
        return rig_path

    with run.exp.reworded("calibrate"):
        # a chessboard or a ChArUco board ("charuco:9x6[:DICT]", marker_mm): the same parser as calibrate --board
        board = parse_board(cal.get("board", "9x6"), cal.get("square_mm", 25.0), cal.get("marker_mm"))
    params = {k: cal.get(k) for k in ("board", "square_mm", "marker_mm", "origin_mm", "yaw_deg", "laser_colour")}
    if "corner0" in cal:  # only when given: an earlier run's fingerprint stays valid
        params["corner0"] = cal["corner0"]
    inputs = [cal["intrinsics"], cal["table"], cal["laser_on"]] + [cal[k] for k in ("laser_off", "reference", "reference_off") if k in cal]

    def do():
        with run.exp.reworded("calibrate"):
            rep = calibrate(
                board=board,
                intrinsics=expand_paths(cal["intrinsics"], "intrinsics"),
                table=cal["table"],
                origin_xy=tuple(cal["origin_mm"]),
                yaw_deg=cal.get("yaw_deg", 0.0),
                laser_on=expand_paths(cal["laser_on"], "laser_on"),
                laser_off=expand_paths(cal["laser_off"], "laser_off") if "laser_off" in cal else None,
                laser_colour=cal.get("laser_colour", "red"),
                reference=cal.get("reference"),
                reference_off=cal.get("reference_off"),
                figures=run.out / "calibration",
                quiet=run.quiet,
                corner0=cal.get("corner0"),
            )
        save_rig(rep.rig, rig_path)

    run.step("calibrate", params, inputs, [rig_path], do)
    return rig_path


def _step_extract(run: _Run, section: str, rig_path: Path, output: Path) -> Path:

    sec = run.exp.sections[section]
    e = run.exp.sections.get("experiment", {})
    meta = {k: v for k, v in e.items() if isinstance(v, (int, float, str))}
    # the options this experiment gives (io.experiment.STEP_KEYS); extract's own defaults for the rest
    kw = run.exp.step_values("extract", source=section)
    kw.pop("source")
    if "x_range" in kw:
        kw["x_range"] = tuple(kw["x_range"])
    inputs = [sec["source"], rig_path] + [p for p in (sec.get("reference"), sec.get("traverse")) if p]

    def do():
        with run.exp.reworded("extract", source=section):
            extract(sec["source"], rig_path, output, meta=meta, quiet=run.quiet, **kw)

    run.step(f"extract-{section}", {**kw, "meta": meta, "source": sec["source"]}, inputs, [output], do)
    times = read_profiles(output).time
    if not (times >= 0).any():
        # t = 0 (contact) after the last frame: nothing of the experiment was filmed
        last = float(times[-1]) + float(kw.get("t0", 0.0)) if len(times) else math.nan
        with run.exp.reworded("extract", source=section):
            raise ParameterError("t0", f"leaves no frame at t >= 0: the last frame of {Path(sec['source']).name} is at {last:g} s")
    return output


def _step_master(run: _Run, profiles: Path) -> Path:

    an = run.exp.sections.get("analysis", {})
    params = {k: an.get(k) for k in ("master_start_s", "master_count", "master_every_s")}
    out = run.out / "master.h5"
    figs = [run.out / "master.png", run.out / "depth_series.png"]

    def do():
        ps = read_profiles(profiles)
        with run.exp.reworded("master-curve"), data_from(profiles, "ps"):
            mc = master_curve(ps, start=params["master_start_s"], count=params["master_count"], every=params["master_every_s"],
                              layer_mm=model_parameters_of(run.exp).b_mm)
        mc.attrs["source"] = str(profiles)
        write_master(out, mc)
        title = f"{run.exp.name}: θ_M = {mc.theta_M_deg:.2f}°"
        plot_master_curve(mc, figs[0], title=title)
        with data_from(profiles, "ps"):
            series = depth_series(ps)
        plot_depth_series(series, figs[1], title=f"{run.exp.name}: depth at the blade H(y0, t)")

    run.step("master-curve", params, [profiles], [out] + figs, do)
    return out


def _step_lateral(run: _Run, sweep_profiles: Path, master: Path | None) -> Path:

    an = run.exp.sections.get("analysis", {})
    p = experiment_parameters(run.exp)
    edge = an.get("edge_mm", 1.0)
    out = run.out / "lateral.h5"
    figs = [run.out / "lateral.png", run.out / "edge_tracks.png"]

    def do():
        mu = p.get("mu")
        if master is not None and master.exists():

            th = read_master(master).theta_M_deg
            if np.isfinite(th):
                mu = math.tan(math.radians(th))
        sweeps = read_profiles(sweep_profiles)
        with run.exp.reworded("lateral"), data_from(sweep_profiles, "ps"):
            lat = lateral_profiles(sweeps, edge_mm=edge, mu=mu, y0=p.get("y0_mm"))
        lat.attrs["source"] = str(sweep_profiles)
        write_lateral(out, lat)
        plot_lateral(lat, figs[0], title=f"{run.exp.name}: lateral profiles H(y, t)")
        plot_edge_tracks([lat], figs[1], labels=[run.exp.name])

    run.step("lateral", {"edge_mm": edge, "p": p}, [sweep_profiles] + ([master] if master else []), [out] + figs, do)
    return out


def model_parameters_of(exp: Experiment):
    """b, the mu(I) law, d and the table radius of the models (:func:`models.rheology.model_parameters`).

    Each value comes from ``experiment.toml`` when it gives one (its origin then
    names the key as written), else from the documented defaults of
    :mod:`models.rheology` for the experiment's material.
    """
    e, an = exp.sections.get("experiment", {}), exp.sections.get("analysis", {})
    keys = {"layer_mm": ("experiment", e), "table_radius_mm": ("experiment", e), "d_mm": ("experiment", e),
            "mu1_deg": ("analysis", an), "mu2_deg": ("analysis", an), "I0": ("analysis", an)}
    given = {k: body.get(k) for k, (_, body) in keys.items()}
    origin = {k: exp.describe(sec, k) for k, (sec, body) in keys.items() if k in body}
    mp = model_parameters(material=e.get("material") or None, given_by=origin, **given)
    if mp.mu2_deg < mp.mu1_deg:  # one of them given, the other the material's default
        key = "mu1_deg" if "mu1_deg" in an else "mu2_deg"
        other = "mu2_deg" if key == "mu1_deg" else "mu1_deg"
        raise ConfigError(f"{exp.describe('analysis', key)}: needs mu2_deg >= mu1_deg, and {other} = {getattr(mp, other):g} "
                          f"is the default ({mp.origin[other]}): give [analysis] {other} too")
    return mp


def _step_surface(run: _Run, sweep_profiles: Path) -> Path:
    """The surface h(x, y) of each sweep, its volume and the mass check (``surface.h5``, ``surface.png``)."""
    edge = run.exp.sections.get("analysis", {}).get("edge_mm", 1.0)
    out = run.out / "surface.h5"
    fig = run.out / "surface.png"

    def do():
        sweeps = read_profiles(sweep_profiles)
        with run.exp.reworded("lateral"), data_from(sweep_profiles, "ps"):
            surf = surface_from_profiles(sweeps, edge_mm=edge)
        surf.attrs["source"] = str(sweep_profiles)
        write_surface(out, surf)
        plot_surface(surf, fig, title=f"{run.exp.name}: surface h(x, y) of the traverse sweeps")

    run.step("surface", {"edge_mm": edge}, [sweep_profiles], [out, fig], do)
    return out


def _model_defaults(run: _Run) -> dict:
    """The perpendicular model's keyword arguments (mu(I), d, b) for this experiment."""
    return model_parameters_of(run.exp).perpendicular_kwargs()


class _ModelSkipped(Exception):
    """A model that cannot be computed for values the experiment derives (not a key of its file): skipped, with a warning."""


@contextlib.contextmanager
def _model_values(run: _Run, step: str, what: str) -> Iterator[None]:
    """Name a rejected value by its key (exit 2); a derived one skips the model (:class:`_ModelSkipped`)."""
    try:
        with run.exp.reworded(step):
            yield
    except ParameterError as exc:
        if exc.where is not None and exc.where != exc.param:
            raise  # a value of experiment.toml: the user's to fix
        raise _ModelSkipped(f"no {what}: {exc}") from None


def _skip(run: _Run, what: str) -> None:
    logger.warning("[%s] %s", run.exp.name, what)
    run.result.missing.append(what)


def _step_models(run: _Run, master: Path | None, lateral: Path | None) -> dict:
    """The perpendicular mu(I) profile at the experiment's H and speed; the rotating model.

    A model that cannot be computed from what the experiment measured (a depth or
    a time out of the model's range) is left out with a warning (and a line in
    ``summary.md``); a value of ``experiment.toml`` it rejects is an error naming the key.
    """

    p = experiment_parameters(run.exp)
    out = {}
    if master is not None:

        perp_csv = run.out / "perpendicular_model.csv"
        perp_json = run.out / "perpendicular_model.json"
        mp = model_parameters_of(run.exp)
        md = mp.perpendicular_kwargs()

        def do_perp():

            mc = read_master(master)
            H = float(np.nanmedian(mc.H)) if np.isfinite(mc.H).any() else math.nan
            y = float(np.nanmedian(mc.y)) if np.isfinite(mc.y).any() else (p.get("y0_mm") or 0.0)
            speed = (p.get("omega_rad_s") or 0.0) * y
            with _model_values(run, "model-perpendicular", "perpendicular model"):
                x, h = perpendicular_profile_for(H_mm=H, speed_mm_s=speed, allow_overturn=True, **md)
            with atomic_path(perp_csv) as tmp:
                np.savetxt(tmp, np.column_stack([x, h]), delimiter=",", header="x_mm,h_mm", comments="", fmt="%.6g")
            write_json(perp_json, perpendicular_summary(x, h, H_mm=H, speed_mm_s=speed, y_mm=y, parameters=mp))

        try:
            run.step("model-perpendicular", {**md, "p": p}, [master], [perp_csv, perp_json], do_perp)
            out["perpendicular"] = perp_csv
            out["perpendicular_json"] = perp_json
        except _ModelSkipped as exc:
            _skip(run, str(exc))
    if lateral is not None and p.get("volume_mm3") and p.get("omega_rad_s") and p.get("y0_mm"):

        lat_model = run.out / "lateral_model.h5"
        fit_json = run.out / "fit.json"
        lat0 = read_lateral(lateral)
        t_end = float(np.nanmax(lat0.time)) * 1.05 if np.isfinite(lat0.time).any() else 60.0
        mu0 = lat0.attrs.get("mu", p["mu"])
        if not t_end > 0 or mu0 is None:
            _skip(run, "no lateral model: " + ("no sweep after t = 0" if mu0 is not None else "no mu (give [experiment] mu or material)"))
            return out

        rim = model_parameters_of(run.exp)

        def do_lat():

            lat = read_lateral(lateral)
            mu = lat.attrs.get("mu", p["mu"])
            with _model_values(run, "model-lateral", "lateral model"):
                model = rotating_model_for_experiment(
                    mu=float(mu), omega_rad_s=p["omega_rad_s"], delta_mm=p.get("delta_mm") or 0.0,
                    volume_mm3=p["volume_mm3"], y0_mm=p["y0_mm"], t_end_s=t_end, n_snapshots=41,
                    edge_mm=float(lat.attrs.get("edge_mm", 1.0)), table_radius_mm=rim.table_radius_mm,
                )
            model.attrs["table_radius_origin"] = rim.origin["table_radius_mm"]
            write_lateral(lat_model, model)
            fit = {}
            try:
                # an edge is known to about half the traverse's step between frames
                dy = float(np.median(np.diff(lat.y))) if len(lat.y) > 1 else 0.0
                f = fit_rotating(lat, omega_rad_s=p["omega_rad_s"], volume_mm3=p["volume_mm3"], y0_mm=p["y0_mm"],
                                 mu_start=float(mu), delta_start_mm=max(p.get("delta_mm") or 5.0, 1.0),
                                 sigma_y_mm=max(2.0, 0.5 * dy), table_radius_mm=rim.table_radius_mm)
                fit = f.as_dict()  # a value the tracks do not determine is null, with the reason
            except (InputError, ValueError, RuntimeError) as exc:
                fit = {"error": str(exc)}
            write_json(fit_json, fit)

        try:
            run.step("model-lateral", {"p": p, "table_radius_mm": rim.table_radius_mm}, [lateral], [lat_model, fit_json], do_lat)
            out["lateral_model"] = lat_model
            out["fit"] = fit_json
        except _ModelSkipped as exc:
            _skip(run, str(exc))
    return out


def figure17_parameters(exp: Experiment, lateral: LateralSet) -> dict | None:
    """The rotating model's parameters of an experiment's figure 17 and where each came from (None: not enough to run it).

    mu: the lateral tracks' (tan theta_M); delta: ``[experiment] delta_mm`` when
    given and positive, else the paper's 2 cm (its figure 17); the initial cone's
    slope mu_s: tan theta_stop of the material (table 1; the paper takes 33 deg
    for aquarium sand, theta_stop 33.7 deg), else mu; Omega, y0 and V = m / rho as for
    the lateral model; the table radius of :func:`model_parameters_of`; from t = 0
    to the last sweep (snapshots every twelfth of it).
    """
    p = experiment_parameters(exp)
    mu = lateral.attrs.get("mu", p.get("mu"))
    t_last = float(np.nanmax(lateral.time)) if np.isfinite(lateral.time).any() else math.nan
    if not (p.get("volume_mm3") and p.get("omega_rad_s") and p.get("y0_mm") and mu and t_last > 0):
        return None
    mat = _material(exp)
    given_delta = p.get("delta_mm") or 0.0
    rim = model_parameters_of(exp)
    return {
        "mu": float(mu), "omega_rad_s": float(p["omega_rad_s"]), "y0_mm": float(p["y0_mm"]), "volume_mm3": float(p["volume_mm3"]),
        "delta_mm": float(given_delta) if given_delta > 0 else float(FIGURE17["delta_mm"]),
        "mu_s": math.tan(math.radians(mat.theta_stop_deg)) if mat is not None else float(mu),
        "table_radius_mm": rim.table_radius_mm, "t_end_s": t_last * 1.05, "every_s": t_last * 1.05 / 12.0,
        "origin": {"delta_mm": "[experiment] delta_mm" if given_delta > 0 else "the paper's 2 cm (its figure 17; no [experiment] delta_mm)",
                   "mu_s": f"tan θ_stop of {mat.key} (table 1)" if mat is not None else "μ (no material)",
                   "table_radius_mm": rim.origin["table_radius_mm"]},
    }


def _step_figure17(run: _Run, lateral: Path) -> dict | None:
    """Figure 17 of the run: the rotating model from the three initial shapes against the experiment's edge tracks."""
    lat = read_lateral(lateral)
    par = figure17_parameters(run.exp, lat)
    if par is None:
        _skip(run, "no figure 17: it needs the mass, Omega, y0 and mu of the experiment, and a sweep after t = 0")
        return None
    out = run.out / FIGURE17_FILE
    kw = {k: v for k, v in par.items() if k not in ("origin", "volume_mm3")}

    def do():
        with _model_values(run, "figure-17", "figure 17"):
            figure_three_shapes(out, volume_mm3=par["volume_mm3"], measured=lat,
                                edge_mm=float(lat.attrs.get("edge_mm", 1.0)), **kw)

    try:
        run.step("figure-17", {k: v for k, v in par.items() if k != "origin"}, [lateral], [out], do)
    except _ModelSkipped as exc:
        _skip(run, str(exc))
        return None
    return par


def _step_piv(run: _Run, rig_path: Path, profiles: Path | None) -> Path:
    """Surface velocity by PIV (``[piv]``): ``piv.h5`` and ``piv.png`` from the PIV source, default the video.

    The options are those of ``profilometry piv`` (:data:`~profilometry.io.experiment.STEP_KEYS`);
    the surface heights come from the run's ``profiles.h5`` when there is one (z = 0 without).
    A source other than the video keeps its own ``[piv]`` fps and t0_s ([experiment]'s otherwise).
    """
    own = "source" in run.exp.sections["piv"]
    section = "piv" if own else "video"
    kw = run.exp.step_values("piv", source=section)
    source = kw.pop("source")
    for k in ("x_range", "y_range"):
        if k in kw:
            kw[k] = tuple(kw[k])
    out, png = run.out / "piv.h5", run.out / "piv.png"

    def do():
        with run.exp.reworded("piv", source=section):
            res = compute_piv(source, rig_path, profiles=profiles, out=out, quiet=run.quiet,
                              command=f"profilometry run {run.exp.path} ([piv])", **kw)
        save_piv_figure(res, png)

    inputs = [source, rig_path] + ([profiles] if profiles is not None else [])
    run.step("piv", {**kw, "source": source, "profiles": str(profiles)}, inputs, [out, png], do)
    return out


MODEL_LABEL = "μ(I) model"


def compare_files(*, master: Path | None, perpendicular_csv: Path | None = None, lateral: Path | None = None,
                  lateral_model: Path | None = None, with_dem: bool = True, out_dir: Path, name: str = "") -> ComparisonResult:
    """Compare an experiment's master curve and lateral tracks with models and DEM.

    Writes ``compare_master.png`` (and ``compare_lateral.png``) in ``out_dir``
    and returns the gaps: RMS differences of h/H on the common s range and of
    the edge tracks and H_max in mm.
    """

    result = ComparisonResult()
    if master is not None:

        mc = read_master(master)
        H = float(np.nanmedian(mc.H))
        fr = float(mc.attrs.get("froude", np.nan))
        model = None
        if perpendicular_csv is not None and Path(perpendicular_csv).exists():
            xh = read_table(perpendicular_csv, ("x_mm", "h_mm"), what="perpendicular model")
            Hm = float(xh[0, 1])  # the model's own depth at the blade
            if not Hm > 0:
                raise InputError(f"{perpendicular_csv}: the first row's h_mm (the depth at the blade) must be positive, got {Hm:g}")
            model = (xh[:, 0] / Hm, xh[:, 1] / Hm)
        dem = dem_curves(load_bundled(), froude=fr) if with_dem else []
        curves = ({MODEL_LABEL: model} if model is not None else {}) | {c.label: (c.s, c.h_over_H) for c in dem}
        gaps = master_gaps(mc.s, mc.mean, curves)
        result.has_master = True
        result.theta_M_deg, result.froude, result.H_median_mm = mc.theta_M_deg, fr, H
        result.curve_gaps = gaps
        result.gap_model = gaps[MODEL_LABEL] if model is not None else None
        result.gap_dem = next((gaps[c.label] for c in dem if c.nearest), None)
        material = mc.attrs.get("material") or "material not given"  # the DEM's is in its curves' labels
        plot_master_comparison(out_dir / "compare_master.png", mc.s, mc.mean, mc.std, curves, theta_M_deg=mc.theta_M_deg,
                               title=f"{name} ({material}, θ_M {mc.theta_M_deg:.1f}°): master curve against the μ(I) model and DEM")
    if lateral is not None and lateral_model is not None and Path(lateral_model).exists():

        exp_l, mod_l = read_lateral(lateral), read_lateral(lateral_model)
        gaps = lateral_gaps(exp_l, mod_l)
        result.has_lateral = True
        result.gap_y_minus_mm, result.gap_y_plus_mm = gaps.get("y_minus_rms_mm"), gaps.get("y_plus_rms_mm")
        result.gap_y_max_mm, result.gap_H_max_mm = gaps.get("y_max_rms_mm"), gaps.get("H_max_rms_mm")
        plot_lateral_comparison(out_dir / "compare_lateral.png", exp_l, mod_l, title=f"{name}: edge tracks against the rotating-bulldozer model")
    return result


def _scales(p: dict) -> Scales:
    return Scales(**{k: p.get(k) for k in ("H0_mm", "t0_scale_s", "C", "H0_mm_std", "t0_scale_s_std", "C_std",
                                            "H0_mm_std_sys", "t0_scale_s_std_sys", "C_std_sys")})


def run_experiment(experiment, *, out_dir=None, quiet: bool = False, force: bool = False, with_dem: bool = True) -> ExperimentResult:
    """Run the whole chain for one experiment.

    Parameters
    ----------
    experiment : Experiment or path
        The experiment (or its ``experiment.toml``).
    out_dir : path, optional
        Output folder (default ``results/<name>`` beside the TOML file).
    quiet : bool
        No progress bars (the steps are logged on this module's logger).
    force : bool
        Re-run every step even if its inputs did not change.
    with_dem : bool
        Compare with the bundled DEM predictions.

    Returns
    -------
    ExperimentResult
        The key numbers (also in ``summary.md`` and ``numbers.json``).
    """
    exp = experiment if isinstance(experiment, Experiment) else load_experiment(experiment)
    out = Path(out_dir) if out_dir is not None else exp.path.parent / "results" / exp.name
    if out.exists() and not out.is_dir():
        raise ParameterError("out_dir", f"{out} exists and is not a folder")
    check_run_paths(exp, out)
    check_choices(exp)
    # one run at a time in a folder: a second one exits naming the first one's pid
    exp_sha = file_sha256(exp.path) if exp.path.is_file() else None
    with output_lock(out), recording_provenance(experiment=exp.path, experiment_sha256=exp_sha):
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ParameterError("out_dir", f"cannot create {out} ({exc.strerror or exc})") from None
        return _run_experiment(exp, out, quiet=quiet, force=force, with_dem=with_dem)


def _run_experiment(exp: Experiment, out: Path, *, quiet: bool, force: bool, with_dem: bool) -> ExperimentResult:
    run = _Run(exp, out, quiet=quiet, force=force)
    rig_path = _step_rig(run)

    numbers = ExperimentNumbers(calibration=CalibrationNumbers.from_quality(load_rig(rig_path).quality),
                                scales=_scales(experiment_parameters(exp)))
    master = lateral = profiles = None
    if "video" in exp.sections:
        profiles = _step_extract(run, "video", rig_path, out / "profiles.h5")
        master = _step_master(run, profiles)

        numbers.master = MasterNumbers.from_master(read_master(master))
    if "sweep" in exp.sections:
        sweep = _step_extract(run, "sweep", rig_path, out / "sweep_profiles.h5")
        lateral = _step_lateral(run, sweep, master)
        _step_surface(run, sweep)

        lat = read_lateral(lateral)
        la = lat.attrs
        numbers.lateral = LateralNumbers.from_lateral(lat)
        numbers.scales = numbers.scales.updated(H0_mm=la.get("H0_mm"), t0_scale_s=la.get("t0_s"), C=la.get("C"),
                                                H0_mm_std=la.get("H0_mm_std"), t0_scale_s_std=la.get("t0_s_std"), C_std=la.get("C_std"),
                                                H0_mm_std_sys=la.get("H0_mm_std_sys"), t0_scale_s_std_sys=la.get("t0_s_std_sys"),
                                                C_std_sys=la.get("C_std_sys"))
    models = _step_models(run, master, lateral)
    fig17 = _step_figure17(run, lateral) if lateral is not None else None
    if "fit" in models:
        numbers.fit = FitNumbers.from_json(json.loads(Path(models["fit"]).read_text()))
    cmp_json = out / "compare.json"

    def do_compare():

        res = compare_files(master=master, perpendicular_csv=models.get("perpendicular"), lateral=lateral,
                            lateral_model=models.get("lateral_model"), with_dem=with_dem, out_dir=out, name=exp.name)
        write_json(cmp_json, res.to_json())

    inputs = [p for p in (master, lateral, models.get("perpendicular"), models.get("lateral_model")) if p is not None]
    run.step("compare", {"with_dem": with_dem}, inputs, [cmp_json], do_compare)
    numbers.comparison = ComparisonResult.from_json(json.loads(cmp_json.read_text()))
    figures = ["master.png", "depth_series.png", "lateral.png", "edge_tracks.png", "surface.png", "compare_master.png", "compare_lateral.png",
               FIGURE17_FILE]
    piv = _step_piv(run, rig_path, profiles) if "piv" in exp.sections else None
    piv_nums = piv_numbers(read_piv(piv)) if piv is not None else {}

    params = experiment_parameters(exp)
    write_numbers(out, exp.name, params, numbers, piv_nums)
    summary = write_summary(out, exp, numbers, figures + (["piv.png"] if piv is not None else []), mass_g=params.get("mass_g"),
                            missing=run.result.missing, piv=piv_nums, figure17=fig17)
    run.result.numbers = numbers
    run.result.files = {"summary": summary, "rig": rig_path, "master": master, "lateral": lateral, **models,
                        **({"piv": piv} if piv is not None else {})}
    return run.result


def expand_experiment_paths(items) -> list[Path]:
    """TOML files and folders of them (``*.toml`` inside, sorted) -> a list of files."""
    out: list[Path] = []
    for it in items:
        p = Path(it)
        if p.is_dir():
            found = sorted(p.glob("*.toml")) or sorted(p.glob("*/experiment.toml"))
            if not found:
                raise InputError(f"{p}: folder holds no .toml experiment file")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise InputError(f"{p}: experiment file not found")
    return out


def _one(path: str, out_dir: str | None, quiet: bool, force: bool, with_dem: bool) -> ExperimentResult:
    """Run one experiment, catching its failure (for pools and Dask workers)."""
    try:
        return run_experiment(path, out_dir=out_dir, quiet=quiet, force=force, with_dem=with_dem)
    except InputError as exc:
        return ExperimentResult(Path(path).stem, Path(out_dir or "."), error=str(exc))
    except Exception as exc:  # noqa: BLE001 - one failing experiment must not stop the campaign
        return ExperimentResult(Path(path).stem, Path(out_dir or "."), error=f"internal error: {exc!r}\n{traceback.format_exc()}")


def run_many(paths, *, out_root=None, jobs: int = 1, scheduler: str | None = None, quiet: bool = False,
             force: bool = False, with_dem: bool = True) -> tuple[list[ExperimentResult], Path | None]:
    """Run several experiments (processes, or a Dask cluster) and write the campaign table.

    Parameters
    ----------
    paths : list of path
        Experiment files (see :func:`expand_experiment_paths`).
    out_root : path, optional
        Each experiment goes to ``out_root/<name>``; the campaign table and the
        per-material master-curve figure to ``out_root``.  Default: each
        experiment's own ``results/<name>``, no campaign files.
    jobs : int
        Parallel processes (ignored with ``scheduler``).
    scheduler : str, optional
        Address of a ``dask.distributed`` scheduler (e.g. ``tcp://host:8786``),
        or ``"local"`` for a local cluster.

    Returns
    -------
    results, campaign_csv
        One result per experiment (``error`` set where it failed) and the
        campaign table's path (None without ``out_root``).
    """
    files = expand_experiment_paths(paths)
    exps = [load_experiment(f) for f in files]
    names = [e.name for e in exps]
    dup = {n for n in names if names.count(n) > 1}
    if dup and out_root is not None:
        raise InputError(f"experiments share the name(s) {', '.join(sorted(dup))}: give each a distinct experiment.name")
    outs = [str(Path(out_root) / e.name) if out_root is not None else None for e in exps]
    args = [(str(f), o, quiet or len(files) > 1, force, with_dem) for f, o in zip(files, outs)]
    if scheduler:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise InputError("--scheduler: needs the optional package dask.distributed (pip install distributed)") from None

        cluster = LocalCluster(n_workers=max(jobs, 1), threads_per_worker=1, processes=True, dashboard_address=None) if scheduler == "local" else None
        try:
            with Client(cluster if cluster is not None else scheduler) as client:
                futures = [client.submit(_one, *a, pure=False) for a in args]
                results = client.gather(futures)
        finally:
            if cluster is not None:
                cluster.close()
    elif jobs > 1 and len(args) > 1:

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            results = list(pool.map(_one, *zip(*args)))
    else:
        results = [_one(*a) for a in args]
    csv = None
    if out_root is not None:
        csv = write_campaign(results, exps, Path(out_root))
    return results, csv


def write_campaign(results, exps, out_root: Path) -> Path:
    """The campaign table and figures of several experiments, in ``out_root``.

    Parameters
    ----------
    results : list of ExperimentResult
        One per experiment, failed ones included.
    exps : list of Experiment
        The same experiments, in the same order.
    out_root : path

    Returns
    -------
    pathlib.Path
        ``campaign.csv``: one row per experiment, ``name``, ``status`` (ok or
        failed), ``error`` (its first line), the experiment's material, mass_g,
        r0_mm, omega_rad_s, delta_mm and its key numbers
        (:meth:`~profilometry.app.results.ExperimentNumbers.as_dict`).  Beside it,
        ``master_curves_<material>.png``: the master curves of each material.
    """
    rows = []
    for r, e in zip(results, exps):
        row = {"name": r.name, "status": "ok" if r.error is None else "failed", "error": (r.error or "").splitlines()[0] if r.error else ""}
        row.update({k: v for k, v in experiment_parameters(e).items() if k in ("material", "mass_g", "r0_mm", "omega_rad_s", "delta_mm")})
        row.update(r.flat_numbers())
        rows.append(row)
    df = pd.DataFrame(rows)
    out_root.mkdir(parents=True, exist_ok=True)
    csv = out_root / "campaign.csv"
    with atomic_path(csv) as tmp:
        df.to_csv(tmp, index=False)
    ok = [(r, e) for r, e in zip(results, exps) if r.error is None and r.files.get("master")]
    if ok:

        by_mat: dict = {}
        for r, e in ok:
            by_mat.setdefault(experiment_parameters(e)["material"] or "unknown", []).append((r.name, read_master(r.files["master"])))
        for mat, items in by_mat.items():
            plot_master_curves([m for _, m in items], out_root / f"master_curves_{mat or 'unknown'}.png",
                               labels=[n for n, _ in items], title=f"master curves: {mat}")
    return csv
