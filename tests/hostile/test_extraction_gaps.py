"""Hostile inputs that once broke the contract inside the extraction, kept as named regression cases.

Each exits 2 naming what is wrong: an x grid too large for memory, an infinite search band,
a smoothing window longer than the profile, a sheet that misses the dune (nothing measured),
a binary traverse file.
"""

from __future__ import annotations

import json
import shutil

import pytest

from tests.hostile.contract import case_dir, check_contract, measured_profiles
from tests.hostile.test_files import TRAVERSE_BYTES

OPTION_CASES = [("--x-range", "0,1e12"), ("--z-range", "-inf,inf"), ("--smooth-mm", "1e12")]
RIG_CASES = [(("laser_plane", "d"), -1.0), (("laser_plane", "d"), 0.0)]


def _clip(valid):
    d = case_dir()
    return d, shutil.copy(valid / "rig.json", d / "rig.json"), shutil.copytree(valid / "clip", d / "clip")


@pytest.mark.parametrize("option,value", OPTION_CASES)
def test_values_checked_for_range_in_extraction(valid, option, value):
    d, rig, clip = _clip(valid)
    out = d / "out.h5"
    check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", f"{option}={value}", "--quiet", "-o", str(out)],
                   klass="extraction regression", inputs=[rig, clip], outputs=[out], names=[option], folder=d,
                   measured=measured_profiles)


@pytest.mark.parametrize("kind", ["binary"])
def test_binary_traverse_file_named(valid, kind):
    d, rig, clip = _clip(valid)
    tr = d / "traverse.csv"
    tr.write_bytes(TRAVERSE_BYTES[kind])
    out = d / "out.h5"
    check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", "--traverse", str(tr), "--quiet", "-o", str(out)],
                   klass="extraction regression", inputs=[rig, clip, tr], outputs=[out], names=["traverse.csv"], folder=d,
                   measured=measured_profiles)


@pytest.mark.parametrize("key,value", RIG_CASES)
def test_exit_0_with_nothing_useful_a_sheet_that_misses_the_dune(valid, key, value):
    d, _, clip = _clip(valid)
    doc = json.loads((valid / "rig.json").read_text())
    node = doc
    for k in key[:-1]:
        node = node[k]
    node[key[-1]] = value
    rig = d / "rig.json"
    rig.write_text(json.dumps(doc))
    out = d / "out.h5"
    check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", "--quiet", "-o", str(out)], klass="extraction regression",
                   inputs=[rig, clip], outputs=[out], names=["rig.json"], folder=d, measured=measured_profiles)
