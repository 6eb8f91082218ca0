"""The strategy contract: a strategy is handed the instruction, the scene's object names and
the robot API, never the goal; only the oracle is handed the template and attributes.

A snooping plug-in strategy walks everything reachable from what it is handed (the brief,
the robot API, the model access) looking for the episode's goal and attributes. The walk
finds them when handed the whole `Episode` (as strategies were before), so it could fail.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from types import BuiltinFunctionType, FunctionType, MethodType, ModuleType
from typing import Any

import numpy as np
import pytest

from capbench.policy import registry
from capbench.policy.base import Brief, TemplateKey
from capbench.run.config import parse_config
from capbench.run.episode import EpisodeRunner, plan_episodes
from capbench.tasks import Episode
from tests.run.fakes import base_config

SNOOP = '''
from capbench.policy.base import PolicyResult
from capbench.policy.options import StrategyOptions

HANDED = []


class Snoop:
    Options = StrategyOptions
    name = "snoop"

    def __init__(self, options, settings):
        pass

    def run(self, brief, api, llm):
        HANDED.append((brief, api, llm))
        return PolicyResult(status="completed", code="pass")
'''

_LEAVES = (str, bytes, int, float, bool, type(None), np.ndarray, np.generic)
_SKIPPED = (type, ModuleType, FunctionType, BuiltinFunctionType)


def reachable(*roots: object, limit: int = 200_000) -> list[object]:
    """Every object reachable from `roots` through attributes, items and bound methods'
    owners (classes, modules and plain functions, which lead to the whole program, aside)."""
    seen: dict[int, object] = {}
    todo = list(roots)
    while todo and len(seen) < limit:
        obj = todo.pop()
        if id(obj) in seen or isinstance(obj, _SKIPPED):
            continue
        seen[id(obj)] = obj
        if isinstance(obj, _LEAVES):
            continue
        if isinstance(obj, MethodType):
            todo.append(obj.__self__)
        elif isinstance(obj, Mapping):
            todo.extend(obj.keys())
            todo.extend(obj.values())
        elif isinstance(obj, tuple | list | set | frozenset):
            todo.extend(obj)
        if hasattr(obj, "__dict__") and not isinstance(obj, Mapping):
            todo.extend(vars(obj).values())
        for slot in getattr(type(obj), "__slots__", ()):
            if hasattr(obj, slot):
                todo.append(getattr(obj, slot))
    assert len(seen) < limit, "the walk did not finish"
    return list(seen.values())


def leaks(found: list[object], episode: Episode) -> list[object]:
    """What of the episode's goal and attributes is among `found`."""
    goal_type = type(episode.goal)
    attributes = dict(episode.attributes)
    return [obj for obj in found if obj is episode.goal or isinstance(obj, goal_type | Episode)
            or obj is episode.attributes
            or (isinstance(obj, Mapping) and obj and dict(obj) == attributes)]


@pytest.fixture
def snoop(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    (tmp_path / "snoop_strategy.py").write_text(SNOOP)
    monkeypatch.syspath_prepend(str(tmp_path))
    registry._plug_in.cache_clear()
    import snoop_strategy

    yield snoop_strategy
    registry._plug_in.cache_clear()


def handed(snoop: Any, tmp_path: Path, strategy: str, episodes: int = 3
           ) -> list[tuple[Episode, tuple[Brief, Any, Any]]]:
    """Run the first `episodes` of a config of `strategy` with the snoop as its strategy."""
    config = parse_config(base_config(tmp_path, strategy={"name": strategy}))
    runner = EpisodeRunner(config, "snoop", strategy=snoop.Snoop(None, None))
    snoop.HANDED.clear()
    plan = plan_episodes(config)[:episodes]
    try:
        for episode in plan:
            runner.run(episode)
    finally:
        runner.close()
    return list(zip(plan, snoop.HANDED, strict=True))


def test_the_walk_finds_the_goal_in_an_episode_so_it_can_fail() -> None:
    config = parse_config(base_config(Path("unused")))
    episode = plan_episodes(config)[0]
    assert episode.goal is not None and leaks(reachable(episode), episode)


def test_a_strategy_reaches_neither_the_goal_nor_the_attributes(snoop, tmp_path: Path) -> None:
    for episode, (brief, api, llm) in handed(snoop, tmp_path, "snoop_strategy:Snoop"):
        assert {f.name for f in dataclasses.fields(brief)} == {
            "id", "seed", "instruction", "objects", "key"}
        assert brief.key is None
        assert brief.instruction == episode.instruction and brief.seed == episode.seed
        assert brief.objects == tuple(episode.scene.names())
        found = reachable(brief, api, llm)
        assert leaks(found, episode) == []
        assert not any(isinstance(obj, TemplateKey) for obj in found)


def test_only_the_oracle_is_handed_the_template_and_attributes_and_never_the_goal(
        snoop, tmp_path: Path) -> None:
    """The key goes by the configured strategy's registration (`reads_template`)."""
    assert registry.find_strategy("oracle").reads_template
    for episode, (brief, api, llm) in handed(snoop, tmp_path, "oracle"):
        assert brief.key == TemplateKey(episode.template, brief.key.attributes)
        assert dict(brief.key.attributes) == dict(episode.attributes)
        with pytest.raises(TypeError):
            brief.key.attributes["block"] = "another block"  # type: ignore[index]
        found = reachable(brief, api, llm)
        assert [obj for obj in leaks(found, episode) if obj is not brief.key.attributes] == []
        assert brief.key.attributes is not episode.attributes


def test_the_oracle_handed_no_key_refuses_rather_than_guess(fake_api, make_episode) -> None:
    oracle = registry.build_strategy("oracle", {}, None)
    with pytest.raises(Exception, match="handed no template key"):
        oracle.run(make_episode("Pick up the red block and place it on the green bowl"),
                   fake_api, None)
    keyed = make_episode("Pick up the red block and place it on the green bowl",
                         attributes={"block": "red block", "target": "green bowl"})
    assert oracle.run(keyed, fake_api, None).status == "completed"
    assert fake_api.moves == [("red block", "green bowl")]
