"""`capbench report` (success tables of runs) and `capbench show` (one episode)."""

from __future__ import annotations

import itertools
import json
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console

from capbench.commands._options import (
    DEFAULT_IMAGE_SIZE,
    format_option,
    image_size_option,
    output_option,
)
from capbench.core.errors import CapbenchError
from capbench.core.textsafe import markup_safe, terminal_safe

if TYPE_CHECKING:
    from capbench.report import Run
    from capbench.results.record import EpisodeRecord
    from capbench.tasks import Episode

console = Console()
err_console = Console(stderr=True)
app = typer.Typer()
ORDER = 20
# The gallery shows a picture (two views) 32rem wide, about 256 px per view: 320 px per
# view stays sharp and keeps the page light (1.4 MB for the demo's 30 episodes).
HTML_IMAGE_SIZE = 320


class PaperChoice(str, Enum):
    fig2 = "fig2"
    table6 = "table6"


class GradingChoice(str, Enum):
    strict = "strict"
    lenient = "lenient"


class Format(str, Enum):
    table = "table"
    markdown = "markdown"
    csv = "csv"
    json = "json"
    html = "html"


def _write(text: str, output: Path | None) -> None:
    if output is None:
        typer.echo(terminal_safe(text), nl=not text.endswith("\n"))
        return
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(text, encoding="utf-8")
    console.print(f"wrote {output}", highlight=False)


def _fill_floors(runs: list[Run], baselines: tuple[str, ...]) -> None:
    """Compute the floors each run lacks (its attempts of this capbench's versions that
    neither the shipped floors nor its cache hold) into `RUN/floor/<baseline>/`, saying so
    on stderr. Attempts that cannot get one keep none; the report's footnote says why. A
    stale cache (of another config or capbench version) is removed and made anew."""
    import shutil

    from capbench.core.errors import RunError
    from capbench.report.floor import FloorBook, cache_dir, computable, episode_source
    from capbench.results import rundir
    from capbench.tasks import Cell, build_episode

    for run in runs:
        source = episode_source(run)
        config_tasks = (rundir.read_config(run.path) or {}).get("tasks")
        if isinstance(source, str) or not isinstance(config_tasks, dict):
            continue
        _, seed = source
        for baseline in baselines:
            directory = cache_dir(run.path, baseline)
            for retry in (False, True):
                todo = [r for r in FloorBook.for_run(run, (baseline,)).missing(run)
                        if computable(r)]
                if not todo:
                    break
                try:
                    _compute_floor(baseline, config_tasks, directory, [
                        build_episode(r.suite, seed, Cell(r.split, r.template), r.index)
                        for r in todo])
                    break
                except RunError as exc:
                    if retry:
                        raise
                    err_console.print(f"{directory} is stale ({str(exc).splitlines()[0]}); "
                                      "computing it anew", highlight=False)
                    shutil.rmtree(directory)


def _compute_floor(baseline: str, tasks: dict[str, Any], directory: Path,
                   episodes: list[Episode]) -> None:
    """Run `baseline` on `episodes` here, into the cache `directory`."""
    import time

    from capbench.run.floorrun import baseline_config, run_here

    err_console.print(f"computing the {baseline} floor of {len(episodes)} episodes into "
                      f"{directory} (--no-floor skips this)", highlight=False)
    counter = itertools.count(1)

    def tick(_: EpisodeRecord) -> None:
        if (done := next(counter)) % 100 == 0:
            err_console.print(f"  {done}/{len(episodes)}", highlight=False)

    start = time.perf_counter()
    run_here(baseline_config(baseline, tasks, directory), episodes, tick)
    err_console.print(f"  done in {time.perf_counter() - start:.1f} s", highlight=False)


def _report(runs: list[Path], paper: PaperChoice | None, fmt: Format, output: Path | None,
            plot: Path | None, images: bool, gallery_max: int, image_size: int,
            grading: GradingChoice, floor: bool = True,
            noise_plot: Path | None = None) -> None:
    from capbench import report as rep
    from capbench.report.floor import FLOOR_BASELINES

    loaded = [rep.load_run(path) for path in runs]
    if floor:
        _fill_floors(loaded, FLOOR_BASELINES)
    report = rep.build_report(loaded, paper.value if paper else None, grading.value)
    if fmt is Format.table and output is None:
        console.print(rep.to_rich(report, console.width))
    elif fmt is Format.table:
        _write(rep.to_text(report), output)
    elif fmt is Format.markdown:
        _write(rep.to_markdown(report), output)
    elif fmt is Format.csv:
        _write(rep.to_csv(report), output)
    elif fmt is Format.json:
        _write(json.dumps(rep.to_json(report), indent=2) + "\n", output)
    else:
        if output is None:
            raise CapbenchError("--format html writes a file: add --output report.html")
        imager = rep.SimImager(image_size=image_size) if images else None
        try:
            page = rep.render_html(report, imager=imager, gallery_max=gallery_max)
        finally:
            if imager is not None:
                imager.close()
        _write(page, output)
    # Said on stderr, so a report on stdout (`--format json`) stays one document.
    if plot is not None:
        rep.write_plot(report, plot)
        err_console.print(f"wrote {plot}", highlight=False)
    if noise_plot is not None:
        rep.write_noise_plot(report, noise_plot)
        err_console.print(f"wrote {noise_plot}", highlight=False)


