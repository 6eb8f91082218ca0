"""Run a config's episodes into a run directory that survives crashes.

The loop: plan the episodes, settle the run once (`capbench.run.resolve`: label, options,
models, prompt folder, contamination, limits; the manifest keeps it), check the run
directory (`capbench.results.rundir` owns its format), check every model can be reached
(`capbench.run.preflight`), build the run's LLM gateway, hand the missing episodes to the
executor and record each result as it lands. A run without `output.dir` gets a fresh
directory, `results/<name>/<UTC time>`. `resume` continues one named directory: it runs only
what is missing (and what a stop cut off), refuses a changed config (or a run its config now
settles differently) naming each field, never duplicates an episode, and leaves a complete
run untouched, byte for byte. Each invocation is kept in the manifest with its wall time.
Ctrl-C (or SIGTERM) stops scheduling, kills the workers, records the episodes in flight as
cut off, keeps every finished one and marks the run "interrupted" before raising
`Interrupted`. A run whose budget (`llm.max_cost_usd`) ran out ends "stopped_at_budget", one
whose provider kept failing "stopped_by_breaker"; the episodes they cut off are recorded
with what they spent, and a resume runs them again.
"""

from __future__ import annotations

import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console

from capbench.core.errors import RunError
from capbench.core.versions import PHYSICS_VERSION, SUITE_VERSION
from capbench.results import rundir
from capbench.results.provenance import git_state, versions
from capbench.results.record import (
    OUTCOMES,
    RETRYABLE_OUTCOMES,
    EpisodeRecord,
    Outcome,
    PerceptionRecord,
)
from capbench.results.rundir import (
    CONFIG_FILE,
    EPISODES_FILE,
    MANIFEST_FILE,
    Invocation,
    Manifest,
    PerceptionSummary,
    RunStatus,
)
from capbench.run.config import RunConfig, config_diff
from capbench.run.episode import (
    EpisodeKey,
    EpisodeRunner,
    EpisodeSpec,
    failed_record,
    key_of,
    plan_episodes,
)
from capbench.run.executors import ExecutionStats, Executor, RunnerFactory, build_executor
from capbench.run.progress import Bar, progress_bar
from capbench.run.resolve import Settled, refuse_changed, settle
from capbench.tasks.grading import CUT_OFF_KINDS

if TYPE_CHECKING:
    from collections.abc import Sequence

    from capbench.llm.base import CallLog
    from capbench.llm.gateway import GatewayPlan
    from capbench.tasks import Episode
    from capbench.tasks.grading import FailureKind

__all__ = ["CONFIG_FILE", "EPISODES_FILE", "MANIFEST_FILE", "Interrupted", "Manifest",
           "RunSummary", "run"]

# The run status each stop kind ends a run with.
_STOP_STATUS: dict[str, RunStatus] = {"budget": "stopped_at_budget",
                                      "circuit_breaker": "stopped_by_breaker"}


