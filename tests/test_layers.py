"""The layering of DESIGN.md, read from the imports: no module imports from a layer above it, and the
middle-layer packages talk to each other only through the bottom layer (types, geometry, utils ...)."""

import ast
from pathlib import Path

import pytest

from conftest import REPO

SRC = REPO / "src" / "semmap"
BOTTOM = {"types", "errors", "classes", "geometry", "utils", "formats", "__init__"}
MIDDLE = {"data", "models", "refine", "tracking", "mapping", "neural", "tuning", "evaluation", "export"}
UPPER = {"lit"}
TOP = {"tasks"}


def layer_of(part: str) -> int:
    for rank, names in enumerate((BOTTOM, MIDDLE, UPPER, TOP)):
        if part in names:
            return rank
    raise AssertionError(f"semmap.{part} is in no layer of DESIGN.md: add it to tests/test_layers.py")


def semmap_imports(path: Path) -> set[str]:
    """First component after 'semmap.' of every import in the file, at any depth (lazy imports count)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
            [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
        for name in names:
            if name.startswith("semmap."):
                found.add(name.split(".")[1])
    return found


MODULES = sorted(p for p in SRC.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(SRC)))
def test_imports_respect_the_layers(path):
    rel = path.relative_to(SRC)
    own = rel.parts[0] if len(rel.parts) > 1 else rel.stem
    own_layer = layer_of(own)
    for other in semmap_imports(path) - {own}:
        other_layer = layer_of(other)
        assert other_layer <= own_layer, f"{rel} imports semmap.{other}, a layer above it"
        if own_layer == layer_of("data") == other_layer:
            pytest.fail(f"{rel} imports semmap.{other}: middle-layer packages meet only through the bottom layer")


def test_entry_points_only_run_tasks():
    for script in ("train.py", "evaluate.py"):
        assert semmap_imports(REPO / script) <= {"tasks"}, script
