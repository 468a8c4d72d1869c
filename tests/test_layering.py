"""The folder layout is the architecture: the simulator and the protocol never import the host, the
protocol never imports the simulator, and the host imports the simulator only in the modules that
start one (checked on the source, every import statement)."""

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


PACKAGES = ("host", "protocol", "firmware_sim")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path) -> set[str]:
    """Every module of ours that ``path`` imports, anywhere in it: function bodies and
    ``if TYPE_CHECKING:`` blocks too (a cycle through annotations is a cycle of the design)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*up, base] if base else up)
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names}
    return {name for name in found if name.split(".")[0] in PACKAGES}


def import_graph() -> dict[str, set[str]]:
    sources = [p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))]
    modules = {module_name(p): p for p in sources}
    return {
        name: {m for m in imported_modules(path) if m in modules and m != name}
        for name, path in modules.items()
    }


def test_no_import_cycle() -> None:
    graph = import_graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = [*stack[stack.index(nxt) :], nxt]
                raise AssertionError("import cycle: " + " → ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)


def test_no_subcommand_imports_another() -> None:
    """Each ``host/cli`` subcommand stands alone: shared helpers live in ``host.arguments``."""
    graph = import_graph()
    bad = {
        name: sorted(m for m in deps if m.startswith("host.cli"))
        for name, deps in graph.items()
        if name.startswith("host.cli.") and any(m.startswith("host.cli") for m in deps)
    }
    assert not bad, bad


def prints_outside_main(path: Path) -> list[int]:
    """Lines calling ``print`` outside a ``main`` function (a ``python -m`` entry point)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    allowed: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name == "main":
            allowed |= {id(n) for n in ast.walk(node)}
    return [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id == "print"
        and id(node) not in allowed
    ]


def test_library_code_never_prints() -> None:
    """Library modules return values or log; only the command lines (``cli``), ``__main__`` and the
    ``main()`` of a ``python -m`` tool write to the terminal."""
    bad = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT)
            if "cli" in rel.parts or rel.stem in ("cli", "__main__"):
                continue
            lines = prints_outside_main(path)
            if lines:
                bad[str(rel)] = lines
    assert not bad, bad


# The host's modules that start a simulated device for the user: the in-process controller
# (devices.py) and the pose-holding sweep. No other host module imports the simulator, not even for
# a type: the arm's dynamics both sides use live in protocol.arm.
STARTS_A_SIMULATOR = {"host.devices", "host.sweep"}


def test_the_host_imports_the_simulator_only_where_it_starts_one() -> None:
    graph = {module_name(path): imported_modules(path) for path in sorted((ROOT / "host").rglob("*.py"))}
    importing = {
        name: sorted(m for m in deps if m.split(".")[0] == "firmware_sim") for name, deps in graph.items()
    }
    bad = {name: deps for name, deps in importing.items() if deps and name not in STARTS_A_SIMULATOR}
    assert not bad, f"host modules importing the simulator: {bad}"
    assert all(importing[name] for name in STARTS_A_SIMULATOR)  # the rule names no stale module
