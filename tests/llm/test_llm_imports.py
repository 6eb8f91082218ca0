"""The LLM layer looks only down: `capbench/llm/` imports its own modules and
`capbench.errors`, never the strategies, tasks or stand-ins (checked on the source's AST,
imports inside functions included)."""

from __future__ import annotations

import ast
from pathlib import Path

LLM = Path(__file__).resolve().parents[2] / "capbench" / "llm"


def capbench_imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return {name for name in found if name.split(".")[0] == "capbench"}


def test_the_llm_layer_imports_only_itself_and_errors():
    files = sorted(LLM.glob("*.py"))
    assert len(files) >= 5
    upward = {f.name: sorted(m for m in capbench_imports(f)
                             if m != "capbench.errors" and not m.startswith("capbench.llm"))
              for f in files}
    assert {name: found for name, found in upward.items() if found} == {}


def test_the_check_sees_an_upward_import(tmp_path: Path):
    planted = tmp_path / "x.py"
    planted.write_text("def f():\n    from capbench.policy.cap import NESTED_LMPS\n")
    assert capbench_imports(planted) == {"capbench.policy.cap"}
