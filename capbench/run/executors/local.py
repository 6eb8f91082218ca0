"""A pool of worker processes on this machine, each running several episodes in threads.

`execution.workers` processes host the simulators (about one per core);
`execution.in_flight` episodes run at once, spread over them as threads (slots), so a
latency-bound run keeps many episodes waiting on the model without a process each. The
run's model calls go to the gateway in this process (`capbench.llm.gateway_socket`); workers are
started as `capbench.run.executors.worker` (through `capbench.core.interpreter.module_command`, so
they import this process's capbench whatever the current directory holds) with an
environment without provider keys or settings (`capbench.llm.secrets.worker_environment`).
They start before they are needed: `capbench run` starts the first ones before it reads
the config (`started_ahead`), the runner the rest right after planning (`prestart`); a
worker gets its setup (the episode spec, the gateway's address) once the run has one.
The workers of a run share one code-process zygote, which this process starts with the
first worker and reaps after the last (`capbench.isolation.zygote.start_shared`): each
worker gets a link of its own; one started when it has gone starts its own.

Not a `multiprocessing.Pool`, which cannot kill one task. The parent sends episode keys,
collects records and watches every episode's deadline. Each worker holds a few keys more
than it has slots (`prefetch`), so a slot that finishes starts its next episode at once
instead of after a round trip through this process; a worker says when it starts each
one, and the deadline runs from then. The workers' slots add up to `in_flight` exactly,
so no more episodes than that ever run at once. A thread cannot be killed, so an
episode past its time limit is reported as `timeout` and its worker is drained: it gets no
new episodes, its other episodes finish (or reach their own deadlines), and then it is
killed and replaced; the keys it held but had not started run elsewhere. A timeout never
kills a sibling episode. The time an episode waits on the model (the gateway counts it)
does not count toward its limit: the per-call timeout bounds that. A worker that dies is
replaced, with each of its running episodes recorded as `infra_error` and the keys it had
not started sent elsewhere. Workers ignore SIGINT: Ctrl-C reaches the whole process
group, and the parent alone decides to stop: it kills the workers and records each
episode in flight as cut off, with the calls it had made.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import signal
import socket
import subprocess
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import TYPE_CHECKING, Any

from capbench.core.errors import RunError
from capbench.core.interpreter import child_path, module_command
from capbench.isolation.zygote import Zygote, ZygoteGone, start_shared
from capbench.llm.secrets import worker_environment
from capbench.run.executors import ExecutionStats, ResultSink, RunnerFactory
from capbench.run.executors.worker import DRAIN, WorkerSetup

if TYPE_CHECKING:
    from capbench.llm.base import CallLog
    from capbench.llm.gateway import Gateway, GatewayPlan, GatewayStats
    from capbench.llm.gateway_socket import GatewayServer
    from capbench.run.config import ExecutionConfig
    from capbench.run.episode import EpisodeKey, EpisodeSpec

# Workers that die before becoming ready this many times in a row abort the run.
MAX_STARTUP_DEATHS = 3
_POLL_S = 0.5
# glibc gives each thread its own malloc arena (64 MiB of address space each); slots are
# threads, and the worker runs under an address-space limit. A worker's parallelism is its
# processes: OpenBLAS's own threads would only spin between numpy's tiny calls (measured:
# `capbench bench llm`, docs/architecture.md).
_WORKER_ENV_DEFAULTS = {"MALLOC_ARENA_MAX": "2", "OPENBLAS_NUM_THREADS": "1",
                        "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class _Running:
    """An episode a worker has started: since when, and when its time is up unless it
    has waited on the model since (that time does not count)."""

    key: EpisodeKey
    started: float
    deadline: float


@dataclass
class _Worker:
    name: str
    slots: int
    process: subprocess.Popen[bytes]
    conn: Connection
    ready: bool = False
    draining: bool = False
    queued: dict[str, EpisodeKey] = field(default_factory=dict)  # sent, not started
    running: dict[str, _Running] = field(default_factory=dict)
    abandoned: set[str] = field(default_factory=set)

    @property
    def load(self) -> int:
        return len(self.running) + len(self.queued)

    def drain(self) -> None:
        """Stop it starting the keys it holds (they run elsewhere once it has ended)."""
        if not self.draining:
            self.draining = True
            with contextlib.suppress(OSError):
                self.conn.send(DRAIN)


def slot_counts(workers: int, in_flight: int) -> list[int]:
    """Slots per worker, adding up to `in_flight` (workers <= in_flight)."""
    return [in_flight // workers + (i < in_flight % workers) for i in range(workers)]


def prefetch(slots: int) -> int:
    """Keys a worker holds beyond its slots: enough to cover the finishes of one round
    trip through the runner (measured: `capbench bench llm`, docs/architecture.md)."""
    return max(1, math.ceil(slots / 8))


@dataclass(frozen=True)
class _Launched:
    """A worker process started ahead of its setup: it imports, starts its zygote and
    waits for the setup `_spawn` sends it."""

    process: subprocess.Popen[bytes]
    conn: Connection

    def end(self) -> None:
        self.process.kill()
        self.process.wait()
        self.conn.close()


# Workers `started_ahead` started before the config was read, for the run's executor,
# and the zygote they link to (the executor takes it with them).
_AHEAD: list[_Launched] = []
_AHEAD_ZYGOTE: list[Zygote] = []


@contextlib.contextmanager
def started_ahead(count: int) -> Iterator[None]:
    """Have `count` workers started now (those started ahead already count), before the
    config is even read (`capbench run`), with the run's zygote: they import while this
    process parses the config and plans. The run's `LocalExecutor` takes them; those it
    does not (a Ray run, a config refused) end with the block or once an executor is
    built."""
    if count > len(_AHEAD) and not _AHEAD_ZYGOTE:
        _AHEAD_ZYGOTE.append(start_shared())
    _AHEAD.extend(_launch(_AHEAD_ZYGOTE[0]) for _ in range(count - len(_AHEAD)))
    try:
        yield
    finally:
        discard_ahead()


def discard_ahead() -> None:
    """End the workers started ahead that no executor took, and their zygote."""
    for launched in _AHEAD:
        launched.end()
    _AHEAD.clear()
    for zygote in _AHEAD_ZYGOTE:
        zygote.close(timeout_s=0)  # unused: killed, not waited for through its warm-up
    _AHEAD_ZYGOTE.clear()


def _launch(zygote: Zygote) -> _Launched:
    """Start a worker process linked to `zygote` (if it still runs; else the worker starts
    its own); it gets this process's path at once, its setup later."""
    ours, theirs = socket.socketpair()
    link = None
    if zygote.alive():
        with contextlib.suppress(ZygoteGone):
            link = zygote.attach()
    fds = [theirs.fileno(), *([] if link is None else [link.fileno()])]
    env = {**_WORKER_ENV_DEFAULTS, **worker_environment()}
    process = subprocess.Popen(
        module_command("capbench.run.executors.worker", str(fds[0]), str(os.getpid()),
                       *(str(fd) for fd in fds[1:])),
        pass_fds=fds, env=env, cwd=os.getcwd(),
    )
    theirs.close()
    if link is not None:
        link.close()
    conn = Connection(ours.detach())
    with contextlib.suppress(OSError):  # a worker dead at birth is seen by _read
        conn.send(child_path())
    return _Launched(process, conn)


