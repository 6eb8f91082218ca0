"""Run a config's episodes into a run directory that survives crashes.

The loop: plan the episodes, check the run directory (`capbench.rundir` owns its format),
check every model can be reached (`capbench.preflight`), build the run's LLM gateway,
hand the missing episodes to the executor and record each result as it lands. `resume`
runs only what is missing, refuses a changed config and never duplicates an episode.
Ctrl-C (or SIGTERM) stops scheduling, kills the workers, keeps every finished episode and
marks the run "interrupted" before re-raising `KeyboardInterrupt`. A run whose budget
(`llm.max_cost_usd`) ran out ends "stopped_at_budget": the episodes it cut off are not
recorded, so a resume with a larger budget completes the run exactly.
"""

from __future__ import annotations

import signal
import socket
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console

from capbench import rundir
from capbench.config import RunConfig, config_diff
from capbench.contamination import scan_config
from capbench.episode import EpisodeKey, EpisodeRunner, failed_record, key_of, plan_episodes
from capbench.errors import RunError
from capbench.executors import ExecutionStats, Executor, RunnerFactory, build_executor
from capbench.llm.gateway import GatewayPlan
from capbench.policy.code_process import probe_layers
from capbench.progress import Bar, progress_bar
from capbench.provenance import git_state, versions
from capbench.record import OUTCOMES, RETRYABLE_OUTCOMES, EpisodeRecord, Outcome
from capbench.rundir import CONFIG_FILE, EPISODES_FILE, MANIFEST_FILE, Manifest, RunStatus
from capbench.versions import PHYSICS_VERSION, SUITE_VERSION

if TYPE_CHECKING:
    from capbench.tasks import Episode

__all__ = ["CONFIG_FILE", "EPISODES_FILE", "MANIFEST_FILE", "Manifest", "RunSummary", "run"]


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
    manifest = _start_manifest(config, [], set(), None, None)
    recorder = _Recorder(directory, config, [], records, manifest, executor=None)
    recorder.isolation(probe_layers())  # this process runs the episodes: its own zygote
    with _marking_failures(recorder):
        yield recorder.record
    recorder.finish("complete")


@contextmanager
def _marking_failures(recorder: _Recorder) -> Iterator[None]:
    """Ctrl-C marks the run interrupted, any other exception failed; both re-raise."""
    try:
        yield
    except KeyboardInterrupt:
        recorder.finish("interrupted")
        raise
    except BaseException as exc:
        recorder.finish("failed", error=str(exc) or type(exc).__name__)
        raise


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
    from capbench import standin
    from capbench.preflight import preflight

    standin.register()  # `llm.backend: scripted`, built by the gateway below

    if retry_errors and not resume:
        raise RunError("--retry-errors only makes sense with --resume")
    directory = config.output_dir
    plan = plan_episodes(config, limit)
    previous = rundir.read_manifest(directory) if resume else None
    gateway = gateway_plan(config, previous)
    if gateway is not None:
        gateway.warm_up()
        gateway.budget()  # an unpriced model under a budget: refuse before anything runs
        assert config.llm is not None
        preflight(config.llm.backend, config.models, config.llm.api_base)
    records = _prepare(directory, config, resume=resume, retry_errors=retry_errors)
    done = {r.id for r in records}
    todo = [ep for ep in plan if ep.id not in done]
    manifest = _start_manifest(config, plan, done, limit, previous)
    executor = build_executor(config, factory, gateway)
    recorder = _Recorder(directory, config, plan, records, manifest, executor)
    with progress_bar(progress, manifest) as bar, _sigterm_interrupts():
        recorder.on_record = bar
        with _marking_failures(recorder):
            stats = executor.run([key_of(ep) for ep in todo], recorder)
    if recorder.stopped:
        recorder.finish("stopped_at_budget", error=recorder.stop_reason)
    else:
        recorder.finish("complete")
    return RunSummary(directory=directory, manifest=recorder.manifest, stats=stats)


