"""Hostile inputs that still break the contract inside the extraction (issue 14, the extraction engineer's part).

Each is the generated case it came from, run alone as a strict xfail: the day the extraction
refuses it cleanly (or measures something), the xfail turns into a failure, and the input goes
back into the generated cases (remove it from the ``*_GAPS`` table it came from).
"""

from __future__ import annotations

import json
import shutil

import pytest

from tests.hostile.contract import case_dir, check_contract, measured_profiles
from tests.hostile.test_files import RIG_EXTRACTION_GAPS, TRAVERSE_BYTES, TRAVERSE_GAPS
from tests.hostile.test_options import EXTRACTION_GAPS


def _clip(valid):
    d = case_dir()
    return d, shutil.copy(valid / "rig.json", d / "rig.json"), shutil.copytree(valid / "clip", d / "clip")


@pytest.mark.parametrize("option,value", [pytest.param(o, v, marks=pytest.mark.xfail(strict=True, reason=why))
                                          for (o, v), why in EXTRACTION_GAPS.items()])
def test_extraction_gap_option_value(valid, option, value):
    d, rig, clip = _clip(valid)
    out = d / "out.h5"
    check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", f"{option}={value}", "--quiet", "-o", str(out)],
                   klass="extraction gap (xfail)", inputs=[rig, clip], outputs=[out], names=[option], folder=d,
                   measured=measured_profiles)


@pytest.mark.parametrize("kind", [pytest.param(k, marks=pytest.mark.xfail(strict=True, reason=why)) for k, why in TRAVERSE_GAPS.items()])
def test_extraction_gap_traverse(valid, kind):
    d, rig, clip = _clip(valid)
    tr = d / "traverse.csv"
    tr.write_bytes(TRAVERSE_BYTES[kind])
    out = d / "out.h5"
    check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", "--traverse", str(tr), "--quiet", "-o", str(out)],
                   klass="extraction gap (xfail)", inputs=[rig, clip, tr], outputs=[out], names=["traverse.csv"], folder=d,
                   measured=measured_profiles)


@pytest.mark.parametrize("key,value", [pytest.param(k, v, marks=pytest.mark.xfail(strict=True, reason=why))
                                       for (k, v), why in RIG_EXTRACTION_GAPS.items()])
def test_extraction_gap_rig(valid, key, value):
    d, _, clip = _clip(valid)
    doc = json.loads((valid / "rig.json").read_text())
    node = doc
    for k in key[:-1]:
        node = node[k]
    node[key[-1]] = value
    rig = d / "rig.json"
    rig.write_text(json.dumps(doc))
    out = d / "out.h5"
    check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", "--quiet", "-o", str(out)], klass="extraction gap (xfail)",
                   inputs=[rig, clip], outputs=[out], names=["rig.json"], folder=d, measured=measured_profiles)
