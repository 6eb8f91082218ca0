"""CLI command groups. Each module exposes `register(app)` that adds its commands.

Error handling is shared: `run_cli` turns a `CapbenchError` into a rich message and
its exit code, with no traceback.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType
from typing import TypeVar

import typer
from rich.console import Console

from capbench.errors import CapbenchError

_MODULES = ("run", "report", "tasks", "render", "bench", "interactive")

err_console = Console(stderr=True)
T = TypeVar("T")


def run_cli(fn: Callable[[], T]) -> T:
    """Call `fn`; show a `CapbenchError` as a one-line message and exit with its code."""
    try:
        return fn()
    except CapbenchError as exc:
        err_console.print(f"[bold red]error:[/] {exc}", highlight=False)
        raise typer.Exit(exc.exit_code) from None


COMMAND_GROUPS: list[ModuleType] = [
    importlib.import_module(f"capbench.commands.{name}") for name in _MODULES
]