def _show(run_dir: Path, episode_id: str | None, images_dir: Path | None,
          image_size: int) -> None:
    from rich.panel import Panel
    from rich.syntax import Syntax

    from capbench import report as rep
    from capbench.report.describe import episode_index, trace_summary
    from capbench.report.media import episode_stem, picture_file

    run = rep.load_run(run_dir)
    if episode_id is None:
        console.print(f"{len(run.records)} episodes; `capbench show {run_dir} ID` shows one:",
                      highlight=False, markup=False)
        for line in episode_index(run.records, console.width):
            console.print(line, highlight=False, markup=False, overflow="ignore", crop=False)
        return
    record = run.record(episode_id)
    usage = record.usage
    cost = "unknown" if usage.cost_usd is None else f"${usage.cost_usd:.4f}"
    console.print(Panel(
        f"[bold]{markup_safe(record.instruction)}[/]\n"
        f"strategy {markup_safe(record.strategy)} · model {markup_safe(record.model)} · "
        f"seed {record.seed}\n"
        f"outcome [bold]{markup_safe(record.outcome)}[/]: {markup_safe(record.reason)}\n"
        + _grading_line(record) +
        f"{usage.calls} LLM calls, {usage.prompt_tokens}+{usage.completion_tokens} tokens, "
        f"cost {cost}{f', {usage.replayed_calls} replayed' if usage.replayed_calls else ''}; "
        f"{record.actions} actions, {record.sim_steps} sim steps, {record.timings.total_s:.1f} s"
        + (f"\ndisturbed: {markup_safe(', '.join(record.disturbed))}"
           if record.disturbed else ""),
        title=markup_safe(record.id), highlight=False,
    ))
    if record.code:
        console.print(Syntax(terminal_safe(record.code), "python", line_numbers=True,
                             word_wrap=True))
    for number, line in enumerate(trace_summary(record), 1):
        console.print(f"{number:3d}. {terminal_safe(line)}", highlight=False, markup=False)
    if images_dir is None:
        return
    imager = rep.SimImager(image_size=image_size)
    try:
        pictures = imager.images(record)
    finally:
        imager.close()
    images_dir.mkdir(parents=True, exist_ok=True)
    stem = episode_stem(record.id)
    written = [images_dir / picture_file(stem, "before")]
    written[0].write_bytes(pictures.before)
    if pictures.after is not None:
        written.append(images_dir / picture_file(stem, "after"))
        written[1].write_bytes(pictures.after)
    else:
        console.print("no final state was recorded (the episode ended before the robot acted)")
    for path in written:
        console.print(f"wrote {path}", highlight=False, soft_wrap=True)


@app.command("report")
def report(
    runs: Annotated[list[Path], typer.Argument(
        help="Run directories of `capbench run`, or a run's name (results/demo): its newest run.")],
    paper: Annotated[PaperChoice | None, typer.Option(
        help="Layout and published columns; default: fig2 when the runs fit in it, "
        "else table6.")] = None,
    fmt: Annotated[Format, format_option()] = Format.table,
    grading: Annotated[GradingChoice, typer.Option(
        help="strict: the goal holds and nothing else moved; lenient: the goal only "
        "(closest to CaP's check).")] = GradingChoice.strict,
    output: Annotated[Path | None, output_option(
        "Write to this file instead of stdout.")] = None,
    plot: Annotated[Path | None, typer.Option(help="Also write a bar chart PNG.")] = None,
    noise_plot: Annotated[Path | None, typer.Option(
        help="Also write a PNG of success against perception noise: needs runs of the "
        "noise suites (and their table6 run for sigma 0).")] = None,
    images: Annotated[bool, typer.Option(
        help="HTML: render before/after images in the simulator.")] = True,
    gallery_max: Annotated[int, typer.Option(
        min=0, help="HTML: at most this many episodes in the gallery.")] = 60,
    image_size: Annotated[int, image_size_option(
        "HTML: side of each view, pixels.")] = HTML_IMAGE_SIZE,
    floor: Annotated[bool, typer.Option(
        help="Compute the chance floor of episodes the shipped floors and the run's cache "
        "(RUN/floor/) lack, by running the no-model baselines on them here; --no-floor "
        "shows only the floors already known.")] = True,
) -> None:
    """Success per template, beside the paper's numbers and the chance floor, with 95 %
    intervals."""
    _report(runs, paper, fmt, output, plot, images, gallery_max, image_size, grading, floor,
            noise_plot)


@app.command("show")
def show(
    run: Annotated[Path, typer.Argument(
        help="A run directory, or a run's name (results/demo): its newest run.")],
    episode_id: Annotated[str | None, typer.Argument(
        help="'<split>/<template>/<index>'; without it, the run's ids and outcomes.")] = None,
    output: Annotated[Path | None, output_option(
        "Write before/after pictures (PNG) into this folder.")] = None,
    image_size: Annotated[int, image_size_option()] = DEFAULT_IMAGE_SIZE,
) -> None:
    """One episode: instruction, code, trace and outcome (and pictures with --output).

    Without an episode id, lists the run's ids with their outcomes."""
    _show(run, episode_id, output, image_size)


def _grading_line(record: EpisodeRecord) -> str:
    """Strict and lenient verdicts, the failure kind and repairs, for `capbench show`."""
    from capbench.tasks.grading import FAILURE_KIND_TEXT

    if record.outcome == "unchecked":
        return (f"not judged: no checker (neither success nor failure); {record.repairs} "
                "repairs\n")
    kind = "" if record.failure_kind is None else (
        f"; failure kind: {FAILURE_KIND_TEXT[record.failure_kind]}"
        + (f" ({record.error_type})" if record.error_type else ""))
    return (f"strict {'pass' if record.success else 'fail'}, lenient "
            f"{'pass' if record.lenient else 'fail'}{kind}; {record.repairs} repairs\n")
