"""Text renderers of a `Report`: the terminal report (`report/terminal.py`), markdown, CSV
and JSON.

Markdown and CSV are meant to be pasted (into a paper draft, a spreadsheet) as they are;
JSON carries every number unrounded for scripts.
"""

from __future__ import annotations

import csv
import io
from typing import Any

from rich.console import Console, Group

from capbench.report.floor import ALPHA, FloorStat
from capbench.report.grid import (
    Grid,
    footnotes,
    grading_grid,
    main_grid,
    run_versions,
    suite_grid,
    suite_title,
    summary_grid,
)
from capbench.report.paper import SPLIT_TITLES
from capbench.report.tables import (
    CellStat,
    PairStat,
    Report,
    RunColumn,
    SuiteEntry,
    SuiteTable,
)
from capbench.report.terminal import render_terminal


def to_rich(report: Report, width: int = 80) -> Group:
    """The report as rich renderables for a terminal `width` columns wide."""
    return render_terminal(report, width)


def to_text(report: Report, width: int = 1000) -> str:
    """The terminal report as plain text; by default unwrapped (what `--format table
    --output` writes)."""
    console = Console(file=io.StringIO(), width=width, color_system=None, record=True)
    console.print(render_terminal(report, width))
    return console.export_text()


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|").replace("<", "&lt;").replace(">", "&gt;")


def _md_grid(grid: Grid) -> list[str]:
    lines = ["| " + " | ".join(_md_escape(h) for h in grid.headers) + " |",
             "|" + "|".join(":---" if i == 0 else "---:" for i in range(len(grid.headers))) + "|"]
    for row in grid.rows:
        cells = [_md_escape(c) for c in row.cells]
        if row.kind == "split":
            cells[0] = f"**{cells[0]}**"
        elif row.kind in ("total", "overall"):
            cells = [f"*{c}*" if c else c for c in cells]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def to_markdown(report: Report) -> str:
    """Both tables and the footnotes, as GitHub-flavoured markdown."""
    lines = _md_grid(main_grid(report)) + [""]
    for table in report.suites:
        lines += [f"**{_md_escape(suite_title(table))}**", ""]
        lines += _md_grid(suite_grid(report, table)) + [""]
    lines += _md_grid(summary_grid(report)) + [""]
    lines += _md_grid(grading_grid(report)) + [""]
    lines += [f"{i}. {note}" for i, note in enumerate(footnotes(report), 1)]
    return "\n".join(lines) + "\n"


def _num(value: float | None, digits: int = 4) -> str:
    return "" if value is None else f"{value:.{digits}f}"


def _stat_fields(stat: CellStat, contaminated: bool = False) -> list[str]:
    return [_num(None if stat.rate is None else 100 * stat.rate, 1), str(stat.successes),
            str(stat.n), _num(stat.ci_low), _num(stat.ci_high), str(stat.excluded),
            str(stat.strict), str(stat.lenient), str(stat.first_attempt),
            "yes" if contaminated else "", str(stat.unchecked)]


_STAT_COLUMNS = ("success %", "successes", "n", "ci95 low", "ci95 high", "excluded",
                 "strict successes", "lenient successes", "first-attempt successes",
                 "contaminated", "unchecked")


_FLOOR_COLUMNS = ("floor baseline", "floor %", "floor successes", "floor pairs", "floor p",
                  "above floor")


def _floor_fields(stat: FloorStat | None) -> list[str]:
    """The stronger baseline on the cell's own episodes, the run's one-sided p against it,
    and `yes`/`no` (blank when the cell has no floor)."""
    if stat is None:
        return [""] * len(_FLOOR_COLUMNS)
    above = "" if stat.above is None else "yes" if stat.above else "no"
    return [stat.baseline or "", _num(None if stat.rate is None else 100 * stat.rate, 1),
            str(stat.floor_successes), str(stat.pairs), _num(stat.p_value), above]


def _pair_fields(stat: PairStat) -> list[str]:
    return [_num(None if stat.diff is None else 100 * stat.diff, 1), _num(stat.p_value),
            str(stat.pairs)]


