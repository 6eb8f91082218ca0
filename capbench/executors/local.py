"""A pool of worker processes on this machine, one PyBullet client each.

Not a `multiprocessing.Pool`: a pool cannot kill one task. Each worker is a spawned
`Process` with its own `Pipe`; the parent sends an episode key, waits for the record and
watches the deadline. An episode past its time limit is killed with its worker and
reported as `timeout`; a worker that dies mid-episode is reported as `infra_error`; both
are replaced and the pool goes on. Workers ignore SIGINT: Ctrl-C reaches the whole process
group, and the parent alone decides to stop (it kills the workers on its way out).
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from typing import TYPE_CHECKING, Any

from capbench.episode import EpisodeKey, describe_exception
from capbench.errors import RunError
from capbench.executors import ExecutionStats, ResultSink, RunnerFactory
from capbench.record import EpisodeRecord

if TYPE_CHECKING:
    from capbench.config import RunConfig

# Workers that die before becoming ready this many times in a row abort the run.
MAX_STARTUP_DEATHS = 3
_POLL_S = 0.5
_PR_SET_PDEATHSIG = 1  # from <sys/prctl.h>
_CONTEXT = multiprocessing.get_context("spawn")  # no fork: the parent has threads (rich)


def _worker_main(
    conn: Connection, config: RunConfig, factory: RunnerFactory, memory_bytes: int | None,
    name: str,
) -> None:
    """A worker's whole life: start up, say ready, run keys until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    try:
        from capbench.limits import apply_worker_limits

        apply_worker_limits(memory_bytes)
        run_one = factory(config, name)
    except Exception as exc:
        conn.send(("init_error", describe_exception(exc)))
        return
    conn.send(("ready", ""))
    while True:
        try:
            key = conn.recv()
        except EOFError:  # the parent is gone
            return
        if key is None:
            return
        try:
            conn.send(("record", run_one(key).model_dump_json()))
        except Exception as exc:  # the runner itself failed: report it, then die
            conn.send(("crash", describe_exception(exc)))
            return


def _die_with_parent() -> None:
    """Ask Linux to SIGKILL this worker when the runner dies (even by SIGKILL).

    Otherwise an orphan would finish its episode (or hang in it) with nobody to report to.
    """
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    parent = multiprocessing.parent_process()
    if parent is not None and os.getppid() != parent.pid:  # it died before prctl took effect
        os._exit(1)


@dataclass
class _Worker:
    name: str
    process: BaseProcess
    conn: Connection
    ready: bool = False
    key: EpisodeKey | None = None
    deadline: float = 0.0


class LocalExecutor:
    """Runs episodes on `execution.workers` local processes (more than cores is allowed)."""

    def __init__(self, config: RunConfig, factory: RunnerFactory) -> None:
        self._config = config
        self._factory = factory
        self._limit_s = config.execution.episode_time_limit_s
        mb = config.execution.memory_limit_mb
        self._memory_bytes = None if mb is None else mb * 1024 * 1024
        self._spawned = 0
        self._startup_deaths = 0

    def run(self, keys: Sequence[EpisodeKey], sink: ResultSink) -> ExecutionStats:
        start = time.monotonic()
        pending = deque(keys)
        workers = [self._spawn() for _ in range(min(self._config.execution.workers, len(keys)))]
        ready_s = 0.0
        try:
            while pending or any(w.key is not None for w in workers):
                self._dispatch(workers, pending)
                if not ready_s and workers and all(w.ready for w in workers):
                    ready_s = time.monotonic() - start
                self._collect(workers, pending, sink)
        except BaseException:
            self._kill(workers)
            raise
        self._stop(workers)
        return ExecutionStats(wall_s=time.monotonic() - start, ready_s=ready_s)

    def _spawn(self) -> _Worker:
        name = f"local-{self._spawned}"
        self._spawned += 1
        parent, child = _CONTEXT.Pipe()
        process = _CONTEXT.Process(
            target=_worker_main,
            args=(child, self._config, self._factory, self._memory_bytes, name),
            name=f"capbench-{name}",
            daemon=True,
        )
        process.start()
        child.close()
        return _Worker(name=name, process=process, conn=parent)

    def _dispatch(self, workers: list[_Worker], pending: deque[EpisodeKey]) -> None:
        for worker in workers:
            if worker.ready and worker.key is None and pending:
                key = pending.popleft()
                try:
                    worker.conn.send(key)
                except OSError:  # died while idle: the key never started; _collect replaces it
                    pending.appendleft(key)
                    continue
                worker.key, worker.deadline = key, time.monotonic() + self._limit_s

    def _collect(
        self, workers: list[_Worker], pending: deque[EpisodeKey], sink: ResultSink
    ) -> None:
        """Wait for the next message, death or deadline, and handle every one that is due."""
        deadlines = [w.deadline for w in workers if w.key is not None]
        timeout = min([_POLL_S, *(d - time.monotonic() for d in deadlines)])
        handles: list[Any] = [w.conn for w in workers] + [w.process.sentinel for w in workers]
        wait(handles, timeout=max(timeout, 0.0))
        for worker in list(workers):
            alive = self._read(worker, sink)
            if alive and worker.key is not None and time.monotonic() > worker.deadline:
                self._end(worker)
                reason = f"episode exceeded the {self._limit_s:g} s time limit; worker killed"
                sink.failed(worker.key, "timeout", reason, worker.name)
                alive = False
            if not alive:
                workers.remove(worker)
                if pending:
                    workers.append(self._spawn())

    def _read(self, worker: _Worker, sink: ResultSink) -> bool:
        """Handle the worker's pending messages; False when it is dead (and reported)."""
        try:
            while worker.conn.poll():
                kind, payload = worker.conn.recv()
                if kind == "ready":
                    worker.ready = True
                    self._startup_deaths = 0
                elif kind == "record":
                    worker.key = None
                    sink.record(EpisodeRecord.model_validate_json(payload))
                elif kind == "init_error":
                    raise RunError(f"worker {worker.name} could not start: {payload}")
                else:  # "crash": the worker reported why, then exits
                    self._end(worker)
                    self._report_death(worker, sink, f"worker {worker.name} failed: {payload}")
                    return False
        except (EOFError, OSError):
            pass
        if worker.process.is_alive():
            return True
        self._end(worker)
        self._report_death(worker, sink, f"worker {worker.name} died ({_exit(worker.process)})")
        return False

    def _report_death(self, worker: _Worker, sink: ResultSink, reason: str) -> None:
        if worker.key is not None:
            sink.failed(worker.key, "infra_error", reason, worker.name)
        elif not worker.ready:
            self._startup_deaths += 1
            if self._startup_deaths >= MAX_STARTUP_DEATHS:
                raise RunError(
                    f"workers keep dying at start-up ({reason}); if memory_limit_mb is set, "
                    "try a larger value"
                )

    @staticmethod
    def _end(worker: _Worker) -> None:
        if worker.process.is_alive():
            worker.process.kill()
        worker.process.join(timeout=10)
        worker.conn.close()

    def _kill(self, workers: list[_Worker]) -> None:
        for worker in workers:
            self._end(worker)

    def _stop(self, workers: list[_Worker]) -> None:
        for worker in workers:
            with contextlib.suppress(OSError):
                worker.conn.send(None)
        for worker in workers:
            worker.process.join(timeout=10)
        self._kill(workers)


def _exit(process: BaseProcess) -> str:
    code = process.exitcode
    if code is not None and code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"
