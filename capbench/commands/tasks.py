"""`capbench tasks`: the suites, their cells and sampled instructions; `tasks show` one episode."""

from __future__ import annotations

import json
import textwrap
from dataclasses import asdict, is_dataclass
from enum import Enum
from typing import Annotated, Any

import typer
from rich.console import Console

from capbench.commands._options import format_option
from capbench.core.errors import ConfigError

console = Console()
ORDER = 30
app = typer.Typer(
    name="tasks",
    help="The task suite: suites, cells, sampled instructions, single episodes.",
    invoke_without_command=True,
)


class Format(str, Enum):
    table = "table"
    json = "json"


SuiteOption = Annotated[str, typer.Option(help="Suite: table6 (CaP Table VI) or fig2.")]
SeedOption = Annotated[int, typer.Option(help="Suite seed: the same seed, the same episodes.")]
FormatOption = Annotated[Format, format_option()]


def _episode_json(episode: Any) -> dict[str, Any]:
    goal = asdict(episode.goal) if is_dataclass(episode.goal) else repr(episode.goal)
    return {
        "id": episode.id,
        "seed": episode.seed,
        "instruction": episode.instruction,
        "attributes": dict(episode.attributes),
        "objects": [
            {"name": o.name, "kind": o.kind, "x": o.x, "y": o.y} for o in episode.scene.objects
        ],
        "goal": goal,
    }


def overview(suite: str, seed: int, examples: int) -> dict[str, Any]:
    """The suite's cells, each with its template and `examples` sampled episodes."""
    from capbench.tasks import SPLIT_VOCAB, SUITES, build_episode, get_template, suite_cells

    cells = []
    for cell in suite_cells(suite):
        template = get_template(cell.template)
        episodes = [build_episode(suite, seed, cell, i) for i in range(examples)]
        cells.append({
            "split": cell.split,
            "template": cell.template,
            "text": template.text,
            "seen_instruction": template.seen_instruction,
            "examples": [_episode_json(e) for e in episodes],
        })
    return {
        "suites": {name: len(suite_cells) for name, suite_cells in SUITES.items()},
        "suite": suite,
        "seed": seed,
        "vocabulary": {split: asdict(vocab) for split, vocab in SPLIT_VOCAB.items()},
        "cells": cells,
    }


def overview_lines(data: dict[str, Any], width: int) -> list[tuple[str, str]]:
    """The overview as (text, style) lines no wider than `width`, words never broken: a
    heading per split, then each template with its wording and its sampled instructions."""
    width = max(width, 40)

    def wrap(text: str, first: str, rest: str) -> list[str]:
        return textwrap.wrap(text, width, initial_indent=first, subsequent_indent=rest,
                             break_long_words=False, break_on_hyphens=False)

    suites = ", ".join(f"{name} ({n} cells)" for name, n in data["suites"].items())
    lines = [(line, "bold") for line in wrap(
        f"suite {data['suite']}, seed {data['seed']}; suites: {suites}", "", "")]
    previous = None
    for cell in data["cells"]:
        if cell["split"] != previous:
            lines += [("", ""), (cell["split"], "bold cyan")]
            previous = cell["split"]
        lines += [(line, "") for line in wrap(f"{cell['template']}: {cell['text']}", "  ",
                                               "      ")]
        for example in cell["examples"]:
            lines += [(line, "dim") for line in wrap(example["instruction"], "    - ",
                                                      "      ")]
    return lines


def _print_overview(data: dict[str, Any]) -> None:
    from rich.text import Text

    for line, style in overview_lines(data, console.width):
        console.print(Text(line, style=style), overflow="ignore", crop=False)


def _show(episode_id: str, suite: str, seed: int, fmt: Format) -> None:
    from rich.syntax import Syntax

    from capbench.tasks import Cell, build_episode, get_template

    parts = episode_id.split("/")
    if len(parts) != 3 or not parts[2].isdigit():
        raise ConfigError(f"episode id {episode_id!r} is not '<split>/<template>/<index>'")
    episode = build_episode(suite, seed, Cell(parts[0], parts[1]), int(parts[2]))
    template = get_template(episode.template)
    program = template.program(episode.attributes)
    movers = list(template.movers(episode.goal))
    if fmt is Format.json:
        typer.echo(json.dumps({**_episode_json(episode), "may_move": movers,
                               "oracle_program": program}, indent=2))
        return
    console.print(f"[bold]{episode.instruction}[/]  ({episode.id}, seed {episode.seed})")
    for o in episode.scene.objects:
        console.print(f"  {o.name:14} x {o.x:+.4f}  y {o.y:+.4f}", highlight=False)
    console.print(f"goal: {episode.goal}", highlight=False)
    console.print(f"may move: {', '.join(movers)} (anything else moved fails strict success)",
                  highlight=False)
    console.print("oracle program:")
    console.print(Syntax(program, "python", word_wrap=True))


@app.callback()
def tasks(
    ctx: typer.Context,
    suite: SuiteOption = "table6",
    seed: SeedOption = 0,
    examples: Annotated[int, typer.Option(min=0, help="Sampled episodes per cell.")] = 2,
    fmt: FormatOption = Format.table,
) -> None:
    """Show a suite's cells with a few sampled instructions each."""
    if ctx.invoked_subcommand is not None:
        return
    data = overview(suite, seed, examples)
    if fmt is Format.json:
        typer.echo(json.dumps(data, indent=2))
    else:
        _print_overview(data)


@app.command("show")
def show(
    episode_id: Annotated[str, typer.Argument(help="'<split>/<template>/<index>'.")],
    suite: SuiteOption = "table6",
    seed: SeedOption = 0,
    fmt: FormatOption = Format.table,
) -> None:
    """One episode: instruction, scene, ground truth and the oracle's program."""
    _show(episode_id, suite, seed, fmt)
