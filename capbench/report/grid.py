"""The report laid out as text grids: the success table, the per-run summary, footnotes.

The terminal, markdown and HTML renderers all draw these same grids, so a number reads
the same in each. Cells are plain strings; a row's `kind` says how to style it.
"""

from __future__ import annotations

from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Decimal
from typing import Literal

from capbench.record import OUTCOMES
from capbench.report.paper import PAPER_EPISODES_PER_CELL, PAPER_TITLES, SPLIT_TITLES
from capbench.report.tables import CellStat, PairStat, Report, RunColumn, RunSummary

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


def pct(rate: float | None) -> str:
    return "—" if rate is None else f"{100 * rate:.1f}%"


def cell_text(stat: CellStat) -> str:
    """`80.0% (12/15) [54.8–93.0]`, plus the excluded llm/infra errors when there are any."""
    if stat.n == 0:
        text = "— (0/0)"
    else:
        assert stat.ci_low is not None and stat.ci_high is not None
        text = (f"{pct(stat.rate)} ({stat.successes}/{stat.n}) "
                f"[{100 * stat.ci_low:.1f}–{100 * stat.ci_high:.1f}]")
    return f"{text} +{stat.excluded} excl." if stat.excluded else text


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


def main_grid(report: Report) -> Grid:
    """Rows grouped by split in the paper's order, a total per split, then all splits."""
    number = {c.label: i for i, c in enumerate(report.runs, 1)}
    headers = (
        "Template",
        *(f"({i}) {run_header(c)}" for i, c in enumerate(report.runs, 1)),
        *(f"{c.label} (published)" for c in report.paper_columns),
        *(f"Δ ({number[c.other]}) − ({number[c.base]})" for c in report.comparisons),
    )
    rows: list[GridRow] = []
    for split in report.splits:
        title = SPLIT_TITLES.get(split, split)
        rows.append(GridRow("split", (title,) + ("",) * (len(headers) - 1)))
        for row in report.rows_of(split):
            rows.append(GridRow("row", (
                row.text,
                *(cell_text(c.cells[row.key]) for c in report.runs),
                *(published_text(p.values[row.key]) for p in report.paper_columns),
                *(pair_text(c.cells[row.key]) for c in report.comparisons),
            ), cell=f"{row.split}/{row.template}"))
        paper_means = [report.paper_split_mean(p, split) for p in report.paper_columns]
        rows.append(GridRow("total", (
            "Total",
            *(cell_text(c.split_totals[split]) for c in report.runs),
            *(mean_text(mean, count, len(report.rows_of(split))) for mean, count in paper_means),
            *(pair_text(c.split_totals[split]) for c in report.comparisons),
        )))
    rows.append(GridRow("overall", (
        "All splits",
        *(cell_text(c.overall) for c in report.runs),
        *("" for _ in report.paper_columns),
        *(pair_text(c.overall) for c in report.comparisons),
    )))
    return Grid(headers=headers, rows=tuple(rows))


def summary_grid(report: Report) -> Grid:
    """One line per run: status, outcome counts, LLM usage, cost and time."""
    headers = ("Run", "Status", "Episodes", *OUTCOMES, "LLM calls", "Tokens", "Cost (USD)",
               "Wall time", "Episode time")
    rows = tuple(
        GridRow("row", (
            c.label,
            c.run.state_label,
            str(len(c.run.records)),
            *(str(c.summary.outcomes[o]) for o in OUTCOMES),
            str(c.summary.llm_calls),
            f"{c.summary.tokens:,}",
            cost_text(c.summary),
            duration_text(c.summary.wall_s),
            duration_text(c.summary.episode_s),
        ))
        for c in report.runs
    )
    return Grid(headers=headers, rows=rows)


def footnotes(report: Report) -> tuple[str, ...]:
    """What a reader needs to read the tables right, including every caveat about a run."""
    paper = report.paper.name
    notes = [
        "Cells: success rate (successes/attempts) [95 % Wilson interval, %]. Anything the "
        "model's code causes counts against the policy: a crash, kill, oversized output or "
        "exception of its code process, and a provider refusal of a request the code caused (an "
        "oversized prompt, a 400), end as code_error or timeout with the reason, and "
        "code_error, rejected and timeout count as failures. llm_error is only a provider or "
        "transport fault after retries and infra_error only a fault of capbench itself: "
        "neither is the policy's fault, so they are left out of n and shown as '+k excl.'.",
        f"Published columns: {PAPER_TITLES[paper]}, as printed "
        f"({PAPER_EPISODES_PER_CELL[paper]} episodes per cell); their totals are row means.",
    ]
    if report.comparisons:
        notes.append("Δ (j) − (i): paired difference in success rate of run j over run i "
                     "(percentage points) on the episodes both attempted, with the exact "
                     "two-sided McNemar p-value.")
    if report.unpaired:
        notes.append(f"No paired test for {', '.join(report.unpaired)}: it shares no attempted "
                     f"episode with {report.runs[0].label} (different suite, seed or cells?).")
    for c in report.runs:
        run = c.run
        if not run.complete:
            notes.append(f"{c.label}: {run.state_label} ({run.path}); numbers are not final.")
        if run.torn_last_line:
            notes.append(f"{c.label}: the last line of episodes.jsonl was torn and skipped.")
        if run.superseded_lines:
            notes.append(f"{c.label}: {run.superseded_lines} re-run episodes; the last record of "
                         "each counts.")
        errors = c.summary.outcomes["llm_error"] + c.summary.outcomes["infra_error"]
        if errors:
            notes.append(f"{c.label}: {errors} of {len(run.records)} episodes ended in llm_error "
                         "or infra_error and are excluded; re-run them with `capbench run "
                         "CONFIG --resume --retry-errors`.")
        if c.outside_layout:
            other = "table6" if paper == "fig2" else "fig2"
            notes.append(
                f"{c.label}: {sum(c.outside_layout.values())} episodes in "
                f"{len(c.outside_layout)} cells outside this layout are not shown "
                f"(try --paper {other})."
            )
        if c.summary.cost_unknown_episodes:
            notes.append(f"{c.label}: some calls had no known price, so the cost is a lower "
                         "bound.")
        if c.summary.replayed_calls:
            notes.append(f"{c.label}: {c.summary.replayed_calls} calls were replayed from a "
                         "cassette; their cost is as recorded, not spent by this run.")
    return tuple(notes)
