"""The CLI's shape: one registration style, one error handler, one option vocabulary."""

from __future__ import annotations

import ast
from enum import Enum
from pathlib import Path
from typing import Any

import typer
from typer.testing import CliRunner

from capbench.cli import app
from capbench.commands import command_apps

COMMANDS = Path(__file__).resolve().parents[2] / "capbench" / "commands"
# Spellings that mean the same as one of the vocabulary's options.
SYNONYMS = {
    "--out": "--output", "--outdir": "--output", "--out-dir": "--output",
    "--output-dir": "--output", "--dest": "--output", "--images": "--output",
    "--json": "--format json", "--fmt": "--format", "--as": "--format",
    "--count": "--limit", "--num": "--limit", "--number": "--limit", "--max": "--limit",
    "--first": "--limit", "--size": "--image-size", "--img-size": "--image-size",
}
SHORT = {"-o": "--output", "-n": "--limit"}


def _params() -> list[tuple[str, Any]]:
    """Every (command path, parameter) of the app, walked from the root command."""
    found: list[tuple[str, Any]] = []

    def walk(command: Any, path: str) -> None:
        found.extend((path, param) for param in command.params)
        for name, sub in getattr(command, "commands", {}).items():
            walk(sub, f"{path} {name}")

    walk(typer.main.get_command(app), "capbench")
    return found


def test_the_app_has_the_commands_of_every_module() -> None:
    root = typer.main.get_command(app)
    assert {"run", "validate", "report", "show", "tasks", "render", "bench", "init"} <= set(
        root.commands)
    modules = [p.stem for p in COMMANDS.glob("*.py") if not p.stem.startswith("_")]
    assert len(command_apps()) == len(modules)


def test_no_option_is_a_synonym_of_the_vocabulary() -> None:
    bad = [f"{path} {name} (say {SYNONYMS[name]})" for path, param in _params()
           for name in param.opts if name in SYNONYMS and not param.is_flag]
    assert not bad, bad


def test_short_names_always_come_with_their_long_name() -> None:
    seen = set()
    for path, param in _params():
        for short, long in SHORT.items():
            if short in param.opts or long in param.opts:
                assert {short, long} <= set(param.opts), f"{path}: {param.opts}"
                seen.add(long)
        others = [o for o in param.opts if len(o) == 2 and o.startswith("-") and o not in SHORT]
        assert not others, f"{path}: a short option outside the vocabulary: {others}"
    assert seen == {"--output", "--limit"}


def test_every_format_option_is_a_choice_spelled_the_same() -> None:
    formats = [(path, param) for path, param in _params() if "--format" in param.opts]
    assert len(formats) >= 4
    for path, param in formats:
        assert param.opts == ["--format"], path
        choices = param.type_descriptor.annotation
        assert issubclass(choices, Enum), path
        assert "table" in {c.value for c in choices}, f"{path}: the terminal format is 'table'"


def test_every_limit_takes_at_least_one() -> None:
    limits = [(path, param) for path, param in _params() if "--limit" in param.opts]
    assert limits
    for path, param in limits:
        assert param.type_descriptor.annotation in (int, int | None) and param.min == 1, path


def test_no_command_module_turns_capbench_errors_into_exits_itself() -> None:
    """Only the root group maps a `CapbenchError` to an exit code. A command that must go
    on after one (chat's session) shows it through `print_error` and exits nothing."""
    for path in COMMANDS.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ExceptHandler) and node.type is not None:
                caught = ast.unparse(node.type)
                if "CapbenchError" not in caught:
                    continue
                body = ast.unparse(ast.Module(body=node.body, type_ignores=[]))
                assert "print_error(" in body and "Exit" not in body and "raise" not in body, (
                    f"{path.name} handles {caught} itself")


def test_a_capbench_error_is_one_line_and_its_exit_code(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["validate", str(tmp_path / "missing.yaml")])
    assert result.exit_code == 2  # ConfigError.exit_code
    assert result.output == f"error: config file not found: {tmp_path / 'missing.yaml'}\n"
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
