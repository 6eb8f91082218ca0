"""Human-readable pieces of one episode: a one-line-per-event trace summary and code
highlighted as HTML (Python's own tokenizer, CSS classes, nothing fetched from a CDN).
"""

from __future__ import annotations

import html
import io
import json
import keyword
import textwrap
import tokenize
from typing import Any

from capbench.results.record import EpisodeRecord, TraceEvent

_MAX_DETAIL = 160


def _short(value: Any, limit: int = _MAX_DETAIL) -> str:
    text = value if isinstance(value, str) else json.dumps(value, default=str)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def event_line(event: TraceEvent) -> str:
    """`llm_call ObjectParser: gpt-4o, 812+40 tokens, $0.0021 — <answer>` and the like."""
    detail = event.detail
    if event.kind == "llm_call":
        cost = detail.get("cost_usd")
        cost_text = "cost unknown" if cost is None else f"${cost:.4f}"
        replayed = ", replayed" if detail.get("replayed") else ""
        head = (f"{detail.get('model', '?')}, {detail.get('prompt_tokens', 0)}+"
                f"{detail.get('completion_tokens', 0)} tokens, {cost_text}{replayed}")
        answer = detail.get("content") or detail.get("tool_calls") or ""
        return f"{event.kind} {event.name}: {head} — {_short(answer)}"
    code = detail.get("code")
    if isinstance(code, str) and len(detail) == 1:  # shown in full elsewhere
        lines = code.strip().splitlines()
        return f"{event.kind} {event.name}: {len(lines)} lines, {_short(lines[0] if lines else '')}"
    if not detail:
        return f"{event.kind} {event.name}"
    return f"{event.kind} {event.name}: {_short(detail)}"


def trace_summary(record: EpisodeRecord) -> list[str]:
    return [event_line(event) for event in record.trace]


def _ranges(numbers: list[int]) -> str:
    """`0–4, 7, 9–10`."""
    spans: list[list[int]] = []
    for n in sorted(numbers):
        if spans and n == spans[-1][1] + 1:
            spans[-1][1] = n
        else:
            spans.append([n, n])
    return ", ".join(str(a) if a == b else f"{a}–{b}" for a, b in spans)


def episode_index(records: tuple[EpisodeRecord, ...], width: int) -> list[str]:
    """A run's episode ids and outcomes in lines of at most `width` characters: per cell,
    `split/template/N` and then, indented, the indices N of each outcome (`success 0–4`)."""
    cells: dict[str, dict[str, list[int]]] = {}
    loose: list[str] = []  # an id without a numeric index is listed whole
    for record in records:
        prefix, _, index = record.id.rpartition("/")
        if prefix and index.isdigit():
            cells.setdefault(prefix, {}).setdefault(record.outcome, []).append(int(index))
        else:
            loose.append(f"{record.id}  {record.outcome}")
    lines: list[str] = []
    for prefix, outcomes in sorted(cells.items()):
        lines.append(f"{prefix}/N")
        parts = [f"{outcome} {_ranges(numbers)}" for outcome, numbers in outcomes.items()]
        lines += textwrap.wrap("; ".join(parts), max(width, 20), initial_indent="  ",
                               subsequent_indent="  ", break_on_hyphens=False)
    return lines + loose


def _token_class(token: tokenize.TokenInfo) -> str | None:
    if token.type == tokenize.COMMENT:
        return "c-com"
    if token.type == tokenize.STRING:
        return "c-str"
    if token.type == tokenize.NUMBER:
        return "c-num"
    if token.type == tokenize.NAME:
        if keyword.iskeyword(token.string):
            return "c-kw"
        if token.string in ("True", "False", "None", "np"):
            return "c-const"
    return None


def highlight_python(code: str) -> str:
    """`code` as escaped HTML with spans for keywords, strings, numbers and comments.

    Model-written code need not tokenize; past the first bad token the rest is plain.
    """
    lines = code.splitlines(keepends=True)
    out: list[str] = []
    row, col = 1, 0  # where the text emitted so far ends

    def emit_until(end_row: int, end_col: int) -> None:
        nonlocal row, col
        while row < end_row:
            out.append(html.escape(lines[row - 1][col:]))
            row, col = row + 1, 0
        if row <= len(lines):
            out.append(html.escape(lines[row - 1][col:end_col]))
        col = end_col

    try:
        for token in tokenize.generate_tokens(io.StringIO(code).readline):
            css = _token_class(token)
            if css is None or token.start[0] > len(lines):
                continue
            emit_until(*token.start)
            out.append(f'<span class="{css}">')
            emit_until(*token.end)
            out.append("</span>")
    except (tokenize.TokenError, IndentationError, SyntaxError):
        pass
    emit_until(len(lines) + 1, 0)
    return "".join(out)
