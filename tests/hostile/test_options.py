"""Hostile values of command-line options: NaN, inf, negative, zero, huge, wrong type, malformed."""

from __future__ import annotations

import shutil

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.hostile.contract import case_dir, check_contract, measured_lateral, measured_master, measured_profiles

BAD_NUMBERS = ["nan", "inf", "-inf", "-1", "0", "-0.5", "1e12", "1e308", "abc", "", "1,2", "0x10", "--"]
BAD_PAIRS = ["nan,1", "1,nan", "5,1", "1,1", "-inf,inf", "1", "1,2,3", "a,b", "0,1e12", ",", "1;2"]

SETTINGS = settings(max_examples=30, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

EXTRACT_OPTIONS = {
    "--dx": BAD_NUMBERS, "--fps": BAD_NUMBERS, "--t0": ["nan", "inf", "abc", "1e308"], "--x-range": BAD_PAIRS,
    "--z-range": BAD_PAIRS, "--smooth-mm": BAD_NUMBERS, "--line-sigma": BAD_NUMBERS,
}


@SETTINGS
@given(option=st.sampled_from(sorted(EXTRACT_OPTIONS)), data=st.data())
def test_extract_option_values(valid, option, data):
    value = data.draw(st.sampled_from(EXTRACT_OPTIONS[option]))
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