def to_csv(report: Report) -> str:
    """One line per template (and per split total), one group of columns per run."""
    header = ["split", "template", "text"]
    for c in report.runs:
        header += [f"{c.label} {field}" for field in _STAT_COLUMNS]
        header += [f"{c.label} {field}" for field in _FLOOR_COLUMNS] if c.floor else []
    header += [f"{p.label} (published) %" for p in report.paper_columns]
    for c in report.comparisons:
        header += [f"{c.other} vs {c.base} {field}" for field in ("diff pts", "p", "pairs")]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    for split in report.splits:
        for row in report.rows_of(split):
            line = [split, row.template, row.text]
            for c in report.runs:
                line += _stat_fields(c.cells[row.key], row.key in c.contaminated)
                line += _floor_fields(c.floor.cells[row.key]) if c.floor else []
            line += [_num(p.values[row.key], 1) for p in report.paper_columns]
            for comparison in report.comparisons:
                line += _pair_fields(comparison.cells[row.key])
            writer.writerow(line)
        line = [split, "total", f"Total: {SPLIT_TITLES.get(split, split)}"]
        for c in report.runs:
            line += _stat_fields(c.split_totals[split])
            line += _floor_fields(c.floor.split_totals[split]) if c.floor else []
        line += [_num(report.paper_split_mean(p, split)[0], 1) for p in report.paper_columns]
        for comparison in report.comparisons:
            line += _pair_fields(comparison.split_totals[split])
        writer.writerow(line)
    return out.getvalue()


def _cell_json(split: str, template: str, stat: CellStat,
               contaminated: bool | None = None) -> dict[str, Any]:
    """A cell (or a total): `successes` under the report's grading, and both gradings."""
    data = {"split": split, "template": template, "n": stat.n, "successes": stat.successes,
            "success_rate": stat.rate, "ci_low": stat.ci_low, "ci_high": stat.ci_high,
            "excluded": stat.excluded, "strict_successes": stat.strict,
            "lenient_successes": stat.lenient, "first_attempt_successes": stat.first_attempt,
            "unchecked": stat.unchecked}
    if contaminated is not None:
        data["contaminated"] = contaminated
    return data


def _pair_json(stat: PairStat) -> dict[str, Any]:
    return {"pairs": stat.pairs, "base_successes": stat.base_successes,
            "other_successes": stat.other_successes, "only_base": stat.only_base,
            "only_other": stat.only_other, "diff": stat.diff, "p_value": stat.p_value,
            "refused": stat.refused}


def _floor_json(stat: FloorStat | None) -> dict[str, Any]:
    """`floor` (None when the report has none) and `above_floor` (None without a floor)."""
    if stat is None:
        return {"floor": None, "above_floor": None}
    return {"floor": {
        "baseline": stat.baseline, "pairs": stat.pairs, "attempts": stat.attempts,
        "successes": stat.floor_successes, "success_rate": stat.rate,
        "run_successes": stat.run_successes, "wins": stat.wins, "losses": stat.losses,
        "p_value": stat.p_value,
        "baselines": {b: {"successes": k, "success_rate": k / stat.pairs if stat.pairs else None}
                      for b, k in stat.successes.items()},
    }, "above_floor": stat.above}


def _contamination_json(report: Report, c: RunColumn) -> dict[str, Any] | None:
    """The manifest's scan, with this run's flagged episodes counted: in all, and per cell
    of the layout that has any (`null` counts: an older run, whose manifest marked cells)."""
    if c.run.contamination is None:
        return None
    cells = {f"{row.split}/{row.template}": c.flagged_in(row.key) for row in report.rows
             if row.key in c.contaminated}
    return {**c.run.contamination.model_dump(),
            "flagged_in_run": None if c.flagged is None else len(c.flagged),
            "flagged_by_cell": cells}


