"""The report's model: which rows and columns a table has and every number in it.

`build_report` does all the counting once; every renderer (terminal, markdown, CSV,
JSON, HTML, plot) only formats this model, so the formats cannot disagree.

Counting rule: `llm_error` and `infra_error` episodes are not the policy's fault, so
they are left out of a cell's n and shown apart (`excluded`); so are `unchecked` ones
(`capbench try`/`chat` instructions no checker judged: neither success nor failure).
Every other outcome is an attempt. Under `strict` grading (the default) an attempt
succeeds when its goal holds and nothing else moved (`EpisodeRecord.success`); under
`lenient`, when its goal holds (`EpisodeRecord.lenient`). Both counts are always kept,
and so are first-attempt successes (no repairs) and, per run, the failure kind of every
other attempt.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Literal

from capbench.report import floor
from capbench.report.floor import (
    FloorBook,
    FloorStat,
    RunFloor,
    floor_key,
    gap_reason,
)
from capbench.report.load import Run
from capbench.report.paper import (
    PAPERS,
    CellKey,
    LayoutRow,
    Paper,
    PaperColumn,
    PaperName,
    load_paper,
)
from capbench.report.stats import mcnemar_exact, wilson_interval
from capbench.results.record import (
    NOT_ATTEMPTS,
    OUTCOMES,
    RETRYABLE_OUTCOMES,
    EpisodeRecord,
    Outcome,
)
from capbench.tasks.grading import FAILURE_KINDS, FailureKind
from capbench.tasks.suites import PERTURBATIONS, STANDARD_SUITES, noise_sigma
from capbench.tasks.vocab import ROBUSTNESS_SUITES

Grading = Literal["strict", "lenient"]
GRADINGS: tuple[Grading, ...] = ("strict", "lenient")


def succeeded(record: EpisodeRecord, grading: Grading) -> bool:
    """Whether an episode counts as a success under `grading`."""
    return record.lenient if grading == "lenient" else record.success


@dataclass(frozen=True)
class CellStat:
    """Successes out of n attempts under the report's grading, with the 95 % Wilson
    interval (None when n is 0); `strict`, `lenient` and `first_attempt` count both gradings
    and the successes that needed no repair. `excluded` (llm/infra errors) and `unchecked`
    are outside n."""

    n: int
    successes: int
    excluded: int
    ci_low: float | None
    ci_high: float | None
    strict: int = 0
    lenient: int = 0
    first_attempt: int = 0
    unchecked: int = 0

    @property
    def rate(self) -> float | None:
        return self.successes / self.n if self.n else None

    @classmethod
    def count(cls, records: list[EpisodeRecord], grading: Grading = "strict") -> CellStat:
        attempts = [r for r in records if r.outcome not in NOT_ATTEMPTS]
        successes = sum(succeeded(r, grading) for r in attempts)
        interval = wilson_interval(successes, len(attempts))
        return cls(
            n=len(attempts),
            successes=successes,
            excluded=sum(r.outcome in RETRYABLE_OUTCOMES for r in records),
            unchecked=sum(r.outcome == "unchecked" for r in records),
            ci_low=interval.low if interval else None,
            ci_high=interval.high if interval else None,
            strict=sum(r.success for r in attempts),
            lenient=sum(r.lenient for r in attempts),
            first_attempt=sum(succeeded(r, grading) and r.repairs == 0 for r in attempts),
        )


@dataclass(frozen=True)
class PairStat:
    """Two runs on the same episodes: `only_base`/`only_other` are the discordant pairs.

    An episode pairs only when both records have the same id, episode seed, suite version
    and physics version; `refused` counts ids both attempted that differ in one of those
    (other scenes or other physics: not the same episode)."""

    pairs: int
    base_successes: int
    other_successes: int
    only_base: int
    only_other: int
    p_value: float | None  # None when no episode is shared: there is nothing to test
    refused: int = 0

    @property
    def diff(self) -> float | None:
        """Other minus base success rate over the paired episodes."""
        return (self.other_successes - self.base_successes) / self.pairs if self.pairs else None

    @classmethod
    def count(cls, base: list[EpisodeRecord], other: dict[str, EpisodeRecord],
              grading: Grading = "strict") -> PairStat:
        shared = [(b, other[b.id]) for b in base if b.id in other
                  and b.outcome not in NOT_ATTEMPTS and other[b.id].outcome not in NOT_ATTEMPTS]
        pairs = [(b, o) for b, o in shared if floor_key(b) == floor_key(o)]
        base_ok = [succeeded(b, grading) for b, _ in pairs]
        other_ok = [succeeded(o, grading) for _, o in pairs]
        only_base = sum(b and not o for b, o in zip(base_ok, other_ok, strict=True))
        only_other = sum(o and not b for b, o in zip(base_ok, other_ok, strict=True))
        return cls(
            pairs=len(pairs),
            base_successes=sum(base_ok),
            other_successes=sum(other_ok),
            only_base=only_base,
            only_other=only_other,
            p_value=mcnemar_exact(only_base, only_other) if pairs else None,
            refused=len(shared) - len(pairs),
        )


@dataclass(frozen=True)
class RunSummary:
    """Per-run totals: outcome and failure-kind counts, LLM usage, cost and time.

    `failure_kinds` counts the attempts that did not succeed under the report's grading;
    `error_types` splits `code_error` by exception class ("" when none was named);
    `unclassified` are failures of version-1 records, which did not say what failed.
    `outcomes` has every outcome, `unchecked` (try/chat only) last.
    """

    outcomes: dict[Outcome, int]
    failure_kinds: dict[FailureKind, int]
    error_types: dict[str, int]
    unclassified: int
    llm_calls: int
    prompt_tokens: int
    completion_tokens: int
    cost_usd: float
    cost_unknown_episodes: int
    replayed_calls: int
    wall_s: float | None
    episode_s: float
    invocations_s: tuple[float, ...] = ()

    @property
    def tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens

    @classmethod
    def count(cls, run: Run, grading: Grading = "strict") -> RunSummary:
        outcomes = Counter(r.outcome for r in run.records)
        failed = [r for r in run.records
                  if r.outcome not in NOT_ATTEMPTS and not succeeded(r, grading)]
        kinds = Counter(r.failure_kind for r in failed)
        error_types = Counter(r.error_type or "" for r in failed if r.failure_kind == "code_error")
        usages = [r.usage for r in run.records]
        return cls(
            outcomes={o: outcomes.get(o, 0) for o in (*OUTCOMES, "unchecked")},
            failure_kinds={k: kinds.get(k, 0) for k in FAILURE_KINDS},
            error_types=dict(error_types.most_common()),
            unclassified=kinds.get(None, 0),
            llm_calls=sum(u.calls for u in usages),
            prompt_tokens=sum(u.prompt_tokens for u in usages),
            completion_tokens=sum(u.completion_tokens for u in usages),
            cost_usd=sum(u.cost_usd or 0.0 for u in usages),
            cost_unknown_episodes=sum(u.cost_usd is None for u in usages),
            replayed_calls=sum(u.replayed_calls for u in usages),
            wall_s=run.wall_s,
            episode_s=sum(r.timings.total_s for r in run.records),
            invocations_s=run.invocations_s,
        )


@dataclass(frozen=True)
class RunColumn:
    """One measured run: its label, a stat per layout row, totals per split and overall."""

    def flagged_in(self, key: CellKey) -> int | None:
        """How many of the cell's episodes are flagged (None: not known, an older run)."""
        if self.flagged is None:
            return None
        return sum(r.id in self.flagged for r in self.run.records
                   if (r.split, r.template) == key)

    run: Run
    label: str
    cells: dict[CellKey, CellStat]
    split_totals: dict[str, CellStat]
    overall: CellStat
    summary: RunSummary
    outside_layout: dict[CellKey, int]
    # Ids of the run's flagged episodes; None for an older manifest (cells only).
    flagged: frozenset[str] | None
    contaminated: frozenset[CellKey] = frozenset()
    floor: RunFloor | None = None  # None: the report was built without floors


