"""The layering of docs/architecture.md, checked from the source: every package imports only
the packages its row of the rule table allows.

Every `import capbench...` is an arrow, wherever it stands (module top, inside a function,
under `TYPE_CHECKING`): a lazy import is still a dependency. `RULES` is the table of
docs/architecture.md ("The pipeline and its layers"); a test keeps the two the same.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "capbench"

# Package -> the capbench packages it may import (besides itself). Top-level modules count as
# packages of their own name (`cli`, `__main__`).
RULES: dict[str, frozenset[str]] = {
    "core": frozenset(),
    "tasks": frozenset({"core"}),
    "isolation": frozenset({"core"}),
    "llm": frozenset({"core"}),
    "results": frozenset({"core", "tasks"}),
    "sim": frozenset({"core", "results"}),
    "policy": frozenset({"core", "tasks", "isolation", "llm", "results", "sim"}),
    "standin": frozenset({"core", "tasks", "isolation", "llm", "policy"}),
    "run": frozenset({"core", "tasks", "isolation", "llm", "results", "sim", "policy", "standin"}),
    "report": frozenset({"core", "tasks", "results", "sim"}),
    "bench": frozenset({"core", "tasks", "isolation", "llm", "results", "sim", "policy",
                        "standin", "run", "report"}),
    "commands": frozenset({"core", "tasks", "isolation", "llm", "results", "sim", "policy",
                           "standin", "run", "report", "bench"}),
    "cli": frozenset({"core", "commands"}),
    "__main__": frozenset({"cli"}),
}


def package_of(module: str) -> str:
    """`capbench.run.config` -> `run`; `capbench.cli` -> `cli`."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def modules() -> list[tuple[str, Path]]:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        found.append((".".join(p for p in rel.parts if p != "__init__"), path))
    return found


def imports(path: Path) -> set[str]:
    """Every capbench module `path` imports; `from capbench import x` is `capbench.x`."""
    targets: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "capbench":
                targets.update(f"capbench.{alias.name}" for alias in node.names)
            else:
                targets.add(node.module)
        elif isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
    return {t for t in targets if t.startswith("capbench.")}


def broken_arrows() -> list[str]:
    """Every arrow the table does not allow, as 'module -> import'."""
    broken = []
    for name, path in modules():
        here = package_of(name)
        allowed = RULES.get(here, frozenset()) | {here}
        broken += [f"{name} -> {t}" for t in sorted(imports(path)) if package_of(t) not in allowed]
    return broken


def test_every_package_has_a_row() -> None:
    packages = {package_of(name) for name, _ in modules()} - {"capbench"}
    assert packages == set(RULES)


def test_no_import_breaks_the_table() -> None:
    assert broken_arrows() == []


def test_the_table_is_the_one_in_the_docs() -> None:
    """docs/architecture.md's table names the same packages and the same allowed imports."""
    text = (REPO / "docs" / "architecture.md").read_text(encoding="utf-8")
    section = text.split("## The pipeline and its layers", 1)[1].split("\n## ", 1)[0]
    documented: dict[str, frozenset[str]] = {}
    for line in section.splitlines():
        row = re.match(r"^\| `([a-z_]+)(?:/|\.py)?` \|.*\| (.*) \|$", line)
        if row:
            may = row.group(2).strip()
            documented[row.group(1)] = frozenset() if may == "nothing" else frozenset(
                re.findall(r"`([a-z_]+)`", may))
    assert documented == RULES


def test_the_table_has_no_cycle() -> None:
    """The table is a layering: the packages can be ordered so every arrow points down."""
    placed: set[str] = set()
    remaining = dict(RULES)
    while remaining:
        ready = [package for package, allowed in remaining.items() if allowed <= placed]
        assert ready, f"a cycle among {sorted(remaining)}"
        placed.update(ready)
        for package in ready:
            del remaining[package]


@pytest.mark.parametrize("package", ["core", "tasks", "isolation", "llm", "sim", "report"])
def test_the_checker_sees_a_forbidden_import(tmp_path: Path, package: str,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """The check could fail: an import the table forbids, planted lazily, is reported."""
    planted = tmp_path / "planted.py"
    planted.write_text("def f():\n    from capbench.commands import run\n", encoding="utf-8")
    name = f"capbench.{package}.planted"
    monkeypatch.setattr(sys.modules[__name__], "modules", lambda: [(name, planted)])
    assert broken_arrows() == [f"{name} -> capbench.commands"]


def test_the_tests_mirror_the_package() -> None:
    """One rule: `tests/<package>/test_<topic>.py`, every folder of tests a Python package named
    for a capbench package, no file that repeats its folder's name as a prefix."""
    tests = REPO / "tests"
    wrong = []
    for folder in sorted(p for p in tests.rglob("*") if p.is_dir() and p.name != "__pycache__"):
        if not any(folder.glob("*.py")):
            continue  # data (hostile snippets, a prompt folder in CaP's format)
        rel = folder.relative_to(tests)
        if len(rel.parts) != 1 or rel.parts[0] not in RULES:
            wrong.append(f"{rel}/ is not a capbench package")
        if not (folder / "__init__.py").is_file():
            wrong.append(f"{rel}/ has no __init__.py")
        wrong += [f"{rel}/{f.name} repeats its folder" for f in folder.glob("test_*.py")
                  if f.name.startswith(f"test_{rel.parts[0]}_")]
    assert wrong == []
