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

if TYPE_CHECKING:
    from capbench.llm.base import CallLog, LLMBackend
    from capbench.llm.gateway import GatewayPlan, GatewayStats
    from capbench.results.record import EpisodeRecord, Outcome
    from capbench.run.config import ExecutionConfig
    from capbench.run.episode import EpisodeKey, EpisodeSpec
    from capbench.tasks.grading import FailureKind

# Builds, inside a worker (once per episode slot), the callable that runs one episode, given
# the run's episode spec (never its config) and the backend that reaches the run's gateway;
# `EpisodeRunner` in real runs. Only names: this package is what a worker imports first,
# before its zygote starts, so it imports nothing heavy (the episode and record modules
# pull in numpy, pydantic and the tasks).
RunnerFactory = Callable[
    ["EpisodeSpec", str, "LLMBackend | None"], Callable[["EpisodeKey"], "EpisodeRecord"]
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
    def prestart(self, episodes: int) -> None:
        """Start the hosts `episodes` episodes need, ahead of `run`, so their start-up
        (imports, zygote, simulator) overlaps the runner's own (the gateway, the
        preflight call, the manifest); a no-op where hosts start with the run."""

    def run(self, keys: Sequence[EpisodeKey], sink: ResultSink,
            gateway: GatewayPlan | None = None) -> ExecutionStats:
        """Run `keys`; `gateway` is None when the run makes no model call."""

    def close(self) -> None:
        """End what `prestart` started and `run` never used (a run refused before it ran)."""

    def llm_stats(self) -> GatewayStats | None:
        """The gateway's figures so far (also after an interrupted `run`)."""


def build_executor(execution: ExecutionConfig, spec: EpisodeSpec,
                   factory: RunnerFactory) -> Executor:
    """The configured executor, running episodes of `spec`."""
    from capbench.run.executors.local import LocalExecutor, discard_ahead

    if execution.executor == "ray":
        from capbench.run.executors.ray_cluster import RayExecutor

        discard_ahead()  # `capbench run` started a local worker before reading the config
        return RayExecutor(execution, spec, factory)
    return LocalExecutor(execution, spec, factory)


__all__ = ["ExecutionStats", "Executor", "ResultSink", "RunnerFactory", "build_executor"]
