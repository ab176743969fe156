"""The documentation's tutorials run as written (docs/tutorials/*.md).

Every fenced ``bash`` block of a tutorial page is run, in page order, with ``bash -euo pipefail``
in one working folder per page that holds the clone's ``sample_data`` (as a user who followed
the page from the root of the clone would have it), so a tutorial whose commands, options or
outputs drifted from the code fails here.  Blocks fenced as ``shell`` are shown, not run
(a real camera, a cluster).  The pages are run in the order of ``ORDER``: a later page may use
what an earlier one made (the rig of the calibration page).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TUTORIALS = ROOT / "docs" / "tutorials"
#: pages in the order a reader takes them (each runs in its own folder; "needs": pages run before it there)
ORDER = ["calibrate", "experiment", "campaign", "models", "piv", "acquire"]
NEEDS = {"experiment": ["calibrate"], "campaign": ["calibrate"]}
BLOCK = re.compile(r"^```bash\n(.*?)^```", re.MULTILINE | re.DOTALL)


def bash_blocks(page: Path) -> list[str]:
    """The page's fenced bash blocks, in order."""
    return BLOCK.findall(page.read_text(encoding="utf-8"))


def _run_page(name: str, folder: Path) -> None:
    env = dict(os.environ, MPLBACKEND="Agg", PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    for k, block in enumerate(bash_blocks(TUTORIALS / f"{name}.md")):
        r = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=folder, env=env, capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, f"{name}.md block {k + 1} exited {r.returncode}:\n{block}\n--- stderr:\n{r.stderr[-3000:]}"


def test_every_tutorial_page_is_run_here():
    pages = sorted(p.stem for p in TUTORIALS.glob("*.md"))
    assert pages == sorted(ORDER)
    assert all(bash_blocks(TUTORIALS / f"{p}.md") for p in ORDER)


@pytest.mark.slow
@pytest.mark.parametrize("name", ORDER)
def test_tutorial_runs_as_written(name, tmp_path):
    (tmp_path / "sample_data").symlink_to(ROOT / "sample_data", target_is_directory=True)
    (tmp_path / "tutorial").mkdir()
    for before in NEEDS.get(name, []):
        _run_page(before, tmp_path)
    _run_page(name, tmp_path)