@dataclass(frozen=True)
class Comparison:
    """`other` against `base` on their shared episodes, per row, per split and overall.

    `base_number` and `other_number` are the runs' 1-based places in the report, the
    numbers their columns are headed with: labels alone need not say which column is which.
    """

    base: str
    other: str
    base_number: int
    other_number: int
    cells: dict[CellKey, PairStat]
    split_totals: dict[str, PairStat]
    overall: PairStat

    @property
    def header(self) -> str:
        """`Δ (2) − (1)`: run 2's success rate minus run 1's."""
        return f"Δ ({self.other_number}) − ({self.base_number})"


@dataclass(frozen=True)
class SuiteEntry:
    """One run of a robustness suite, beside the standard run of the same strategy and
    model when the report has one (`comparison`: that run as base, this one as other)."""

    number: int
    column: RunColumn
    standard: int | None
    comparison: Comparison | None


@dataclass(frozen=True)
class SuiteTable:
    """A robustness suite's runs, each paired with its standard run (docs/suites.md)."""

    suite: str
    description: str
    sigma_m: float
    entries: tuple[SuiteEntry, ...]


@dataclass(frozen=True)
class Report:
    """Everything a rendered report shows."""

    paper: Paper
    rows: tuple[LayoutRow, ...]
    splits: tuple[str, ...]
    runs: tuple[RunColumn, ...]
    comparisons: tuple[Comparison, ...]
    unpaired: tuple[str, ...] = ()  # runs sharing no attempted episode with the first
    grading: Grading = "strict"
    floor_baselines: tuple[str, ...] = ()  # () when built without floors
    suites: tuple[SuiteTable, ...] = ()  # one per robustness suite among the runs

    @property
    def paper_columns(self) -> tuple[PaperColumn, ...]:
        return self.paper.columns

    def rows_of(self, split: str) -> tuple[LayoutRow, ...]:
        return tuple(row for row in self.rows if row.split == split)

    def paper_split_mean(self, column: PaperColumn, split: str) -> tuple[float | None, int]:
        """The mean of a published column over a split's rows, and how many rows had a value.

        With equal n per cell the mean is the pooled rate; for CaP's Table VI it reproduces
        the printed "Total" rows (rounded half up, as printed).
        """
        values = [v for row in self.rows_of(split) if (v := column.values[row.key]) is not None]
        return (sum(values) / len(values) if values else None, len(values))


