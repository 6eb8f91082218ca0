"""The `capbench` command: the root app, which gathers every module in `capbench.commands`.

This is the one place a `CapbenchError` becomes a message and an exit code: commands
raise, the root group catches, prints one line through rich (no traceback) and exits
with the error's `exit_code`.
"""

from __future__ import annotations

from typing import Any

import typer
from typer.core import TyperGroup

from capbench.commands import command_apps, print_error
from capbench.core.errors import CapbenchError


class _CapbenchGroup(TyperGroup):
    """The root command; every subcommand runs inside its `invoke`."""

    def invoke(self, ctx: typer.Context) -> Any:
        try:
            return super().invoke(ctx)
        except CapbenchError as exc:
            print_error(exc)
            raise typer.Exit(exc.exit_code) from None


app = typer.Typer(
    name="capbench",
    cls=_CapbenchGroup,
    help="Benchmark LLM-written robot code policies on a simulated UR5e tabletop.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)

for _commands in command_apps():
    app.add_typer(_commands)
