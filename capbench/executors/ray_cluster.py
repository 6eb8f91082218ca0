"""Episodes as Ray tasks, for runs that outgrow one machine (`execution.executor: ray`).

`ray.init(address=...)` joins an existing cluster (or starts a local instance when the
address is "local"); at most `execution.workers` tasks are in flight and each finished
record streams back to the runner's writer as it lands. Every Ray worker process keeps
one `EpisodeRunner` (one PyBullet client) across the tasks it runs. A task past the time
limit is cancelled with force (its worker process is killed) and reported as `timeout`; a
task whose worker died is reported as `infra_error`. The cluster's nodes need capbench
installed, and any cassette path must be readable on them. `memory_limit_mb` is not
applied: Ray's workers map shared memory far beyond their real use, so an address-space
limit would break them; Ray's own memory monitor guards the nodes instead.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from capbench.episode import EpisodeKey, describe_exception
from capbench.errors import RunError
from capbench.executors import ExecutionStats, ResultSink, RunnerFactory
from capbench.record import EpisodeRecord

if TYPE_CHECKING:
    from collections.abc import Callable

    from capbench.config import RunConfig

_POLL_S = 0.5
# One runner per Ray worker process, keyed by the run's config (a worker may serve two runs).
_RUNNERS: dict[str, Callable[[EpisodeKey], EpisodeRecord]] = {}


def _run_task(config: RunConfig, factory: RunnerFactory, key: EpisodeKey) -> str:
    """Body of the Ray task: run one episode on this worker's cached runner."""
    import os

    cache_key = config.model_dump_json()
    if cache_key not in _RUNNERS:
        _RUNNERS[cache_key] = factory(config, f"ray-{os.getpid()}")
    return _RUNNERS[cache_key](key).model_dump_json()


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RunError(
            "execution.executor is 'ray' but ray is not installed: pip install -e '.[ray]'"
        ) from None
    return ray


class RayExecutor:
    """Streams episodes through Ray tasks, `execution.workers` in flight at a time."""

    def __init__(self, config: RunConfig, factory: RunnerFactory) -> None:
        self._config = config
        self._factory = factory
        self._limit_s = config.execution.episode_time_limit_s

    def run(self, keys: Sequence[EpisodeKey], sink: ResultSink) -> ExecutionStats:
        ray = import_ray()
        start = time.monotonic()
        address = self._config.execution.ray_address
        started_here = not ray.is_initialized()
        if started_here:
            ray.init(
                address=None if address == "local" else address,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
            )
        task = ray.remote(num_cpus=1, max_retries=0)(_run_task)
        config_ref = ray.put(self._config)
        pending = list(reversed(keys))
        in_flight: dict[Any, tuple[EpisodeKey, float]] = {}
        try:
            while pending or in_flight:
                while pending and len(in_flight) < self._config.execution.workers:
                    key = pending.pop()
                    ref = task.remote(config_ref, self._factory, key)
                    in_flight[ref] = (key, time.monotonic() + self._limit_s)
                self._collect(ray, in_flight, sink)
        except BaseException:
            for ref in in_flight:
                ray.cancel(ref, force=True)
            raise
        finally:
            if started_here:
                ray.shutdown()
        return ExecutionStats(wall_s=time.monotonic() - start, ready_s=0.0)

    def _collect(self, ray: Any, in_flight: dict[Any, tuple[EpisodeKey, float]],
                 sink: ResultSink) -> None:
        timeout = min([_POLL_S, *(d - time.monotonic() for _, d in in_flight.values())])
        done, _ = ray.wait(list(in_flight), num_returns=1, timeout=max(timeout, 0.0))
        for ref in done:
            key, _ = in_flight.pop(ref)
            try:
                sink.record(EpisodeRecord.model_validate_json(ray.get(ref)))
            except (ray.exceptions.RayError, ValueError) as exc:
                sink.failed(key, "infra_error", f"ray task failed: {describe_exception(exc)}", None)
        now = time.monotonic()
        for ref, (key, deadline) in list(in_flight.items()):
            if now > deadline:
                ray.cancel(ref, force=True)
                del in_flight[ref]
                reason = f"episode exceeded the {self._limit_s:g} s time limit; task cancelled"
                sink.failed(key, "timeout", reason, None)
