"""Run a config's episodes into a run directory that survives crashes.

`DIR/episodes.jsonl` gets one `EpisodeRecord` per finished episode, appended with a single
write each (so a killed run leaves at most one torn last line), beside
`config.resolved.yaml` (the validated config, paths absolute) and `manifest.json`
(versions, git commit, times, status, counts; rewritten atomically as records land).
`resume` runs only what is missing, refuses a changed config and never duplicates an
episode. Ctrl-C (or SIGTERM) stops scheduling, kills the workers, keeps every finished
episode and marks the run "interrupted" before re-raising `KeyboardInterrupt`.
"""

from __future__ import annotations

import os
import platform
import resource
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO, Literal

import yaml
from pydantic import BaseModel, Field
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from capbench.config import RunConfig, config_diff, parse_config
from capbench.episode import EpisodeKey, EpisodeRunner, failed_record, key_of, plan_episodes
from capbench.errors import RunError
from capbench.executors import ExecutionStats, RunnerFactory, build_executor
from capbench.record import OUTCOMES, RETRYABLE_OUTCOMES, EpisodeRecord, Outcome

if TYPE_CHECKING:
    from capbench.tasks import Episode

EPISODES_FILE = "episodes.jsonl"
CONFIG_FILE = "config.resolved.yaml"
MANIFEST_FILE = "manifest.json"
MANIFEST_VERSION = 1

RunStatus = Literal["running", "complete", "interrupted", "failed"]


class Manifest(BaseModel):
    """What `manifest.json` holds: provenance and progress of one run directory."""

    version: int = MANIFEST_VERSION
    name: str
    status: RunStatus
    planned: int = Field(description="Episodes this run covers (the plan plus any recorded).")
    done: int = Field(default=0, description="Episodes recorded in episodes.jsonl.")
    counts: dict[str, int] = Field(description="Recorded episodes per outcome (all outcomes).")
    cost_usd: float | None = Field(description="Sum of episode costs; None if any is unknown.")
    started: str = Field(description="UTC ISO time the run first started.")
    ended: str | None = None
    resumed: list[str] = Field(default_factory=list, description="UTC times of each resume.")
    error: str | None = Field(default=None, description="Why the run failed (status failed).")
    limit: int | None = Field(default=None, description="--limit of the latest invocation.")
    versions: dict[str, str | None] = Field(description="capbench, pybullet, litellm, python.")
    git_commit: str | None = None
    git_dirty: bool | None = None
    command: list[str] = Field(default_factory=list)
    host: str = ""
    executor: str = "local"
    workers: int = 1


@dataclass(frozen=True)
class RunSummary:
    directory: Path
    manifest: Manifest
    stats: ExecutionStats


@contextmanager
def recording(config: RunConfig) -> Iterator[Callable[[EpisodeRecord], None]]:
    """A new run directory at `config.output_dir` that appends each record it is given,
    for episodes nobody planned ahead (`capbench try` / `chat`); same files as `run`."""
    directory = config.output_dir
    records = _prepare(directory, config, resume=False, retry_errors=False)
    manifest = _start_manifest(directory, config, [], set(), None, resuming=False)
    recorder = _Recorder(directory, config, [], records, manifest)
    try:
        yield recorder.record
    except KeyboardInterrupt:
        recorder.finish("interrupted")
        raise
    except BaseException as exc:
        recorder.finish("failed", error=str(exc) or type(exc).__name__)
        raise
    recorder.finish("complete")


def run(
    config: RunConfig,
    *,
    limit: int | None = None,
    resume: bool = False,
    retry_errors: bool = False,
    progress: bool = True,
    factory: RunnerFactory = EpisodeRunner,
) -> RunSummary:
    """Run `config` into `config.output_dir`; see the module docstring for the guarantees."""
    if retry_errors and not resume:
        raise RunError("--retry-errors only makes sense with --resume")
    directory = config.output_dir
    plan = plan_episodes(config)[:limit]
    records = _prepare(directory, config, resume=resume, retry_errors=retry_errors)
    done = {r.id for r in records}
    todo = [ep for ep in plan if ep.id not in done]
    manifest = _start_manifest(directory, config, plan, done, limit, resuming=resume)
    recorder = _Recorder(directory, config, plan, records, manifest)
    executor = build_executor(config, factory)
    with _progress(progress, manifest) as bar, _sigterm_interrupts():
        recorder.on_record = bar
        try:
            stats = executor.run([key_of(ep) for ep in todo], recorder)
        except KeyboardInterrupt:
            recorder.finish("interrupted")
            raise
        except BaseException as exc:
            recorder.finish("failed", error=str(exc) or type(exc).__name__)
            raise
    recorder.finish("complete")
    return RunSummary(directory=directory, manifest=recorder.manifest, stats=stats)


