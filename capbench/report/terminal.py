"""The report for a terminal: it fits the terminal's width, one line per cell.

The richest layout that fits wins. Wide: the paper's row texts, full cells and every
column (what `--format table --output FILE` writes). Narrower: rows keyed T1, T2, ...
and published columns P1, P2, ... with a legend, then compact cells, then fewer optional
columns (published first, then paired tests), and a line says what was left out. Runs
are described in a block each rather than a table, one fact per line (`RUN_FACTS`:
append a function to add one); footnotes close the report. Run names, labels and paths
come from run directories, which anyone may hand over: every line is `terminal_safe`.
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from dataclasses import dataclass, replace

from rich.console import Group
from rich.text import Text

from capbench.core.textsafe import terminal_safe
from capbench.report.floor import ALPHA, FloorStat
from capbench.report.grid import (
    AT_FLOOR,
    Grid,
    GridStyle,
    cost_text,
    duration_text,
    footnotes,
    left_out,
    main_grid,
    pct,
    suite_grid,
    suite_physics_text,
    suite_title,
    template_order,
    versions_text,
)
from capbench.report.paper import PAPER_TITLES
from capbench.report.tables import CellStat, PairStat, Report, RunColumn, SuiteTable

GAP = 2  # spaces between columns
_ROW_STYLES = {"split": "bold cyan", "row": "", "total": "bold", "overall": "bold magenta"}


def compact_cell(stat: CellStat) -> str:
    """`80.0% 12/15 55–93`: the rate, k/n and the 95 % interval in whole percent."""
    if stat.n == 0:
        text = "— 0/0"
    else:
        assert stat.ci_low is not None and stat.ci_high is not None
        text = (f"{pct(stat.rate)} {stat.successes}/{stat.n} "
                f"{100 * stat.ci_low:.0f}–{100 * stat.ci_high:.0f}")
    return text + left_out(stat, "+{}x", "+{}u")


def compact_floor(stat: FloorStat) -> str:
    """`60% p=0.50`: the floor's rate in whole percent and the run's one-sided p."""
    if stat.rate is None or stat.p_value is None:
        return "—"
    return f"{100 * stat.rate:.0f}% p={stat.p_value:.2f}" + ("*" if stat.missing else "")


def bare_floor(stat: FloorStat) -> str:
    """`60%`."""
    return "—" if stat.rate is None else f"{100 * stat.rate:.0f}%" + ("*" if stat.missing else "")


def bare_cell(stat: CellStat) -> str:
    """`80.0% 12/15`, for many runs side by side."""
    text = "— 0/0" if stat.n == 0 else f"{pct(stat.rate)} {stat.successes}/{stat.n}"
    return text + left_out(stat, "+{}x", "+{}u")


def compact_pair(stat: PairStat) -> str:
    """`+13.3 p=0.50`."""
    if stat.diff is None or stat.p_value is None:
        return "—"
    return f"{100 * stat.diff:+.1f} p={stat.p_value:.2f}"


_FULL_CELLS = "Cells: success rate (successes/attempts) [95 % Wilson interval, %]."
_COMPACT_CELLS = "Cells: success rate, successes/attempts, 95 % Wilson interval (%)."
_BARE_CELLS = "Cells: success rate, successes/attempts (for the intervals, widen the terminal)."
# The terminal's short form of OUTCOMES_NOTE (every other format gives the whole of it).
_EXCLUDED = (" Failures include all the code causes (code_error, rejected, timeout); llm_error "
             "and infra_error are not the policy's: left out of n, shown as {mark}.")
_FULL_NOTE = _FULL_CELLS + _EXCLUDED.format(mark="'+k excl.'")
_COMPACT_NOTE = _COMPACT_CELLS + _EXCLUDED.format(mark="'+kx'")
_BARE_NOTE = _BARE_CELLS + _EXCLUDED.format(mark="'+kx'")
_KEYED = GridStyle(
    row_label=lambda i, _: f"T{i}",
    run_header=lambda i, _: f"({i})",
    paper_header=lambda i, _: f"P{i}",
    pair=compact_pair,
    floor=compact_floor,
)
# The terminal's short form of the floor footnote (every other format gives the whole of it).
_FLOOR_NOTE = ("{mark} not above floor (i), the stronger of the no-model baselines {names} "
               "on the same episodes: p ≥ {alpha:g}, one-sided exact McNemar{star}.")


@dataclass(frozen=True)
class Fit:
    """One candidate layout; `keyed` ones print a legend for their short labels, and
    `cells_note` says how to read its cells."""

    style: GridStyle
    keyed: bool
    cells_note: str = _FULL_NOTE


FITS = (
    Fit(GridStyle(), keyed=False),
    Fit(replace(_KEYED, pair=GridStyle().pair), keyed=True),
    Fit(replace(_KEYED, cell=compact_cell), keyed=True, cells_note=_COMPACT_NOTE),
    Fit(replace(_KEYED, cell=compact_cell, published=False), keyed=True,
        cells_note=_COMPACT_NOTE),
    Fit(replace(_KEYED, cell=bare_cell, published=False), keyed=True, cells_note=_BARE_NOTE),
    Fit(replace(_KEYED, cell=bare_cell, published=False, comparisons=False), keyed=True,
        cells_note=_BARE_NOTE),
    Fit(replace(_KEYED, cell=bare_cell, published=False, comparisons=False, floor=bare_floor),
        keyed=True, cells_note=_BARE_NOTE),
)


def _widths(grid: Grid) -> list[int]:
    """Column widths; a split row's title spans the whole line, so it does not count."""
    widths = [len(terminal_safe(h)) for h in grid.headers]
    for row in grid.rows:
        if row.kind != "split":
            widths = [max(w, len(terminal_safe(c))) for w, c in zip(widths, row.cells,
                                                                   strict=True)]
    return widths


