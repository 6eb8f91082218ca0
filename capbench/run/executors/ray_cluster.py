"""Episodes on Ray, for runs that outgrow one machine (`execution.executor: ray`).

Two kinds of actor. One `_GatewayActor` holds the run's LLM gateway (the key, the client,
the concurrency cap, the cassette and the budget): it is the only Ray process given the
provider's variables, through its own `runtime_env`. `execution.workers` `_EpisodeHost`
actors (one CPU each) run episodes, several at once in threads (`execution.in_flight`
in all), each thread with its own `EpisodeRunner`; their model calls go to the gateway
actor. When this process starts the Ray instance (`ray_address: local`), it starts it
with the provider variables removed from the environment, so the Ray workers that host
episodes never inherit them. On an existing cluster the nodes' own environments apply.

A task past the time limit (time waiting on the model not counted, as the gateway actor
measures it) is reported as `timeout` and its host is drained like a local worker: no
new episodes, then killed and replaced once its other episodes are done. A host that dies
has its episodes reported as `infra_error`; Ctrl-C records the episodes in flight as cut
off; each such record carries the calls the gateway answered for it. The cluster's nodes need
capbench installed, and any cassette path must be readable where the gateway actor runs.
`memory_limit_mb` is not applied: Ray's workers map shared memory far beyond their real
use, so an address-space limit would break them; Ray's own memory monitor guards them.

The gateway actor is pinned to the driver's node (the head, where the run directory and
the cassette are). Each episode host reports its node and the isolation layers its code
processes hold there; the manifest keeps every node's (`node_isolation`). The driver's
node address is `RAY_NODE_IP_ADDRESS` when set (e.g. 127.0.0.1 for a cluster bound to
loopback; without it Ray picks the machine's outward address and a driver cannot find a
loopback cluster's local node).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from capbench.core.errors import RunError
from capbench.llm.secrets import is_provider_variable
from capbench.results.record import EpisodeRecord
from capbench.run.episode import EpisodeKey, describe_exception
from capbench.run.executors import ExecutionStats, ResultSink, RunnerFactory

if TYPE_CHECKING:
    from capbench.llm.base import CallKey, CallLog, LLMRequest, LLMResponse
    from capbench.llm.gateway import GatewayPlan, GatewayStats
    from capbench.run.config import ExecutionConfig
    from capbench.run.episode import EpisodeSpec

_POLL_S = 0.5


def import_ray() -> Any:
    """Ray, told to keep a loopback address when `RAY_NODE_IP_ADDRESS` is one.

    Ray turns every loopback address it is given (the cluster's, the driver node's) into
    the machine's outward one, unless it believes it runs on one machine only: then a
    driver looks for a cluster bound to 127.0.0.1 at the outward address and waits for it
    forever. Ray reads that belief (`RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER`) once, at its
    import; it is set here before, and on Ray's constant when Ray was imported already
    (a test that made the cluster in this process)."""
    loopback = _loopback_requested()
    if loopback:
        os.environ.setdefault(_CLUSTER_MODE_ENV, "0")
    try:
        import ray
    except ImportError:
        raise RunError(
            "execution.executor is 'ray' but ray is not installed: pip install -e '.[ray]'"
        ) from None
    if loopback:
        from ray._private import ray_constants

        ray_constants.ENABLE_RAY_CLUSTER = False
    return ray


# Ray's switch between "one machine, loopback" and "a cluster, the outward address".
_CLUSTER_MODE_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def _loopback_requested() -> bool:
    """Whether `RAY_NODE_IP_ADDRESS` names a loopback address (127.0.0.0/8, ::1)."""
    import ipaddress

    address = os.environ.get("RAY_NODE_IP_ADDRESS", "")
    if address == "localhost":
        return True
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


class _GatewayActor:
    """The run's gateway as a threaded Ray actor."""

    def __init__(self, plan: GatewayPlan) -> None:
        self.gateway = plan.build()

    def complete(self, message: dict[str, Any]) -> dict[str, Any]:
        from capbench.llm.gateway_socket import answer

        return answer(self.gateway, message)

    def stats(self) -> GatewayStats:
        return self.gateway.stats()

    def node(self) -> str:
        """The Ray node this actor runs on."""
        import ray

        return str(ray.get_runtime_context().get_node_id())

    def model_seconds(self, episode_id: str) -> float:
        return self.gateway.model_seconds(episode_id)

    def take(self, episode_id: str) -> list[CallLog]:
        return self.gateway.take(episode_id)


class _RayGatewayClient:
    """The `LLMBackend` of episodes on Ray: each call is a call of the gateway actor."""

    def __init__(self, actor: Any, name: str) -> None:
        self.actor = actor
        self.name = name

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        import ray

        from capbench.core.errors import LLMError
        from capbench.llm.gateway_socket import decode_reply, request_message

        try:
            reply = ray.get(self.actor.complete.remote(request_message(request, key)))
        except ray.exceptions.RayError as exc:
            raise LLMError(f"the run's LLM gateway actor failed: {exc}") from None
        return decode_reply(reply)


