"""Run one episode inside a worker and turn whatever happened into an `EpisodeRecord`.

Each episode slot of a worker builds one `EpisodeRunner` (one PyBullet client, one
strategy) and reuses it for every episode it is given; the env is reset fully each
episode, so an outcome never depends on which worker or slot ran it or what ran before.
Runners share nothing, so a worker runs several at once in threads. Nothing an episode
does escapes as an exception: the checker decides success/failure, the policy's own
failures map to code_error/rejected/timeout, and so does whatever ends the episode's code
process (killed at its code-time budget, crashed, oversized output) or a provider refusal
the policy's own output caused (`PolicyFailure`). A model call that fails for good is
llm_error (failure kind `provider`, or `budget`/`circuit_breaker` when the run's gateway
stopped and cut the episode off), and anything else infra_error with the exception's last
line (docs/architecture.md). Whatever ends it, the record keeps every call the episode
made, its tokens, cost and trace so far.

`capbench try` and `chat` use the same runner, with three extras a run never needs: an
observer that sees each trace event as it happens, an episode that carries on from the
scene as the previous one left it (no reset), and the session's earlier exchanges for the
strategy to show its model.
"""

from __future__ import annotations

import time
import traceback
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from capbench.core.errors import (
    BudgetExhausted,
    CircuitOpen,
    LLMError,
    ModelUseLimit,
    PolicyFailure,
)
from capbench.core.scene import Perception
from capbench.llm.base import (
    BackendSpec,
    CallLog,
    EpisodeLimits,
    EpisodeLLM,
    LLMBackend,
    ModelSettings,
)
from capbench.policy.base import Brief, Exchange, llm_call_event, with_history
from capbench.policy.observation import OBJECT_LIST, Observation
from capbench.results.observe import TraceObserver, observing
from capbench.results.record import EpisodeRecord, ObjectRecord, Outcome, PoseRecord, Timings, Usage
from capbench.tasks.grading import MODEL_LIMIT, FailureKind, classify_policy

if TYPE_CHECKING:
    from collections.abc import Sequence

    from capbench.core.scene import SceneSpec, SceneState
    from capbench.policy.base import Strategy
    from capbench.run.config import RunConfig
    from capbench.tasks import Episode


@dataclass(frozen=True)
class EpisodeSpec:
    """What a worker needs to run a run's episodes, settled once by the runner
    (`capbench.run.resolve.episode_spec`): the strategy and its validated options, the
    model settings, the backend (no secret in it: keys stay in the environment of the
    process that calls the provider), the limits on one episode's model use, the suite an
    episode key is rebuilt from, and what the strategy shows its model of the scene.
    Workers get this, never the whole `RunConfig`: what they are sent is what they may use
    (docs/architecture.md).
    """

    strategy: str
    options: dict[str, Any]
    settings: ModelSettings | None
    backend: BackendSpec | None
    limits: EpisodeLimits
    model: str  # what each record carries as its model
    suite: str
    suite_seed: int
    perception: Perception = "ground_truth"  # where the robot API's objects come from
    observation: Observation = OBJECT_LIST  # what the strategy shows its model of the scene


@dataclass(frozen=True, order=True)
class EpisodeKey:
    """What a worker needs to rebuild an episode deterministically (cheap to send).

    `episode` is the episode itself when the sender has built it already (the runner
    plans every episode of the run): it travels with the key (about 800 bytes pickled),
    so a worker need not sample the scene again (about 1.5 ms of CPU). It is no part of
    the key's identity.
    """

    split: str
    template: str
    index: int
    episode: Episode | None = field(default=None, compare=False, repr=False)

    @property
    def id(self) -> str:
        return f"{self.split}/{self.template}/{self.index}"


def build_episode_for(spec: EpisodeSpec, key: EpisodeKey) -> Episode:
    from capbench.tasks import Cell, build_episode

    return build_episode(spec.suite, spec.suite_seed, Cell(key.split, key.template), key.index)


def plan_episodes(config: RunConfig, limit: int | None = None) -> list[Episode]:
    """The run's first `limit` episodes (all without one), index-major: every cell's
    episode 0, then 1, ...

    Index-major order makes `--limit K` and the running success rate cover every cell.
    Only the episodes taken are sampled: a one-episode run of table6 samples one scene,
    not 1,100 (seconds of CPU).
    """
    from capbench.core.errors import ConfigError
    from capbench.tasks import Cell, build_episode, suite_cells
    from capbench.tasks.episodes import validate_cell

    tasks = config.tasks
    if tasks.episodes_per_cell < 1:
        raise ConfigError(f"episodes_per_cell must be at least 1, got {tasks.episodes_per_cell}")
    cells = (suite_cells(tasks.suite) if tasks.cells is None
             else [Cell(c.split, c.template) for c in tasks.cells])
    for cell in cells:
        validate_cell(cell)
    order = [(cell, i) for i in range(tasks.episodes_per_cell) for cell in cells][:limit]
    return [build_episode(tasks.suite, tasks.seed, cell, i) for cell, i in order]


