"""The CLI's command modules, found by name: each public module here owns one `app`.

A module `capbench/commands/<name>.py` defines `app = typer.Typer(...)`. With a `name`
(`typer.Typer(name="render", ...)`) its commands form the group `capbench render ...`;
without one they sit at the top level (`capbench run`, `capbench validate`). An optional
module constant `ORDER` (default 50, lower first) places it in `capbench --help`. Modules
whose name starts with `_` are helpers, not commands. Commands raise `CapbenchError`
and never catch it: `capbench.cli` turns it into one message and its exit code.
Modules import their heavy machinery inside the commands, so `capbench --help` stays fast.
"""

from __future__ import annotations

import importlib
import pkgutil

import typer
from rich.console import Console
from rich.text import Text

from capbench.core.textsafe import terminal_safe

err_console = Console(stderr=True)


def print_error(exc: BaseException) -> None:
    """A user error as capbench shows it: one line on stderr, no traceback (and no control
    character: a message may quote model text)."""
    err_console.print(Text.assemble(("error:", "bold red"), " ", terminal_safe(str(exc))),
                      soft_wrap=True)


def command_apps() -> list[typer.Typer]:
    """Every command module's `app`, by `ORDER` and then by module name."""
    modules = [importlib.import_module(f"{__name__}.{info.name}")
               for info in pkgutil.iter_modules(__path__) if not info.name.startswith("_")]
    modules.sort(key=lambda m: (getattr(m, "ORDER", 50), m.__name__))
    apps = []
    for module in modules:
        app = getattr(module, "app", None)
        if not isinstance(app, typer.Typer):
            raise TypeError(f"{module.__name__} is a command module without `app = typer.Typer()`")
        apps.append(app)
    return apps
