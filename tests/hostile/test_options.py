"""Hostile values of command-line options: NaN, inf, negative, zero, huge, wrong type, malformed."""

from __future__ import annotations

import shutil

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.hostile.contract import case_dir, check_contract, examples, measured_lateral, measured_master, measured_profiles

BAD_NUMBERS = ["nan", "inf", "-inf", "-1", "0", "-0.5", "1e12", "1e308", "abc", "", "1,2", "0x10", "--"]
BAD_PAIRS = ["nan,1", "1,nan", "5,1", "1,1", "-inf,inf", "1", "1,2,3", "a,b", "0,1e12", ",", "1;2"]

SETTINGS = settings(max_examples=examples(30), deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

EXTRACT_OPTIONS = {
    "--dx": BAD_NUMBERS, "--fps": BAD_NUMBERS, "--t0": ["nan", "inf", "abc", "1e308"], "--x-range": BAD_PAIRS,
    "--z-range": BAD_PAIRS, "--smooth-mm": BAD_NUMBERS, "--line-sigma": BAD_NUMBERS,
}


#: Extraction options left out of the generated cases (none now; the former gaps stand by name in
#: test_extraction_gaps.py).
EXTRACTION_GAPS: dict = {}


@SETTINGS
@given(option=st.sampled_from(sorted(EXTRACT_OPTIONS)), data=st.data())
def test_extract_option_values(valid, option, data):
    value = data.draw(st.sampled_from([v for v in EXTRACT_OPTIONS[option] if (option, v) not in EXTRACTION_GAPS]))
    d = case_dir()
    rig = shutil.copy(valid / "rig.json", d / "rig.json")
    clip = shutil.copytree(valid / "clip", d / "clip")
    out = d / "out.h5"
    check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", f"{option}={value}", "--quiet", "-o", str(out)],
                   klass="option value", inputs=[rig, clip], outputs=[out], names=[option], folder=d,
                   measured=measured_profiles)


MASTER_OPTIONS = {"--start": ["nan", "inf", "-inf", "abc", "1e308"], "--count": ["0", "-1", "nan", "1.5", "abc", "100000000"],
                  "--every": BAD_NUMBERS, "--y": ["nan", "inf", "abc"], "--ds": BAD_NUMBERS}


@SETTINGS
@given(option=st.sampled_from(sorted(MASTER_OPTIONS)), data=st.data())
def test_master_curve_option_values(valid, option, data):
    value = data.draw(st.sampled_from(MASTER_OPTIONS[option]))
    d = case_dir()
    prof = shutil.copy(valid / "profiles.h5", d / "profiles.h5")
    out = d / "master.h5"
    check_contract(["master-curve", str(prof), f"{option}={value}", "--quiet", "-o", str(out)],
                   klass="option value", inputs=[prof], outputs=[out], names=[option], folder=d, measured=measured_master)


LATERAL_OPTIONS = {"--edge": BAD_NUMBERS, "--dy": BAD_NUMBERS, "--mu": BAD_NUMBERS, "--y0": ["nan", "inf", "abc", "-1e308"]}


@SETTINGS
@given(option=st.sampled_from(sorted(LATERAL_OPTIONS)), data=st.data())
def test_lateral_option_values(valid, option, data):
    value = data.draw(st.sampled_from(LATERAL_OPTIONS[option]))
    d = case_dir()
    prof = shutil.copy(valid / "sweep_profiles.h5", d / "sweep_profiles.h5")
    out = d / "lateral.h5"
    check_contract(["lateral", str(prof), f"{option}={value}", "--quiet", "-o", str(out)],
                   klass="option value", inputs=[prof], outputs=[out], names=[option], folder=d, measured=measured_lateral)


PERPENDICULAR_OPTIONS = {"--H": BAD_NUMBERS, "--speed": BAD_NUMBERS, "--b": BAD_NUMBERS, "--d": BAD_NUMBERS,
                         "--mu1": BAD_NUMBERS + ["90", "35"], "--mu2": BAD_NUMBERS + ["90", "10"], "--I0": BAD_NUMBERS,
                         "--g": BAD_NUMBERS, "--points": ["0", "-1", "1.5", "100000000", "abc"]}


