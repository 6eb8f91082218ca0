"""One episode in-process on the real simulator: every way it can end maps to its outcome."""

from __future__ import annotations

import contextlib
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from capbench.core.errors import LLMError
from capbench.llm.base import EpisodeLLM
from capbench.policy.api import RobotAPI
from capbench.policy.base import Brief, PolicyResult, PolicyStatus
from capbench.run.config import RunConfig, parse_config
from capbench.run.episode import EpisodeRunner, plan_episodes
from capbench.sim import TabletopEnv
from capbench.tasks import Episode
from tests.run.fakes import base_config


@dataclass
class StubStrategy:
    """Ends an episode the way a test asks: a status, an exception, or one robot action."""

    status: PolicyStatus = "completed"
    error: BaseException | None = None
    act: bool = False
    name: str = "stub"

    def run(self, brief: Brief, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult:
        if self.error is not None:
            raise self.error
        if self.act:
            api.put_first_on_second(api.get_obj_names()[0], (0.0, -0.5))
        return PolicyResult(status=self.status, code="pass", error=f"{self.status} happened")


@pytest.fixture(scope="module")
def config(tmp_path_factory: pytest.TempPathFactory) -> RunConfig:
    return parse_config(base_config(tmp_path_factory.mktemp("episode")))


@pytest.fixture(scope="module")
def episode(config: RunConfig) -> Episode:
    return plan_episodes(config)[0]


def run_with(config: RunConfig, episode: Episode, strategy: StubStrategy | None = None):
    runner = EpisodeRunner(config, "test-worker", strategy=strategy)
    try:
        return runner.run(episode)
    finally:
        runner.close()


def test_the_oracle_succeeds_and_the_record_is_complete(config: RunConfig,
                                                        episode: Episode) -> None:
    record = run_with(config, episode)
    assert record.outcome == "success" and record.success, record.reason
    assert record.id == episode.id and record.seed == episode.seed
    assert record.instruction == episode.instruction
    assert [o.name for o in record.scene] == episode.scene.names()
    assert record.strategy == "oracle" and record.model == "oracle"
    assert record.code and record.trace
    assert record.actions >= 1 and record.sim_steps > 0
    assert record.final_state is not None and len(record.final_state) == len(record.scene)
    assert 0 < record.timings.sim_s <= record.timings.total_s
    assert record.worker == "test-worker"


@pytest.mark.parametrize("status", ["code_error", "rejected", "timeout"])
def test_policy_failures_keep_their_status(config: RunConfig, episode: Episode,
                                           status: PolicyStatus) -> None:
    record = run_with(config, episode, StubStrategy(status=status))
    assert record.outcome == status and not record.success
    assert record.reason == f"{status} happened"


def test_code_that_does_the_wrong_thing_is_a_failure(config: RunConfig, episode: Episode) -> None:
    record = run_with(config, episode, StubStrategy(act=True))
    assert record.outcome == "failure" and record.actions == 1
    assert record.reason


def test_a_failed_model_call_is_an_llm_error(config: RunConfig, episode: Episode) -> None:
    record = run_with(config, episode, StubStrategy(error=LLMError("openai/x: rate limited")))
    assert record.outcome == "llm_error" and record.reason == "openai/x: rate limited"


def test_anything_unexpected_is_an_infra_error_with_the_last_line(config: RunConfig,
                                                                  episode: Episode) -> None:
    record = run_with(config, episode, StubStrategy(error=ZeroDivisionError("division by zero")))
    assert record.outcome == "infra_error"
    assert record.reason.startswith("ZeroDivisionError: division by zero (at ")
    assert "tests/run/test_episode.py" in record.reason


def test_one_env_serves_many_episodes_with_identical_results(config: RunConfig) -> None:
    first, second = plan_episodes(config)[:2]
    runner = EpisodeRunner(config, "w")
    try:
        records = [runner.run(ep) for ep in (first, second, first)]
    finally:
        runner.close()
    fresh = run_with(config, first)
    for record in (records[0], records[2]):
        assert record.outcome == fresh.outcome
        assert record.final_state == fresh.final_state  # bit-identical after a full reset
        assert record.sim_steps == fresh.sim_steps


def test_usage_sums_the_calls(tmp_path: Path) -> None:
    raw = base_config(tmp_path, strategy={"name": "cot"})
    raw["llm"] = {"backend": "scripted", "model": "scripted"}
    config = parse_config(raw)
    record = run_with(config, plan_episodes(config)[0])
    assert record.usage.calls >= 1 and record.usage.cost_usd == 0.0
    assert record.usage.prompt_tokens > 0
    assert record.model == "scripted"
    assert any(event.kind == "llm_call" for event in record.trace)


@dataclass
class WatchingStrategy:
    """Reads the scene's names, then notes whether the env was still resetting, then acts
    (an action waits for the reset), as a model strategy asks its model in between."""

    resetting: threading.Event
    saw_reset_running: bool | None = None
    name: str = "watching"

    def run(self, brief: Brief, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult:
        names = api.get_obj_names()
        self.saw_reset_running = self.resetting.is_set()
        # Model code may catch what the API raises: that must not decide the outcome.
        with contextlib.suppress(Exception):
            api.put_first_on_second(names[0], (0.0, -0.5))
        return PolicyResult(status="completed", code="pass")


def slow_reset(monkeypatch: pytest.MonkeyPatch, resetting: threading.Event,
               fail: bool = False) -> None:
    real = TabletopEnv.reset

    def reset(env: TabletopEnv, scene):  # noqa: ANN001, ANN202 (TabletopEnv.reset's own)
        resetting.set()
        try:
            time.sleep(0.3)
            if fail:
                raise RuntimeError("the simulator could not load the scene")
            return real(env, scene)
        finally:
            resetting.clear()

    monkeypatch.setattr(TabletopEnv, "reset", reset)


def test_the_reset_runs_while_the_strategy_starts_and_actions_wait_for_it(
        config: RunConfig, episode: Episode, monkeypatch: pytest.MonkeyPatch) -> None:
    resetting = threading.Event()
    slow_reset(monkeypatch, resetting)
    strategy = WatchingStrategy(resetting)
    record = run_with(config, episode, strategy)  # type: ignore[arg-type]
    assert strategy.saw_reset_running is True  # the names came before the scene was built
    assert record.actions == 1 and record.sim_steps > 100  # the action ran after the reset
    assert record.outcome in ("success", "failure")


def test_a_failed_background_reset_is_an_infra_error_not_the_policys(
        config: RunConfig, episode: Episode, monkeypatch: pytest.MonkeyPatch) -> None:
    resetting = threading.Event()
    slow_reset(monkeypatch, resetting, fail=True)
    record = run_with(config, episode, WatchingStrategy(resetting))  # type: ignore[arg-type]
    assert record.outcome == "infra_error"
    assert "could not load the scene" in (record.reason or "")
