"""The run-directory format: file names, the manifest model, append, read and repair.

The one owner of what `capbench run` writes and `capbench report` reads:

- `episodes.jsonl`: one `EpisodeRecord` per finished episode, each appended with a single
  write, so a killed run leaves at most one torn last line (`repair` cuts it off, `read`
  skips it);
- `config.resolved.yaml`: the validated config, paths absolute;
- `manifest.json`: a `Manifest`, rewritten atomically as records land; it holds the run as
  the runner settled it (`capbench.results.resolved.ResolvedRun`), which the report reads.

A run without an explicit directory gets a fresh one, `results/<name>/<UTC time>`
(`fresh_run_dir`), so the same config runs again and again; `resolve_run` turns a run's
name (`results/<name>`) into its newest run for `report` and `show`.

docs/config.md describes the files for users.
"""

from __future__ import annotations

import json
import os
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np
import yaml
from pydantic import BaseModel, Field, ValidationError

from capbench.core.errors import RunError
from capbench.core.versions import LEGACY_VERSION
from capbench.results.record import (
    READABLE_VERSIONS,
    RECORD_VERSION,
    EpisodeRecord,
    KindScore,
    PerceptionRecord,
)
from capbench.results.resolved import ResolvedRun

EPISODES_FILE = "episodes.jsonl"
CONFIG_FILE = "config.resolved.yaml"
MANIFEST_FILE = "manifest.json"
MANIFEST_VERSION = 1

RunStatus = Literal["running", "complete", "interrupted", "failed", "stopped_at_budget",
                    "stopped_by_breaker"]
# The time a fresh run directory is named after (UTC, sortable).
RUN_STAMP = "%Y%m%d-%H%M%S"


class Invocation(BaseModel):
    """One `capbench run`/`resume` of the directory: when, how long, what it recorded."""

    started: str = Field(description="UTC ISO time it started.")
    ended: str | None = None
    wall_s: float | None = Field(default=None, description="Its wall seconds (monotonic).")
    status: RunStatus = "running"
    recorded: int = Field(default=0, description="Episodes it recorded.")
    command: list[str] = Field(default_factory=list)


class KindError(BaseModel):
    """The camera's detector on one kind of object over a run's views."""

    objects: int = Field(description="Objects of the kind in the scored views.")
    missed: int
    false_detections: int
    median_mm: float | None = Field(description="Median xy error of the objects found, mm.")
    p95_mm: float | None = Field(description="95th percentile of that error, mm.")
    max_mm: float | None

    @classmethod
    def of(cls, scores: list[KindScore]) -> KindError:
        errors = [e for s in scores for e in s.errors_mm]

        def at(q: float) -> float | None:
            return round(float(np.percentile(errors, q)), 2) if errors else None

        return cls(objects=sum(s.objects for s in scores), missed=sum(s.missed for s in scores),
                   false_detections=sum(s.false_detections for s in scores),
                   median_mm=at(50), p95_mm=at(95), max_mm=at(100))


class PerceptionSummary(BaseModel):
    """Camera perception over a run: the detector's own error against the simulator's
    truth, per kind, on each episode's first view (`kinds`) and on every view; and what
    it cost."""

    source: Literal["camera"] = "camera"
    episodes: int = Field(description="Episodes whose first view was scored.")
    frames: int = Field(description="Top views rendered and read, over every episode.")
    cpu_s: float = Field(description="CPU seconds spent rendering and detecting, in all.")
    kinds: dict[str, KindError] = Field(default_factory=dict)
    every_view: dict[str, KindError] = Field(
        default_factory=dict, description="The same over every view of every episode (a "
        "block under another counts as missed).")

    @classmethod
    def of(cls, records: list[PerceptionRecord]) -> PerceptionSummary:
        def by_kind(views: list[dict[str, KindScore]]) -> dict[str, KindError]:
            kinds = sorted({k for view in views for k in view})
            return {k: KindError.of([v[k] for v in views if k in v]) for k in kinds}

        return cls(episodes=sum(1 for r in records if r.first_view),
                   frames=sum(r.frames for r in records),
                   cpu_s=round(sum(r.cpu_s for r in records), 3),
                   kinds=by_kind([r.first_view for r in records]),
                   every_view=by_kind([r.every_view for r in records]))


class ContaminationHit(BaseModel):
    """One unseen-split word in a text a model sees."""

    file: str = Field(description="The prompt file, or 'tool:<name>' for a tool description.")
    line: int = Field(description="1-based line number.")
    word: str = Field(description="The vocabulary value found, e.g. 'pink' or 'bottom side'.")
    attribute: str = Field(description="Its vocabulary field, e.g. 'colors' or 'places'.")


