"""The layering of DESIGN.md, read from the imports: no module imports from a layer above it, and the
middle-layer packages talk to each other only through the bottom layer (types, geometry, utils ...).

Relative imports count, and so do the `_target_` strings of configs/: an object a config builds inside another
one's arguments is code that one runs, so it may not come from a layer above it either."""

import ast
from pathlib import Path

import pytest
import yaml

from conftest import REPO

SRC = REPO / "src" / "semmap"
CONFIGS = REPO / "configs"
BOTTOM = {"types", "errors", "classes", "class_sets", "geometry", "utils", "formats", "observation", "__init__"}
MIDDLE = {"data", "models", "refine", "tracking", "mapping", "neural", "evaluation", "export"}
ABOVE_MIDDLE = {"labels", "pipeline"}  # labels: models + refine; pipeline: mapping + evaluation
UPPER = {"tuning", "lit"}  # tuning drives the map pipeline
TOP = {"tasks"}
LAYERS = (BOTTOM, MIDDLE, ABOVE_MIDDLE, UPPER, TOP)


def layer_of(part: str) -> int:
    for rank, names in enumerate(LAYERS):
        if part in names:
            return rank
    raise AssertionError(f"semmap.{part} is in no layer of DESIGN.md: add it to tests/test_layers.py")


def package_of(path: Path) -> list[str]:
    """['semmap', 'mapping'] for src/semmap/mapping/x.py: the package a module's relative imports start from."""
    return ["semmap", *path.relative_to(SRC).parent.parts]


def semmap_imports(path: Path, source: str | None = None) -> set[str]:
    """First component after 'semmap.' of every import in the file (or in `source`, read as that file), at any
    depth (lazy and relative imports count)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text() if source is None else source)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module or ""]
        elif isinstance(node, ast.ImportFrom):
            base = package_of(path)[:len(package_of(path)) - (node.level - 1)]
            module = ".".join(base + ([node.module] if node.module else []))
            names = [module] if node.module else [f"{module}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            if name.startswith("semmap."):
                found.add(name.split(".")[1])
    return found


def layer_violation(own: str, other: str) -> str | None:
    """Why `own` may not use `other`, or None."""
    if other == own:
        return None
    if layer_of(other) > layer_of(own):
        return f"semmap.{other} is a layer above semmap.{own}"
    if layer_of(own) == layer_of("data") == layer_of(other):
        return f"middle-layer packages semmap.{own} and semmap.{other} meet only through the bottom layer"
    return None


MODULES = sorted(p for p in SRC.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(SRC)))
def test_imports_respect_the_layers(path):
    rel = path.relative_to(SRC)
    own = rel.parts[0] if len(rel.parts) > 1 else rel.stem
    layer_of(own)
    for other in semmap_imports(path):
        problem = layer_violation(own, other)
        assert problem is None, f"{rel} imports semmap.{other}: {problem}"


def test_relative_imports_are_read():
    source = "from .fusion import BayesFusion\nfrom ..geometry.scan import scan_keys\nfrom .. import tasks\n"
    assert semmap_imports(SRC / "mapping" / "example.py", source) == {"mapping", "geometry", "tasks"}


def nested_targets(node, parent: str | None = None):
    """(parent _target_ or None, _target_) of every literal _target_ in a parsed YAML tree."""
    if isinstance(node, dict):
        target = node.get("_target_")
        if isinstance(target, str):
            yield parent, target
        for key, value in node.items():
            if key != "_target_":
                yield from nested_targets(value, target if isinstance(target, str) else parent)
    elif isinstance(node, list):
        for item in node:
            yield from nested_targets(item, parent)


CONFIG_FILES = sorted(CONFIGS.rglob("*.yaml"))


@pytest.mark.parametrize("path", CONFIG_FILES, ids=lambda p: str(p.relative_to(CONFIGS)))
def test_config_targets_respect_the_layers(path):
    for parent, target in nested_targets(yaml.safe_load(path.read_text()) or {}):
        if not target.startswith("semmap."):
            continue
        module = SRC.joinpath(*target.split(".")[1:-1])
        assert module.with_suffix(".py").is_file() or (module / "__init__.py").is_file(), \
            f"configs/{path.relative_to(CONFIGS)}: _target_ {target} names no module of src/semmap"
        part = target.split(".")[1]
        layer_of(part)
        if parent and parent.startswith("semmap."):
            problem = layer_violation(parent.split(".")[1], part)
            assert problem is None, f"configs/{path.relative_to(CONFIGS)}: {target} built into {parent}: {problem}"


def test_a_config_that_builds_across_the_layers_is_caught():
    tree = {"_target_": "semmap.mapping.multi_view.MultiViewMap",
            "statistics": {"_target_": "semmap.evaluation.maps.Score2D"}, "fusion": {"_target_": "semmap.utils.x.Y"}}
    problems = [layer_violation(p.split(".")[1], t.split(".")[1]) for p, t in nested_targets(tree) if p]
    assert problems == ["middle-layer packages semmap.mapping and semmap.evaluation meet only through the bottom "
                        "layer", None]


def test_entry_points_only_run_tasks():
    for script in ("train.py", "evaluate.py"):
        assert semmap_imports(REPO / script) <= {"tasks"}, script


def test_tests_mirror_the_package():
    folders = {p.name for p in (REPO / "tests").iterdir() if p.is_dir() and not p.name.startswith((".", "__"))}
    assert folders and all((SRC / name).is_dir() for name in folders), sorted(folders)
    assert not sorted(p.name for p in (REPO / "tests").glob("test_*.py") if p.stem not in ("test_layers", "test_configs"))
