"""The published numbers a report sets beside measured runs, read from package data.

`paper/table6.csv` and `paper/fig2.csv` are verbatim copies of CaP's Table VI and Fig. 2
of "Improving LLM code generated policies using Multi-Agent Reasoning Frameworks" (the
multi-agent paper); `paper/rows.csv` maps each paper row text to our template id and
`paper/columns.csv` names each published column. Keeping the row text as printed lets
a reader find every row of ours in the paper.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Literal

PaperName = Literal["fig2", "table6"]
PAPERS: tuple[PaperName, ...] = ("fig2", "table6")

SPLIT_TITLES: dict[str, str] = {
    "seen_attributes_seen_instructions": "Seen attributes, seen instructions",
    "unseen_attributes_seen_instructions": "Unseen attributes, seen instructions",
    "unseen_attributes_unseen_instructions": "Unseen attributes, unseen instructions",
}
# Episodes per cell behind each paper's percentages (docs/tasks.md).
PAPER_EPISODES_PER_CELL: dict[PaperName, int] = {"table6": 50, "fig2": 15}
MULTI_AGENT_PAPER = ("Improving LLM code generated policies using Multi-Agent Reasoning "
                     "Frameworks")
# How a report names each layout in titles, and in full where it cites the published numbers.
PAPER_TITLES: dict[PaperName, str] = {
    "table6": "CaP (Liang et al. 2022) Table VI",
    "fig2": "the multi-agent paper's Fig. 2",
}
PAPER_CITATIONS: dict[PaperName, str] = {
    "table6": "Table VI of Code as Policies (CaP, Liang et al. 2022)",
    "fig2": f"Fig. 2 of \"{MULTI_AGENT_PAPER}\" (the multi-agent paper)",
}

CellKey = tuple[str, str]  # (split, template)


@dataclass(frozen=True)
class LayoutRow:
    """One row of a paper's table: its cell and the text the paper prints for it."""

    split: str
    template: str
    text: str

    @property
    def key(self) -> CellKey:
        return (self.split, self.template)


@dataclass(frozen=True)
class PaperColumn:
    """One published column: percentages by cell, None where the paper has no number."""

    paper: PaperName
    column: str
    label: str
    values: dict[CellKey, float | None]


@dataclass(frozen=True)
class Paper:
    """A paper's layout (rows in print order) and its published columns."""

    name: PaperName
    rows: tuple[LayoutRow, ...]
    columns: tuple[PaperColumn, ...]

    @property
    def splits(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(row.split for row in self.rows))


def _read_csv(name: str) -> list[dict[str, str]]:
    text = resources.files("capbench.report").joinpath("paper", name).read_text(encoding="utf-8")
    return list(csv.DictReader(io.StringIO(text)))


def template_for_text(text: str) -> str:
    """The template id of a paper row text; KeyError for text not in `rows.csv`."""
    mapping = {row["text"]: row["template"] for row in _read_csv("rows.csv")}
    return mapping[text]


@cache
def load_paper(name: PaperName) -> Paper:
    """The layout and published columns of `name` ("fig2" or "table6")."""
    if name not in PAPERS:
        raise ValueError(f"unknown paper {name!r}; expected one of {', '.join(PAPERS)}")
    labels = {row["column"]: row["label"] for row in _read_csv("columns.csv")
              if row["paper"] == name}
    table = _read_csv(f"{name}.csv")
    rows = tuple(
        LayoutRow(split=r["split"], template=template_for_text(r["template"]), text=r["template"])
        for r in table
    )
    columns = tuple(
        PaperColumn(
            paper=name,
            column=column,
            label=label,
            values={row.key: float(r[column]) if r[column].strip() else None
                    for row, r in zip(rows, table, strict=True)},
        )
        for column, label in labels.items()
    )
    return Paper(name=name, rows=rows, columns=columns)
