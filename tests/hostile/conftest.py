"""The hostile-input suite: valid inputs of every command, mutated, and the contract checked.

The contract (docs/reliability.md): a command given any input either exits 0 with a
readable result, or exits 2 with one error line that names the file, option or TOML key
at fault (warnings may come before it). Never a traceback or exit 1, never a changed
input, never a half-written output or a leftover temporary file.

The valid inputs are made once per session by running the demo (``profilometry demo``)
into a temporary folder; every case copies what it needs into its own folder.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import pytest
from hypothesis import Phase, settings

from profilometry.app.cli import main
from tests.hostile.contract import CASES

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"

#: ``pytest tests/hostile --hypothesis-profile=triage``: every generated case, no shrinking of failures
#: (a failing case is reported as generated, in seconds instead of minutes).
settings.register_profile("triage", phases=[Phase.explicit, Phase.reuse, Phase.generate])


def pytest_terminal_summary(terminalreporter):
    if CASES:
        terminalreporter.write_sep("-", "hostile-input cases by class")
        for name, n in sorted(CASES.items()):
            terminalreporter.write_line(f"{name:<28} {n:5d}")
        terminalreporter.write_line(f"{'total':<28} {sum(CASES.values()):5d}")


def write_clip(path: Path, *, first: int, n: int, fps: float, grey: bool = False) -> Path:
    """An MJPG AVI (``cv2.VideoWriter``) of frames ``first`` to ``first + n - 1`` of the sample video, where the dune is in view.

    ``grey``: the frames as a grey camera would give them (one grey level in every channel).
    """
    cap = cv2.VideoCapture(str(SAMPLE / "dune.avi"))
    frames = []
    k = 0
    while len(frames) < n:
        ok, img = cap.read()
        assert ok, f"the sample video has fewer than {first + n} frames"
        if k >= first:
            frames.append(cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR) if grey else img)
        k += 1
    cap.release()
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.CAP_OPENCV_MJPEG, cv2.VideoWriter_fourcc(*"MJPG"), float(fps), (w, h))
    for img in frames:
        vw.write(img)
    vw.release()
    return path


@pytest.fixture(scope="session")
def valid(tmp_path_factory) -> Path:
    """A folder of valid inputs for every command (the demo's outputs and a short clip)."""
    root = tmp_path_factory.mktemp("valid")
    demo = root / "demo"
    rc = main(["demo", "--out", str(demo), "--quiet"])
    assert rc == 0
    for name in ("rig.json", "profiles.h5", "master.h5", "sweep_profiles.h5", "lateral.h5", "lateral_model.h5",
                 "perpendicular_model.csv"):
        shutil.copy(demo / name, root / name)
    shutil.copy(SAMPLE / "traverse.csv", root / "traverse.csv")
    shutil.copy(SAMPLE / "dune.avi", root / "dune.avi")
    shutil.copy(SAMPLE / "sweep.avi", root / "sweep.avi")
    clip = root / "clip"
    clip.mkdir()
    cap = cv2.VideoCapture(str(SAMPLE / "dune.avi"))
    k = 0
    while k < 40:
        ok, frame = cap.read()
        if not ok:
            break
        if k >= 36:
            cv2.imwrite(str(clip / f"frame_{k:03d}.png"), frame)
        k += 1
    cap.release()
    assert len(list(clip.glob("*.png"))) == 4
    return root