class Contamination(BaseModel):
    """The scan of one run's prompts, as kept in the manifest."""

    prompt_dir: str | None = Field(description="The prompt folder scanned.")
    scanned: int = Field(description="How many texts (files and tool descriptions) were read.")
    hits: list[ContaminationHit] = Field(default_factory=list)
    cells: list[str] = Field(default_factory=list,
                             description="Contaminated cells, as '<split>/<template>': those "
                             "with a flagged episode.")
    episodes: dict[str, list[str]] | None = Field(
        default=None, description="Each flagged episode's id and the unseen words of its own "
        "instruction that the prompts show. None in a manifest written before episodes were "
        "flagged: its `cells` were marked on any unseen word of the cell's vocabulary.")
    checked: int | None = Field(default=None, description="How many episodes were checked.")

    def lines(self, limit: int = 20) -> list[str]:
        """The hits as `file:line: 'word' (attribute)`, capped, for a terminal."""
        shown = [f"{h.file}:{h.line}: {h.word!r} ({h.attribute})" for h in self.hits[:limit]]
        if len(self.hits) > limit:
            shown.append(f"... and {len(self.hits) - limit} more")
        return shown

    def summary(self) -> str:
        """How many episodes and cells are flagged, for a terminal line."""
        if self.episodes is None:
            return f"{len(self.cells)} cell(s) marked (episodes not checked)"
        return (f"{len(self.episodes)} of {self.checked} episode(s) flagged, in "
                f"{len(self.cells)} cell(s)")


class Manifest(BaseModel):
    """What `manifest.json` holds: provenance and progress of one run directory."""

    version: int = MANIFEST_VERSION
    name: str
    status: RunStatus
    planned: int = Field(description="Episodes this run covers (the plan plus any recorded).")
    done: int = Field(default=0, description="Episodes recorded in episodes.jsonl.")
    counts: dict[str, int] = Field(description="Recorded episodes per outcome (all outcomes).")
    cost_usd: float | None = Field(description="Sum of episode costs; None if any is unknown.")
    llm_spent_usd: float = Field(
        default=0.0, description="USD the run's gateway spent on new (not replayed) calls, over "
        "every invocation; what llm.max_cost_usd caps.")
    started: str = Field(description="UTC ISO time the run first started.")
    ended: str | None = None
    resumed: list[str] = Field(default_factory=list, description="UTC times of each resume.")
    invocations: list[Invocation] = Field(
        default_factory=list, description="Every invocation that ran episodes, in order; "
        "the run's wall time is the sum of theirs.")
    error: str | None = Field(default=None, description="Why the run failed or stopped.")
    limit: int | None = Field(default=None, description="--limit of the latest invocation.")
    versions: dict[str, str | None] = Field(description="capbench, pybullet, litellm, python.")
    suite_version: int = Field(
        default=LEGACY_VERSION, description="The task suite's version (capbench/core/versions.py); "
        "1 for a manifest written before the field existed.")
    physics_version: int = Field(
        default=LEGACY_VERSION, description="The physics' version (capbench/core/versions.py); "
        "1 for a manifest written before the field existed.")
    git_commit: str | None = None
    git_dirty: bool | None = None
    command: list[str] = Field(default_factory=list)
    host: str = ""
    executor: str = "local"
    workers: int = 1
    in_flight: int = Field(default=1, description="Episodes run at once.")
    isolation: dict[str, bool | str] | None = Field(
        default=None, description="Which layers around model code held on this machine "
                                  "(process, seccomp, rlimits, namespaces), as the first worker's "
                                  "code process reported them.")
    node_isolation: dict[str, dict[str, bool | str]] | None = Field(
        default=None, description="Under Ray: the layers each node's code processes hold, "
                                  "by Ray node id (the run's own node included).")
    contamination: Contamination | None = Field(
        default=None, description="Unseen-split words in the prompts in use and the cells they "
        "affect (None: the strategy shows no prompt).")
    perception: PerceptionSummary | None = Field(
        default=None, description="Under camera perception, the detector's error against the "
        "truth per kind and its cost (None: ground truth).")
    run: ResolvedRun | None = Field(
        default=None, description="The run as the runner settled it before anything ran "
        "(label, options, models, prompt folder, limits, suite); None in a manifest written "
        "before runs were settled, whose readers fall back to its config.")


class RunFormatError(RunError):
    """Raised when a run directory's files cannot be read as a run (damaged, foreign)."""


def read_records(path: Path) -> tuple[list[EpisodeRecord], bool]:
    """The records of an episodes file, and whether a torn last line was skipped."""
    records, intact = _scan(path)
    return records, path.exists() and intact < path.stat().st_size


