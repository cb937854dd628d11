"""The house rules of the package's imports (#36), read from the source with ast: no two modules import each other
(at the top or inside a function), nothing in ros/ imports from analysis/ (what both need lives below them), and
no module imports another's private name."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "bloomtrack"


def _modules() -> dict[str, Path]:
    """Every module of the package by its dotted name (a package by its own name)."""
    out = {}
    for f in PACKAGE.rglob("*.py"):
        parts = list(f.relative_to(PACKAGE.parent).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _imports(modules: dict[str, Path]) -> tuple[dict[str, set[str]], list[tuple[str, str]]]:
    """(the package's modules each module imports, (module, private name) for each `from x import _name`)."""
    edges: dict[str, set[str]] = {m: set() for m in modules}
    private = []
    for mod, path in modules.items():
        package = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                edges[mod] |= {a.name for a in node.names if a.name in modules}
            elif isinstance(node, ast.ImportFrom):
                base = package[: len(package) - node.level + 1] if node.level else []
                source = ".".join([*base, node.module] if node.module else base)
                for alias in node.names:
                    full = f"{source}.{alias.name}"
                    if full in modules:
                        edges[mod].add(full)
                    elif source in modules:
                        edges[mod].add(source)
                        if alias.name.startswith("_") and not alias.name.startswith("__"):
                            private.append((mod, f"{source}.{alias.name}"))
    for mod in edges:
        edges[mod].discard(mod)
    return edges, private


def test_the_scan_sees_the_imports_it_judges():
    """The scan itself: it finds imports of every kind the rules are about (top level, relative, inside a function)."""
    edges, _ = _imports(_modules())
    assert "bloomtrack.mission.core" in edges["bloomtrack.mission.simulate"]  # `from .core import ...`
    assert "bloomtrack.ros.vehicle_sim" in edges["bloomtrack.ros.connect"]  # inside open_transport
    assert "bloomtrack.errors" in edges["bloomtrack.cli.vehicles"]  # `from ..errors import InputError`


def test_no_two_modules_import_each_other_and_ros_does_not_reach_up_into_analysis():
    modules = _modules()
    edges, _ = _imports(modules)
    # a package's __init__ re-exporting its modules is not a circle
    mutual = sorted(
        (a, b)
        for a in edges
        for b in edges[a]
        if a < b and a in edges[b] and modules[a].name != "__init__.py" and modules[b].name != "__init__.py"
    )
    assert mutual == []
    upward = sorted((a, b) for a in edges for b in edges[a] if ".ros." in a and ".analysis." in b)
    assert upward == []


def test_no_module_imports_another_modules_private_name():
    _, private = _imports(_modules())
    assert private == []
