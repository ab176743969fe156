"""The public API: ``__all__`` true in every public module, only public names across packages."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("profilometry", "calibration", "models")


def _modules() -> list[tuple[str, Path]]:
    out = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out.append((".".join(parts), path))
    return out


def _is_public(modname: str) -> bool:
    return not any(p.startswith("_") for p in modname.split(".")) and not modname.endswith("__main__")


PUBLIC = [m for m, _ in _modules() if _is_public(m)]


@pytest.mark.parametrize("modname", PUBLIC)
def test_all_is_true(modname):
    """Every public module lists its public names in ``__all__`` and each of them exists."""
    mod = importlib.import_module(modname)
    assert hasattr(mod, "__all__"), f"{modname} has no __all__"
    missing = [n for n in mod.__all__ if not hasattr(mod, n)]
    assert not missing, f"{modname}.__all__ names what it does not define: {missing}"
    assert len(set(mod.__all__)) == len(mod.__all__), f"{modname}.__all__ has duplicates"


def _subpackage(modname: str) -> str:
    """The unit of privacy: the top package, or its first subpackage (profilometry.core, models.dem)."""
    parts = modname.split(".")
    return ".".join(parts[:2]) if len(parts) > 2 or (ROOT / Path(*parts)).is_dir() else parts[0]


def test_only_public_names_cross_packages():
    """An import from another (sub)package takes only names without a leading underscore."""
    bad = []
    for modname, path in _modules():
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if not isinstance(node, ast.ImportFrom) or node.level or not node.module:
                continue
            if node.module.split(".")[0] not in PACKAGES:
                continue
            if _subpackage(node.module) == _subpackage(modname):
                continue
            private_module = any(p.startswith("_") for p in node.module.split("."))
            for alias in node.names:
                if private_module or (alias.name.startswith("_") and not alias.name.startswith("__")):
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: from {node.module} import {alias.name}")
    assert not bad, "private names imported across packages:\n" + "\n".join(bad)
