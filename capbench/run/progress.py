"""The run's progress bar on stderr: done/total, success so far, cost so far, ETA."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from capbench.core.textsafe import markup_safe
from capbench.results.record import RETRYABLE_OUTCOMES, EpisodeRecord
from capbench.results.rundir import Manifest


class Bar:
    """Updated by the runner after each record."""

    def __init__(self, progress: Progress, manifest: Manifest) -> None:
        self._progress = progress
        self._task = progress.add_task(
            markup_safe(manifest.name), total=manifest.planned, completed=manifest.done,
            **_fields(manifest),
        )

    def __call__(self, record: EpisodeRecord, manifest: Manifest) -> None:
        self._progress.update(self._task, completed=manifest.done, **_fields(manifest))


def _fields(manifest: Manifest) -> dict[str, str]:
    counts = manifest.counts
    judged = sum(n for o, n in counts.items() if o not in RETRYABLE_OUTCOMES)
    errors = sum(counts[o] for o in RETRYABLE_OUTCOMES)
    rate = f"{100 * counts['success'] / judged:.0f}%" if judged else "-"
    cost = "cost ?" if manifest.cost_usd is None else f"${manifest.cost_usd:.4f}"
    extra = f" [yellow]{errors} errors[/]" if errors else ""
    return {"success": f"success {counts['success']}/{judged} ({rate}){extra}", "cost": cost}


@contextmanager
def progress_bar(enabled: bool, manifest: Manifest) -> Iterator[Bar | None]:
    if not enabled:
        yield None
        return
    columns = (
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[success]}"), TextColumn("{task.fields[cost]}"),
        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
    )
    with Progress(*columns, console=Console(stderr=True)) as progress:
        yield Bar(progress, manifest)
