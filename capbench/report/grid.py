"""The report laid out as text grids: the success table, the per-run summary, footnotes.

The terminal, markdown and HTML renderers all draw these same grids, so a number reads
the same in each. Cells are plain strings; a row's `kind` says how to style it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Decimal
from typing import Literal

from capbench.report.floor import ALPHA, FloorStat
from capbench.report.load import Run
from capbench.report.paper import (
    PAPER_CITATIONS,
    PAPER_EPISODES_PER_CELL,
    SPLIT_TITLES,
    LayoutRow,
    PaperColumn,
)
from capbench.report.tables import (
    CellStat,
    Comparison,
    PairStat,
    Report,
    RunColumn,
    RunSummary,
    SuiteTable,
)
from capbench.results.record import OUTCOMES
from capbench.results.rundir import PerceptionSummary
from capbench.tasks.grading import FAILURE_KIND_TEXT, FAILURE_KINDS
from capbench.tasks.tolerances import DISTURBED_XY

# Marks a run's cell whose prompts showed the cell's unseen words (see the footnote).
CONTAMINATED = "†"
# Marks a run's cell that is not significantly above its chance floor (see the footnote).
AT_FLOOR = "‡"

RowKind = Literal["split", "row", "total", "overall"]


@dataclass(frozen=True)
class GridRow:
    """One line of a grid; `cell` is the "split/template" a template row is about."""

    kind: RowKind
    cells: tuple[str, ...]
    cell: str | None = None


@dataclass(frozen=True)
class Grid:
    headers: tuple[str, ...]
    rows: tuple[GridRow, ...]


# How outcomes count, said once for every format (the terminal words its cells differently).
OUTCOMES_NOTE = (
    " Failures include code_error, rejected and timeout: all the code causes (a crash, kill, "
    "oversized output, a provider refusing the code's own request). Left out of n, as "
    "'+k excl.': llm_error (provider fault after retries), infra_error (capbench's fault)."
)


def marked(cell: str, contaminated: bool) -> str:
    """A run's cell text, with the contamination mark after its count when it is one."""
    if not contaminated:
        return cell
    head, paren, rest = cell.partition(")")
    return f"{head}){CONTAMINATED}{rest}" if paren else f"{cell}{CONTAMINATED}"


def at_floor(stat: FloorStat | None) -> bool:
    """Whether a cell gets the floor mark: it has a floor and is not significantly above it."""
    return stat is not None and stat.above is False


def floor_marked(cell: str, stat: FloorStat | None) -> str:
    """A run's cell text with the floor mark after its count (and any other mark)."""
    if not at_floor(stat):
        return cell
    head, paren, rest = cell.partition(")")
    if paren:
        marks = rest[:len(rest) - len(rest.lstrip(CONTAMINATED))]
        return f"{head}){marks}{AT_FLOOR}{rest[len(marks):]}"
    return f"{cell}{AT_FLOOR}"


def floor_text(stat: FloorStat) -> str:
    """`shallow 40.0% (6/15), p=0.274`: the stronger baseline on the same episodes and the
    one-sided p of the run against it; `on k/n` when some attempts have no floor."""
    if stat.rate is None:
        return "—"
    text = (f"{stat.baseline} {pct(stat.rate)} ({stat.floor_successes}/{stat.pairs}), "
            f"p={stat.p_value:.3f}")
    return f"{text}, on {stat.pairs}/{stat.attempts}" if stat.missing else text


def pct(rate: float | None) -> str:
    return "—" if rate is None else f"{100 * rate:.1f}%"


def left_out(stat: CellStat, excluded: str, unchecked: str) -> str:
    """What a cell left out of n, in the words of its format: `excluded` and `unchecked`
    take the count, as in `+{} excl.`; empty when nothing was left out."""
    return ((" " + excluded.format(stat.excluded) if stat.excluded else "")
            + (" " + unchecked.format(stat.unchecked) if stat.unchecked else ""))


