"""Every citation of the specification in the code points at a section that docs/spec.md has."""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CITATION = re.compile(r"docs/spec\.md §§?(\d+)")
SECTION = re.compile(r"^## (\d+)\. ", re.MULTILINE)


def test_every_spec_citation_names_a_section_of_the_specification():
    sections = set(SECTION.findall((ROOT / "docs" / "spec.md").read_text(encoding="utf-8")))
    assert sections == {str(k) for k in range(1, 9)}
    files = subprocess.run(["git", "ls-files", "*.py", "*.md"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    cited, wrong = 0, []
    for f in files:
        for m in CITATION.finditer((ROOT / f).read_text(encoding="utf-8")):
            cited += 1
            if m.group(1) not in sections:
                wrong.append(f"{f}: §{m.group(1)}")
    assert cited > 50 and not wrong, wrong
    # and none of the old citations of a file a clone does not have
    stale = [f for f in files if f != "docs/spec.md" and re.search(r"SPEC\.md|SPEC (section|§)", (ROOT / f).read_text(encoding="utf-8"))]
    assert not stale, stale