def _group(records: tuple[EpisodeRecord, ...]) -> dict[CellKey, list[EpisodeRecord]]:
    groups: dict[CellKey, list[EpisodeRecord]] = {}
    for record in records:
        groups.setdefault((record.split, record.template), []).append(record)
    return groups


def choose_paper(runs: list[Run]) -> PaperName:
    """Fig. 2 when every run's cells fit inside it, else Table VI."""
    fig2 = {row.key for row in load_paper("fig2").rows}
    cells = {(r.split, r.template) for run in runs for r in run.records}
    return "fig2" if cells <= fig2 else "table6"


def _labels(runs: list[Run]) -> list[str]:
    """Each run's label, made unique: where several runs would share one, each gets the
    first of its name, its directory or its place in the report that tells them apart."""
    base = [run.label for run in runs]
    ways = (lambda i: runs[i].name, lambda i: str(runs[i].path), lambda i: f"#{i + 1}")
    labels = list(base)
    for label in {b for b in base if base.count(b) > 1}:
        group = [i for i, b in enumerate(base) if b == label]
        way = next(w for w in ways if len({w(i) for i in group}) == len(group))
        for i in group:
            labels[i] = f"{label} ({way(i)})"
    return labels


def _run_floor(run: Run, rows: tuple[LayoutRow, ...], in_layout: list[EpisodeRecord],
               book: FloorBook, grading: Grading) -> RunFloor:
    groups = _group(tuple(in_layout))
    lenient = grading == "lenient"
    missing = [r for r in book.missing(run) if (r.split, r.template) in groups]
    return RunFloor(
        cells={row.key: FloorStat.count(groups.get(row.key, []), book, lenient) for row in rows},
        split_totals={
            split: FloorStat.count([r for r in in_layout if r.split == split], book, lenient)
            for split in dict.fromkeys(row.split for row in rows)
        },
        overall=FloorStat.count(in_layout, book, lenient),
        missing=len(missing),
        gap=gap_reason(run, missing) if missing else None,
    )