def cell_text(stat: CellStat) -> str:
    """`80.0% (12/15) [54.8–93.0]`, plus the excluded llm/infra errors and the unchecked
    episodes when there are any."""
    if stat.n == 0:
        text = "— (0/0)"
    else:
        assert stat.ci_low is not None and stat.ci_high is not None
        text = (f"{pct(stat.rate)} ({stat.successes}/{stat.n}) "
                f"[{100 * stat.ci_low:.1f}–{100 * stat.ci_high:.1f}]")
    return text + left_out(stat, "+{} excl.", "+{} unchecked")


def pair_text(stat: PairStat) -> str:
    """`+13.3 pts, p=0.500` over the paired episodes; `—` when none are shared."""
    if stat.diff is None:
        return "—"
    return f"{100 * stat.diff:+.1f} pts, p={stat.p_value:.3f}"


def published_text(value: float | None) -> str:
    return "—" if value is None else f"{value:g}%"


def mean_text(mean: float | None, count: int, rows: int) -> str:
    """A published column's split mean; says so when some rows had no published number."""
    if mean is None:
        return "—"
    # Half up, as the papers rounded their totals (CaP's 94.25 is printed 94.3, not 94.2).
    shown = Decimal(repr(mean)).quantize(Decimal("0.1"), rounding=ROUND_HALF_UP)
    return f"{shown}%" + ("" if count == rows else f" (mean of {count})")


def run_header(column: RunColumn) -> str:
    state = "" if column.run.complete else f" [{column.run.state_label}]"
    return f"{column.label}{state}"


