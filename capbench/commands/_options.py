"""The CLI's option vocabulary: one spelling per meaning, shared by every command.

`--output/-o` is where a command's results go, `--format` how they are written,
`-n/--limit` how many things to take, `--image-size` the side of a picture in pixels.
`tests/test_cli_options.py` walks the app and refuses synonyms (`--out`, `--json`, ...).
"""

from __future__ import annotations

from typing import Any

import typer

DEFAULT_IMAGE_SIZE = 480  # pixels per view: big enough to read the labels beside objects


def output_option(help: str) -> Any:
    """Where the command's results go (a file or a folder, as `help` says)."""
    return typer.Option("--output", "-o", help=help)


def format_option(help: str = "Output format.") -> Any:
    return typer.Option("--format", help=help)


def limit_option(help: str) -> Any:
    """How many of something to take, at least one."""
    return typer.Option("--limit", "-n", min=1, help=help)


def image_size_option(help: str = "Side of each view, pixels.") -> Any:
    return typer.Option("--image-size", min=32, max=2048, help=help)