@dataclass(frozen=True)
class Throughput:
    """One timed run: episodes per second once every worker was up (start-up excluded).

    `worker_cpu_s` (CPU seconds of all workers) over `wall_s` says how many cores the run
    really got: on a shared machine, fewer than `workers` means the CPU, not the runner,
    capped the speed-up. `load_avg` is the 1-minute load average when the run started.
    """

    workers: int
    episodes: int
    successes: int
    wall_s: float
    startup_s: float
    worker_cpu_s: float
    load_avg: float

    @property
    def episodes_per_s(self) -> float:
        return self.episodes / max(self.wall_s - self.startup_s, 1e-9)

    @property
    def cores_used(self) -> float:
        return self.worker_cpu_s / max(self.wall_s, 1e-9)


def measure_throughput(config: RunConfig, workers: int, directory: Path) -> Throughput:
    """Run `config` with `workers` workers into `directory` (which must be new) and time it."""
    raw = config.model_dump(mode="json")
    raw["execution"]["workers"] = workers
    raw["output"]["dir"] = str(directory)
    load_avg = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)  # workers count once joined
    summary = run(parse_config(raw), progress=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return Throughput(
        workers=workers,
        episodes=summary.manifest.done,
        successes=summary.manifest.counts["success"],
        wall_s=summary.stats.wall_s,
        startup_s=summary.stats.ready_s,
        worker_cpu_s=(after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
        load_avg=load_avg,
    )


def read_records(path: Path) -> list[EpisodeRecord]:
    """The records of an episodes file, without a torn last line (a killed writer's)."""
    return _scan(path)[0]


def _scan(path: Path) -> tuple[list[EpisodeRecord], int]:
    """The records and the byte length of the file's intact part (all but a torn tail)."""
    if not path.exists():
        return [], 0
    data = path.read_bytes()
    records: list[EpisodeRecord] = []
    intact = 0
    lines = data.splitlines(keepends=True)
    for number, line in enumerate(lines, start=1):
        try:
            records.append(EpisodeRecord.model_validate_json(line))
        except ValueError as exc:
            if number < len(lines):
                raise RunError(f"{path}:{number}: not an episode record ({exc})") from None
            break
        intact += len(line)
    return records, intact


def _repair(path: Path) -> list[EpisodeRecord]:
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


def _prepare(
    directory: Path, config: RunConfig, *, resume: bool, retry_errors: bool
) -> list[EpisodeRecord]:
    """Check the run directory and return the records already done (to keep and skip)."""
    episodes = directory / EPISODES_FILE
    has_records = episodes.exists() and episodes.stat().st_size > 0
    if has_records and not resume:
        raise RunError(
            f"{directory} already holds a run; pass --resume to continue it, or --output "
            "to write elsewhere"
        )
    directory.mkdir(parents=True, exist_ok=True)
    resolved = config.resolved()
    config_path = directory / CONFIG_FILE
    if has_records:
        if not config_path.exists():
            raise RunError(f"{directory} has episodes but no {CONFIG_FILE}: cannot resume it")
        diff = config_diff(yaml.safe_load(config_path.read_text(encoding="utf-8")), resolved)
        if diff:
            raise RunError(
                f"cannot resume {directory} with a different config; fields that differ "
                "(run -> now):\n  " + "\n  ".join(diff)
            )
    records = _repair(episodes)
    if retry_errors:
        kept = [r for r in records if r.outcome not in RETRYABLE_OUTCOMES]
        if len(kept) < len(records):
            _write_atomic(episodes, "".join(r.model_dump_json() + "\n" for r in kept))
        records = kept
    _write_atomic(config_path, yaml.safe_dump(resolved, sort_keys=False))
    return records


def _start_manifest(
    directory: Path, config: RunConfig, plan: list[Episode], done: set[str],
    limit: int | None, *, resuming: bool,
) -> Manifest:
    now = _now()
    previous = directory / MANIFEST_FILE
    started, resumed = now, []
    if resuming and previous.exists():
        old = Manifest.model_validate_json(previous.read_text(encoding="utf-8"))
        started, resumed = old.started, [*old.resumed, now]
    commit, dirty = _git_state()
    return Manifest(
        name=config.name,
        status="running",
        planned=len({ep.id for ep in plan} | done),
        counts=dict.fromkeys(OUTCOMES, 0),
        cost_usd=0.0,
        started=started,
        resumed=resumed,
        limit=limit,
        versions=_versions(config),
        git_commit=commit,
        git_dirty=dirty,
        command=list(sys.argv),
        host=socket.gethostname(),
        executor=config.execution.executor,
        workers=config.execution.workers,
    )


class _Recorder:
    """The executors' sink: appends each record with one write and keeps the manifest current."""

    def __init__(self, directory: Path, config: RunConfig, plan: list[Episode],
                 records: list[EpisodeRecord], manifest: Manifest) -> None:
        self._directory = directory
        self._config = config
        self._episodes = {ep.id: ep for ep in plan}
        self._seen = {r.id for r in records}
        self.manifest = manifest
        self.on_record: _Bar | None = None
        self._fd = os.open(directory / EPISODES_FILE, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        for record in records:
            self._count(record)
        self._save()

    def record(self, record: EpisodeRecord) -> None:
        if record.id in self._seen:
            raise RunError(f"episode {record.id} was reported twice (an executor bug)")
        self._seen.add(record.id)
        data = (record.model_dump_json() + "\n").encode("utf-8")
        while data:
            data = data[os.write(self._fd, data):]
        self._count(record)
        self._save()
        if self.on_record is not None:
            self.on_record(record, self.manifest)

    def failed(self, key: EpisodeKey, outcome: Outcome, reason: str, worker: str | None) -> None:
        self.record(failed_record(self._episodes[key.id], self._config, outcome, reason, worker))

    def finish(self, status: RunStatus, error: str | None = None) -> None:
        os.close(self._fd)
        self.manifest = self.manifest.model_copy(update={
            "status": status, "ended": _now(), "error": error,
        })
        self._save()

    def _count(self, record: EpisodeRecord) -> None:
        manifest = self.manifest
        manifest.counts[record.outcome] = manifest.counts.get(record.outcome, 0) + 1
        manifest.done += 1
        manifest.planned = max(manifest.planned, manifest.done)
        cost = record.usage.cost_usd
        manifest.cost_usd = None if cost is None or manifest.cost_usd is None else (
            manifest.cost_usd + cost
        )

    def _save(self) -> None:
        _write_atomic(self._directory / MANIFEST_FILE, self.manifest.model_dump_json(indent=2))


class _Bar:
    """The rich progress bar: done/total, success so far, cost so far, ETA."""

    def __init__(self, progress: Progress, manifest: Manifest) -> None:
        self._progress = progress
        self._task = progress.add_task(
            manifest.name, total=manifest.planned, completed=manifest.done, **_fields(manifest)
        )

    def __call__(self, record: EpisodeRecord, manifest: Manifest) -> None:
        self._progress.update(self._task, completed=manifest.done, **_fields(manifest))


def _fields(manifest: Manifest) -> dict[str, str]:
    counts = manifest.counts
    judged = sum(n for o, n in counts.items() if o not in RETRYABLE_OUTCOMES)
    errors = sum(counts[o] for o in RETRYABLE_OUTCOMES)
    rate = f"{100 * counts['success'] / judged:.0f}%" if judged else "-"
    cost = "cost ?" if manifest.cost_usd is None else f"${manifest.cost_usd:.4f}"
    extra = f" [yellow]{errors} errors[/]" if errors else ""
    return {"success": f"success {counts['success']}/{judged} ({rate}){extra}", "cost": cost}


@contextmanager
def _progress(enabled: bool, manifest: Manifest) -> Iterator[_Bar | None]:
    if not enabled:
        yield None
        return
    columns = (
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[success]}"), TextColumn("{task.fields[cost]}"),
        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
    )
    with Progress(*columns, console=Console(stderr=True)) as progress:
        yield _Bar(progress, manifest)


@contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """Treat SIGTERM like Ctrl-C, so a killed-by-scheduler run is marked interrupted."""

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():  # signals are main-only
        yield
        return
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _versions(config: RunConfig) -> dict[str, str | None]:
    names = ["capbench", "pybullet", "litellm"] + (["ray"] if config.execution.executor == "ray"
                                                  else [])
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in names:  # read metadata: importing litellm would be slow and noisy
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _git_state() -> tuple[str | None, bool | None]:
    """The commit of the capbench checkout (and whether it has local changes), if it is one."""
    where = str(Path(__file__).resolve().parent)
    try:
        commit = subprocess.run(["git", "-C", where, "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()
        status = subprocess.run(["git", "-C", where, "status", "--porcelain",
                                 "--untracked-files=no"], capture_output=True, text=True,
                                timeout=10, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return None, None
    return commit, bool(status.strip())
