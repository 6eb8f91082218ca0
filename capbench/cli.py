"""The `capbench` command: one Typer sub-app per command group.

Sub-apps import their heavy machinery inside their commands, so `capbench --help`
stays fast (and never imports litellm).
"""

from __future__ import annotations

import typer

from capbench.commands import COMMAND_GROUPS

app = typer.Typer(
    name="capbench",
    help="Benchmark LLM-written robot code policies on a simulated UR5e tabletop.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)

for _group in COMMAND_GROUPS:
    _group.register(app)