def _run_column(run: Run, label: str, rows: tuple[LayoutRow, ...],
                grading: Grading, floor_baselines: tuple[str, ...]) -> RunColumn:
    groups = _group(run.records)
    keys = {row.key for row in rows}
    in_layout = [r for r in run.records if (r.split, r.template) in keys]
    run_floor = None if not floor_baselines else _run_floor(
        run, rows, in_layout, FloorBook.for_run(run, floor_baselines), grading)
    return RunColumn(
        run=run,
        label=label,
        cells={row.key: CellStat.count(groups.get(row.key, []), grading) for row in rows},
        split_totals={
            split: CellStat.count([r for r in in_layout if r.split == split], grading)
            for split in dict.fromkeys(row.split for row in rows)
        },
        overall=CellStat.count(in_layout, grading),
        summary=RunSummary.count(run, grading),
        outside_layout={key: len(recs) for key, recs in groups.items() if key not in keys},
        flagged=run.contaminated_episodes,
        contaminated=run.contaminated_cells,
        floor=run_floor,
    )


def run_suite(run: Run) -> str:
    """The suite a run's episodes belong to (its most common one; "" for no records)."""
    found = Counter(r.suite for r in run.records).most_common(1)
    return found[0][0] if found else ""


def _suite_tables(columns: tuple[RunColumn, ...], rows: tuple[LayoutRow, ...],
                  grading: Grading) -> tuple[SuiteTable, ...]:
    """Per robustness suite among the runs, its runs, each paired with the standard run
    of the same label (strategy and model), or with the only standard run there is."""
    suites = [run_suite(c.run) for c in columns]
    standard = [i for i, suite in enumerate(suites) if suite in STANDARD_SUITES]
    tables = []
    for suite in ROBUSTNESS_SUITES:
        entries = []
        for i in (i for i, s in enumerate(suites) if s == suite):
            same = [j for j in standard if columns[j].run.label == columns[i].run.label]
            base = same[0] if same else (standard[0] if len(standard) == 1 else None)
            comparison = None if base is None else _comparison(
                columns[base], columns[i], i + 1, rows, grading, base + 1)
            entries.append(SuiteEntry(i + 1, columns[i], None if base is None else base + 1,
                                      comparison))
        if entries:
            tables.append(SuiteTable(suite, PERTURBATIONS[suite].description,
                                     noise_sigma(suite), tuple(entries)))
    return tuple(tables)


def _comparison(base: RunColumn, other: RunColumn, other_number: int,
                rows: tuple[LayoutRow, ...], grading: Grading,
                base_number: int = 1) -> Comparison:
    keys = {row.key for row in rows}
    base_records = [r for r in base.run.records if (r.split, r.template) in keys]
    others = {r.id: r for r in other.run.records}
    groups = _group(tuple(base_records))
    return Comparison(
        base=base.label,
        other=other.label,
        base_number=base_number,
        other_number=other_number,
        cells={row.key: PairStat.count(groups.get(row.key, []), others, grading)
               for row in rows},
        split_totals={
            split: PairStat.count([r for r in base_records if r.split == split], others, grading)
            for split in dict.fromkeys(row.split for row in rows)
        },
        overall=PairStat.count(base_records, others, grading),
    )


def build_report(runs: list[Run], paper: PaperName | None = None,
                 grading: Grading = "strict",
                 floor_baselines: tuple[str, ...] | None = None) -> Report:
    """Count every cell of every run in the layout of `paper` (chosen from the runs if None).

    Each run after the first is compared with the first on the episodes they share. Each
    cell gets its floor from the baselines' floors known for the run (shipped, or cached
    in the run directory; `capbench report` computes missing ones first); None means
    `FLOOR_BASELINES`, `()` no floor.
    """
    if floor_baselines is None:
        floor_baselines = floor.FLOOR_BASELINES
    if paper is not None and paper not in PAPERS:
        raise ValueError(f"unknown paper {paper!r}; expected one of {', '.join(PAPERS)}")
    if grading not in GRADINGS:
        raise ValueError(f"unknown grading {grading!r}; expected one of {', '.join(GRADINGS)}")
    layout = load_paper(paper or choose_paper(runs))
    rows = layout.rows
    columns = tuple(_run_column(run, label, rows, grading, tuple(floor_baselines))
                    for run, label in zip(runs, _labels(runs), strict=True))
    compared = [_comparison(columns[0], other, number, rows, grading)
                for number, other in enumerate(columns[1:], 2)]
    return Report(paper=layout, rows=rows, splits=layout.splits, runs=columns,
                  comparisons=tuple(c for c in compared if c.overall.pairs),
                  unpaired=tuple(c.other for c in compared if not c.overall.pairs),
                  grading=grading, floor_baselines=tuple(floor_baselines),
                  suites=_suite_tables(columns, rows, grading))
