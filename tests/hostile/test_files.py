"""Damaged input files: truncated, emptied, overwritten with noise, bytes flipped, keys removed or poisoned."""

from __future__ import annotations

import json
import math
import shutil

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.hostile.contract import case_dir, check_contract, examples, measured_lateral, measured_master, measured_profiles

SETTINGS = settings(max_examples=examples(25), deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

DAMAGE = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0.0, 0.98)),
    st.tuples(st.just("empty"), st.just(0.0)),
    st.tuples(st.just("noise"), st.integers(1, 4096)),
    st.tuples(st.just("flip"), st.integers(0, 2**32 - 1)),
)


def damage(path, how) -> None:
    """Damage a file in place: truncate to a fraction, empty it, replace by noise or flip 64 bytes."""
    kind, arg = how
    data = bytearray(path.read_bytes())
    if kind == "truncate":
        data = data[: int(len(data) * arg)]
    elif kind == "empty":
        data = bytearray()
    elif kind == "noise":
        data = bytearray(np.random.default_rng(arg).integers(0, 256, size=arg, dtype=np.uint8).tobytes())
    else:
        rng = np.random.default_rng(arg)
        for k in rng.integers(0, len(data), size=64):
            data[k] ^= 0xFF
    path.write_bytes(bytes(data))


@SETTINGS
@given(how=DAMAGE)
def test_damaged_profiles_for_master_curve(valid, how):
    d = case_dir()
    prof = shutil.copy(valid / "profiles.h5", d / "profiles.h5")
    damage(prof, how)
    out = d / "master.h5"
    check_contract(["master-curve", str(prof), "--quiet", "-o", str(out)], klass="damaged file", inputs=[prof],
                   outputs=[out], names=["profiles.h5"], folder=d, measured=measured_master)


@SETTINGS
@given(how=DAMAGE)
def test_damaged_sweep_for_lateral(valid, how):
    d = case_dir()
    prof = shutil.copy(valid / "sweep_profiles.h5", d / "sweep_profiles.h5")
    damage(prof, how)
    out = d / "lateral.h5"
    check_contract(["lateral", str(prof), "--quiet", "-o", str(out)], klass="damaged file", inputs=[prof],
                   outputs=[out], names=["sweep_profiles.h5"], folder=d, measured=measured_lateral)


@SETTINGS
@given(how=DAMAGE, which=st.sampled_from(["rig.json", "frame"]))
def test_damaged_rig_or_frame_for_extract(valid, how, which):
    d = case_dir()
    rig = shutil.copy(valid / "rig.json", d / "rig.json")
    clip = shutil.copytree(valid / "clip", d / "clip")
    target = rig if which == "rig.json" else sorted(clip.glob("*.png"))[1]
    damage(target, how)
    out = d / "out.h5"
    check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", "--quiet", "-o", str(out)], klass="damaged file",
                   inputs=[rig, clip], outputs=[out], names=[target.name, "rig.json", "clip"], folder=d,
                   measured=measured_profiles)


@SETTINGS
@given(how=DAMAGE, which=st.sampled_from(["master.h5", "perpendicular_model.csv", "lateral.h5", "lateral_model.h5"]))
def test_damaged_inputs_for_compare(valid, how, which):
    d = case_dir()
    files = {n: shutil.copy(valid / n, d / n) for n in ("master.h5", "perpendicular_model.csv", "lateral.h5", "lateral_model.h5")}
    damage(files[which], how)
    out = d / "compare.json"
    check_contract(["compare", str(files["master.h5"]), "--perpendicular", str(files["perpendicular_model.csv"]),
                    "--lateral", str(files["lateral.h5"]), "--lateral-model", str(files["lateral_model.h5"]), "--no-dem",
                    "--quiet", "-o", str(out)], klass="damaged file", inputs=list(files.values()), outputs=[out],
                   names=[which], folder=d)


RIG_KEYS = [("camera_matrix", 0, 0), ("camera_matrix", 1, 1), ("camera_matrix", 0, 2), ("dist_coeffs", 0),
            ("world_to_camera", "rvec", 0), ("world_to_camera", "tvec", 2), ("laser_plane", "normal", 1),
            ("laser_plane", "d"), ("image_size", 0), ("laser_colour",), ("format",), ("board", "square_mm")]
