"""The episode record carries the grading: strict and lenient verdicts, the failure kind, the
code error's type and the repairs, for a lazy policy in the real simulator and for code
that never got to the checker."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from capbench.llm.base import EpisodeLLM
from capbench.policy.api import RobotAPI
from capbench.policy.base import Brief, PolicyResult, PolicyStatus
from capbench.run.config import RunConfig, parse_config
from capbench.run.episode import EpisodeRunner
from capbench.tasks import Cell, Episode, build_episode
from capbench.tasks.vocab import PLACE_POSITIONS, UNSEEN_SEEN
from tests.run.fakes import base_config


@dataclass
class LazyStrategy:
    """Moves every block to the named place, so the resolved one is there too. It runs in
    the oracle's config, which hands it the template key to read the place from."""

    name: str = "lazy"

    def run(self, brief: Brief, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult:
        assert brief.key is not None
        place = PLACE_POSITIONS[brief.key.attributes["place"]]
        for name in api.get_obj_names():
            if "block" in name:
                api.put_first_on_second(name, list(place))
        return PolicyResult(status="completed", code="# every block to the place")


@dataclass
class EndsStrategy:
    """Ends without the checker: a status, code or none, an error text, some repairs."""

    status: PolicyStatus
    code: str | None
    error: str | None
    repairs: int = 0
    name: str = "ends"

    def run(self, brief: Brief, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult:
        return PolicyResult(status=self.status, code=self.code, error=self.error,
                            repairs=self.repairs)


@pytest.fixture(scope="module")
def config(tmp_path_factory: pytest.TempPathFactory) -> RunConfig:
    return parse_config(base_config(tmp_path_factory.mktemp("grading")))


def run_with(config: RunConfig, episode: Episode, strategy) -> object:
    runner = EpisodeRunner(config, "test-worker", strategy=strategy)
    try:
        return runner.run(episode)
    finally:
        runner.close()


def first_episode_with_three_blocks() -> Episode:
    for index in range(50):
        episode = build_episode("fig2", 0, Cell(UNSEEN_SEEN, "block_direction_of_bowl"), index)
        if len(episode.scene.names("block")) >= 3:
            return episode
    raise AssertionError("no episode with three blocks")


@pytest.mark.slow
def test_a_lazy_policy_in_the_sim_fails_strict_and_passes_lenient(config: RunConfig) -> None:
    episode = first_episode_with_three_blocks()
    record = run_with(config, episode, LazyStrategy())
    assert (record.outcome, record.success, record.lenient) == ("failure", False, True)
    assert record.failure_kind == "collateral" and len(record.disturbed) >= 2
    assert "did not ask" in record.reason


@pytest.mark.parametrize(("strategy", "expected"), [
    (EndsStrategy("completed", None, "the agents wrote no code"), ("failure", "no_action", None)),
    (EndsStrategy("code_error", "x = objects", "NameError: name 'objects' is not defined",
                  repairs=2), ("code_error", "code_error", "NameError")),
    (EndsStrategy("rejected", "import os", "line 1: import is not allowed"),
     ("rejected", "refused", None)),
    (EndsStrategy("timeout", "while True: pass", "ran out of time"), ("timeout", "timeout", None)),
])
def test_code_that_never_reached_the_checker(config: RunConfig, strategy, expected) -> None:
    episode = build_episode("fig2", 0, Cell(UNSEEN_SEEN, "block_direction_of_bowl"), 0)
    record = run_with(config, episode, strategy)
    assert (record.outcome, record.failure_kind, record.error_type) == expected
    assert record.repairs == strategy.repairs and not record.success and not record.lenient