@dataclass(frozen=True)
class RunSummary:
    """What a run did; `untouched` when it resumed a complete run and changed nothing."""

    directory: Path
    manifest: Manifest
    stats: ExecutionStats
    untouched: bool = False


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) stopped the run in `directory`; everything finished is kept."""

    def __init__(self, directory: Path) -> None:
        super().__init__(str(directory))
        self.directory = directory


@contextmanager
def recording(config: RunConfig, *, resume: bool = False
              ) -> Iterator[Callable[[EpisodeRecord], None]]:
    """A run directory at `config.output_dir` that appends each record it is given, for
    episodes nobody planned ahead (`capbench try` / `chat`, a report's missing floors);
    same files as `run`. `resume` adds to the directory's run (same config and versions;
    its llm/infra errors are dropped, to be run again) instead of refusing it."""
    directory = config.output_dir
    settled = settle(config, [])
    found, _ = _check_directory(directory, config, settled, resume=resume)
    records = _prepare(directory, config, [r for r in found if _rerun(r, retry_errors=True)])
    previous = rundir.read_manifest(directory) if resume else None
    manifest = _start_manifest(config, settled, [], {r.id for r in records}, None, previous)
    recorder = _Recorder(directory, settled.episode, [], records, manifest, executor=None)
    from capbench.isolation.code_process import probe_layers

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
    preflight_call: bool = False,
    on_settled: Callable[[Settled], None] | None = None,
) -> RunSummary:
    """Run `config`; see the module docstring for the guarantees.

    `resume` needs `output.dir`: the one directory to continue. It keeps the run's
    `--limit` unless given another. `preflight_call` makes one 1-token call per model
    before anything starts (`capbench run` does, unless told not to). `on_settled` sees
    the settled run (with the plan's contamination) before anything starts: the CLI
    warns there, so that it need not settle the run a second time.
    """
    if retry_errors and not resume:
        raise RunError("--retry-errors only makes sense with --resume")
    if resume and config.output.dir is None:
        raise RunError(_name_the_directory(config.output_dir))
    explicit = config.output.dir is not None
    directory = config.output_dir
    previous = rundir.read_manifest(directory) if resume else None
    if resume and limit is None and previous is not None:
        limit = previous.limit
    plan = plan_episodes(config, limit)
    settled = settle(config, plan)
    if on_settled is not None:
        on_settled(settled)
    records, torn = (_check_directory(directory, config, settled, resume=resume) if explicit
                     else ([], False))
    rerun = [r for r in records if _rerun(r, retry_errors)]
    done = {r.id for r in records} - {r.id for r in rerun}
    todo = [ep for ep in plan if ep.id not in done]
    if (previous is not None and previous.status == "complete" and not todo and not rerun
            and not torn):
        return RunSummary(directory, previous, ExecutionStats(0.0, 0.0), untouched=True)
    executor = build_executor(config.execution, settled.episode, factory)
    executor.prestart(len(todo))
    try:
        directory, config, recorder, gateway = _start(config, settled, previous, plan, done,
                                                      rerun, limit, explicit, executor,
                                                      preflight_call=preflight_call)
        try:
            with progress_bar(progress, recorder.manifest) as bar, _sigterm_interrupts():
                recorder.on_record = bar
                with _marking_failures(recorder):
                    stats = executor.run([key_of(ep) for ep in todo], recorder, gateway)
        except KeyboardInterrupt:
            raise Interrupted(directory) from None
    finally:
        executor.close()
    if recorder.stop_kind is not None:
        recorder.finish(_STOP_STATUS[recorder.stop_kind], error=recorder.stop_reason)
    else:
        recorder.finish("complete")
    return RunSummary(directory=directory, manifest=recorder.manifest, stats=stats)


def _start(config: RunConfig, settled: Settled, previous: Manifest | None,
           plan: list[Episode], done: set[str], rerun: list[EpisodeRecord],
           limit: int | None, explicit: bool, executor: Executor, *, preflight_call: bool
           ) -> tuple[Path, RunConfig, _Recorder, GatewayPlan | None]:
    """Everything between planning and the first episode, while the workers start: the
    gateway and its preflight, the run directory, the manifest."""
    from capbench.run.preflight import preflight

    gateway = gateway_plan(config, previous)
    if gateway is not None:
        gateway.warm_up()
        gateway.budget()  # an unpriced model under a budget: refuse before anything runs
        assert config.llm is not None
        spent = preflight(config.llm.backend_spec(), config.models, config.llm.api_base,
                          call=preflight_call)
        gateway = replace(gateway, spent_usd=gateway.spent_usd + spent)
    directory = config.output_dir
    if not explicit:
        directory = rundir.fresh_run_dir(directory)
        config = config.with_output(directory)
    kept = _prepare(directory, config, rerun)
    manifest = _start_manifest(config, settled, plan, done, limit, previous)
    recorder = _Recorder(directory, settled.episode, plan, kept, manifest, executor)
    return directory, config, recorder, gateway


def _rerun(record: EpisodeRecord, retry_errors: bool) -> bool:
    """Whether a resume runs a recorded episode again: one a run stop cut off always,
    one that failed outside the policy when asked (--retry-errors)."""
    return record.failure_kind in CUT_OFF_KINDS or (
        retry_errors and record.outcome in RETRYABLE_OUTCOMES)


def _name_the_directory(home: Path) -> str:
    runs = rundir.runs_in(home)
    newest = f"; the newest there is {runs[-1]}: capbench resume {runs[-1]}" if runs else ""
    return (f"a resume continues one run directory, and each run of this config gets its own "
            f"under {home}: name it with `capbench resume DIR` or `--resume -o DIR`{newest}")


def gateway_plan(config: RunConfig, previous: Manifest | None = None) -> GatewayPlan | None:
    """What the run's gateway is built from; None for a run without a model (oracle)."""
    if config.llm is None:
        return None
    from capbench.llm.gateway import GatewayPlan

    return GatewayPlan(
        spec=config.llm.backend_spec(), models=config.models,
        max_cost_usd=config.llm.max_cost_usd,
        spent_usd=0.0 if previous is None else previous.llm_spent_usd,
        stop_after_failed_calls=config.llm.stop_after_failed_calls,
    )


def _check_directory(directory: Path, config: RunConfig, settled: Settled, *, resume: bool
                     ) -> tuple[list[EpisodeRecord], bool]:
    """The records already in `directory` (read only) and whether a torn last line follows
    them: refuse to run over them without `resume`, or to resume them with a config that
    differs from theirs or settles differently from how their run was settled."""
    episodes = directory / EPISODES_FILE
    has_records = episodes.exists() and episodes.stat().st_size > 0
    if has_records and not resume:
        raise RunError(
            f"{directory} already holds a run; continue it with `capbench resume "
            f"{directory}`, or give another --output (without one, each run gets a fresh "
            "directory)"
        )
    if not has_records:
        return [], False
    written = rundir.read_config(directory)
    if written is None:
        raise RunError(f"{directory} has episodes but no {CONFIG_FILE}: cannot resume it")
    diff = config_diff(written, config.resolved())
    if diff:
        raise RunError(
            f"cannot resume {directory} with a different config; fields that differ "
            "(run -> now):\n  " + "\n  ".join(diff)
        )
    manifest = rundir.read_manifest(directory)
    refuse_changed(directory, None if manifest is None else manifest.run, settled.run)
    records, torn = rundir.read_records(episodes)
    stale = sorted({(r.suite_version, r.physics_version) for r in records}
                   - {(SUITE_VERSION, PHYSICS_VERSION)})
    if stale:
        raise RunError(
            f"cannot resume {directory}: its episodes were recorded under suite version "
            f"{stale[0][0]} and physics version {stale[0][1]}, and this capbench runs suite "
            f"version {SUITE_VERSION} and physics version {PHYSICS_VERSION}, so its episodes "
            "would not pair; start a new run (capbench run CONFIG), or resume it with the capbench "
            "that wrote it"
        )
    return records, torn


def _prepare(directory: Path, config: RunConfig, rerun: list[EpisodeRecord]
             ) -> list[EpisodeRecord]:
    """Make `directory` ready to append to: cut a torn last line, drop the records to
    run again, write the resolved config; return the records kept."""
    directory.mkdir(parents=True, exist_ok=True)
    episodes = directory / EPISODES_FILE
    records = rundir.repair(episodes)
    dropped = {r.id for r in rerun}
    kept = [r for r in records if r.id not in dropped]
    if len(kept) < len(records):
        rundir.rewrite_records(episodes, kept)
    rundir.write_config(directory, config.resolved())
    return kept


def _start_manifest(
    config: RunConfig, settled: Settled, plan: list[Episode], done: set[str],
    limit: int | None, previous: Manifest | None,
) -> Manifest:
    now = _now()
    started, resumed, invocations = now, [], []
    if previous is not None:
        started, resumed = previous.started, [*previous.resumed, now]
        invocations = list(previous.invocations)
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
        invocations=[*invocations, Invocation(started=now, command=list(sys.argv))],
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
        contamination=settled.contamination,
        run=settled.run,
        in_flight=config.execution.in_flight_episodes,
    )