def _table(grid: Grid, widths: list[int]) -> list[Text]:
    def line(cells: tuple[str, ...]) -> str:
        shown = (terminal_safe(c) for c in cells)
        return (" " * GAP).join(c.ljust(w) if i == 0 else c.rjust(w)
                                for i, (c, w) in enumerate(zip(shown, widths, strict=True)))

    total = sum(widths) + GAP * (len(widths) - 1)
    lines = [Text(line(grid.headers), style="bold"), Text("─" * total, style="dim")]
    rows_in_split = 0
    for row in grid.rows:
        rows_in_split = 0 if row.kind == "split" else rows_in_split + (row.kind == "row")
        if row.kind == "total" and rows_in_split == 1:
            continue  # the Total of a one-row split repeats that row
        text = terminal_safe(row.cells[0]) if row.kind == "split" else line(row.cells)
        lines.append(Text(text.rstrip(), style=_ROW_STYLES[row.kind]))
    return lines


def _wrapped(text: str | list[str], width: int, first: str, rest: str,
             style: str = "") -> list[Text]:
    """`text` wrapped at spaces; a list of items is joined by commas and breaks only
    between items (so "16 llm_error" stays on one line)."""
    joined = terminal_safe(text) if isinstance(text, str) else ", ".join(
        terminal_safe(i).replace(" ", "\0") for i in text)
    lines = textwrap.wrap(joined, width, initial_indent=first, subsequent_indent=rest,
                          break_on_hyphens=False)
    return [Text(line.replace("\0", " "), style=style) for line in lines]


def _legend(report: Report, fit: Fit, width: int) -> list[Text]:
    lines: list[Text] = []
    texts = {row.template: row.text for row in reversed(report.rows)}  # the first row's
    for i, template in enumerate(template_order(report), 1):
        lines += _wrapped(texts[template], width, f"T{i}".ljust(4), "    ", "dim")
    if fit.style.published and report.paper_columns:
        keys = [f"P{i} {p.label}" for i, p in enumerate(report.paper_columns, 1)]
        keys[0] = f"Published in {PAPER_TITLES[report.paper.name]}: {keys[0]}"
        lines += _wrapped(keys, width, "", "    ", "dim")
    return lines


def _left_out(report: Report, fit: Fit, width: int) -> list[Text]:
    missing = []
    if not fit.style.published and report.paper_columns:
        missing.append(f"{len(report.paper_columns)} published columns")
    if not fit.style.comparisons and report.comparisons:
        missing.append(f"{len(report.comparisons)} paired tests")
    if not missing:
        return []
    return _wrapped(f"Not shown at {width} columns: {' and '.join(missing)}; widen the "
                    "terminal, or use --format markdown.", width, "", "", "yellow")


