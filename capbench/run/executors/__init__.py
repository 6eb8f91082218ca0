"""Executors run a run's episodes somewhere and stream each result to the runner's sink.

The contract is small so that a local process pool and a Ray cluster are interchangeable:
an executor gets episode keys and reports every one of them it started exactly once: as a
finished `EpisodeRecord`, or as a failure the runner turns into a record (a timeout, a
worker that died, an episode cut off by the budget or by Ctrl-C) with the calls the
gateway answered for it; and it reports which isolation layers its workers' code
processes hold. Once the sink says `stopped`, it starts no new episode. It hosts the
run's LLM gateway where its workers can reach it, and leaves the time an episode waits on
the model out of its wall-clock limit. It never writes files; the runner owns the output
directory.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from capbench.results.record import EpisodeRecord, Outcome
from capbench.run.episode import EpisodeKey, EpisodeRunner

if TYPE_CHECKING:
    from capbench.llm.base import CallLog, LLMBackend
    from capbench.llm.gateway import Gateway, GatewayPlan, GatewayStats
    from capbench.run.config import RunConfig
    from capbench.tasks.grading import FailureKind

# Builds, inside a worker (once per episode slot), the callable that runs one episode, given
# the backend that reaches the run's gateway; `EpisodeRunner` in real runs.
RunnerFactory = Callable[
    ["RunConfig", str, "LLMBackend | None"], Callable[[EpisodeKey], EpisodeRecord]
]


class ResultSink(Protocol):
    stopped: bool

    def record(self, record: EpisodeRecord) -> None: ...

    def failed(self, key: EpisodeKey, outcome: Outcome, reason: str, worker: str | None,
               kind: FailureKind, calls: Sequence[CallLog] = ()) -> None:
        """Record an episode that could not report itself, with the calls it made."""

    def isolation(self, layers: dict[str, bool | str], node: str | None = None) -> None:
        """Which layers a worker's code processes get (for the manifest; first one wins),
        and under Ray on which node (every node's is kept)."""


@dataclass(frozen=True)
class ExecutionStats:
    """Wall seconds of the whole execution, and of its start-up until every worker was ready."""

    wall_s: float
    ready_s: float


class Executor(Protocol):
    def run(self, keys: Sequence[EpisodeKey], sink: ResultSink) -> ExecutionStats: ...

    def llm_stats(self) -> GatewayStats | None:
        """The gateway's figures so far (also after an interrupted `run`)."""


def build_executor(config: RunConfig, factory: RunnerFactory = EpisodeRunner,
                   gateway: GatewayPlan | None = None) -> Executor:
    """The configured executor; `gateway` is None when the run makes no model call."""
    execution = config.execution
    if execution.executor == "ray":
        from capbench.run.executors.ray_cluster import RayExecutor

        return RayExecutor(config, factory, gateway)
    from capbench.run.executors.local import LocalExecutor

    local_gateway: Gateway | None = None if gateway is None else gateway.build()
    return LocalExecutor(config, factory, local_gateway)


__all__ = ["ExecutionStats", "Executor", "ResultSink", "RunnerFactory", "build_executor"]
