"""The chance floor: what the no-model baselines score on the very episodes a run attempted.

Floors are ordinary runs of the baseline strategies (`FLOOR_BASELINES`), matched to a
run's episodes one by one on (id, episode seed, suite version, physics version) and the
digest of the episode's instruction and scene, so a floor is never taken from other
scenes (even under a suite version someone forgot to bump) or other physics. Two
sources, in this order:

- the shipped reference floors, `floors/<baseline>.jsonl` in this package: Table VI at
  the default suite seed, 50 episodes per cell, written by `capbench floor build` (Fig. 2's
  episodes are Table VI's with the same indices, so they cover Fig. 2 too);
- a run's own cache, `RUN/floor/<baseline>/` (a run directory of that baseline), which
  `capbench report` fills with the episodes the shipped files do not hold.

A cell is above its floor when a paired one-sided exact McNemar test of the run against
the stronger baseline on the cell's episodes gives p < `ALPHA` (docs/report.md, "The
chance floor").
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from capbench.core.errors import CapbenchError
from capbench.core.versions import PHYSICS_VERSION, SUITE_VERSION
from capbench.report.load import Run
from capbench.report.stats import mcnemar_one_sided
from capbench.results import rundir
from capbench.results.record import RETRYABLE_OUTCOMES, EpisodeRecord
from capbench.tasks.suites import noise_sigma

FLOOR_BASELINES: tuple[str, ...] = ("random", "shallow")
ALPHA = 0.05
FLOOR_DIR = "floor"  # a run's cache of computed floors, one run directory per baseline
SHIPPED_SUITE = "table6"

FloorKey = tuple[str, int, int, int]  # (episode id, episode seed, suite version, physics version)


class FloorFileError(CapbenchError):
    """Raised when a floor file cannot be read (damaged, or not a floor file)."""


class FloorHeader(BaseModel):
    """The first line of a floor file: which baseline, which episodes, made by what."""

    baseline: str
    suite: str
    suite_seed: int
    episodes_per_cell: int
    episodes: int
    capbench: str | None = None
    git_commit: str | None = None


def scene_digest(record: EpisodeRecord) -> str:
    """12 hex digits of SHA-256 over the episode's instruction and initial scene, and the
    σ of its perception noise when it has any: a baseline that read noisy positions is no
    floor of one that read exact ones, on the same scene."""
    scene = [(o.name, o.kind, o.color, round(o.x, 5), round(o.y, 5)) for o in record.scene]
    sigma = noise_sigma(record.suite)
    parts: list[Any] = [record.instruction, scene] + ([sigma] if sigma else [])
    text = json.dumps(parts, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


class FloorEpisode(BaseModel):
    """A baseline's verdicts on one episode, and what identifies that episode."""

    id: str
    seed: int
    suite_version: int
    physics_version: int
    scene: str  # `scene_digest` of the episode the baseline ran
    success: bool
    lenient: bool

    @property
    def key(self) -> FloorKey:
        return (self.id, self.seed, self.suite_version, self.physics_version)

    @classmethod
    def of(cls, record: EpisodeRecord) -> FloorEpisode:
        return cls(id=record.id, seed=record.seed, suite_version=record.suite_version,
                   physics_version=record.physics_version, scene=scene_digest(record),
                   success=record.success, lenient=record.lenient)


def floor_key(record: EpisodeRecord) -> FloorKey:
    return (record.id, record.seed, record.suite_version, record.physics_version)


def write_floor_file(path: Path, header: FloorHeader, episodes: Sequence[FloorEpisode]) -> None:
    """The header line, then one compact line per episode (sorted by id, so diffs read)."""
    lines = [header.model_dump_json()]
    lines += [e.model_dump_json() for e in sorted(episodes, key=lambda e: e.id)]
    path.parent.mkdir(parents=True, exist_ok=True)
    rundir.write_atomic(path, "\n".join(lines) + "\n")


