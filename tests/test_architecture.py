"""The layering of docs/architecture.md, checked from the source: no import runs upward.

Every `import capbench...` is an arrow, wherever it stands (module top, inside a function,
under `TYPE_CHECKING`): a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "capbench"

# Layer -> the layers it must never import. Lower layers know nothing of higher ones.
_ABOVE_RECORD = {"policy", "standin", "episode", "runner", "executors", "commands", "cli",
                 "report", "rundir", "gateway", "interactive", "config"}
FORBIDDEN: dict[str, set[str]] = {
    "scene": _ABOVE_RECORD | {"tasks", "sim", "llm", "record"},
    "errors": _ABOVE_RECORD | {"tasks", "sim", "llm", "record", "scene"},
    "tasks": _ABOVE_RECORD | {"sim", "llm"},
    "sim": _ABOVE_RECORD | {"tasks", "llm"},
    "record": _ABOVE_RECORD | {"sim", "llm"},
}


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _modules() -> list[tuple[str, Path]]:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(p for p in rel.parts if p != "__init__")
        found.append((name, path))
    return found


def _imports(path: Path) -> set[str]:
    targets: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            targets.add(node.module)
        elif isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
    return {t for t in targets if t == "capbench" or t.startswith("capbench.")}


def upward_imports() -> list[str]:
    """Every arrow that breaks the layering, as 'module -> import'."""
    broken = []
    for name, path in _modules():
        layer = _layer(name)
        for target in sorted(_imports(path)):
            if _layer(target) in FORBIDDEN.get(layer, set()):
                broken.append(f"{name} -> {target}")
    return broken


def test_no_import_runs_upward() -> None:
    assert upward_imports() == []


def test_llm_imports_only_itself_and_errors() -> None:
    broken = [f"{name} -> {target}" for name, path in _modules() if _layer(name) == "llm"
              for target in sorted(_imports(path)) if _layer(target) not in {"llm", "errors"}]
    assert broken == []


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_the_checker_sees_an_upward_import(tmp_path: Path, layer: str) -> None:
    """The check could fail: a planted upward import is reported."""
    planted = tmp_path / "planted.py"
    planted.write_text("def f():\n    from capbench.policy import api\n")
    assert any(_layer(t) in FORBIDDEN[layer] for t in _imports(planted))
