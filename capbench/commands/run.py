"""`capbench run` (run an experiment config) and `capbench validate` (check one, run nothing)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
import yaml
from rich.console import Console
from rich.table import Table

from capbench.commands import err_console
from capbench.commands._options import limit_option, output_option
from capbench.textsafe import markup_safe

if TYPE_CHECKING:
    from collections.abc import Sequence

    from capbench.config import RunConfig
    from capbench.runner import RunSummary
    from capbench.tasks.base import Episode

console = Console()
app = typer.Typer()
ORDER = 10

# Exit code of a run that finished but has episodes that failed outside the policy
# (llm_error, infra_error): the table is not final until they are retried.
EXIT_EPISODE_ERRORS = 3
# Exit code of a run that stopped at its budget (llm.max_cost_usd / --max-cost): resumable.
EXIT_BUDGET = 4

ConfigArg = Annotated[Path, typer.Argument(help="Experiment YAML, e.g. configs/demo.yaml.")]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a field, YAML-typed: --set tasks.episodes_per_cell=5."),
]


@app.command("run")
def run_command(
    config: ConfigArg,
    workers: Annotated[
        int | None, typer.Option(min=1, help="Simulator processes (execution.workers).")
    ] = None,
    in_flight: Annotated[
        int | None, typer.Option("--in-flight", min=1,
                                 help="Episodes at once (execution.in_flight).")
    ] = None,
    max_cost: Annotated[
        float | None, typer.Option("--max-cost", min=0.0,
                                   help="Budget in USD (llm.max_cost_usd).")
    ] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Print the plan and its expected cost; call nothing.")
    ] = False,
    limit: Annotated[int | None, limit_option("Run only the first N episodes of the plan.")] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue the run in the output dir.")
    ] = False,
    retry_errors: Annotated[
        bool,
        typer.Option("--retry-errors",
                     help="With --resume, also rerun llm_error and infra_error episodes."),
    ] = False,
    output: Annotated[Path | None, output_option("Run directory (output.dir).")] = None,
    set_: SetOption = None,
    progress: Annotated[bool, typer.Option(help="Show the progress bar.")] = True,
) -> None:
    """Run an experiment: every episode of the config, streamed to DIR/episodes.jsonl."""
    from capbench import runner
    from capbench.config import check_runnable, load_config
    from capbench.record import RETRYABLE_OUTCOMES

    overrides = list(set_ or [])
    if workers is not None:
        overrides.append(f"execution.workers={workers}")
    if in_flight is not None:
        overrides.append(f"execution.in_flight={in_flight}")
    if max_cost is not None:
        overrides.append(f"llm.max_cost_usd={max_cost}")
    if output is not None:
        overrides.append(f"output.dir={output}")

    cfg = load_config(config, overrides)
    check_runnable(cfg)
    _warn_contamination(cfg)
    if dry_run:
        from capbench.dryrun import estimate, print_estimate

        print_estimate(console, estimate(cfg, limit=limit))
        return
    try:
        summary = runner.run(cfg, limit=limit, resume=resume, retry_errors=retry_errors,
                             progress=progress)
    except KeyboardInterrupt:
        err_console.print(
            "[yellow]interrupted:[/] finished episodes are kept; continue with "
            f"`capbench run {config} --resume` (same --set/--output)", highlight=False,
        )
        raise typer.Exit(130) from None
    _print_summary(summary)
    if summary.manifest.status == "stopped_at_budget":
        err_console.print(
            f"[yellow]stopped at budget:[/] {markup_safe(summary.manifest.error)}. The episodes "
            f"cut off are not recorded; continue with `capbench run {config} --resume "
            "--max-cost USD` (a larger budget; same --set/--output)", highlight=False,
        )
        raise typer.Exit(EXIT_BUDGET)
    errored = sum(summary.manifest.counts.get(o, 0) for o in RETRYABLE_OUTCOMES)
    if errored:
        err_console.print(
            f"[yellow]{errored} episode(s) ended in llm_error or infra_error[/] (not the "
            f"policy's fault; see their `reason`): retry them with `capbench run {config} "
            "--resume --retry-errors` (same --set/--output)", highlight=False,
        )
        raise typer.Exit(EXIT_EPISODE_ERRORS)


def _print_summary(summary: RunSummary) -> None:
    manifest = summary.manifest
    console.print(f"{markup_safe(manifest.name)}: {manifest.done}/{manifest.planned} episodes",
                  highlight=False)
    table = Table()
    table.add_column("outcome")
    table.add_column("episodes", justify="right")
    for outcome, count in manifest.counts.items():
        if count:
            table.add_row(outcome, str(count))
    console.print(table)
    cost = "unknown" if manifest.cost_usd is None else f"${manifest.cost_usd:.4f}"
    found = manifest.contamination
    if found is not None and found.hits:
        err_console.print(f"[yellow]contamination:[/] {found.summary()}: "
                          + ", ".join(found.cells), highlight=False, soft_wrap=True)
    console.print(
        f"cost {cost} (new calls ${manifest.llm_spent_usd:.4f} over the run), wall "
        f"{summary.stats.wall_s:.1f} s -> {markup_safe(summary.directory)}\n"
        f"tables: capbench report {markup_safe(summary.directory)}", highlight=False,
        soft_wrap=True,
    )


@app.command("validate")
def validate_command(
    config: ConfigArg,
    set_: SetOption = None,
    show: Annotated[bool, typer.Option("--show", help="Print the resolved config.")] = False,
) -> None:
    """Check a config (schema, strategy options, cassette) without running anything."""
    from capbench.config import check_runnable, load_config
    from capbench.episode import plan_episodes

    cfg = load_config(config, list(set_ or []))
    check_runnable(cfg)
    episodes = plan_episodes(cfg)
    cells = len({(ep.split, ep.template) for ep in episodes})
    console.print(
        f"{config}: valid; {len(episodes)} episodes ({cells} cells x "
        f"{cfg.tasks.episodes_per_cell}, suite {cfg.tasks.suite}), {cfg.label}, "
        f"output {cfg.output_dir}",
        highlight=False, soft_wrap=True,
    )
    _warn_contamination(cfg, episodes)
    if show:
        console.print(yaml.safe_dump(cfg.resolved(), sort_keys=False), highlight=False,
                      soft_wrap=True)


def _warn_contamination(cfg: RunConfig, episodes: Sequence[Episode] | None = None) -> None:
    """Name each unseen-split word in the prompts in use, and with `episodes` how many of
    them it flags; a warning, never a failure."""
    from capbench.contamination import scan_config

    found = scan_config(cfg, episodes)
    if found is None or not found.hits:
        return
    flagged = (f"{found.summary()} (those whose own instruction holds a word shown): "
               + ", ".join(found.cells) if found.episodes is not None else
               "the run flags each episode whose own instruction holds one")
    err_console.print(
        f"[yellow]contamination:[/] the prompts in use show {len(found.hits)} unseen-split "
        f"word(s); {flagged}; the manifest and the report keep it", highlight=False,
        soft_wrap=True)
    for line in found.lines():
        err_console.print(f"  {line}", highlight=False, markup=False, soft_wrap=True)