def _scan(path: Path) -> tuple[list[EpisodeRecord], int]:
    """The records and the byte length of the file's intact part (all but a torn tail)."""
    if not path.exists():
        return [], 0
    lines = path.read_bytes().splitlines(keepends=True)
    records: list[EpisodeRecord] = []
    intact = 0
    for number, line in enumerate(lines, start=1):
        if line.strip():
            try:
                data = json.loads(line)
            except ValueError:
                if number == len(lines):  # a killed writer's torn line
                    break
                raise RunFormatError(
                    f"line {number} of {path} is not valid JSON; the file is damaged (remove "
                    "that line, then re-run the missing episode with `capbench resume DIR`)"
                ) from None
            records.append(_record(path, number, data))
        intact += len(line)
    return records, intact


def _record(path: Path, number: int, data: Any) -> EpisodeRecord:
    version = data.get("version") if isinstance(data, dict) else None
    if version not in READABLE_VERSIONS:
        raise RunFormatError(
            f"line {number} of {path} has record version {version!r}; this capbench reads "
            f"versions {sorted(READABLE_VERSIONS)} (it writes {RECORD_VERSION}): read it with "
            "the capbench version that wrote it"
        )
    try:
        return EpisodeRecord.model_validate(data)
    except ValidationError as exc:
        raise RunFormatError(f"line {number} of {path} is not an episode record: {exc}") from None


def repair(path: Path) -> list[EpisodeRecord]:
    """Cut a torn last line off the episodes file (and end a whole one); return its records."""
    records, intact = _scan(path)
    if path.exists():
        with path.open("r+b") as handle:
            handle.truncate(intact)
            if intact and not _ends_with_newline(handle, intact):
                handle.write(b"\n")
    return records


def _ends_with_newline(handle: BinaryIO, size: int) -> bool:
    handle.seek(size - 1)
    return handle.read(1) == b"\n"


def rewrite_records(path: Path, records: list[EpisodeRecord]) -> None:
    write_atomic(path, "".join(r.model_dump_json() + "\n" for r in records))


class RecordAppender:
    """Appends records to an episodes file, one `write` each (O_APPEND)."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def append(self, record: EpisodeRecord) -> None:
        data = (record.model_dump_json() + "\n").encode("utf-8")
        while data:
            data = data[os.write(self._fd, data):]

    def close(self) -> None:
        os.close(self._fd)


def read_manifest(directory: Path) -> Manifest | None:
    """The run's manifest; None when there is none yet (or it is not a capbench manifest)."""
    path = directory / MANIFEST_FILE
    try:
        return Manifest.model_validate_json(path.read_text(encoding="utf-8"))
    except (OSError, ValidationError):
        return None


def write_manifest(directory: Path, manifest: Manifest) -> None:
    write_atomic(directory / MANIFEST_FILE, manifest.model_dump_json(indent=2))


def read_config(directory: Path) -> dict[str, Any] | None:
    """The resolved config as written; None when absent or unreadable."""
    try:
        data = yaml.safe_load((directory / CONFIG_FILE).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        return None
    return data if isinstance(data, dict) else None


def write_config(directory: Path, resolved: dict[str, Any]) -> None:
    write_atomic(directory / CONFIG_FILE, yaml.safe_dump(resolved, sort_keys=False))


def write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def is_run(directory: Path) -> bool:
    """Whether `directory` holds a run (its manifest or its episodes)."""
    return (directory / MANIFEST_FILE).is_file() or (directory / EPISODES_FILE).is_file()


def runs_in(directory: Path) -> list[Path]:
    """The runs `directory` names, oldest first: itself if it is one, and the runs in it.

    Ordered by when each first started (then by name), so the last is the newest run.
    """
    candidates = [directory] if is_run(directory) else []
    if directory.is_dir():
        candidates += sorted(child for child in directory.iterdir()
                             if child.is_dir() and is_run(child))

    def started(run: Path) -> tuple[str, str]:
        manifest = read_manifest(run)
        return (manifest.started if manifest else "", run.name)

    return sorted(candidates, key=started)


def resolve_run(directory: Path) -> Path:
    """The run directory `directory` names: itself, or (for a run's name such as
    `results/demo`) the newest run in it. Unchanged when it names no run at all."""
    runs = runs_in(directory)
    return runs[-1] if runs else directory


def fresh_run_dir(home: Path, now: datetime | None = None) -> Path:
    """Create and return a new, empty run directory `home/<UTC time>` (`-2`, `-3`, ...
    when runs start in the same second)."""
    stamp = (now or datetime.now(timezone.utc)).strftime(RUN_STAMP)
    home.mkdir(parents=True, exist_ok=True)
    for n in range(1, 1000):
        candidate = home / (stamp if n == 1 else f"{stamp}-{n}")
        try:
            candidate.mkdir()
        except FileExistsError:
            continue
        return candidate
    raise RunError(f"{home} already holds 999 runs started at {stamp}")
