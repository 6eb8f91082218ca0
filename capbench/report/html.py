"""The self-contained HTML report: tables, chart and a filterable episode gallery.

Everything is inline (CSS, JS, images as base64 PNG), so the file can be mailed or
attached to a paper's supplement and opens offline. The gallery is capped: it takes
episodes round-robin across (run, cell, outcome, failure kind) groups, so every kind of
outcome of every cell is shown before any group gets a second example; the gallery
filters by run, cell, outcome and failure kind.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Iterator
from importlib import resources
from itertools import zip_longest

from capbench.core.errors import CapbenchError
from capbench.report.describe import highlight_python, trace_summary
from capbench.report.grid import (
    Grid,
    footnotes,
    grading_grid,
    main_grid,
    suite_grid,
    suite_title,
    summary_grid,
)
from capbench.report.images import Imager
from capbench.report.paper import PAPER_TITLES
from capbench.report.plot import plot_png
from capbench.report.tables import Report
from capbench.results.record import OUTCOMES, EpisodeRecord
from capbench.tasks.grading import FAILURE_KIND_TEXT, FAILURE_KINDS

DEFAULT_GALLERY_MAX = 60


def select_gallery(report: Report, limit: int) -> list[tuple[int, EpisodeRecord]]:
    """Up to `limit` (run index, record) pairs, round-robin over (run, cell, outcome, kind)."""
    groups: dict[tuple[int, str, str, str, str], list[EpisodeRecord]] = {}
    for i, column in enumerate(report.runs):
        for record in sorted(column.run.records, key=lambda r: (r.split, r.template, r.index)):
            key = (i, record.split, record.template, record.outcome, record.failure_kind or "")
            groups.setdefault(key, []).append(record)
    ordered = sorted(groups.items(), key=lambda item: item[0])
    chosen: list[tuple[int, EpisodeRecord]] = []
    for layer in zip_longest(*(records for _, records in ordered)):
        for ((run_index, *_), _), record in zip(ordered, layer, strict=True):
            if record is not None and len(chosen) < limit:
                chosen.append((run_index, record))
    return sorted(chosen, key=lambda pair: (pair[0], pair[1].split, pair[1].template,
                                            pair[1].index))


def _e(text: object) -> str:
    return html.escape(str(text))


def _png_img(data: bytes, alt: str) -> str:
    return f'<img alt="{_e(alt)}" src="data:image/png;base64,{base64.b64encode(data).decode()}">'


def _cell(text: str) -> str:
    """A cell's text, escaped, to wrap at spaces and little else: a word with a dash
    (`54.8–93.0`) stays on one line, while one with `_` (`code_error`) or a long one (a
    run's directory) may break after `_` or `/`, so the tables fit a 1,400 px window."""
    words = []
    for word in text.split(" "):
        if len(word) > 20 or "_" in word:
            words.append(re.sub(r"([/_])", r"\1<wbr>", _e(word)))
        elif "–" in word or "-" in word:
            words.append(f'<span class="nw">{_e(word)}</span>')
        else:
            words.append(_e(word))
    return " ".join(words)


def _table(grid: Grid, filter_columns: range | None = None, css: str = "",
           floor_of: dict[int, int] | None = None) -> str:
    """The grid as an HTML table. `floor_of` maps a run's column to its floor's column:
    the floor is shown under the run's numbers in the same cell (wrapping there), so the
    floors add no width to the page."""
    floor_of = floor_of or {}
    hidden = set(floor_of.values())
    shown = [j for j in range(len(grid.headers)) if j not in hidden]
    head = "".join(f"<th>{_cell(grid.headers[j])}</th>" for j in shown)
    body: list[str] = []
    for row in grid.rows:
        if row.kind == "split":
            body.append(f'<tr class="split"><td colspan="{len(shown)}">'
                        f"{_e(row.cells[0])}</td></tr>")
            continue
        cells: list[str] = []
        for j in shown:
            inner = _cell(row.cells[j])
            if j in floor_of:
                inner += f'<span class="floor">floor {_cell(row.cells[floor_of[j]])}</span>'
            if row.cell and filter_columns is not None and j in filter_columns:
                run = j - filter_columns.start
                cells.append(f'<td class="filterable" data-run="{run}" data-cell="{_e(row.cell)}" '
                             f'title="show these episodes">{inner}</td>')
            else:
                cells.append(f"<td>{inner}</td>")
        body.append(f'<tr class="{row.kind}">{"".join(cells)}</tr>')
    table = f'<table class="{css}">' if css else "<table>"
    return f"{table}<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _images_html(record: EpisodeRecord, imager: Imager | None) -> str:
    if imager is None:
        return ""
    try:
        images = imager.images(record)
    except CapbenchError as exc:
        return f'<p class="reason">images unavailable: {_e(exc)}</p>'
    before = _png_img(images.before, "before")
    figures = [f"<figure>{before}<figcaption>before</figcaption></figure>"]
    if images.after is not None:
        figures.append(
            f"<figure>{_png_img(images.after, 'after')}<figcaption>after</figcaption></figure>")
    return f'<div class="images">{"".join(figures)}</div>'


def _episode_html(run_index: int, label: str, record: EpisodeRecord,
                  imager: Imager | None) -> str:
    code = (f'<details open><summary>code</summary><pre class="code">'
            f"{highlight_python(record.code)}</pre></details>") if record.code else ""
    trace = trace_summary(record)
    trace_html = (f"<details><summary>trace ({len(trace)} events)</summary><ol class=\"trace\">"
                  + "".join(f"<li>{_e(line)}</li>" for line in trace)
                  + "</ol></details>") if trace else ""
    kind = record.failure_kind or ""
    kind_html = f'<span class="kind">{_e(_kind_label(record))}</span>' if kind else ""
    return (
        f'<article class="episode" data-run="{run_index}" '
        f'data-cell="{_e(record.split)}/{_e(record.template)}" data-outcome="{_e(record.outcome)}" '
        f'data-kind="{_e(kind)}">'
        f"<header><code>{_e(record.id)}</code>"
        f'<span class="outcome outcome-{_e(record.outcome)}">{_e(record.outcome)}</span>'
        f"{kind_html}<span>{_e(label)}</span></header>"
        f'<p class="instruction">{_e(record.instruction)}</p>'
        f'<p class="reason">{_e(record.reason)}</p>'
        f"{_images_html(record, imager)}{code}{trace_html}</article>"
    )


def _kind_label(record: EpisodeRecord) -> str:
    kind = record.failure_kind
    if kind is None:
        return ""
    text = FAILURE_KIND_TEXT[kind]
    return f"{text}: {record.error_type}" if kind == "code_error" and record.error_type else text


def _options(values: Iterator[tuple[str, str]]) -> str:
    return "".join(f'<option value="{_e(v)}">{_e(text)}</option>' for v, text in values)


def render_html(report: Report, *, imager: Imager | None,
                gallery_max: int = DEFAULT_GALLERY_MAX) -> str:
    """The whole page; `imager` None leaves the images out."""
    chosen = select_gallery(report, gallery_max)
    total = sum(len(c.run.records) for c in report.runs)
    labels = [c.label for c in report.runs]
    incomplete = [c.label for c in report.runs if not c.run.complete]
    subtitle = (f"{len(report.runs)} run(s) in the layout of {PAPER_TITLES[report.paper.name]}.")
    if incomplete:
        subtitle += (f' <span class="incomplete">Not final: {_e(", ".join(incomplete))} '
                     "incomplete.</span>")
    cells = sorted({(r.split, r.template) for _, r in chosen})
    floored = [i for i, c in enumerate(report.runs, 1) if c.floor is not None]
    floor_of = {run: len(report.runs) + k for k, run in enumerate(floored, 1)}
    fields = {
        "title": "capbench report: " + _e(" vs ".join(labels)),
        "subtitle": subtitle,
        "main_table": _table(main_grid(report), range(1, 1 + len(report.runs)),
                             floor_of=floor_of),
        "suite_tables": "".join(f"<h2>{_e(suite_title(t))}</h2>{_table(suite_grid(report, t))}"
                                for t in report.suites),
        "summary_table": _table(summary_grid(report), css="runs"),
        "grading_table": _table(grading_grid(report)),
        "notes": "".join(f"<li>{_e(note)}</li>" for note in footnotes(report)),
        "chart": _png_img(plot_png(report), "success rate by template"),
        "gallery_note": _e(f"{len(chosen)} of {total} episodes, chosen to cover every run, cell "
                           "and outcome; click a run's table cell to filter."),
        "run_options": _options((str(i), label) for i, label in enumerate(labels)),
        "cell_options": _options((f"{s}/{t}", f"{s}/{t}") for s, t in cells),
        "outcome_options": _options((o, o) for o in OUTCOMES + tuple(
            {"unchecked"} & {r.outcome for c in report.runs for r in c.run.records})),
        "kind_options": _options((k, FAILURE_KIND_TEXT[k]) for k in FAILURE_KINDS),
        "episodes": "\n".join(_episode_html(i, labels[i], record, imager) for i, record in chosen),
    }
    page = resources.files("capbench.report").joinpath("page.html").read_text(encoding="utf-8")
    # One pass, so text inside a field (model-written code, say) is never re-expanded.
    return re.sub(r"\{\{(\w+)\}\}", lambda match: fields[match.group(1)], page)