@SETTINGS
@given(option=st.sampled_from(sorted(PERPENDICULAR_OPTIONS)), data=st.data())
def test_model_perpendicular_option_values(option, data):
    value = data.draw(st.sampled_from(PERPENDICULAR_OPTIONS[option]))
    d = case_dir()
    out = d / "perp.csv"
    base = {"--H": "50", "--speed": "12.5"}
    base[option] = value
    argv = ["model", "perpendicular", *[f"{k}={v}" for k, v in base.items()], "--quiet", "-o", str(out)]
    check_contract(argv, klass="option value", inputs=[], outputs=[out], names=[option], folder=d)


LATERAL_MODEL_OPTIONS = {"--mu": BAD_NUMBERS + ["1e-300"], "--omega": BAD_NUMBERS, "--delta": BAD_NUMBERS, "--volume": BAD_NUMBERS,
                         "--y0": BAD_NUMBERS, "--t-end": BAD_NUMBERS + ["1e9"], "--width": BAD_NUMBERS, "--mu-s": BAD_NUMBERS + ["1e-300"],
                         "--snapshots": ["0", "1", "-1", "1.5", "100000000", "abc"],
                         "--cells-per-width": ["0", "3", "-1", "1.5", "100000000", "abc"]}


@SETTINGS
@given(option=st.sampled_from(sorted(LATERAL_MODEL_OPTIONS)), data=st.data())
def test_model_lateral_option_values(option, data):
    value = data.draw(st.sampled_from(LATERAL_MODEL_OPTIONS[option]))
    d = case_dir()
    out = d / "lateral_model.h5"
    base = {"--mu": "0.5", "--omega": "0.05", "--volume": "1.6e5", "--y0": "250", "--t-end": "50", "--snapshots": "11"}
    base[option] = value
    argv = ["model", "lateral", "--geometry", "rotating", *[f"{k}={v}" for k, v in base.items()], "--quiet", "-o", str(out)]
    check_contract(argv, klass="option value", inputs=[], outputs=[out], names=[option], folder=d)


COMPARE_OPTIONS = {"--perpendicular": ["", "nowhere.csv", "{folder}"], "--lateral": ["", "nowhere.h5", "{folder}"],
                   "--plot-dir": ["{file}", "", "{master}"], "-o": ["", "{folder}", "{master}", "{csv}"]}


@SETTINGS
@given(option=st.sampled_from(sorted(COMPARE_OPTIONS)), data=st.data())
def test_compare_path_values(valid, option, data):
    """Paths of compare that are missing, folders, files where a folder goes, or the inputs themselves."""
    d = case_dir()
    files = {n: shutil.copy(valid / n, d / n) for n in ("master.h5", "perpendicular_model.csv", "lateral.h5", "lateral_model.h5")}
    (d / "a_folder").mkdir()
    (d / "a_file").write_text("x")
    value = data.draw(st.sampled_from(COMPARE_OPTIONS[option])).format(folder=d / "a_folder", file=d / "a_file",
                                                                      master=files["master.h5"], csv=files["perpendicular_model.csv"])
    args = {"--perpendicular": str(files["perpendicular_model.csv"]), "--lateral": str(files["lateral.h5"]),
            "--lateral-model": str(files["lateral_model.h5"]), "-o": str(d / "compare.json")}
    args[option] = value
    argv = ["compare", str(files["master.h5"]), *[f"{k}={v}" for k, v in args.items()], "--no-dem", "--quiet"]
    out = d / "compare.json" if option != "-o" else None
    check_contract(argv, klass="option value", inputs=[*files.values(), d / "a_file"], outputs=[out] if out else [],
                   names=[option, "nowhere", "a_folder", "a_file", "master.h5", "perpendicular_model.csv"], folder=d)
