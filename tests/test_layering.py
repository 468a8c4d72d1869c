"""The folder layout is the architecture: the simulator and the protocol never import the host, and
the protocol never imports the simulator (checked on the source, every import statement)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN = {"firmware_sim": {"host"}, "protocol": {"host", "firmware_sim"}}


def imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_does_not_import_upwards(package: str) -> None:
    sources = sorted((ROOT / package).rglob("*.py"))
    assert sources
    bad = {
        str(p.relative_to(ROOT)): sorted(imported_packages(p) & FORBIDDEN[package])
        for p in sources
        if imported_packages(p) & FORBIDDEN[package]
    }
    assert not bad, f"{package} imports {bad}"