class LocalExecutor:
    """Runs episodes on `execution.workers` local processes, `in_flight` at a time."""

    def __init__(self, execution: ExecutionConfig, spec: EpisodeSpec,
                 factory: RunnerFactory) -> None:
        self._spec = spec
        self._factory = factory
        self._gateway: Gateway | None = None
        self._launched: list[_Launched] = []
        self._limit_s = execution.episode_time_limit_s
        self._in_flight = execution.in_flight_episodes
        self._slot_counts = slot_counts(min(execution.workers, self._in_flight),
                                        self._in_flight)
        mb = execution.memory_limit_mb
        self._memory_bytes = None if mb is None else mb * 1024 * 1024
        self._spawned = 0
        self._startup_deaths = 0
        self._server: GatewayServer | None = None
        self._zygote: Zygote | None = None

    def llm_stats(self) -> GatewayStats | None:
        return None if self._gateway is None else self._gateway.stats()

    def _needed(self, episodes: int) -> int:
        """Workers `episodes` episodes keep busy: no more than one per slot-full."""
        return min(len(self._slot_counts), math.ceil(episodes / self._slot_counts[0]))

    def prestart(self, episodes: int) -> None:
        """Take the workers `started_ahead` (ending those not needed) and their zygote,
        start the rest."""
        needed = self._needed(episodes)
        self._launched.extend(itertools.islice(_AHEAD, needed))
        del _AHEAD[:needed]
        if self._launched and _AHEAD_ZYGOTE:
            self._zygote = _AHEAD_ZYGOTE.pop()
        discard_ahead()
        self._launched.extend(_launch(self._shared())
                              for _ in range(needed - len(self._launched)))

    def close(self) -> None:
        """End the workers started ahead and never given a setup, and the run's zygote
        (`run` ends it itself, after its workers)."""
        self._end_launched()
        self._end_zygote()

    def _shared(self) -> Zygote:
        """The run's zygote, started with its first worker."""
        if self._zygote is None:
            self._zygote = start_shared()
        return self._zygote

    def _end_launched(self) -> None:
        for launched in self._launched:
            launched.end()
        self._launched.clear()

    def _end_zygote(self) -> None:
        """Stop the run's zygote and reap it (its code processes' CPU reaches this
        process's usage); its workers have ended."""
        if self._zygote is not None:
            self._zygote.close()
            self._zygote = None

    def run(self, keys: Sequence[EpisodeKey], sink: ResultSink,
            gateway: GatewayPlan | None = None) -> ExecutionStats:
        from capbench.llm.gateway_socket import GatewayServer

        start = time.monotonic()
        pending = deque(keys)
        self._gateway = None if gateway is None else gateway.build()
        self._server = None if self._gateway is None else GatewayServer(self._gateway)
        workers: list[_Worker] = []
        ready_s = 0.0
        try:
            count = self._needed(len(keys))
            workers.extend(self._spawn(slots) for slots in self._slot_counts[:count])
            self._end_launched()  # started ahead for more episodes than are left to run
            while any(w.running or (w.queued and not sink.stopped) for w in workers) or (
                    pending and not sink.stopped):
                if sink.stopped:  # what a worker holds but has not started stays unrun
                    for worker in workers:
                        worker.drain()
                self._dispatch(workers, pending, sink)
                if not ready_s and workers and all(w.ready for w in workers):
                    ready_s = time.monotonic() - start
                self._collect(workers, pending, sink)
        except KeyboardInterrupt:
            self._kill(workers)
            self._end_zygote()
            self._report_interrupted(workers, sink)
            raise
        except BaseException:
            self._kill(workers)
            self._end_zygote()
            raise
        finally:
            self._end_launched()
            if self._server is not None:
                self._server.close()
        self._stop(workers)
        self._end_zygote()
        return ExecutionStats(wall_s=time.monotonic() - start, ready_s=ready_s)

    def _spawn(self, slots: int) -> _Worker:
        """A worker with `slots` slots: one started ahead, or a new one."""
        name = f"local-{self._spawned}"
        self._spawned += 1
        launched = self._launched.pop(0) if self._launched else _launch(self._shared())
        process, conn = launched.process, launched.conn
        setup = WorkerSetup(
            spec=self._spec, factory=self._factory, name=name, slots=slots,
            memory_bytes=self._memory_bytes,
            gateway=None if self._server is None else self._server.address,
        )
        with contextlib.suppress(OSError):  # a worker dead at birth is seen by _read
            conn.send(setup)
        return _Worker(name=name, slots=slots, process=process, conn=conn)

    def _dispatch(self, workers: list[_Worker], pending: deque[EpisodeKey],
                  sink: ResultSink) -> None:
        """Fill free slots, least loaded worker first; then, once every worker is up and
        busy and more than a wave of keys is left, the few keys each holds beyond its slots.
        So no key waits on a busy worker while another has a free slot, at the end of a
        run included."""
        if sink.stopped:
            return
        self._fill(workers, pending, lambda w: w.slots)
        if len(pending) > sum(w.slots for w in workers) and all(
                w.draining or (w.ready and w.load >= w.slots) for w in workers):
            self._fill(workers, pending, lambda w: w.slots + prefetch(w.slots))

    @staticmethod
    def _fill(workers: list[_Worker], pending: deque[EpisodeKey],
              capacity: Callable[[_Worker], int]) -> None:
        for worker in sorted(workers, key=lambda w: w.load):
            while (worker.ready and not worker.draining and pending
                   and worker.load < capacity(worker)):
                key = pending.popleft()
                try:
                    worker.conn.send(key)
                except OSError:  # died while idle: the key never started; _collect replaces it
                    pending.appendleft(key)
                    break
                worker.queued[key.id] = key

    def _calls(self, episode_id: str) -> list[CallLog]:
        """The calls the gateway answered for an episode now reported (and forgets them)."""
        return [] if self._gateway is None else self._gateway.take(episode_id)

    def _report_interrupted(self, workers: list[_Worker], sink: ResultSink) -> None:
        """Record each episode Ctrl-C cut off, with what it had spent; a resume reruns it."""
        for worker in workers:
            for run in worker.running.values():
                sink.failed(run.key, "infra_error", "the run was interrupted (Ctrl-C or "
                            "SIGTERM) while the episode ran", worker.name, "interrupted",
                            self._calls(run.key.id))
            worker.running.clear()

    def _collect(
        self, workers: list[_Worker], pending: deque[EpisodeKey], sink: ResultSink
    ) -> None:
        """Wait for the next message, death or deadline, and handle every one that is due."""
        deadlines = [r.deadline for w in workers for r in w.running.values()]
        timeout = min([_POLL_S, *(d - time.monotonic() for d in deadlines)])
        wait([w.conn for w in workers], timeout=max(timeout, 0.0))
        for worker in list(workers):
            alive = self._read(worker, sink)
            if alive:
                self._expire(worker, sink)
                if worker.draining and not worker.running:
                    self._end(worker)
                    alive = False
            if not alive:
                workers.remove(worker)
                pending.extendleft(reversed(worker.queued.values()))  # never started
                worker.queued.clear()
                if pending and not sink.stopped:
                    workers.append(self._spawn(worker.slots))

    def _expire(self, worker: _Worker, sink: ResultSink) -> None:
        """Time out the episodes past their limit, not counting their time on the model."""
        now = time.monotonic()
        for episode_id, run in list(worker.running.items()):
            if now <= run.deadline:
                continue
            if self._gateway is not None:
                run.deadline = (run.started + self._limit_s
                                + self._gateway.model_seconds(episode_id))
                if now <= run.deadline:
                    continue
            del worker.running[episode_id]
            worker.abandoned.add(episode_id)
            worker.drain()
            reason = (f"episode exceeded the {self._limit_s:g} s time limit (time waiting on "
                      "the model not counted); its worker is retired once its other "
                      "episodes finish")
            sink.failed(run.key, "timeout", reason, worker.name, "timeout",
                        self._calls(episode_id))

    def _read(self, worker: _Worker, sink: ResultSink) -> bool:
        """Handle the worker's pending messages; False when it is dead (and reported)."""
        try:
            while worker.conn.poll():
                self._handle(worker, json.loads(worker.conn.recv_bytes()), sink)
        except (EOFError, OSError):
            pass
        if worker.process.poll() is None:
            return True
        self._end(worker)
        self._report_death(worker, sink, f"worker {worker.name} died ({_exit(worker.process)})")
        return False

    def _handle(self, worker: _Worker, message: dict[str, Any], sink: ResultSink) -> None:
        kind = message.get("kind")
        if kind == "ready":
            worker.ready = True
            self._startup_deaths = 0
            return
        if kind == "isolation":  # after "ready", before its first episode's report
            layers = message.get("isolation")
            if isinstance(layers, dict):
                sink.isolation({k: v for k, v in layers.items() if isinstance(v, (bool, str))})
            return
        if kind == "init_error":
            raise RunError(f"worker {worker.name} could not start: {message.get('reason')}")
        episode_id = str(message.get("id"))
        if kind == "started":
            started = worker.queued.pop(episode_id, None)
            if started is None:
                raise RunError(f"worker {worker.name} started episode {episode_id} it was "
                               "not given")
            now = time.monotonic()
            worker.running[episode_id] = _Running(started, now, now + self._limit_s)
            return
        calls = self._calls(episode_id)
        if episode_id in worker.abandoned:  # already reported as a timeout
            worker.abandoned.discard(episode_id)
            return
        entry = worker.running.pop(episode_id, None)
        if entry is None:
            raise RunError(f"worker {worker.name} reported episode {episode_id} it was not given")
        key = entry.key
        if kind == "record":
            from capbench.results.record import EpisodeRecord

            record = EpisodeRecord.model_validate_json(message["record"])
            if record.id != key.id:
                raise RunError(f"worker {worker.name} sent {record.id} for episode {key.id}")
            sink.record(record)
        elif kind == "cutoff":
            sink.failed(key, "llm_error", str(message.get("reason")), worker.name, "budget",
                        calls)
        else:  # "failed": the episode's runner raised; the worker goes on
            sink.failed(key, "infra_error", str(message.get("reason")), worker.name, "infra",
                        calls)

    def _report_death(self, worker: _Worker, sink: ResultSink, reason: str) -> None:
        for run in worker.running.values():
            sink.failed(run.key, "infra_error", reason, worker.name, "infra",
                        self._calls(run.key.id))
        if not worker.running and not worker.ready:
            self._startup_deaths += 1
            if self._startup_deaths >= MAX_STARTUP_DEATHS:
                raise RunError(
                    f"workers keep dying at start-up ({reason}); if memory_limit_mb is set, "
                    "try a larger value"
                )
        worker.running.clear()

    @staticmethod
    def _end(worker: _Worker) -> None:
        if worker.process.poll() is None:
            worker.process.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            worker.process.wait(timeout=10)
        worker.conn.close()

    def _kill(self, workers: list[_Worker]) -> None:
        for worker in workers:
            self._end(worker)

    def _stop(self, workers: list[_Worker]) -> None:
        for worker in workers:
            with contextlib.suppress(OSError):
                worker.conn.send(None)
        for worker in workers:
            with contextlib.suppress(subprocess.TimeoutExpired):
                worker.process.wait(timeout=10)
        self._kill(workers)


def _exit(process: subprocess.Popen[bytes]) -> str:
    code = process.returncode
    if code is not None and code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"