def read_floor_file(text: str, name: str) -> tuple[FloorHeader, list[FloorEpisode]]:
    lines = [line for line in text.splitlines() if line.strip()]
    try:
        header = FloorHeader.model_validate(json.loads(lines[0]))
        return header, [FloorEpisode.model_validate(json.loads(line)) for line in lines[1:]]
    except (IndexError, ValueError, ValidationError) as exc:
        raise FloorFileError(f"{name} is not a floor file ({exc}); regenerate it with "
                             "`capbench floor build`") from None


def shipped_floor_path(baseline: str) -> Path:
    """Where the shipped floor of `baseline` lives (in a checkout: capbench/report/floors/)."""
    return Path(str(resources.files("capbench.report").joinpath("floors", f"{baseline}.jsonl")))


@cache
def shipped_floors(baseline: str) -> tuple[FloorHeader | None, dict[FloorKey, FloorEpisode]]:
    """The shipped floor of `baseline` by episode key; empty when none is shipped."""
    path = shipped_floor_path(baseline)
    if not path.is_file():
        return None, {}
    header, episodes = read_floor_file(path.read_text(encoding="utf-8"), str(path))
    return header, {e.key: e for e in episodes}


def cache_dir(run_dir: Path, baseline: str) -> Path:
    return run_dir / FLOOR_DIR / baseline


def cached_floors(run_dir: Path, baseline: str) -> dict[FloorKey, FloorEpisode]:
    """The floors `capbench report` computed for a run (its llm/infra errors are no floor)."""
    records, _ = rundir.read_records(cache_dir(run_dir, baseline) / rundir.EPISODES_FILE)
    return {floor_key(r): FloorEpisode.of(r) for r in records
            if r.outcome not in RETRYABLE_OUTCOMES}


def baseline_floors(run_dir: Path, baseline: str) -> dict[FloorKey, FloorEpisode]:
    """Every floor episode of `baseline` known for a run: shipped, then its cache."""
    return {**shipped_floors(baseline)[1], **cached_floors(run_dir, baseline)}


@dataclass(frozen=True)
class FloorBook:
    """Per baseline, its verdict on each episode key known for one run."""

    baselines: tuple[str, ...]
    floors: dict[str, dict[FloorKey, FloorEpisode]]

    @classmethod
    def for_run(cls, run: Run, baselines: Sequence[str] = FLOOR_BASELINES) -> FloorBook:
        return cls(tuple(baselines), {b: baseline_floors(run.path, b) for b in baselines})

    def verdicts(self, record: EpisodeRecord) -> dict[str, FloorEpisode] | None:
        """Every baseline's verdict on the record's episode (the same scene, too); None
        unless all have one."""
        key, digest = floor_key(record), scene_digest(record)
        found = {b: found for b in self.baselines
                 if (found := self.floors[b].get(key)) is not None and found.scene == digest}
        return found if len(found) == len(self.baselines) else None

    def missing(self, run: Run) -> list[EpisodeRecord]:
        """The run's attempts that some baseline has no verdict on."""
        return [r for r in attempts(run.records) if self.verdicts(r) is None]


def attempts(records: Iterable[EpisodeRecord]) -> list[EpisodeRecord]:
    """The records a floor is about: judged attempts (not llm/infra errors, nor the
    `unchecked` instructions of `capbench try`/`chat`, which no suite episode backs)."""
    return [r for r in records if r.outcome not in RETRYABLE_OUTCOMES and r.outcome != "unchecked"]