def _outcomes(report: Report, c: RunColumn) -> str | None:
    """Both gradings, the failure kinds (under the report's grading, named in its
    footnotes), what was left out of n, and contamination: one wrapped line."""
    o = c.overall
    text = (f"strict {o.strict}/{o.n}, lenient {o.lenient}/{o.n}, first attempt "
            f"{o.first_attempt}/{o.n}")
    types = ", ".join(f"{t or 'unnamed'} {n}" for t, n in c.summary.error_types.items())
    kinds = [f"{n} {kind}" + (f" ({types})" if kind == "code_error" and types else "")
             for kind, n in c.summary.failure_kinds.items() if n]
    if kinds:
        text += f"; failures: {', '.join(kinds)}"
    outside = [f"{c.summary.outcomes[o]} {o}" for o in ("llm_error", "infra_error", "unchecked")
               if c.summary.outcomes[o]]
    if outside:
        text += f"; left out: {', '.join(outside)}"
    contaminated = len(c.contaminated & set(c.cells))
    if contaminated:
        episodes = "" if c.flagged is None else \
            f"{len(c.flagged)}/{len(c.run.records)} episodes in "
        text += f"; {episodes}{contaminated}/{len(c.cells)} cells contaminated"
    return text


def _usage(_: Report, c: RunColumn) -> list[str] | None:
    s = c.summary
    wall = f"wall time {duration_text(s.wall_s)}"
    if len(s.invocations_s) > 1:
        wall += (f" ({len(s.invocations_s)} invocations: "
                 f"{' + '.join(duration_text(w) for w in s.invocations_s)})")
    return [f"{s.llm_calls} LLM calls", f"{s.tokens:,} tokens", cost_text(s), wall,
            f"episode time {duration_text(s.episode_s)}"]


def _versions(_: Report, c: RunColumn) -> list[str] | None:
    return [*suite_physics_text(c.run).split(", "), *versions_text(c.run.versions).split(", ")]


# A line of a run's block: text, a list of items (wrapped between items), or None to skip.
RunFact = Callable[[Report, RunColumn], "str | list[str] | None"]
RUN_FACTS: list[RunFact] = [_outcomes, _usage, _versions]


def _runs(report: Report, width: int) -> list[Text]:
    lines: list[Text] = []
    for i, c in enumerate(report.runs, 1):
        head = (f"Run ({i}) {c.label}: {c.run.state_label}, {len(c.run.records)} episodes, "
                f"in {c.run.path}")
        lines += _wrapped(head, width, "", "    ", "bold")
        for fact in RUN_FACTS:
            text = fact(report, c)
            if text:
                lines += _wrapped(text, width, "    ", "      ")
    return lines


def choose_fit(report: Report, width: int) -> tuple[Fit, Grid, list[int]]:
    """The first layout of `FITS` whose table fits in `width` (else the sparest)."""
    for fit in FITS:
        grid = main_grid(report, fit.style)
        widths = _widths(grid)
        if sum(widths) + GAP * (len(widths) - 1) <= width:
            break
    return fit, grid, widths


def fit_suite(report: Report, table: SuiteTable, width: int) -> tuple[Grid, list[int]]:
    """A suite's table in the first layout of `FITS` that fits in `width` (else the
    sparest), its rows named as the main table names them in that layout."""
    for number, fit in enumerate(FITS):
        grid = suite_grid(report, table, fit.style,
                          None if number == 0 else fit.style.row_label)
        widths = _widths(grid)
        if sum(widths) + GAP * (len(widths) - 1) <= width:
            break
    return grid, widths


def render_terminal(report: Report, width: int) -> Group:
    """The whole report as lines of at most `width` characters (given the table fits)."""
    fit, grid, widths = choose_fit(report, width)
    title = f"Success by template, in the layout of {PAPER_TITLES[report.paper.name]}"
    lines = _wrapped(title, width, "", "", "bold")
    lines += _table(grid, widths)
    if fit.keyed:
        lines += _legend(report, fit, width)
    lines += _left_out(report, fit, width)
    for table in report.suites:
        lines += [Text("")] + _wrapped(suite_title(table), width, "", "", "bold")
        grid, widths = fit_suite(report, table, width)
        lines += _table(grid, widths)
    lines += _runs(report, width)
    shown = report if fit.style.comparisons else replace(report, comparisons=())
    star = "; * on only some of the cell's attempts" if any(
        c.floor is not None and c.floor.missing for c in report.runs) else ""
    floor_note = _FLOOR_NOTE.format(mark=AT_FLOOR, alpha=ALPHA, star=star,
                                    names=" and ".join(report.floor_baselines))
    for i, note in enumerate(footnotes(shown, fit.cells_note, floor_note), 1):
        lines += _wrapped(note, width, f"{i}. ", "   ", "dim")
    return Group(*lines)
