"""Paths that collide: an output that is an input, outputs into missing or read-only places."""

from __future__ import annotations

import shutil

import pytest

from tests.hostile.contract import case_dir, check_contract


def _extract_case(valid, collide: str):
    d = case_dir()
    rig = shutil.copy(valid / "rig.json", d / "rig.json")
    video = shutil.copy(valid / "dune.avi", d / "dune.avi")
    ref = shutil.copy(sorted((valid / "clip").glob("*.png"))[0], d / "flat.png")
    tr = shutil.copy(valid / "traverse.csv", d / "traverse.csv")
    target = {"source": video, "rig": rig, "reference": ref, "traverse": tr}[collide]
    argv = ["extract", str(video), "--rig", str(rig), "--reference", str(ref), "--traverse", str(tr), "--quiet",
            "-o", str(target)]
    return d, argv, [rig, video, ref, tr], target


@pytest.mark.parametrize("collide", ["source", "rig", "reference", "traverse"])
def test_output_is_an_input_of_extract(valid, collide):
    d, argv, inputs, target = _extract_case(valid, collide)
    status, _ = check_contract(argv, klass="output is an input", inputs=inputs, outputs=[], names=["-o", target.name],
                               folder=d)
    assert status == 2


@pytest.mark.parametrize("command,src", [("master-curve", "profiles.h5"), ("lateral", "sweep_profiles.h5")])
def test_output_is_the_input_profiles(valid, command, src):
    d = case_dir()
    prof = shutil.copy(valid / src, d / src)
    status, _ = check_contract([command, str(prof), "--quiet", "-o", str(prof)], klass="output is an input",
                               inputs=[prof], outputs=[], names=["-o", src], folder=d)
    assert status == 2


def test_output_is_the_input_through_another_spelling(valid):
    d = case_dir()
    prof = shutil.copy(valid / "profiles.h5", d / "profiles.h5")
    (d / "sub").mkdir()
    other = d / "sub" / ".." / "profiles.h5"
    status, _ = check_contract(["master-curve", str(prof), "--quiet", "-o", str(other)], klass="output is an input",
                               inputs=[prof], outputs=[], names=["-o", "profiles.h5"], folder=d)
    assert status == 2


@pytest.mark.parametrize("command,src", [("master-curve", "profiles.h5"), ("lateral", "sweep_profiles.h5")])
def test_output_in_a_missing_folder(valid, command, src):
    d = case_dir()
    prof = shutil.copy(valid / src, d / src)
    out = d / "no" / "such" / "folder" / "out.h5"
    check_contract([command, str(prof), "--quiet", "-o", str(out)], klass="output path", inputs=[prof], outputs=[out],
                   names=["-o", "folder", "out.h5"], folder=d)


@pytest.mark.parametrize("command,src", [("master-curve", "profiles.h5"), ("lateral", "sweep_profiles.h5")])
def test_output_is_a_folder(valid, command, src):
    d = case_dir()
    prof = shutil.copy(valid / src, d / src)
    out = d / "a_folder"
    out.mkdir()
    status, _ = check_contract([command, str(prof), "--quiet", "-o", str(out)], klass="output path", inputs=[prof, out],
                               outputs=[], names=["-o", "a_folder"], folder=d)
    assert status == 2
