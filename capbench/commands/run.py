"""`capbench run` (run an experiment config), `capbench resume` (continue a run directory)
and `capbench validate` (check a config, run nothing).

Every way a run can stop short (Ctrl-C, the budget, the circuit breaker, episodes that
failed outside the policy) ends with the exact command that continues that directory.
"""

from __future__ import annotations

import json
import math
import shlex
from collections.abc import Sequence
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.table import Table

from capbench.commands import err_console
from capbench.commands._options import limit_option, output_option
from capbench.core.errors import RunError
from capbench.core.textsafe import markup_safe

if TYPE_CHECKING:
    from capbench.results.rundir import Contamination
    from capbench.run.config import RunConfig
    from capbench.run.runner import RunSummary

console = Console()
app = typer.Typer()
ORDER = 10

# Exit code of a run that finished but has episodes that failed outside the policy
# (llm_error, infra_error): the table is not final until they are retried.
EXIT_EPISODE_ERRORS = 3
# Exit code of a run that stopped at its budget (llm.max_cost_usd / --max-cost): resumable.
EXIT_BUDGET = 4
# Exit code of a run its circuit breaker stopped (the provider kept failing): resumable.
EXIT_BREAKER = 5
EXIT_INTERRUPTED = 130

ConfigArg = Annotated[Path, typer.Argument(help="Experiment YAML, e.g. configs/demo.yaml.")]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a field, YAML-typed: --set tasks.episodes_per_cell=5."),
]
WorkersOption = Annotated[
    int | None, typer.Option(min=1, help="Simulator processes (execution.workers).")]
InFlightOption = Annotated[
    int | None, typer.Option("--in-flight", min=1, help="Episodes at once (execution.in_flight).")]
MaxCostOption = Annotated[
    float | None, typer.Option("--max-cost", min=0.0, help="Budget in USD (llm.max_cost_usd).")]
LimitOption = Annotated[int | None, limit_option(
    "Run only the first N episodes of the plan (a resume keeps the run's own).")]
RetryOption = Annotated[bool, typer.Option(
    "--retry-errors", help="With --resume, also rerun llm_error and infra_error episodes.")]
ProgressOption = Annotated[bool, typer.Option(help="Show the progress bar.")]
PreflightCallOption = Annotated[bool, typer.Option(
    "--preflight-call/--no-preflight-call",
    help="Before any episode, make one 1-token call to each model.")]


def _shorthands(*, workers: int | None = None, in_flight: int | None = None,
                max_cost: float | None = None, model: str | None = None,
                api_base: str | None = None, strategy: str | None = None,
                output: Path | None = None) -> list[str]:
    """The `--set` overrides the shorthand options stand for (strings JSON-quoted, so
    a model named `1.5` stays a string)."""
    fields = {"execution.workers": workers, "execution.in_flight": in_flight,
              "llm.max_cost_usd": max_cost, "llm.model": model, "llm.api_base": api_base,
              "strategy.name": strategy, "output.dir": output}
    return [f"{field}={json.dumps(value if not isinstance(value, Path) else str(value))}"
            for field, value in fields.items() if value is not None]


@app.command("run")
def run_command(
    config: Annotated[Path | None, typer.Argument(
        help="Experiment YAML, e.g. configs/demo.yaml; with --resume -o DIR it may be left "
             "out (the run directory knows its config).")] = None,
    model: Annotated[str | None, typer.Option("--model", help="The model (llm.model).")] = None,
    api_base: Annotated[str | None, typer.Option(
        "--api-base", help="OpenAI-compatible server URL (llm.api_base).")] = None,
    strategy: Annotated[str | None, typer.Option(
        "--strategy", help="The strategy (strategy.name).")] = None,
    workers: WorkersOption = None,
    in_flight: InFlightOption = None,
    max_cost: MaxCostOption = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Print the plan and its expected cost; call nothing.")
    ] = False,
    limit: LimitOption = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue the run in the output dir (-o).")
    ] = False,
    retry_errors: RetryOption = False,
    output: Annotated[Path | None, output_option(
        "Run directory (output.dir); default: a fresh results/<name>/<time>.")] = None,
    set_: SetOption = None,
    progress: ProgressOption = True,
    preflight_call: PreflightCallOption = True,
) -> None:
    """Run an experiment: every episode of the config, streamed to DIR/episodes.jsonl."""
    from capbench.run.executors.local import started_ahead

    # Every local run needs a worker: the first started before the command line was
    # parsed (`workers_ahead`), the others of --workers N start now, and they import while
    # this process reads the config and plans (a Ray run ends them unused).
    ahead = 0 if dry_run else min(workers or 1, limit or workers or 1)
    with started_ahead(ahead):
        from capbench.run.config import load_config

        overrides = [*(set_ or []), *_shorthands(
            workers=workers, in_flight=in_flight, max_cost=max_cost, model=model,
            api_base=api_base, strategy=strategy, output=output)]
        if config is None:
            if not (resume and output is not None):
                raise RunError("capbench run needs a CONFIG (e.g. configs/demo.yaml), or "
                               "--resume -o DIR to continue the run in DIR")
            cfg = _run_directory_config(output, overrides)
        else:
            cfg = load_config(config, overrides)
        if dry_run:
            from capbench.run.dryrun import estimate, print_estimate
            from capbench.run.resolve import settle

            _warn_contamination(settle(cfg).contamination)
            print_estimate(console, estimate(cfg, limit=limit))
            return
        _execute(cfg, limit=limit, resume=resume, retry_errors=retry_errors, progress=progress,
                 preflight_call=preflight_call)