def gateway_plan(config: RunConfig, previous: Manifest | None = None) -> GatewayPlan | None:
    """What the run's gateway is built from; None for a run without a model (oracle)."""
    if config.llm is None:
        return None
    return GatewayPlan(
        spec=config.llm.backend_spec(), models=config.models,
        max_cost_usd=config.llm.max_cost_usd,
        spent_usd=0.0 if previous is None else previous.llm_spent_usd,
    )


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
    if has_records:
        written = rundir.read_config(directory)
        if written is None:
            raise RunError(f"{directory} has episodes but no {CONFIG_FILE}: cannot resume it")
        diff = config_diff(written, resolved)
        if diff:
            raise RunError(
                f"cannot resume {directory} with a different config; fields that differ "
                "(run -> now):\n  " + "\n  ".join(diff)
            )
    records = rundir.repair(episodes)
    stale = sorted({(r.suite_version, r.physics_version) for r in records}
                   - {(SUITE_VERSION, PHYSICS_VERSION)})
    if stale:
        raise RunError(
            f"cannot resume {directory}: its episodes were recorded under suite version "
            f"{stale[0][0]} and physics version {stale[0][1]}, and this capbench runs suite "
            f"version {SUITE_VERSION} and physics version {PHYSICS_VERSION}, so its episodes "
            "would not pair; start a new run with --output, or resume it with the capbench "
            "that wrote it"
        )
    if retry_errors:
        kept = [r for r in records if r.outcome not in RETRYABLE_OUTCOMES]
        if len(kept) < len(records):
            rundir.rewrite_records(episodes, kept)
        records = kept
    rundir.write_config(directory, resolved)
    return records


def _start_manifest(
    config: RunConfig, plan: list[Episode], done: set[str], limit: int | None,
    previous: Manifest | None,
) -> Manifest:
    now = _now()
    started, resumed = now, []
    if previous is not None:
        started, resumed = previous.started, [*previous.resumed, now]
    commit, dirty = git_state()
    packages = ["capbench", "pybullet", "litellm"] + (
        ["ray"] if config.execution.executor == "ray" else [])
    return Manifest(
        name=config.name,
        status="running",
        planned=len({ep.id for ep in plan} | done),
        counts=dict.fromkeys(OUTCOMES, 0),
        cost_usd=0.0,
        llm_spent_usd=0.0 if previous is None else previous.llm_spent_usd,
        started=started,
        resumed=resumed,
        limit=limit,
        versions=versions(packages),
        suite_version=SUITE_VERSION,
        physics_version=PHYSICS_VERSION,
        git_commit=commit,
        git_dirty=dirty,
        command=list(sys.argv),
        host=socket.gethostname(),
        executor=config.execution.executor,
        workers=config.execution.workers,
        isolation=None if previous is None else previous.isolation,
        contamination=scan_config(config, plan),
        in_flight=config.execution.in_flight_episodes,
    )


class _Recorder:
    """The executors' sink: appends each record with one write and keeps the manifest current."""

    def __init__(self, directory: Path, config: RunConfig, plan: list[Episode],
                 records: list[EpisodeRecord], manifest: Manifest,
                 executor: Executor | None) -> None:
        self._directory = directory
        self._config = config
        self._executor = executor
        self._episodes = {ep.id: ep for ep in plan}
        self._seen = {r.id for r in records}
        self.manifest = manifest
        self.on_record: Bar | None = None
        self.stopped = False
        self.stop_reason: str | None = None
        self._isolation_known = False
        self._appender = rundir.RecordAppender(directory / EPISODES_FILE)
        for record in records:
            self._count(record)
        self._save()

    def record(self, record: EpisodeRecord) -> None:
        if record.id in self._seen:
            raise RunError(f"episode {record.id} was reported twice (an executor bug)")
        self._seen.add(record.id)
        self._appender.append(record)
        self._count(record)
        self._save()
        if self.on_record is not None:
            self.on_record(record, self.manifest)

    def failed(self, key: EpisodeKey, outcome: Outcome, reason: str, worker: str | None) -> None:
        self.record(failed_record(self._episodes[key.id], self._config, outcome, reason, worker))

    def cut_off(self, key: EpisodeKey, reason: str) -> None:
        self.stopped = True
        self.stop_reason = self.stop_reason or reason

    def isolation(self, layers: dict[str, bool | str], node: str | None = None) -> None:
        """Record the code process's layers once (and each Ray node's); a missing one is
        said once, never fatal."""
        if node is not None:
            self.manifest.node_isolation = {**(self.manifest.node_isolation or {}),
                                            node: layers}
            self._save()
        if self._isolation_known:
            return
        self._isolation_known = True
        self.manifest.isolation = layers
        self._save()
        missing = [name for name, held in layers.items() if held is False]
        if missing:
            Console(stderr=True).print(
                f"[yellow]capbench: model code runs in its own process, but without "
                f"{', '.join(missing)} here ({layers.get('note') or 'unavailable'}); the "
                "manifest records it.[/yellow]", highlight=False)

    def finish(self, status: RunStatus, error: str | None = None) -> None:
        self._appender.close()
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
        stats = None if self._executor is None else self._executor.llm_stats()
        if stats is not None:
            self.manifest.llm_spent_usd = stats.spent_usd
        rundir.write_manifest(self._directory, self.manifest)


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


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")