def duration_text(seconds: float | None) -> str:
    if seconds is None:
        return "—"
    minutes, secs = divmod(round(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m{secs:02d}s" if hours else f"{minutes}m{secs:02d}s"


def cost_text(summary: RunSummary) -> str:
    """Dollars, marked as a lower bound when some cost is unknown, and when replayed."""
    text = f"${summary.cost_usd:.4f}"
    if summary.cost_unknown_episodes:
        text = f"≥ {text} (unknown in {summary.cost_unknown_episodes} episodes)"
    if summary.replayed_calls:
        text += f" (replayed {summary.replayed_calls}/{summary.llm_calls} calls)"
    return text


@dataclass(frozen=True)
class GridStyle:
    """How `main_grid` words headers, labels and cells. The default is the full form, for
    files and wide terminals; the terminal renderer passes shorter ones to fit 80 columns.
    Row labels get their template's 1-based number in `template_order`, headers their
    column's number."""

    cell: Callable[[CellStat], str] = cell_text
    pair: Callable[[PairStat], str] = pair_text
    row_label: Callable[[int, LayoutRow], str] = lambda _, row: row.text
    run_header: Callable[[int, RunColumn], str] = lambda i, c: f"({i}) {run_header(c)}"
    paper_header: Callable[[int, PaperColumn], str] = lambda _, p: f"{p.label} (published)"
    published: bool = True
    comparisons: bool = True
    floor: Callable[[FloorStat], str] = floor_text
    floor_header: Callable[[int, RunColumn], str] = lambda i, _: f"({i}) floor"


def template_order(report: Report) -> list[str]:
    """The layout's templates, each once, in the order rows first name them."""
    return list(dict.fromkeys(row.template for row in report.rows))


SHOWN_VERSIONS = ("capbench", "litellm", "pybullet", "python")


def versions_text(versions: dict[str, str]) -> str:
    """`capbench 0.1.0, litellm 1.50.4, ...` from a run's manifest; says when unrecorded."""
    shown = [f"{name} {versions[name]}" for name in SHOWN_VERSIONS if name in versions]
    return ", ".join(shown) if shown else "versions: not recorded in the manifest"


def run_versions(run: Run) -> list[tuple[int, int]]:
    """The (suite version, physics version) pairs of a run's records, oldest first."""
    return sorted({(r.suite_version, r.physics_version) for r in run.records})


def suite_physics_text(run: Run) -> str:
    """`suite v2, physics v2` (both listed when a run's records mix versions)."""
    found = run_versions(run)
    suites = "+".join(f"v{s}" for s in sorted({s for s, _ in found}))
    physics = "+".join(f"v{p}" for p in sorted({p for _, p in found}))
    return f"suite {suites}, physics {physics}"


def _floored(report: Report) -> list[tuple[int, RunColumn]]:
    return [(i, c) for i, c in enumerate(report.runs, 1) if c.floor is not None]


def _cell_floor(column: RunColumn, key: tuple[str, str]) -> FloorStat | None:
    return None if column.floor is None else column.floor.cells[key]


def _total_floor(column: RunColumn, split: str) -> FloorStat | None:
    return None if column.floor is None else column.floor.split_totals[split]


def main_grid(report: Report, style: GridStyle | None = None) -> Grid:
    """Rows grouped by split in the paper's order, a total per split, then all splits; the
    floor columns follow the runs' columns."""
    style = style or GridStyle()
    papers = report.paper_columns if style.published else ()
    pairs = report.comparisons if style.comparisons else ()
    floored = _floored(report)
    floors = [c.floor for _, c in floored if c.floor is not None]
    templates = template_order(report)
    headers = (
        "Template",
        *(style.run_header(i, c) for i, c in enumerate(report.runs, 1)),
        *(style.floor_header(i, c) for i, c in floored),
        *(style.paper_header(i, p) for i, p in enumerate(papers, 1)),
        *(c.header for c in pairs),
    )
    rows: list[GridRow] = []
    for split in report.splits:
        title = SPLIT_TITLES.get(split, split)
        rows.append(GridRow("split", (title,) + ("",) * (len(headers) - 1)))
        for row in report.rows_of(split):
            rows.append(GridRow("row", (
                style.row_label(templates.index(row.template) + 1, row),
                *(floor_marked(marked(style.cell(c.cells[row.key]), row.key in c.contaminated),
                               _cell_floor(c, row.key)) for c in report.runs),
                *(style.floor(f.cells[row.key]) for f in floors),
                *(published_text(p.values[row.key]) for p in papers),
                *(style.pair(c.cells[row.key]) for c in pairs),
            ), cell=f"{row.split}/{row.template}"))
        paper_means = [report.paper_split_mean(p, split) for p in papers]
        rows.append(GridRow("total", (
            "Total",
            *(floor_marked(style.cell(c.split_totals[split]), _total_floor(c, split))
              for c in report.runs),
            *(style.floor(f.split_totals[split]) for f in floors),
            *(mean_text(mean, count, len(report.rows_of(split))) for mean, count in paper_means),
            *(style.pair(c.split_totals[split]) for c in pairs),
        )))
    rows.append(GridRow("overall", (
        "All splits",
        *(floor_marked(style.cell(c.overall), None if c.floor is None else c.floor.overall)
          for c in report.runs),
        *(style.floor(f.overall) for f in floors),
        *("" for _ in papers),
        *(style.pair(c.overall) for c in pairs),
    )))
    return Grid(headers=headers, rows=tuple(rows))


def summary_grid(report: Report) -> Grid:
    """One line per run: status, outcome counts, LLM usage, cost and time."""
    shown = (*OUTCOMES, *(("unchecked",) if any(c.summary.outcomes["unchecked"]
                                                  for c in report.runs) else ()))
    headers = ("Run", "Status", "Episodes", *shown, "LLM calls", "Tokens", "Cost (USD)",
               "Wall time", "Episode time", "Versions")
    rows = tuple(
        GridRow("row", (
            c.label,
            c.run.state_label,
            str(len(c.run.records)),
            *(str(c.summary.outcomes[o]) for o in shown),
            str(c.summary.llm_calls),
            f"{c.summary.tokens:,}",
            cost_text(c.summary),
            duration_text(c.summary.wall_s),
            duration_text(c.summary.episode_s),
            f"{suite_physics_text(c.run)}; {versions_text(c.run.versions)}",
        ))
        for c in report.runs
    )
    return Grid(headers=headers, rows=rows)


def _fraction(k: int, n: int) -> str:
    return f"{pct(k / n if n else None)} ({k}/{n})"


def contamination_note(c: RunColumn) -> str:
    """Which of a run's episodes and cells the prompts gave away, and the hits."""
    found = c.run.contamination
    assert found is not None
    hits = f"{len(found.hits)} hits: " + "; ".join(found.lines(limit=5))
    if c.flagged is None:
        return (f"{c.label}: {CONTAMINATED} contaminated: the prompts in use show unseen-split "
                f"words of these cells, so they are not unseen (an older run, marked per "
                f"cell; {hits}).")
    cells = "; ".join(
        f"{split}/{template} {c.flagged_in((split, template))}/"
        f"{sum((r.split, r.template) == (split, template) for r in c.run.records)}"
        for split, template in c.cells if (split, template) in c.contaminated)
    return (f"{c.label}: {CONTAMINATED} contaminated: the prompts in use show unseen words of "
            f"their own instructions to {len(c.flagged)} of {len(c.run.records)} episodes, so "
            f"those are not unseen; a cell is marked when any of its episodes is ({cells}; "
            f"{hits}).")


def grading_grid(report: Report) -> Grid:
    """Per run: strict, lenient and first-attempt success, contamination, and failure kinds.

    Runs are columns and measures are rows, so the grid stays narrow however many kinds.
    """
    headers = ("Grading", *(c.label for c in report.runs))
    rows: list[GridRow] = [
        GridRow("row", ("success, strict", *(_fraction(c.overall.strict, c.overall.n)
                                              for c in report.runs))),
        GridRow("row", ("success, lenient", *(_fraction(c.overall.lenient, c.overall.n)
                                               for c in report.runs))),
        GridRow("row", (f"first-attempt success ({report.grading})",
                        *(_fraction(c.overall.first_attempt, c.overall.n) for c in report.runs))),
        GridRow("row", ("contaminated cells", *(
            f"{len(c.contaminated & set(c.cells))}/{len(c.cells)}" for c in report.runs))),
        GridRow("row", ("contaminated episodes", *(
            "— (older run)" if c.flagged is None else f"{len(c.flagged)}/{len(c.run.records)}"
            for c in report.runs))),
        GridRow("split", (f"Failure kinds ({report.grading})",) + ("",) * len(report.runs)),
    ]
    for kind in FAILURE_KINDS:
        rows.append(GridRow("row", (FAILURE_KIND_TEXT[kind],
                                    *(str(c.summary.failure_kinds[kind]) for c in report.runs))))
        if kind == "code_error":
            types = dict.fromkeys(t for c in report.runs for t in c.summary.error_types)
            rows += [GridRow("row", (f"  {t or 'no exception named'}",
                                     *(str(c.summary.error_types.get(t, 0)) for c in report.runs)))
                     for t in types]
    if any(c.summary.unclassified for c in report.runs):
        rows.append(GridRow("row", ("not classified (version-1 records)",
                                    *(str(c.summary.unclassified) for c in report.runs))))
    return Grid(headers=headers, rows=tuple(rows))


CELLS_NOTE = (
    "Cells: success rate (successes/attempts) [95 % Wilson interval, %]." + OUTCOMES_NOTE
)


def published_note(report: Report) -> str:
    """Where the published columns come from and how their totals are made."""
    paper = report.paper.name
    return (f"{PAPER_CITATIONS[paper]}, as printed ({PAPER_EPISODES_PER_CELL[paper]} episodes "
            "per cell); their totals are row means")


def floor_notes(report: Report, legend: str | None = None) -> list[str]:
    """How to read the floor columns and the mark (`legend` replaces the default text), and
    each run's attempts without a floor."""
    if not report.floor_baselines:
        return []
    names = " and ".join(report.floor_baselines)
    notes = [legend or (
        f"{AT_FLOOR} not significantly above the chance floor. Floor (i): the stronger of the "
        f"no-model baselines {names} on run i's own episodes (same id, episode seed, suite and "
        "physics version), its successes, and the one-sided exact McNemar p-value of the run "
        f"against it; a cell with p ≥ {ALPHA:g} gets {AT_FLOOR}.")]
    for c in report.runs:
        if c.floor is not None and c.floor.missing:
            notes.append(f"{c.label}: {c.floor.missing} of {c.overall.n} attempts have no "
                         f"floor, so their cells' floor and {AT_FLOOR} leave them out: "
                         f"{c.floor.gap}.")
    return notes


def version_notes(report: Report) -> list[str]:
    """Runs of different suite or physics versions side by side, and pairs refused."""
    notes = []
    if len({v for c in report.runs for v in run_versions(c.run)}) > 1:
        shown = "; ".join(f"{c.label}: {suite_physics_text(c.run)}" for c in report.runs)
        notes.append(f"Runs of different suite or physics versions are side by side ({shown}): "
                     "their numbers come from other scenes or other physics and do not "
                     "compare; only episodes of the same versions are paired.")
    for comparison in report.comparisons:
        if comparison.overall.refused:
            notes.append(f"{comparison.other} vs {comparison.base}: "
                         f"{comparison.overall.refused} episodes share an id but not the "
                         "episode seed, suite or physics version, so they are not paired.")
    return notes


def perception_note(label: str, summary: PerceptionSummary | None) -> str:
    """What camera perception means for a run's numbers, and the detector's error."""
    text = (f"{label}: the robot API's objects came from the top camera's detector, not the "
            "simulator (docs/perception.md); what it missed was missing and its positions "
            "carried its error, so this run's rate measures the detector too (the oracle's "
            "measures the detector alone). The checker judged the simulator's truth.")
    if summary is None or not summary.kinds:
        return text
    kinds = "; ".join(
        f"{kind}s: median {k.median_mm} mm, p95 {k.p95_mm} mm, max {k.max_mm} mm, "
        f"{k.missed} missed and {k.false_detections} false of {k.objects}"
        for kind, k in summary.kinds.items())
    text += f" Detector on {summary.episodes} episodes' first views: {kinds}."
    if summary.every_view:
        every = "; ".join(f"{kind}s {k.missed} missed and {k.false_detections} false of "
                          f"{k.objects}, p95 {k.p95_mm} mm"
                          for kind, k in summary.every_view.items())
        text += (f" On all {summary.frames} views (stacks hide the blocks under them): "
                 f"{every}.")
    return text


def footnotes(report: Report, cells_note: str = CELLS_NOTE,
              floor_legend: str | None = None) -> tuple[str, ...]:
    """What a reader needs to read the tables right, including every caveat about a run.

    `cells_note`, the first, says how to read a cell, and `floor_legend` the floor; a
    renderer with other cell formats passes its own."""
    paper = report.paper.name
    notes = [
        cells_note,
        f"Published columns: {published_note(report)}.",
        f"Strict grading: goal met and nothing else moved over {100 * DISTURBED_XY:g} cm "
        "(--grading lenient: goal only)." if report.grading == "strict" else
        "Grading: lenient (the goal holds; objects moved that the instruction did not ask "
        "for are ignored, as CaP could not check them). The default is strict.",
    ]
    if report.comparisons:
        notes.append("Δ (j) − (i): paired difference in success rate of run j over run i "
                     "(percentage points) on the episodes both attempted, with the exact "
                     "two-sided McNemar p-value: " + "; ".join(
                         f"{c.header} is {c.other} against {c.base}"
                         for c in report.comparisons) + ".")
    if report.unpaired:
        notes.append(f"No paired test for {', '.join(report.unpaired)}: it shares no attempted "
                     f"episode with {report.runs[0].label} (an episode pairs only with the "
                     "same id, episode seed, suite and physics version: different suite "
                     "seed, versions or cells?).")
    notes += version_notes(report)
    notes += floor_notes(report, floor_legend)
    notes += suite_notes(report)
    for c in report.runs:
        run = c.run
        if not run.complete:
            notes.append(f"{c.label}: {run.state_label} ({run.path}); numbers are not final.")
        if run.torn_last_line:
            notes.append(f"{c.label}: the last line of episodes.jsonl was torn and skipped.")
        if run.perception == "camera":
            notes.append(perception_note(c.label, run.perception_summary))
        errors = c.summary.outcomes["llm_error"] + c.summary.outcomes["infra_error"]
        if errors:
            notes.append(f"{c.label}: {errors} of {len(run.records)} episodes ended in llm_error "
                         f"or infra_error and are excluded; re-run them with `capbench resume "
                         f"{run.path} --retry-errors`.")
        unchecked = c.summary.outcomes["unchecked"]
        if unchecked:
            notes.append(f"{c.label}: {unchecked} episodes are unchecked (instructions of "
                         "`capbench try`/`chat` that no checker judged): neither successes nor "
                         "failures, they are left out of n and shown as '+k unchecked'.")
        if c.outside_layout:
            other = "table6" if paper == "fig2" else "fig2"
            notes.append(
                f"{c.label}: {sum(c.outside_layout.values())} episodes in "
                f"{len(c.outside_layout)} cells outside this layout are not shown "
                f"(try --paper {other})."
            )
        if c.contaminated & set(c.cells) and c.run.contamination is not None:
            notes.append(contamination_note(c))
        if c.summary.cost_unknown_episodes:
            notes.append(f"{c.label}: some calls had no known price, so the cost is a lower "
                         "bound.")
        if c.summary.replayed_calls:
            notes.append(f"{c.label}: {c.summary.replayed_calls} calls were replayed from a "
                         "cassette; their cost is as recorded, not spent by this run.")
    return tuple(notes)


def suite_title(table: SuiteTable) -> str:
    return f"Robustness suite {table.suite}: {table.description}"


def suite_grid(report: Report, table: SuiteTable, style: GridStyle | None = None,
               label: Callable[[int, LayoutRow], str] | None = None) -> Grid:
    """A robustness suite's table: per run of the suite, the standard run it pairs with,
    the suite run (with its floor mark), the suite run's floor, and the paired Δ with
    its exact McNemar p; rows as in the main table. `style` words the cells (the
    terminal's are shorter) and `label` the rows (default: numbered row texts)."""
    style = style or GridStyle()
    label = label or (lambda i, row: f"{i}. {row.text}")
    headers: list[str] = ["Template"]
    for e in table.entries:
        if e.standard is not None:
            headers.append(f"({e.standard}) standard")
        headers += [f"({e.number}) {table.suite}", f"({e.number}) floor"]
        if e.comparison is not None:
            headers.append(e.comparison.header)
    templates = template_order(report)

    def cells(pick: Callable[[RunColumn], CellStat], floor: Callable[[RunColumn], FloorStat | None],
              pair: Callable[[Comparison], PairStat]) -> list[str]:
        out = []
        for e in table.entries:
            if e.standard is not None:
                out.append(style.cell(pick(report.runs[e.standard - 1])))
            stat = floor(e.column)
            out += [floor_marked(style.cell(pick(e.column)), stat),
                    "—" if stat is None else style.floor(stat)]
            if e.comparison is not None:
                out.append(style.pair(pair(e.comparison)))
        return out

    rows: list[GridRow] = []
    for split in report.splits:
        rows.append(GridRow("split", (SPLIT_TITLES.get(split, split),)
                            + ("",) * (len(headers) - 1)))
        for row in report.rows_of(split):
            key = row.key
            rows.append(GridRow("row", (
                label(templates.index(row.template) + 1, row),
                *cells(lambda c, k=key: c.cells[k], lambda c, k=key: _cell_floor(c, k),
                       lambda p, k=key: p.cells[k])), cell=f"{row.split}/{row.template}"))
        rows.append(GridRow("total", ("Total", *cells(
            lambda c, s=split: c.split_totals[s], lambda c, s=split: _total_floor(c, s),
            lambda p, s=split: p.split_totals[s]))))
    rows.append(GridRow("overall", ("All splits", *cells(
        lambda c: c.overall, lambda c: None if c.floor is None else c.floor.overall,
        lambda p: p.overall))))
    return Grid(headers=tuple(headers), rows=tuple(rows))


def suite_notes(report: Report) -> list[str]:
    """How to read the suite tables, and which suite runs had no standard run to pair."""
    if not report.suites:
        return []
    notes = ["Robustness suites (docs/suites.md): each has table6's episodes (same ids and "
             "seeds), changed in one way. Each suite run sits beside the standard (table6 "
             "or fig2) run of the same strategy and model; Δ is the paired difference in "
             "success rate on the episodes both attempted, with the exact two-sided "
             "McNemar p-value; the floor is the baselines' on the suite's own episodes."]
    alone = [f"({e.number}) {e.column.label}" for t in report.suites for e in t.entries
             if e.standard is None]
    if alone:
        notes.append(f"Not paired: {', '.join(alone)}; give its standard run (tasks.suite "
                     "table6, the same strategy and model) to `capbench report` as well.")
    return notes