def workers_ahead(argv: Sequence[str]) -> AbstractContextManager[None]:
    """Start the workers of a `capbench run` now, before typer parses `argv` (about 0.1 s
    of CPU), ending them with the block if the run does not take them: as many as
    `run_command` would (`--workers N`, at most `-n K`; one by default). Only a plain look
    at `argv`: a `--help` or a `--dry-run` anywhere starts none, a value typer would refuse
    starts one (typer then says what is wrong). Any other command imports nothing of
    `capbench.run` here (the report renders where it cannot be imported)."""
    if not argv or argv[0] != "run" or {"--help", "--dry-run"} & set(argv):
        return nullcontext()
    from capbench.run.executors.local import started_ahead

    workers = _count(argv, ("--workers",)) or 1
    return started_ahead(min(workers, _count(argv, ("--limit", "-n")) or workers))


def _count(argv: Sequence[str], names: tuple[str, ...]) -> int | None:
    """The last positive whole number given to one of the options `names` in `argv`."""
    found = None
    for i, arg in enumerate(argv):
        name, equals, value = arg.partition("=")
        if name in names:
            value = value if equals else (argv[i + 1] if i + 1 < len(argv) else "")
            found = int(value) if value.isdigit() and int(value) > 0 else 1
    return found


@app.command("resume")
def resume_command(
    directory: Annotated[Path, typer.Argument(
        help="The run directory to continue, e.g. results/demo/20261221-101500.")],
    workers: WorkersOption = None,
    in_flight: InFlightOption = None,
    max_cost: MaxCostOption = None,
    limit: LimitOption = None,
    retry_errors: RetryOption = False,
    set_: SetOption = None,
    progress: ProgressOption = True,
    preflight_call: PreflightCallOption = True,
) -> None:
    """Continue a run directory with its own config: run what is missing or was cut off
    (the runner settles it and refuses one that settles differently from its run)."""
    overrides = [*(set_ or []), *_shorthands(workers=workers, in_flight=in_flight,
                                             max_cost=max_cost, output=directory)]
    cfg = _run_directory_config(directory, overrides)
    _execute(cfg, limit=limit, resume=True, retry_errors=retry_errors, progress=progress,
             preflight_call=preflight_call)


def _run_directory_config(directory: Path, overrides: list[str]) -> RunConfig:
    """The config a run directory was run with (`config.resolved.yaml`), plus `overrides`;
    a change that could alter an outcome is refused later, naming the field."""
    from capbench.results import rundir
    from capbench.run.config import load_config

    written = directory / rundir.CONFIG_FILE
    if not written.is_file():
        runs = rundir.runs_in(directory)
        if runs:
            raise RunError(f"{directory} holds {len(runs)} run(s), not one run; resume one of "
                           f"them, e.g. the newest: capbench resume {_shown(runs[-1])}")
        raise RunError(f"{directory} is not a run directory (it has no {rundir.CONFIG_FILE}); "
                       "pass the directory `capbench run` printed")
    return load_config(written, overrides)


def resume_hint(directory: Path, *, retry_errors: bool = False,
                max_cost: float | None = None) -> str:
    """The exact command that continues the run in `directory`."""
    words = ["capbench", "resume", _shown(directory)]
    if retry_errors:
        words.append("--retry-errors")
    if max_cost is not None:
        words += ["--max-cost", f"{max_cost:g}"]
    return " ".join(words)


def _shown(directory: Path) -> str:
    """`directory` as the user would type it here: relative below the current folder."""
    path = directory.resolve()
    try:
        text = str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        text = str(path)
    return shlex.quote(text)


