"""Reading a run directory written by `capbench run`, tolerant of runs still being written.

A run directory holds `episodes.jsonl` (one `EpisodeRecord` per line), and, when the
runner got that far, `config.resolved.yaml` and `manifest.json`. A run may be read while
it is still going, or after a crash: the last line may be torn (it is skipped), the
manifest may be missing or say "running", and any key may be absent. Only what a
researcher could not act around is an error: no directory, no episodes, a damaged line in
the middle of the file, or records of an unknown schema version.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from capbench.errors import CapbenchError
from capbench.record import RECORD_VERSION, EpisodeRecord

EPISODES_FILE = "episodes.jsonl"
CONFIG_FILE = "config.resolved.yaml"
MANIFEST_FILE = "manifest.json"


class RunLoadError(CapbenchError):
    """Raised when a run directory cannot be read as a run (missing, empty or damaged)."""


@dataclass(frozen=True)
class Run:
    """One run as a report sees it: who ran what, how far it got, and its episodes.

    `records` holds one record per episode id; when the runner re-ran an episode (resume
    with retries), the last line for that id wins.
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
    superseded_lines: int
    versions: dict[str, str]  # package -> version, from the manifest ({} when unrecorded)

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
        words = {"running": "in progress", "interrupted": "interrupted", "failed": "failed"}
        return f"{words.get(self.status, 'incomplete')}, {progress} episodes"

    @property
    def wall_s(self) -> float | None:
        """Seconds from the run's first start to its end (pauses between resumes included)."""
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


def _read_records(path: Path) -> tuple[list[EpisodeRecord], bool]:
    lines = path.read_text(encoding="utf-8").splitlines()
    records: list[EpisodeRecord] = []
    torn = False
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            data = json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines):  # the runner was killed mid-write
                torn = True
                continue
            raise RunLoadError(
                f"line {number} of {path} is not valid JSON; the file is damaged "
                "(remove that line, then re-run the missing episode with `capbench run --resume`)"
            ) from None
        version = data.get("version") if isinstance(data, dict) else None
        if version != RECORD_VERSION:
            raise RunLoadError(
                f"line {number} of {path} has record version {version!r}; this capbench reads "
                f"version {RECORD_VERSION}: report it with the capbench version that wrote it"
            )
        try:
            records.append(EpisodeRecord.model_validate(data))
        except ValidationError as exc:
            raise RunLoadError(f"line {number} of {path} is not an episode record: {exc}") from None
    return records, torn


def _read_mapping(path: Path, loader: Any) -> dict[str, Any]:
    """A JSON or YAML mapping, or {} when the file is absent, unreadable or not a mapping."""
    try:
        data = loader(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, yaml.YAMLError):
        return {}
    return data if isinstance(data, dict) else {}


def _get(data: dict[str, Any], dotted: str) -> Any:
    value: Any = data
    for part in dotted.split("."):
        if not isinstance(value, dict):
            return None
        value = value.get(part)
    return value


def _time(value: Any) -> datetime | None:
    """A manifest timestamp: ISO 8601 text or epoch seconds."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return datetime.fromtimestamp(value).astimezone()
    if isinstance(value, str):
        try:
            parsed = datetime.fromisoformat(value.replace("Z", "+00:00"))
        except ValueError:
            return None
        return parsed if parsed.tzinfo else parsed.astimezone()
    return None


def _planned(manifest: dict[str, Any]) -> int | None:
    for key in ("planned", "counts.planned", "counts.total", "total"):
        value = _get(manifest, key)
        if isinstance(value, int) and not isinstance(value, bool) and value > 0:
            return value
    return None


def load_run(path: Path | str) -> Run:
    """Read the run in directory `path`; `RunLoadError` when it is not a readable run."""
    run_dir = Path(path)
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
    lines, torn = _read_records(episodes)
    if not lines:
        raise RunLoadError(
            f"{episodes} holds no finished episode yet; wait for the run or re-run it"
        )
    by_id = {record.id: record for record in lines}  # last line per id wins
    config = _read_mapping(run_dir / CONFIG_FILE, yaml.safe_load)
    manifest = _read_mapping(run_dir / MANIFEST_FILE, json.loads)
    first = lines[0]
    status, limit = manifest.get("status"), manifest.get("limit")
    return Run(
        path=run_dir,
        name=str(_get(config, "name") or manifest.get("name") or run_dir.name),
        strategy=str(_get(config, "strategy.name") or first.strategy),
        model=str(_get(config, "llm.model") or first.model),
        backend=_get(config, "llm.backend"),
        status=status if isinstance(status, str) else "unknown",
        planned=_planned(manifest),
        limit=limit if isinstance(limit, int) else None,
        records=tuple(by_id.values()),
        start=_time(manifest.get("started", manifest.get("start"))),
        end=_time(manifest.get("ended", manifest.get("end"))),
        torn_last_line=torn,
        superseded_lines=len(lines) - len(by_id),
        versions=_versions(manifest.get("versions")),
    )


def _versions(value: Any) -> dict[str, str]:
    if not isinstance(value, dict):
        return {}
    return {str(k): str(v) for k, v in value.items() if isinstance(v, str | int | float)}
