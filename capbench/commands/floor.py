"""`capbench floor build`: the shipped reference floors, made from real runs of the
no-model baselines (docs/report.md, "The chance floor")."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from capbench.commands._options import output_option
from capbench.core.errors import CapbenchError

console = Console()
ORDER = 25
app = typer.Typer(name="floor", help="The chance floor: reference runs of the no-model "
                  "baselines that every report sets beside each cell.", no_args_is_help=True)

SHIPPED_EPISODES_PER_CELL = 50


def _default_output() -> Path:
    """The package's own floors folder, in a checkout only (an install is not rewritten)."""
    from capbench.report.floor import shipped_floor_path

    folder = shipped_floor_path("any").parent
    if not (folder.parents[2] / "pyproject.toml").is_file():
        raise CapbenchError("this capbench is installed, not a checkout: pass --output DIR "
                            "for the floor files")
    return folder


def build_floor(baseline: str, suite: str, seed: int, episodes_per_cell: int, workers: int,
                runs: Path, output: Path) -> Path:
    """Run `baseline` on the suite (resuming its run directory when there) and write its
    floor file from the run's records; every episode must have ended in a verdict."""
    from capbench.report.floor import FloorEpisode, FloorHeader, write_floor_file
    from capbench.results import rundir
    from capbench.results.provenance import git_state, versions
    from capbench.results.record import RETRYABLE_OUTCOMES
    from capbench.run.floorrun import baseline_config
    from capbench.run.runner import run

    directory = runs / f"{suite}_seed{seed}_{baseline}"
    config = baseline_config(baseline, {"suite": suite, "seed": seed,
                                        "episodes_per_cell": episodes_per_cell},
                             directory, workers)
    resume = (directory / rundir.EPISODES_FILE).is_file()
    summary = run(config, resume=resume, retry_errors=resume)
    records, _ = rundir.read_records(directory / rundir.EPISODES_FILE)
    errors = [r for r in records if r.outcome in RETRYABLE_OUTCOMES]
    if errors:
        raise CapbenchError(
            f"the {baseline} run in {directory} has {len(errors)} episodes in llm_error or "
            f"infra_error (e.g. {errors[0].id}: {errors[0].reason}); no floor file was written. "
            "Run the same command again to retry them")
    if summary.manifest.status != "complete" or len(records) < summary.manifest.planned:
        raise CapbenchError(f"the {baseline} run in {directory} is {summary.manifest.status}; "
                            "run the same command again to finish it")
    header = FloorHeader(baseline=baseline, suite=suite, suite_seed=seed,
                         episodes_per_cell=episodes_per_cell, episodes=len(records),
                         capbench=versions(["capbench"]).get("capbench"),
                         git_commit=git_state()[0])
    path = output / f"{baseline}.jsonl"
    write_floor_file(path, header, [FloorEpisode.of(r) for r in records])
    successes = sum(r.success for r in records)
    console.print(f"wrote {path}: {baseline} on {len(records)} episodes of {suite} (suite seed "
                  f"{seed}), {successes} strict successes", highlight=False)
    return path


@app.command("build")
def build(
    baseline: Annotated[list[str] | None, typer.Option(
        help="A baseline strategy (repeat for several); default: every floor baseline.")] = None,
    suite: Annotated[str, typer.Option(help="Suite whose episodes the floor covers.")] = "table6",
    seed: Annotated[int, typer.Option(help="Suite seed of those episodes.")] = 0,
    episodes_per_cell: Annotated[int, typer.Option(
        min=1, help="Episodes per cell.")] = SHIPPED_EPISODES_PER_CELL,
    workers: Annotated[int, typer.Option(min=1, help="Simulator processes.")] = 1,
    runs: Annotated[Path, typer.Option(
        help="Where the baselines' run directories go (a run found there is resumed).")
    ] = Path("results/floors"),
    output: Annotated[Path | None, output_option(
        "Folder of the floor files <baseline>.jsonl; default: the shipped ones "
        "(capbench/report/floors/ of this checkout).")] = None,
) -> None:
    """Run each baseline on the suite and write its floor file: the only way to make the
    shipped floors (Table VI, suite seed 0, 50 per cell by default)."""
    from capbench.report.floor import FLOOR_BASELINES, shipped_floors

    folder = output if output is not None else _default_output()
    for name in baseline or FLOOR_BASELINES:
        build_floor(name, suite, seed, episodes_per_cell, workers, runs, folder)
    shipped_floors.cache_clear()