def _execute(cfg: RunConfig, *, limit: int | None, resume: bool, retry_errors: bool,
             progress: bool, preflight_call: bool) -> None:
    """Run (or resume) and exit with the code that says how it ended, with the hint."""
    from capbench.results.record import RETRYABLE_OUTCOMES
    from capbench.run import runner

    try:
        summary = runner.run(cfg, limit=limit, resume=resume, retry_errors=retry_errors,
                             progress=progress, preflight_call=preflight_call,
                             on_settled=lambda settled: _warn_contamination(settled.contamination))
    except runner.Interrupted as stop:
        err_console.print(
            "[yellow]interrupted:[/] finished episodes are kept, the ones cut off are "
            f"recorded and run again; continue with `{markup_safe(resume_hint(stop.directory))}`",
            highlight=False, soft_wrap=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    except KeyboardInterrupt:
        err_console.print("[yellow]interrupted[/] before the run started; nothing was written",
                          highlight=False)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    manifest = summary.manifest
    if summary.untouched:
        console.print(f"{markup_safe(summary.directory)} is complete ({manifest.done}/"
                      f"{manifest.planned} episodes): nothing to run, nothing changed",
                      highlight=False, soft_wrap=True)
    else:
        _print_summary(summary)
    errored = sum(manifest.counts.get(o, 0) for o in RETRYABLE_OUTCOMES)
    if manifest.status == "stopped_by_breaker":
        err_console.print(
            f"[red]stopped by the circuit breaker:[/] {markup_safe(manifest.error)}\nFix the "
            "provider (or the key), then continue with "
            f"`{markup_safe(resume_hint(summary.directory, retry_errors=True))}`"
            " (it reruns the episodes that failed and the ones cut off)",
            highlight=False, soft_wrap=True, markup=True)
        raise typer.Exit(EXIT_BREAKER)
    if manifest.status == "stopped_at_budget":
        cap = cfg.llm.max_cost_usd if cfg.llm is not None else None
        larger = None if cap is None else math.ceil(cap * 200) / 100  # twice, in cents
        err_console.print(
            f"[yellow]stopped at budget:[/] {markup_safe(manifest.error)}. The episodes cut "
            f"off are recorded as such and run again; continue with a larger budget: "
            f"`{markup_safe(resume_hint(summary.directory, max_cost=larger))}`",
            highlight=False, soft_wrap=True)
        raise typer.Exit(EXIT_BUDGET)
    if errored:
        err_console.print(
            f"[yellow]{errored} episode(s) ended in llm_error or infra_error[/] (not the "
            f"policy's fault; see their `reason`): retry them with "
            f"`{markup_safe(resume_hint(summary.directory, retry_errors=True))}`", highlight=False,
            soft_wrap=True)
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
    walls = [i.wall_s or 0.0 for i in manifest.invocations]
    wall = f"wall {walls[-1]:.1f} s" if len(walls) < 2 else (
        f"wall {walls[-1]:.1f} s this time, {sum(walls):.1f} s over {len(walls)} invocations")
    found = manifest.contamination
    if found is not None and found.hits:
        err_console.print(f"[yellow]contamination:[/] {found.summary()}: "
                          + ", ".join(found.cells), highlight=False, soft_wrap=True)
    console.print(
        f"cost {cost} (new calls ${manifest.llm_spent_usd:.4f} over the run), {wall} -> "
        f"{markup_safe(summary.directory)}\ntables: capbench report "
        f"{markup_safe(_shown(summary.directory))}", highlight=False, soft_wrap=True,
    )


@app.command("validate")
def validate_command(
    config: ConfigArg,
    set_: SetOption = None,
    show: Annotated[bool, typer.Option("--show", help="Print the resolved config.")] = False,
) -> None:
    """Check a config (schema, strategy options, cassette) without running anything."""
    from capbench.run.config import load_config
    from capbench.run.episode import plan_episodes
    from capbench.run.resolve import settle

    cfg = load_config(config, list(set_ or []))
    episodes = plan_episodes(cfg)
    settled = settle(cfg, episodes)
    cells = len({(ep.split, ep.template) for ep in episodes})
    console.print(
        f"{config}: valid; {len(episodes)} episodes ({cells} cells x "
        f"{cfg.tasks.episodes_per_cell}, suite {cfg.tasks.suite}), {settled.run.label}, "
        f"output {cfg.output_dir if cfg.output.dir else cfg.output_dir / '<time>'}",
        highlight=False, soft_wrap=True,
    )
    _warn_contamination(settled.contamination)
    if show:
        import yaml

        console.print(yaml.safe_dump(cfg.resolved(), sort_keys=False), highlight=False,
                      soft_wrap=True)


def _warn_contamination(found: Contamination | None) -> None:
    """Name each unseen-split word in the prompts in use, and when the scan checked the
    plan's episodes how many of them it flags; a warning, never a failure."""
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