class _EpisodeHost:
    """Runs episodes in its threads (a threaded actor), one runner per thread; named after
    its node and process, so a record says where it ran."""

    def __init__(self, spec: EpisodeSpec, factory: RunnerFactory, gateway: Any,
                 backend_name: str) -> None:
        import ray

        from capbench.run.executors.worker import EpisodeSlots

        self.node = ray.get_runtime_context().get_node_id()
        backend = None if gateway is None else _RayGatewayClient(gateway, backend_name)
        self.slots = EpisodeSlots(spec, factory, f"ray-{self.node[:8]}-{os.getpid()}",
                                  backend)

    def layers(self) -> str:
        """This node's id and the layers a code process gets here (JSON)."""
        from capbench.isolation.code_process import probe_layers

        return json.dumps({"node": self.node, "layers": probe_layers()})

    def run(self, key: EpisodeKey) -> str:
        return json.dumps(self.slots.run(key))


@dataclass
class _Task:
    key: EpisodeKey
    started: float
    deadline: float


@dataclass
class _Host:
    actor: Any
    layers: Any = None  # the ref of its layers() until reported
    draining: bool = False
    running: dict[Any, _Task] = field(default_factory=dict)


def _node_address() -> dict[str, str]:
    """`ray.init`'s address for this node: `RAY_NODE_IP_ADDRESS` when set."""
    address = os.environ.get("RAY_NODE_IP_ADDRESS")
    return {"_node_ip_address": address} if address else {}


@contextlib.contextmanager
def _without_provider_variables() -> Iterator[dict[str, str]]:
    """Remove the provider variables from os.environ for a moment; yields what was removed."""
    removed = {name: value for name, value in os.environ.items() if is_provider_variable(name)}
    for name in removed:
        del os.environ[name]
    try:
        yield removed
    finally:
        os.environ.update(removed)


