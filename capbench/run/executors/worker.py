"""A local worker process: several episode slots, one PyBullet client each, in threads.

Started by `capbench.run.executors.local` as `capbench.run.executors.worker FD PPID
[LINK]` (`capbench.core.interpreter.module_command`: the current directory is not on its
path) with an environment stripped of provider keys and settings (`worker_environment`),
so nothing in it can reach a provider: its episodes reach a model only through the run's
gateway (`GatewayClient`). FD is its end of a socket pair to the runner; LINK, when
given, its link to the run's shared zygote (`capbench.isolation.zygote`), else it starts
a zygote of its own. The runner sends
pickles (the setup, with the run's `EpisodeSpec` and never its config, then episode keys,
`DRAIN`, and None to stop); the worker answers in
JSON only, so the runner never unpickles anything from a process that runs model-written
code. It may hold more keys than slots; a slot says `started` as it takes one. It says
`ready` once its first runner is built, without waiting for its zygote (which starts
while the first episode resets its scene), and `isolation` once the zygote is up, before
any episode's report.

An episode waiting on the model holds a thread and its slot's simulator, not a process:
that is how many episodes stay in flight on few cores. Each slot builds its own
`EpisodeRunner` on first use and keeps it; a slot whose runner raised drops it and builds
a fresh one for its next episode.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import queue
import signal
import sys
import threading
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

from capbench.core.errors import BudgetExhausted

if TYPE_CHECKING:
    from capbench.llm.base import LLMBackend
    from capbench.llm.gateway_socket import GatewayAddress
    from capbench.run.episode import EpisodeKey, EpisodeSpec
    from capbench.run.executors import RunnerFactory

_PR_SET_PDEATHSIG = 1  # from <sys/prctl.h>
# The runner's word for: start none of the keys you hold (it has given them elsewhere or
# is stopping).
DRAIN = "drain"
# How long a slot thread may hold the GIL while another waits for it (Python's default is
# 5 ms). A slot's work between waits is short except a reset (about 10 ms of PyBullet
# calls); forcing a switch in the middle of one only adds switches. Measured with
# `capbench bench llm` at 64 in flight: 52.1 episodes/s at 5 ms, 54.2 at 20 ms, 54.8 at
# 50 ms (medians of 5 alternating runs); in another batch, 55.4 at 5 ms and 44.8 at 0.5 ms.
_SWITCH_INTERVAL_S = 0.05


@dataclass(frozen=True)
class WorkerSetup:
    """Everything a worker needs, sent (pickled) by the runner once it is connected."""

    spec: EpisodeSpec
    factory: RunnerFactory
    name: str
    slots: int
    memory_bytes: int | None
    gateway: GatewayAddress | None


class EpisodeSlots:
    """Runs episode keys on per-thread runners; shared by local workers and Ray hosts.

    Each thread that calls `run` gets its own runner (its own simulator and strategy),
    built on first use; a runner that raised is dropped and rebuilt for the next key.
    """

    def __init__(self, spec: EpisodeSpec, factory: RunnerFactory, name: str,
                 backend: LLMBackend | None) -> None:
        self.spec = spec
        self.factory = factory
        self.name = name
        self.backend = backend
        self._local = threading.local()

    def build(self) -> Any:
        return self.factory(self.spec, self.name, self.backend)

    def adopt(self, runner: Any) -> None:
        """Make `runner` (built on another thread, to fail fast) this thread's."""
        self._local.runner = runner

    def run(self, key: EpisodeKey) -> dict[str, Any]:
        """The message that reports `key`: a record, a cut-off or a runner failure."""
        from capbench.run.episode import describe_exception

        try:
            if getattr(self._local, "runner", None) is None:
                self._local.runner = self.build()
            record = self._local.runner(key)
        except BudgetExhausted as exc:
            return {"kind": "cutoff", "id": key.id, "reason": str(exc)}
        except Exception as exc:  # the runner itself failed: report it, start afresh
            self._local.runner = None
            return {"kind": "failed", "id": key.id,
                    "reason": f"worker {self.name} failed: {describe_exception(exc)}"}
        return {"kind": "record", "id": key.id, "record": record.model_dump_json()}