POISON = [math.nan, math.inf, -math.inf, -1.0, 0.0, 1e300, "x", None, [], {}, True, "DELETE"]


#: Rig values left out of the generated cases (none now: a sheet moved so that nothing is measured exits 2;
#: those cases also stand by name in test_extraction_gaps.py).
RIG_EXTRACTION_GAPS: dict = {}
RIG_CASES = [(k, v) for k in RIG_KEYS for v in POISON if not any(k == gk and (v == gv and type(v) is type(gv))
                                                                  for gk, gv in RIG_EXTRACTION_GAPS)]


@SETTINGS
@given(case=st.sampled_from(RIG_CASES))
def test_poisoned_rig_keys_for_extract(valid, case):
    key, value = case
    d = case_dir()
    rig = d / "rig.json"
    doc = json.loads((valid / "rig.json").read_text())
    node = doc
    for k in key[:-1]:
        node = node[k]
    if value == "DELETE":
        del node[key[-1]]
    else:
        node[key[-1]] = value
    rig.write_text(json.dumps(doc))
    clip = shutil.copytree(valid / "clip", d / "clip")
    out = d / "out.h5"
    check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", "--quiet", "-o", str(out)], klass="poisoned key",
                   inputs=[rig, clip], outputs=[out], names=["rig.json"], folder=d, measured=measured_profiles)


H5_VARS = ["x", "time", "h", "y", "amplitude"]


@SETTINGS
@given(var=st.sampled_from(H5_VARS), how=st.sampled_from(["delete", "nan", "reverse", "inf", "shrink"]))
def test_poisoned_profiles_variables(valid, var, how):
    d = case_dir()
    prof = shutil.copy(valid / "profiles.h5", d / "profiles.h5")
    _poison_variable(prof, var, how)
    out = d / "master.h5"
    check_contract(["master-curve", str(prof), "--quiet", "-o", str(out)], klass="poisoned key", inputs=[prof],
                   outputs=[out], names=["profiles.h5"], folder=d, measured=measured_master)


TRAVERSE_KINDS = ["binary", "empty", "header-only", "wrong-columns", "nan", "no-frame-of-video", "text"]
#: Traverse files left out of the generated cases (none now; the binary file also stands by name in
#: test_extraction_gaps.py).
TRAVERSE_GAPS: dict = {}
TRAVERSE = st.sampled_from([k for k in TRAVERSE_KINDS if k not in TRAVERSE_GAPS])
TRAVERSE_BYTES = {
    "binary": bytes(range(256)) * 4,
    "empty": b"",
    "header-only": b"frame,y_offset_mm\n",
    "wrong-columns": b"a,b\n1,2\n",
    "nan": b"frame,y_offset_mm\n0,nan\n1,nan\n2,nan\n3,nan\n",
    "no-frame-of-video": b"frame,y_offset_mm\n1000,1\n1001,2\n",
    "text": b"frame,y_offset_mm\nzero,one\n",
}


@SETTINGS
@given(kind=TRAVERSE)
def test_bad_traverse_csv(valid, kind):
    d = case_dir()
    rig = shutil.copy(valid / "rig.json", d / "rig.json")
    clip = shutil.copytree(valid / "clip", d / "clip")
    tr = d / "traverse.csv"
    tr.write_bytes(TRAVERSE_BYTES[kind])
    out = d / "out.h5"
    check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", "--traverse", str(tr), "--quiet", "-o", str(out)],
                   klass="bad CSV", inputs=[rig, clip, tr], outputs=[out], names=["traverse.csv"], folder=d,
                   measured=measured_profiles)


LATERAL_VARS = ["y", "time", "H", "y_minus", "H_max"]


@SETTINGS
@given(var=st.sampled_from(LATERAL_VARS), how=st.sampled_from(["delete", "nan", "reverse", "inf", "shrink"]),
       which=st.sampled_from(["lateral.h5", "lateral_model.h5"]))