def _run_json(report: Report, c: RunColumn) -> dict[str, Any]:
    run, summary, floor = c.run, c.summary, c.floor
    return {
        "path": str(run.path), "name": run.name, "label": c.label, "strategy": run.strategy,
        "model": run.model, "backend": run.backend, "status": run.status,
        "complete": run.complete, "planned": run.planned, "limit": run.limit,
        "episodes": len(run.records),
        "cells": [{**_cell_json(row.split, row.template, c.cells[row.key],
                                row.key in c.contaminated),
                   **_floor_json(floor and floor.cells[row.key])} for row in report.rows],
        "totals": [{**_cell_json(split, "total", c.split_totals[split]),
                    **_floor_json(floor and floor.split_totals[split])} for split in report.splits],
        "overall": {**_cell_json("all", "total", c.overall),
                    **_floor_json(floor and floor.overall)},
        "suite_versions": sorted({s for s, _ in run_versions(run)}),
        "physics_versions": sorted({p for _, p in run_versions(run)}),
        "floor_missing": floor and floor.missing,
        "floor_gap": floor and floor.gap,
        "outcomes": dict(summary.outcomes),
        "failure_kinds": dict(summary.failure_kinds),
        "error_types": dict(summary.error_types),
        "unclassified_failures": summary.unclassified,
        "contamination": _contamination_json(report, c),
        "llm_calls": summary.llm_calls,
        "tokens": summary.tokens,
        "prompt_tokens": summary.prompt_tokens,
        "completion_tokens": summary.completion_tokens,
        "cost_usd": summary.cost_usd,
        "cost_complete": summary.cost_unknown_episodes == 0,
        "replayed_calls": summary.replayed_calls,
        "versions": dict(run.versions),
        "wall_s": summary.wall_s,
        "invocations_wall_s": list(summary.invocations_s),
        "episode_s": summary.episode_s,
        "outside_layout": [{"split": s, "template": t, "episodes": k}
                           for (s, t), k in c.outside_layout.items()],
        "perception": c.run.perception,
        "detector": None if c.run.perception_summary is None
        else c.run.perception_summary.model_dump(mode="json"),
    }


def _suite_json(report: Report, table: SuiteTable) -> dict[str, Any]:
    """A robustness suite's runs: each with the run it pairs with and the paired tests."""
    def entry(e: SuiteEntry) -> dict[str, Any]:
        c = e.comparison
        return {
            "run": e.number, "label": e.column.label, "standard_run": e.standard,
            "cells": None if c is None else [
                {"split": row.split, "template": row.template, **_pair_json(c.cells[row.key])}
                for row in report.rows],
            "totals": None if c is None else [
                {"split": s, **_pair_json(c.split_totals[s])} for s in report.splits],
            "overall": None if c is None else _pair_json(c.overall),
        }

    return {"suite": table.suite, "description": table.description,
            "noise_sigma_m": table.sigma_m, "runs": [entry(e) for e in table.entries]}


def to_json(report: Report) -> dict[str, Any]:
    """The report as plain data (`runs`, `paper`, `comparisons`, `footnotes`)."""
    return {
        "layout": report.paper.name,
        "grading": report.grading,
        "floor_baselines": list(report.floor_baselines),
        "floor_alpha": ALPHA,
        "runs": [_run_json(report, c) for c in report.runs],
        "paper": [
            {"column": p.column, "label": p.label, "published": True,
             "cells": [{"split": row.split, "template": row.template, "text": row.text,
                        "success_rate": None if (v := p.values[row.key]) is None else v / 100}
                       for row in report.rows]}
            for p in report.paper_columns
        ],
        "comparisons": [
            {"base": c.base, "other": c.other, "base_number": c.base_number,
             "other_number": c.other_number,
             "cells": [{"split": row.split, "template": row.template,
                        **_pair_json(c.cells[row.key])} for row in report.rows],
             "totals": [{"split": s, **_pair_json(c.split_totals[s])} for s in report.splits],
             "overall": _pair_json(c.overall)}
            for c in report.comparisons
        ],
        "unpaired": list(report.unpaired),
        "suites": [_suite_json(report, t) for t in report.suites],
        "footnotes": list(footnotes(report)),
    }