class RayExecutor:
    """Streams episodes through Ray actors, `execution.in_flight` at a time."""

    def __init__(self, execution: ExecutionConfig, spec: EpisodeSpec,
                 factory: RunnerFactory) -> None:
        self._spec = spec
        self._factory = factory
        self._plan: GatewayPlan | None = None
        self._address = execution.ray_address
        self._limit_s = execution.episode_time_limit_s
        self._in_flight = execution.in_flight_episodes
        self._hosts = min(execution.workers, self._in_flight)
        self._slots = math.ceil(self._in_flight / self._hosts)
        self._stats: GatewayStats | None = None
        self._gateway: Any = None
        self.head_node: str | None = None  # the driver's Ray node, once connected
        self.gateway_node: str | None = None  # where the gateway actor runs (the head)

    def llm_stats(self) -> GatewayStats | None:
        if self._gateway is not None:
            import ray

            with contextlib.suppress(ray.exceptions.RayError):
                self._stats = ray.get(self._gateway.stats.remote(), timeout=10)
        return self._stats

    def prestart(self, episodes: int) -> None:
        """Nothing: the hosts start once `run` has connected to the cluster."""

    def close(self) -> None:
        """Nothing: `run` ends its hosts (and the instance it started)."""

    def run(self, keys: Sequence[EpisodeKey], sink: ResultSink,
            gateway: GatewayPlan | None = None) -> ExecutionStats:
        from capbench.isolation.code_process import probe_layers

        self._plan = gateway
        ray = import_ray()
        start = time.monotonic()
        layers = probe_layers()
        address = self._address
        started_here = not ray.is_initialized()
        with _without_provider_variables() as secrets:
            if started_here:
                ray.init(address=None if address == "local" else address,
                         include_dashboard=False, log_to_driver=False, configure_logging=False,
                         **_node_address())
        head = self.head_node = ray.get_runtime_context().get_node_id()
        sink.isolation(layers, head)  # this node's; each host reports its own
        hosts: list[_Host] = []
        try:
            if self._plan is not None:
                from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

                self._gateway = ray.remote(_GatewayActor).options(
                    num_cpus=0, max_concurrency=self._in_flight + 4,
                    runtime_env={"env_vars": secrets},
                    scheduling_strategy=NodeAffinitySchedulingStrategy(head, soft=False),
                ).remote(self._plan)
                self.gateway_node = ray.get(self._gateway.node.remote())
            pending = list(reversed(keys))
            hosts.extend(self._new_host(ray) for _ in range(min(self._hosts, len(keys))))
            while any(h.running for h in hosts) or (pending and not sink.stopped):
                self._dispatch(hosts, pending, sink)
                self._collect(ray, hosts, pending, sink)
        except BaseException as exc:
            for host in hosts:
                ray.kill(host.actor)
            if isinstance(exc, KeyboardInterrupt):
                for host in hosts:
                    for task in host.running.values():
                        sink.failed(task.key, "infra_error", "the run was interrupted (Ctrl-C "
                                    "or SIGTERM) while the episode ran", None, "interrupted",
                                    self._calls(ray, task.key.id))
            raise
        finally:
            self.llm_stats()  # keep the last figures: the actor goes with the instance
            self._gateway = None
            if started_here:
                ray.shutdown()
        return ExecutionStats(wall_s=time.monotonic() - start, ready_s=0.0)

    def _new_host(self, ray: Any) -> _Host:
        name = "" if self._plan is None else self._plan.spec.kind
        actor = ray.remote(_EpisodeHost).options(
            num_cpus=1, max_concurrency=self._slots, max_restarts=0,
        ).remote(self._spec, self._factory, self._gateway, name)
        return _Host(actor=actor, layers=actor.layers.remote())

    def _dispatch(self, hosts: list[_Host], pending: list[EpisodeKey], sink: ResultSink) -> None:
        running = sum(len(h.running) for h in hosts)
        for host in sorted(hosts, key=lambda h: len(h.running)):
            while (not host.draining and pending and not sink.stopped
                   and len(host.running) < self._slots and running < self._in_flight):
                key = pending.pop()
                now = time.monotonic()
                host.running[host.actor.run.remote(key)] = _Task(key, now, now + self._limit_s)
                running += 1

    def _collect(self, ray: Any, hosts: list[_Host], pending: list[EpisodeKey],
                 sink: ResultSink) -> None:
        refs = [ref for h in hosts for ref in h.running]
        deadlines = [t.deadline for h in hosts for t in h.running.values()]
        timeout = min([_POLL_S, *(d - time.monotonic() for d in deadlines)])
        done, _ = ray.wait(refs, num_returns=1, timeout=max(timeout, 0.0)) if refs else ([], [])
        done_set = set(done)
        self._report_layers(ray, hosts, sink)
        for host in list(hosts):
            dead = False
            for ref in [r for r in host.running if r in done_set]:
                task = host.running.pop(ref)
                dead = self._report(ray, ref, task.key, sink) or dead
            now = time.monotonic()
            for ref, task in list(host.running.items()):
                if now <= task.deadline:
                    continue
                task.deadline = task.started + self._limit_s + self._model_seconds(ray, task)
                if now <= task.deadline:
                    continue
                del host.running[ref]
                host.draining = True
                reason = (f"episode exceeded the {self._limit_s:g} s time limit (time waiting "
                          "on the model not counted); its Ray host is retired once its other "
                          "episodes finish")
                sink.failed(task.key, "timeout", reason, None, "timeout",
                            self._calls(ray, task.key.id))
            if dead or (host.draining and not host.running):
                for task in host.running.values():
                    sink.failed(task.key, "infra_error", "its Ray host died", None, "infra",
                                self._calls(ray, task.key.id))
                ray.kill(host.actor)
                hosts.remove(host)
                if pending and not sink.stopped:
                    hosts.append(self._new_host(ray))

    @staticmethod
    def _report_layers(ray: Any, hosts: list[_Host], sink: ResultSink) -> None:
        """Record the layers of each host that has said them (never waits for one)."""
        refs = [h.layers for h in hosts if h.layers is not None]
        ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0) if refs else ([], [])
        for host in hosts:
            if host.layers is not None and host.layers in ready:
                with contextlib.suppress(ray.exceptions.RayError, ValueError, KeyError):
                    said = json.loads(ray.get(host.layers))
                    sink.isolation({k: v for k, v in said["layers"].items()
                                    if isinstance(v, (bool, str))}, str(said["node"]))
                host.layers = None

    def _model_seconds(self, ray: Any, task: _Task) -> float:
        """The task's time waiting on the model so far, as the gateway actor counts it."""
        if self._gateway is None:
            return 0.0
        try:
            return float(ray.get(self._gateway.model_seconds.remote(task.key.id), timeout=10))
        except ray.exceptions.RayError:
            return 0.0

    def _calls(self, ray: Any, episode_id: str) -> list[CallLog]:
        """The calls the gateway actor answered for a reported episode (and forgets them)."""
        if self._gateway is None:
            return []
        try:
            return list(ray.get(self._gateway.take.remote(episode_id), timeout=10))
        except ray.exceptions.RayError:
            return []

    def _report(self, ray: Any, ref: Any, key: EpisodeKey, sink: ResultSink) -> bool:
        """Report one finished task; True when its host died."""
        try:
            message = json.loads(ray.get(ref))
        except ray.exceptions.RayError as exc:
            sink.failed(key, "infra_error", f"ray task failed: {describe_exception(exc)}", None,
                        "infra", self._calls(ray, key.id))
            return isinstance(exc, ray.exceptions.RayActorError)
        kind = message["kind"]
        if kind == "record":
            if self._gateway is not None:  # it reported itself: the gateway may forget it
                self._gateway.take.remote(key.id)
            sink.record(EpisodeRecord.model_validate_json(message["record"]))
        elif kind == "cutoff":
            sink.failed(key, "llm_error", str(message["reason"]), None, "budget",
                        self._calls(ray, key.id))
        else:
            sink.failed(key, "infra_error", str(message["reason"]), None, "infra",
                        self._calls(ray, key.id))
        return False