def key_of(episode: Episode) -> EpisodeKey:
    return EpisodeKey(episode.split, episode.template, episode.index, episode)


class EpisodeRunner:
    """One worker's reusable machinery; call it with an `EpisodeKey` to run that episode."""

    def __init__(self, spec: EpisodeSpec | RunConfig, worker: str,
                 backend: LLMBackend | None = None, *, strategy: Strategy | None = None) -> None:
        """Build the env and strategy; `strategy` replaces the configured one (tests).

        `spec` is what a worker is sent; a caller running episodes in this process
        (`try`, `chat`, a dry run, a floor) may pass its config, settled here the same way.
        `backend` is how the episodes reach a model: in a worker, the run's gateway
        (`capbench.llm.gateway_socket.GatewayClient`). Without one, the spec's backend is
        built here, in this process (single episodes run in the foreground).
        """
        from capbench.llm import build_backend
        from capbench.policy.registry import find_strategy
        from capbench.run import resolve
        from capbench.sim import TabletopEnv

        spec = spec if isinstance(spec, EpisodeSpec) else resolve.episode_spec(spec)
        self._spec = spec
        self._worker = worker
        self._strategy = strategy or resolve.build(spec)
        # Only the strategy registered to read it (the oracle) is handed the template key.
        self._reads_template = find_strategy(spec.strategy).reads_template
        if backend is None and spec.backend is not None:
            backend = build_backend(spec.backend)
        self._backend = backend
        self._limits = spec.limits
        self._env = TabletopEnv()
        # An episode's reset runs here, while its strategy builds the prompt and the first
        # model call is out (the call needs only the scene's names): docs/architecture.md.
        self._resetter = ThreadPoolExecutor(max_workers=1, thread_name_prefix="reset")

    def __call__(self, key: EpisodeKey) -> EpisodeRecord:
        return self.run(key.episode or build_episode_for(self._spec, key))

    def set_scene(self, scene: SceneSpec, state: SceneState | None = None) -> None:
        """Reset the env to `scene` (then move objects to `state`), for `run(carry_on=True)`."""
        self._env.reset(scene)
        if state is not None:
            self._env.set_state(state)

    def state(self) -> SceneState:
        """Where every object is now."""
        return self._env.state()

    def run(self, episode: Episode, *, carry_on: bool = False, history: Sequence[Exchange] = (),
            observer: TraceObserver | None = None) -> EpisodeRecord:
        """Run `episode` and record it.

        `carry_on` starts from the env as it is (as `set_scene` or the previous episode left
        it) instead of resetting it to `episode.scene`; `history` is the session so far, for
        the strategy to show its model; `observer` sees each trace event as it is made. An
        episode without a goal is not judged: its outcome is `unchecked`.
        """
        with observing(observer):
            return self._run(episode, carry_on, tuple(history))

    def _run(self, episode: Episode, carry_on: bool, history: tuple[Exchange, ...]
             ) -> EpisodeRecord:
        from capbench.isolation.code_process import episode_code
        from capbench.policy.api import ACTION_BUDGET, RobotAPI
        from capbench.sim.env import validate_scene
        from capbench.tasks import get_template
        from capbench.tasks.suites import PerceptionNoise

        start = time.perf_counter()
        llm = None if self._backend is None else EpisodeLLM(self._backend, episode.id,
                                                             limits=self._limits)
        fields: dict[str, Any] = {}
        api = None
        outcome: Outcome
        # a reset zeroes the env's counters; carrying on, count from where they are
        steps, physics_s = (self._env.sim_steps, self._env.physics_seconds) if carry_on else (0, 0)
        settling: Future[SceneState] | None = None
        try:
            if carry_on:
                fields["start_state"] = [PoseRecord.from_pose(p) for p in self._env.state().objects]
                api = RobotAPI(self._env, action_budget=ACTION_BUDGET,
                               perception=self._spec.perception)
            else:
                validate_scene(episode.scene)  # a bad scene is the caller's error, at once
                settling = self._resetter.submit(self._env.reset, episode.scene)
                noise = (PerceptionNoise(episode.perception_noise_m, episode.seed)
                         if episode.perception_noise_m > 0 else None)
                api = RobotAPI(self._env, action_budget=ACTION_BUDGET, scene=episode.scene,
                               settled=settling.result, perception=self._spec.perception,
                               noise=noise)
            with episode_code():
                brief = Brief.of(episode, reads_template=self._reads_template)
                result = with_history(self._strategy, history).run(brief, api, llm)
            if settling is not None:
                settling.result()  # a failed reset is the episode's infra_error
            final = self._env.state()
            fields.update(
                code=result.code,
                trace=result.trace + api.trace,
                final_state=[PoseRecord.from_pose(p) for p in final.objects],
            )
            fields["repairs"] = result.repairs
            kind, error_type = classify_policy(result.status, result.code, result.error)
            if result.status == "completed" and episode.goal is None:
                outcome, fields["reason"] = "unchecked", "no checker: not a suite episode"
            elif result.status == "completed" and kind is None:
                check = get_template(episode.template).check(episode, final)
                outcome = "success" if check.success else "failure"
                fields.update(reason=check.reason, disturbed=list(check.disturbed),
                              lenient=check.lenient, failure_kind=check.kind)
            else:
                outcome = "failure" if result.status == "completed" else result.status
                fields.update(reason=result.error or result.status, failure_kind=kind,
                              error_type=error_type)
        except PolicyFailure as exc:
            outcome, fields["reason"] = exc.status, exc.reason
            kind, error_type = classify_policy(exc.status, exc.code, exc.reason)
            if isinstance(exc, ModelUseLimit):
                kind, error_type = MODEL_LIMIT, None
            fields.update(code=exc.code, trace=exc.trace + (api.trace if api else []),
                          failure_kind=kind, error_type=error_type)
        except LLMError as exc:
            outcome, fields["reason"] = "llm_error", str(exc)
            fields["failure_kind"] = llm_error_kind(exc)
            fields["trace"] = [llm_call_event(call) for call in (llm.calls if llm else [])] + (
                api.trace if api else [])
        except Exception as exc:
            outcome, fields["reason"] = "infra_error", describe_exception(exc)
            fields["failure_kind"] = "infra"
            fields["trace"] = [llm_call_event(call) for call in (llm.calls if llm else [])]
        finally:
            if settling is not None:
                wait([settling])  # the env is this runner's again before anything else
        usage = episode_usage(llm.calls if llm else [])
        timings = Timings(
            total_s=time.perf_counter() - start, llm_s=usage.latency_s,
            sim_s=self._env.physics_seconds - physics_s,
        )
        return EpisodeRecord(
            **record_identity(episode, self._spec),
            outcome=outcome,
            success=outcome == "success",
            usage=usage,
            timings=timings,
            sim_steps=self._env.sim_steps - steps,
            actions=0 if api is None else api.actions,
            worker=self._worker,
            perception=None if api is None else api.objects.report(),
            **fields,
        )

    def close(self) -> None:
        self._resetter.shutdown(wait=True)
        self._env.close()