class _Worker:
    def __init__(self, conn: Connection, setup: WorkerSetup) -> None:
        from capbench.llm.gateway_socket import GatewayClient

        self.conn = conn
        backend = None if setup.gateway is None else GatewayClient(setup.gateway)
        self.slots = EpisodeSlots(setup.spec, setup.factory, setup.name, backend)
        self.keys: queue.Queue[EpisodeKey | None] = queue.Queue()
        self._send_lock = threading.Lock()
        self._layers_sent = threading.Event()

    def report_layers(self) -> None:
        """Say which layers a code process gets here, once the zygote is up (a probe);
        every episode report waits for it, so the runner has it before any record."""
        from capbench.isolation.code_process import probe_layers

        try:
            self.send({"kind": "isolation", "isolation": probe_layers()})
        finally:
            self._layers_sent.set()

    def send(self, message: dict[str, Any]) -> None:
        data = json.dumps(message).encode()
        with self._send_lock:
            self.conn.send_bytes(data)

    def slot(self, runner: Any) -> None:
        """One slot's life: run keys from the queue until told to stop."""
        if runner is not None:
            self.slots.adopt(runner)
        while (key := self.keys.get()) is not None:
            self.send({"kind": "started", "id": key.id})
            report = self.slots.run(key)
            self._layers_sent.wait()
            self.send(report)

    def discard_held(self) -> None:
        """Drop the keys no slot has taken yet."""
        with contextlib.suppress(queue.Empty):
            while True:
                self.keys.get_nowait()


def _die_with_parent(parent_pid: int) -> None:
    """Ask Linux to SIGKILL this worker when the runner dies (even by SIGKILL).

    Otherwise an orphan would finish its episodes (or hang in them) with nobody to report to.
    """
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent_pid:  # it died before prctl took effect
        os._exit(1)


def main(fd: int, parent_pid: int, link: int | None = None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the runner's to handle
    sys.setswitchinterval(_SWITCH_INTERVAL_S)
    _die_with_parent(parent_pid)
    from capbench.isolation.zygote import close_zygote, use_link, zygote

    # Every episode needs a zygote: the run's (the runner started it with this worker),
    # or else one of its own, started (a Python importing numpy) first, while this process
    # reads its setup and builds its first runner, and the first episode resets its scene
    # (the worker is ready before the zygote). It runs no model code, so the worker's
    # address-space limit (applied below) need not cover it. Started from this, the main,
    # thread: the kernel kills it when the thread that started it ends (PR_SET_PDEATHSIG).
    if link is None:
        zygote()
    else:
        use_link(link)
    conn = Connection(fd)
    sys.path[:] = conn.recv()  # the runner's path, so its factory unpickles here
    # What every run's setup needs (the episode runner, the strategy registry, the
    # simulator): imported now, while the runner (which may have started this worker before
    # reading its config) plans the run and sends the setup.
    import capbench.policy.registry
    import capbench.run.episode
    import capbench.run.resolve
    import capbench.sim  # noqa: F401
    setup: WorkerSetup = conn.recv()
    try:
        from capbench.isolation.limits import apply_worker_limits

        apply_worker_limits(setup.memory_bytes)
        worker = _Worker(conn, setup)
        first = worker.slots.build()  # a start-up failure is the run's, not an episode's
    except Exception as exc:
        from capbench.run.episode import describe_exception

        conn.send_bytes(json.dumps({"kind": "init_error",
                                    "reason": describe_exception(exc)}).encode())
        return
    threads = [threading.Thread(target=worker.slot, args=(first if i == 0 else None,),
                                name=f"slot-{i}", daemon=True) for i in range(setup.slots)]
    for thread in threads:
        thread.start()
    worker.send({"kind": "ready"})
    probe = threading.Thread(target=worker.report_layers, name="layers", daemon=True)
    probe.start()
    while True:
        try:
            message = conn.recv()
        except EOFError:  # the runner is gone
            os._exit(0)
        if message is None:
            break
        if message == DRAIN:
            worker.discard_held()
            continue
        worker.keys.put(message)
    worker.discard_held()
    for _ in threads:
        worker.keys.put(None)
    for thread in [*threads, probe]:
        thread.join()
    close_zygote()  # its own is reaped here (a shared one by the runner): their code
    # processes' CPU reaches the runner's usage
    sys.stderr.flush()
    os._exit(0)  # nothing left to finalize: skip tearing down the simulators


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), *(int(a) for a in sys.argv[3:4]))
