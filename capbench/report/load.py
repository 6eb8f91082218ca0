"""Reading a run directory written by `capbench run`, while it runs or after it stopped.

`capbench.results.rundir` owns the format (names, manifest model, the torn-line reader); this
module turns a directory into the `Run` a report shows. A run may be read while it is
still going, or after a crash: the last line may be torn (it is skipped), and the
manifest may be missing or say "running". Only what a researcher could not act around is
an error: no directory, no episodes, a damaged line in the middle of the file, an episode
recorded twice, or records of an unknown schema version.

A run's label is the one its runner settled and wrote into the manifest (`Manifest.run`),
so the report never asks the policy layer; a manifest written before runs were settled
falls back to what it and the config hold: "strategy · model".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from capbench.core.errors import CapbenchError
from capbench.results import rundir
from capbench.results.record import EpisodeRecord
from capbench.results.rundir import EPISODES_FILE, Contamination, Manifest, PerceptionSummary


class RunLoadError(CapbenchError):
    """Raised when a run directory cannot be read as a run (missing, empty or damaged)."""


@dataclass(frozen=True)
class Run:
    """One run as a report sees it: who ran what, how far it got, and its episodes.

    `records` holds one record per episode id, in the order they were written.
    """

    path: Path
    name: str
    strategy: str
    model: str
    backend: str | None
    status: str
    planned: int | None
    limit: int | None
    records: tuple[EpisodeRecord, ...]
    start: datetime | None
    end: datetime | None
    torn_last_line: bool
    label: str  # "strategy (what it is told) · model", as the run settled it
    contamination: Contamination | None = None

    @property
    def contaminated_episodes(self) -> frozenset[str] | None:
        """Ids of this run's episodes whose own instruction's unseen words the prompts
        showed; None when the manifest predates per-episode flags (cells only)."""
        if self.contamination is None:
            return frozenset()
        if self.contamination.episodes is None:
            return None
        return frozenset(r.id for r in self.records) & set(self.contamination.episodes)

    @property
    def contaminated_cells(self) -> frozenset[tuple[str, str]]:
        """(split, template) of every cell with a flagged episode (in an older manifest:
        every cell whose vocabulary's unseen words the prompts showed)."""
        flagged = self.contaminated_episodes
        if flagged is not None:
            return frozenset((r.split, r.template) for r in self.records if r.id in flagged)
        assert self.contamination is not None
        return frozenset((split, template) for split, _, template
                         in (key.partition("/") for key in self.contamination.cells))
    versions: dict[str, str] = field(default_factory=dict)  # from the manifest
    # Wall seconds of each invocation that ran episodes (run, then each resume).
    invocations_s: tuple[float, ...] = ()
    # Where the robot API's objects came from (config `perception`), and under the camera
    # the detector's error from the manifest.
    perception: str = "ground_truth"
    perception_summary: PerceptionSummary | None = None

    @property
    def limited(self) -> bool:
        """True when `--limit` may have cut the plan short (the runner then plans only K)."""
        return self.limit is not None and (self.planned is None or self.limit <= self.planned)

    @property
    def complete(self) -> bool:
        """True only when the runner finished, every planned episode is here, and no
        `--limit` cut the config's episodes short."""
        enough = self.planned is None or len(self.records) >= self.planned
        return self.status == "complete" and enough and not self.limited

    @property
    def state_label(self) -> str:
        """"complete", or what the run is instead, with how far it got."""
        if self.complete:
            return "complete"
        if self.status == "complete" and self.limited:
            return f"limited by --limit {self.limit}, {len(self.records)} episodes"
        progress = f"{len(self.records)}/{self.planned}" if self.planned else str(len(self.records))
        words = {"running": "in progress", "interrupted": "interrupted", "failed": "failed",
                 "stopped_at_budget": "stopped at budget",
                 "stopped_by_breaker": "stopped by the circuit breaker"}
        return f"{words.get(self.status, 'incomplete')}, {progress} episodes"

    @property
    def wall_s(self) -> float | None:
        """Seconds the run ran: the sum of its invocations' (pauses between resumes left
        out); for a manifest without invocations, from its first start to its end."""
        if self.invocations_s:
            return sum(self.invocations_s)
        if self.start is None or self.end is None:
            return None
        return (self.end - self.start).total_seconds()

    def record(self, episode_id: str) -> EpisodeRecord:
        for record in self.records:
            if record.id == episode_id:
                return record
        known = ", ".join(r.id for r in self.records[:5])
        raise RunLoadError(
            f"episode {episode_id!r} is not in {self.path / EPISODES_FILE}; ids look like: {known}"
        )


def _time(value: str | None) -> datetime | None:
    return None if value is None else datetime.fromisoformat(value)



def load_run(path: Path | str) -> Run:
    """Read the run in directory `path`, or the newest run of a run's name (`results/demo`,
    where each run of the config has a directory); `RunLoadError` when there is none."""
    run_dir = rundir.resolve_run(Path(path))
    if not run_dir.is_dir():
        raise RunLoadError(
            f"run directory {run_dir} does not exist; pass the output directory of "
            "`capbench run` (by default results/<config name>)"
        )
    episodes = run_dir / EPISODES_FILE
    if not episodes.is_file():
        raise RunLoadError(
            f"{run_dir} has no {EPISODES_FILE}; it is not a run directory, or the run has "
            "not finished an episode yet"
        )
    try:
        records, torn = rundir.read_records(episodes)
    except rundir.RunFormatError as exc:
        raise RunLoadError(str(exc)) from None
    if not records:
        raise RunLoadError(
            f"{episodes} holds no finished episode yet; wait for the run or re-run it"
        )
    ids = [record.id for record in records]
    if len(set(ids)) < len(ids):
        twice = next(i for i in ids if ids.count(i) > 1)
        raise RunLoadError(f"{episodes} records episode {twice} twice; the file is damaged")
    config = rundir.read_config(run_dir) or {}
    manifest: Manifest | None = rundir.read_manifest(run_dir)
    first = records[0]
    strategy = config.get("strategy") or {}
    llm = config.get("llm") or {}
    settled = manifest.run if manifest else None
    name = str(strategy.get("name") or first.strategy)
    model = str(llm.get("model") or first.model)
    return Run(
        path=run_dir,
        name=str(config.get("name") or (manifest.name if manifest else run_dir.name)),
        strategy=name,
        model=model,
        backend=llm.get("backend"),
        label=settled.label if settled is not None else f"{name} · {model}",
        status=manifest.status if manifest else "unknown",
        planned=manifest.planned if manifest else None,
        limit=manifest.limit if manifest else None,
        records=tuple(records),
        start=_time(manifest.started) if manifest else None,
        end=_time(manifest.ended) if manifest else None,
        torn_last_line=torn,
        contamination=manifest.contamination if manifest else None,
        versions={k: v for k, v in manifest.versions.items() if v is not None} if manifest else {},
        invocations_s=tuple(i.wall_s for i in manifest.invocations if i.wall_s is not None)
        if manifest else (),
        perception=str(config.get("perception") or "ground_truth"),
        perception_summary=manifest.perception if manifest else None,
    )