def llm_error_kind(exc: LLMError) -> FailureKind:
    """An llm_error's kind: the provider's failure, or the run stop that cut it off."""
    if isinstance(exc, BudgetExhausted):
        return "budget"
    return "circuit_breaker" if isinstance(exc, CircuitOpen) else "provider"


def failed_record(
    episode: Episode, spec: EpisodeSpec, outcome: Outcome, reason: str, worker: str | None,
    kind: FailureKind, calls: Sequence[CallLog] = (),
) -> EpisodeRecord:
    """The record of an episode its worker could not finish or report (past its time
    limit, its worker died, the run was interrupted): `calls` are the calls the run's
    gateway answered for it, so what it spent stays in the record."""
    return EpisodeRecord(
        **record_identity(episode, spec), outcome=outcome, success=False, reason=reason,
        worker=worker, failure_kind=kind, usage=episode_usage(calls),
        trace=[llm_call_event(call) for call in calls],
        timings=Timings(llm_s=sum(call.response.latency_s for call in calls)),
    )


def record_identity(episode: Episode, spec: EpisodeSpec) -> dict[str, Any]:
    return {
        "id": episode.id,
        "suite": episode.suite,
        "split": episode.split,
        "template": episode.template,
        "index": episode.index,
        "seed": episode.seed,
        "instruction": episode.instruction,
        "scene": [ObjectRecord.from_spec(o) for o in episode.scene.objects],
        "strategy": spec.strategy,
        "model": spec.model,
    }


def episode_usage(calls: Sequence[CallLog]) -> Usage:
    costs = [call.response.cost_usd for call in calls]
    return Usage(
        calls=len(calls),
        prompt_tokens=sum(c.response.usage.prompt_tokens for c in calls),
        completion_tokens=sum(c.response.usage.completion_tokens for c in calls),
        cost_usd=None if None in costs else float(sum(c for c in costs if c is not None)),
        replayed_calls=sum(c.response.replayed for c in calls),
        latency_s=sum(c.response.latency_s for c in calls),
    )


def describe_exception(exc: BaseException) -> str:
    """The traceback's last line plus where it was raised: enough to find the bug."""
    last = traceback.format_exception_only(type(exc), exc)[-1].strip()
    frames = traceback.extract_tb(exc.__traceback__)
    return f"{last} (at {frames[-1].filename}:{frames[-1].lineno})" if frames else last