@dataclass(frozen=True)
class FloorStat:
    """A run's attempts in a cell against the baselines on the same episodes.

    `pairs` are the attempts every baseline has a verdict on; `baseline` is the stronger
    one there (more successes; on a tie, the one that leaves the run the larger p), and
    `wins`/`losses` the discordant pairs against it (only the run / only it succeeded).
    """

    attempts: int
    pairs: int
    run_successes: int
    successes: dict[str, int]
    baseline: str | None
    wins: int
    losses: int
    p_value: float | None

    @property
    def missing(self) -> int:
        """Attempts without a floor (they are not in the test)."""
        return self.attempts - self.pairs

    @property
    def floor_successes(self) -> int:
        return 0 if self.baseline is None else self.successes[self.baseline]

    @property
    def rate(self) -> float | None:
        return self.floor_successes / self.pairs if self.pairs else None

    @property
    def above(self) -> bool | None:
        """Significantly above the floor; None when no attempt has a floor."""
        return None if self.p_value is None else self.p_value < ALPHA

    @classmethod
    def count(cls, records: Iterable[EpisodeRecord], book: FloorBook,
              lenient: bool = False) -> FloorStat:
        def ok(verdict: EpisodeRecord | FloorEpisode) -> bool:
            return verdict.lenient if lenient else verdict.success

        tried = attempts(records)
        paired = [(r, v) for r in tried if (v := book.verdicts(r)) is not None]
        # per baseline: (its successes, wins of the run, losses of the run) on the pairs
        against = {b: (sum(ok(v[b]) for _, v in paired),
                       sum(ok(r) and not ok(v[b]) for r, v in paired),
                       sum(ok(v[b]) and not ok(r) for r, v in paired)) for b in book.baselines}
        p_values = {b: mcnemar_one_sided(wins, losses) for b, (_, wins, losses) in against.items()}
        strongest = max(book.baselines, key=lambda b: (against[b][0], p_values[b]),
                        default=None) if paired else None
        return cls(
            attempts=len(tried),
            pairs=len(paired),
            run_successes=sum(ok(r) for r, _ in paired),
            successes={b: k for b, (k, _, _) in against.items()},
            baseline=strongest,
            wins=0 if strongest is None else against[strongest][1],
            losses=0 if strongest is None else against[strongest][2],
            p_value=None if strongest is None else p_values[strongest],
        )


def episode_source(run: Run) -> tuple[str, int] | str:
    """(suite, suite seed) to rebuild the run's episodes from, or why they cannot be.

    The suite seed is read from the run's config and checked against every record's own
    episode seed, so a floor is never computed on other episodes.
    """
    from capbench.tasks.episodes import episode_seed

    tasks: Any = (rundir.read_config(run.path) or {}).get("tasks")
    if not isinstance(tasks, dict) or not isinstance(tasks.get("seed"), int):
        return f"the run's {rundir.CONFIG_FILE} does not give its suite seed"
    seed = tasks["seed"]
    odd = [r.id for r in run.records
           if episode_seed(seed, r.split, r.template, r.index) != r.seed]
    if odd:
        return (f"{len(odd)} episodes (e.g. {odd[0]}) do not have the seeds of suite seed "
                f"{seed} in the run's config")
    return str(tasks.get("suite") or run.records[0].suite), seed


def computable(record: EpisodeRecord) -> bool:
    """Whether this capbench can compute a floor on the record's episode (same versions)."""
    return (record.suite_version, record.physics_version) == (SUITE_VERSION, PHYSICS_VERSION)


def gap_reason(run: Run, missing: Sequence[EpisodeRecord]) -> str:
    """Why the attempts in `missing` have no floor, in a sentence for a footnote."""
    old = sorted({(r.suite_version, r.physics_version) for r in missing if not computable(r)})
    if old:
        versions = ", ".join(f"suite v{s}/physics v{p}" for s, p in old)
        return (f"they were recorded under {versions}; the shipped floors and this capbench "
                f"are suite v{SUITE_VERSION}/physics v{PHYSICS_VERSION}, and a floor must "
                "match its run's versions")
    source = episode_source(run)
    if isinstance(source, str):
        return source
    return "they were not computed (--no-floor); run `capbench report` without it"


@dataclass(frozen=True)
class RunFloor:
    """A run's floor per layout row, per split total and overall, and its gaps."""

    cells: dict[tuple[str, str], FloorStat]
    split_totals: dict[str, FloorStat]
    overall: FloorStat
    missing: int
    gap: str | None  # why `missing` attempts have no floor (None when none is missing)