def test_poisoned_lateral_variables_for_compare(valid, var, how, which):
    d = case_dir()
    files = {n: shutil.copy(valid / n, d / n) for n in ("master.h5", "lateral.h5", "lateral_model.h5")}
    _poison_variable(files[which], var, how)
    out = d / "compare.json"
    check_contract(["compare", str(files["master.h5"]), "--lateral", str(files["lateral.h5"]), "--lateral-model",
                    str(files["lateral_model.h5"]), "--no-dem", "--quiet", "-o", str(out)], klass="poisoned key",
                   inputs=list(files.values()), outputs=[out], names=[which], folder=d)


def _poison_variable(path, var, how) -> None:
    with h5py.File(path, "r+") as f:
        a = f[var][...]
        if how == "delete":
            del f[var]
        elif how == "nan":
            f[var][...] = np.nan
        elif how == "inf":
            f[var][...] = np.inf
        elif how == "reverse":
            f[var][...] = a[::-1]
        else:
            attrs = dict(f[var].attrs)
            del f[var]
            f.create_dataset(var, data=a[..., : max(1, a.shape[-1] // 2)])
            for k, v in attrs.items():
                if k not in ("DIMENSION_LIST", "REFERENCE_LIST", "CLASS", "NAME"):
                    f[var].attrs[k] = v


@SETTINGS
@given(how=DAMAGE)
def test_damaged_master_for_lateral(valid, how):
    d = case_dir()
    prof = shutil.copy(valid / "sweep_profiles.h5", d / "sweep_profiles.h5")
    master = shutil.copy(valid / "master.h5", d / "master.h5")
    damage(master, how)
    out = d / "lateral.h5"
    check_contract(["lateral", str(prof), "--master", str(master), "--quiet", "-o", str(out)], klass="damaged file",
                   inputs=[prof, master], outputs=[out], names=["master.h5"], folder=d, measured=measured_lateral)


@settings(max_examples=examples(12), deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(how=DAMAGE)
def test_damaged_experiment_file(valid, how):
    """A damaged experiment.toml: still valid TOML after the damage runs (slow), the rest names the file."""
    d = case_dir()
    for name in ("dune.avi", "sweep.avi", "traverse.csv", "rig.json"):
        shutil.copy(valid / name, d / name)
    exp = d / "experiment.toml"
    exp.write_text(EXPERIMENT_TEXT)
    damage(exp, how)
    inputs = [d / n for n in ("dune.avi", "sweep.avi", "traverse.csv", "rig.json", "experiment.toml")]
    check_contract(["run", str(exp), "--no-dem", "--quiet", "--out", str(d / "out")], klass="damaged file", inputs=inputs,
                   outputs=[], names=["experiment.toml"], folder=d)


EXPERIMENT_TEXT = """[experiment]
name = "hostile"
material = "ballotini_1mm"
mass_g = 250.0
r0_mm = 250.0
omega_rad_s = 0.05
delta_mm = 5.0
fps = 1.0

[calibration]
rig = "rig.json"

[video]
source = "dune.avi"
x_range_mm = [0.0, 150.0]
dx_mm = 0.5

[sweep]
source = "sweep.avi"
traverse = "traverse.csv"
x_range_mm = [0.0, 150.0]
t0_s = -6.0
fps = 2.0
"""


@pytest.mark.parametrize("block", range(4))
def test_damaged_hdf5_never_crashes_the_process(valid, block):
    """Flipped bytes in an HDF5 file can abort, double-free or segfault the HDF5 library (about one in fifty):
    every one of these 200 damaged files ends in exit 0 or exit 2 naming it, in this very process."""
    for seed in range(50 * block, 50 * (block + 1)):
        d = case_dir()
        prof = shutil.copy(valid / "profiles.h5", d / "profiles.h5")
        damage(prof, ("flip", seed))
        out = d / "master.h5"
        check_contract(["master-curve", str(prof), "--quiet", "-o", str(out)], klass="damaged file", inputs=[prof],
                       outputs=[out], names=["profiles.h5"], folder=d, measured=measured_master)
