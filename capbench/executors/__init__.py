"""Executors run a run's episodes somewhere and stream each result to the runner's sink.

The contract is small so that a local process pool and a Ray cluster are interchangeable:
an executor gets episode keys and reports every one of them exactly once, either as a
finished `EpisodeRecord` or as a failure the runner turns into a record (a timeout, a
worker that died). It never writes files; the runner owns the output directory.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from capbench.episode import EpisodeKey, EpisodeRunner
from capbench.record import EpisodeRecord, Outcome

if TYPE_CHECKING:
    from capbench.config import RunConfig

# Builds, inside a worker, the callable that runs one episode; `EpisodeRunner` in real runs.
RunnerFactory = Callable[["RunConfig", str], Callable[[EpisodeKey], EpisodeRecord]]


class ResultSink(Protocol):
    def record(self, record: EpisodeRecord) -> None: ...

    def failed(self, key: EpisodeKey, outcome: Outcome, reason: str, worker: str | None) -> None:
        ...


@dataclass(frozen=True)
class ExecutionStats:
    """Wall seconds of the whole execution, and of its start-up until every worker was ready."""

    wall_s: float
    ready_s: float


class Executor(Protocol):
    def run(self, keys: Sequence[EpisodeKey], sink: ResultSink) -> ExecutionStats: ...


def build_executor(config: RunConfig, factory: RunnerFactory = EpisodeRunner) -> Executor:
    execution = config.execution
    if execution.executor == "ray":
        from capbench.executors.ray_cluster import RayExecutor

        return RayExecutor(config, factory)
    from capbench.executors.local import LocalExecutor

    return LocalExecutor(config, factory)


__all__ = ["ExecutionStats", "Executor", "ResultSink", "RunnerFactory", "build_executor"]