class _Recorder:
    """The executors' sink: appends each record with one write and keeps the manifest current.

    A record cut off by the budget or the circuit breaker (or the gateway's own figures)
    stops the run: `stopped` turns true and the executor starts nothing new.
    """

    def __init__(self, directory: Path, spec: EpisodeSpec, plan: list[Episode],
                 records: list[EpisodeRecord], manifest: Manifest,
                 executor: Executor | None) -> None:
        self._directory = directory
        self._spec = spec
        self._executor = executor
        self._episodes = {ep.id: ep for ep in plan}
        self._seen = {r.id for r in records}
        self._clock = time.monotonic()
        self.manifest = manifest
        self.on_record: Bar | None = None
        self.stop_kind: FailureKind | None = None
        self.stop_reason: str | None = None
        self._isolation_known = False
        self._appender = rundir.RecordAppender(directory / EPISODES_FILE)
        self._perceived: list[PerceptionRecord] = []
        for record in records:
            self._count(record)
        self._save()

    @property
    def stopped(self) -> bool:
        return self.stop_kind is not None

    def record(self, record: EpisodeRecord) -> None:
        if record.id in self._seen:
            raise RunError(f"episode {record.id} was reported twice (an executor bug)")
        self._seen.add(record.id)
        self._appender.append(record)
        self._count(record)
        self.manifest.invocations[-1].recorded += 1
        if record.failure_kind in _STOP_STATUS:
            self._stop(record.failure_kind, record.reason)
        self._save()
        if self.on_record is not None:
            self.on_record(record, self.manifest)

    def failed(self, key: EpisodeKey, outcome: Outcome, reason: str, worker: str | None,
               kind: FailureKind, calls: Sequence[CallLog] = ()) -> None:
        if kind == "interrupted" and key.id in self._seen:  # Ctrl-C during its own record
            return
        self.record(failed_record(self._episodes[key.id], self._spec, outcome, reason,
                                  worker, kind, calls))

    def _stop(self, kind: FailureKind, reason: str) -> None:
        if self.stop_kind is None:
            self.stop_kind, self.stop_reason = kind, reason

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
        now = _now()
        invocations = list(self.manifest.invocations)
        invocations[-1] = invocations[-1].model_copy(update={
            "ended": now, "wall_s": round(time.monotonic() - self._clock, 3),
            "status": status})
        self.manifest = self.manifest.model_copy(update={
            "status": status, "ended": now, "error": error, "invocations": invocations,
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
        if record.perception is not None:
            self._perceived.append(record.perception)
            manifest.perception = PerceptionSummary.of(self._perceived)

    def _save(self) -> None:
        stats = None if self._executor is None else self._executor.llm_stats()
        if stats is not None:
            self.manifest.llm_spent_usd = stats.spent_usd
            if stats.breaker_open is not None:
                self._stop("circuit_breaker", stats.breaker_open)
            elif stats.stopped_at_budget:
                self._stop("budget", "the run's budget is reached")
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
