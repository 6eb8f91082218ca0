"""The no-model baselines as runs: the chance floor's configs, and running exactly the
episodes a floor lacks in this process (docs/report.md, "The chance floor").

A floor is an ordinary run of a baseline strategy. `capbench floor build` runs one
through the runner like any config; `capbench report` runs the few episodes a run's
floor lacks here, one after another (a baseline episode costs what an oracle one does),
into the run's cache `RUN/floor/<baseline>/`, itself a run directory.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from capbench.results.record import EpisodeRecord
from capbench.run.config import RunConfig, parse_config
from capbench.run.episode import EpisodeRunner
from capbench.run.runner import recording
from capbench.tasks import Episode


def baseline_config(baseline: str, tasks: dict[str, Any], output_dir: Path,
                    workers: int = 1) -> RunConfig:
    """The config of baseline `baseline` on the episodes `tasks` names (a config's `tasks`)."""
    return parse_config({
        "name": f"floor_{baseline}", "strategy": {"name": baseline}, "tasks": tasks,
        "execution": {"workers": workers}, "output": {"dir": str(output_dir)},
    }, source=f"the floor config of {baseline}")


def run_here(config: RunConfig, episodes: Sequence[Episode],
             on_record: Callable[[EpisodeRecord], None] | None = None) -> list[EpisodeRecord]:
    """Run `episodes` with `config`'s strategy in this process, adding their records to
    its run directory (created, or resumed when it holds this config's run)."""
    runner = EpisodeRunner(config, worker="floor")
    done: list[EpisodeRecord] = []
    try:
        with recording(config, resume=True) as record:
            for episode in episodes:
                result = runner.run(episode)
                record(result)
                done.append(result)
                if on_record is not None:
                    on_record(result)
    finally:
        runner.close()
    return done
