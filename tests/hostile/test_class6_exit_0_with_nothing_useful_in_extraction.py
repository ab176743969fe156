"""Issue 14, class 6, in the extraction: exit 0 with nothing useful.

A video without frames, a folder of files that are not images, a traverse for another
recording: exit 2 naming the file, nothing written.  Greyscale frames are valid input: they
are extracted (the line found by its brightness) with a warning that the laser colour is not
used, and give the colour frames' heights.
"""

from __future__ import annotations

import shutil

import cv2
import h5py
import numpy as np
import pytest

from tests.hostile.conftest import write_clip
from tests.hostile.contract import case_dir, check_contract, measured_profiles


def _case(valid):
    d = case_dir()
    return d, shutil.copy(valid / "rig.json", d / "rig.json"), d / "out.h5"


def _h(path):
    with h5py.File(path, "r") as f:
        return f["h"][...]


def test_exit_0_with_nothing_useful_a_video_with_no_frames(valid):
    d, rig, out = _case(valid)
    video = d / "empty.avi"
    vw = cv2.VideoWriter(str(video), cv2.CAP_OPENCV_MJPEG, cv2.VideoWriter_fourcc(*"MJPG"), 2.0, (640, 480))
    vw.release()  # a valid AVI header, no frame
    status, err = check_contract(["extract", str(video), "--rig", str(rig), "-q", "-o", str(out)], klass="6 nothing useful",
                                 inputs=[video, rig], outputs=[out], names=["empty.avi"], folder=d)
    assert status == 2 and "no frames" in err.strip().splitlines()[-1]


def test_exit_0_with_nothing_useful_a_folder_of_fake_images(valid):
    d, rig, out = _case(valid)
    fake = d / "frames"
    fake.mkdir()
    for k in range(3):
        (fake / f"frame_{k:03d}.png").write_text("not an image\n")
    status, err = check_contract(["extract", str(fake), "--rig", str(rig), "--fps", "1", "-q", "-o", str(out)],
                                 klass="6 nothing useful", inputs=[fake, rig], outputs=[out], names=["frames"], folder=d)
    last = err.strip().splitlines()[-1]
    assert status == 2 and "none of its 3 images could be decoded" in last and "frame_000.png" in last


@pytest.mark.parametrize("kind", ["images", "MJPG video"])
def test_exit_0_with_nothing_useful_greyscale_frames_are_extracted(valid, kind):
    d, rig, out = _case(valid)
    if kind == "images":
        grey, colour = d / "grey", valid / "clip"
        grey.mkdir()
        for p in sorted(colour.glob("*.png")):
            cv2.imwrite(str(grey / p.name), cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2GRAY))  # 1-channel PNGs
        argv = ["--fps", "1"]
    else:
        grey, colour = write_clip(d / "grey.avi", first=30, n=4, fps=1, grey=True), write_clip(d / "colour.avi", first=30, n=4, fps=1)
        argv = []
    status, err = check_contract(["extract", str(grey), "--rig", str(rig), *argv, "-q", "-o", str(out)], klass="6 nothing useful",
                                 inputs=[grey, rig], outputs=[out], names=[grey.name], folder=d, measured=measured_profiles)
    assert status == 0 and "greyscale" in err and "laser colour (red)" in err
    assert sum("greyscale" in line for line in err.splitlines()) == 1  # one line per warning, not one per handler
    ref = d / "colour.h5"
    status, err = check_contract(["extract", str(colour), "--rig", str(rig), *argv, "-q", "-o", str(ref)], klass="6 nothing useful",
                                 inputs=[colour, rig], outputs=[ref], names=[colour.name], folder=d, measured=measured_profiles)
    assert status == 0 and "greyscale" not in err
    h, h_colour = _h(out), _h(ref)
    both = np.isfinite(h) & np.isfinite(h_colour)
    # the same line found: as many heights, the same within the grains' speckle
    assert both.sum() >= 0.9 * np.isfinite(h_colour).sum() > 0
    assert np.median(np.abs(h[both] - h_colour[both])) < 0.5


@pytest.mark.parametrize("rows,ok", [("1000,0\n2000,10\n", False), ("-50,0\n-10,5\n", False), ("2,0\n500,10\n", True)])
def test_exit_0_with_nothing_useful_a_traverse_naming_no_frame_of_the_video(valid, rows, ok):
    d, rig, out = _case(valid)
    clip = shutil.copytree(valid / "clip", d / "clip")
    tr = d / "traverse.csv"
    tr.write_text("frame,y_offset_mm\n" + rows)
    status, err = check_contract(["extract", str(clip), "--rig", str(rig), "--fps", "1", "--traverse", str(tr), "-q", "-o", str(out)],
                                 klass="6 nothing useful", inputs=[clip, rig, tr], outputs=[out], names=["traverse.csv"], folder=d,
                                 measured=measured_profiles)
    if ok:  # overlapping the clip's 4 frames: extracted
        assert status == 0
    else:
        assert status == 2 and "none of the 4 frames" in err.strip().splitlines()[-1]
