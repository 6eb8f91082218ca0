"""The chance floors `random` and `shallow`: built without a model, deterministic from the
episode, blind to its template, attributes and goal, and (shallow) blind to the relation."""

from __future__ import annotations

import dataclasses

import pytest

from capbench.policy.base import Brief
from capbench.policy.registry import build_strategy, find_strategy, strategy_label
from capbench.policy.strategies.baselines import random_program, shallow_program
from capbench.run.config import parse_config
from capbench.tasks import Cell, build_episode
from capbench.tasks.vocab import SEEN_SEEN, UNSEEN_SEEN, UNSEEN_UNSEEN


def episodes(split: str, template: str, n: int = 20) -> list:
    return [build_episode("table6", 0, Cell(split, template), i) for i in range(n)]


@pytest.mark.parametrize("name", ["random", "shallow"])
def test_a_baseline_needs_no_model_and_no_llm_section(name) -> None:
    assert find_strategy(name).model_free and not find_strategy(name).reads_template
    strategy = build_strategy(name, {"time_limit_s": 5}, None)
    assert strategy.name == name
    config = parse_config({"name": "floor", "strategy": {"name": name},
                           "tasks": {"suite": "fig2", "episodes_per_cell": 1}})
    assert config.llm is None and config.model_name == name
    assert strategy_label(name, {}) == name


@pytest.mark.parametrize("write", [random_program, lambda b: shallow_program(b.instruction)])
def test_a_baseline_reads_neither_the_template_nor_the_attributes_nor_the_goal(write) -> None:
    for episode in episodes(UNSEEN_SEEN, "block_direction_of_bowl", 5):
        blind = dataclasses.replace(episode, template="stack_all", attributes={}, goal=None)
        assert write(Brief.of(blind)) == write(Brief.of(episode))
        # Handed the key as the oracle is, it writes the same: it does not read it.
        assert write(Brief.of(episode, reads_template=True)) == write(Brief.of(episode))


def test_random_is_seeded_by_the_episode_and_varies_across_episodes() -> None:
    cell = episodes(SEEN_SEEN, "pick_place", 30)
    programs = [random_program(Brief.of(e)) for e in cell]
    assert programs == [random_program(Brief.of(e)) for e in cell]
    assert len(set(programs)) > 15
    for episode, program in zip(cell, programs, strict=True):
        block = program.split("'")[1]
        assert block in episode.scene.names("block")


@pytest.mark.parametrize(("split", "template", "a", "b"), [
    (SEEN_SEEN, "block_direction_of_bowl", "to the left of", "to the top of"),
    (SEEN_SEEN, "nth_block_from_direction", "from the left", "from the top"),
    (UNSEEN_SEEN, "block_distance_to_bowl", "farthest", "closest"),
    (UNSEEN_UNSEEN, "magnitude_direction_of_bowl", "a lot to the right", "a little to the bottom"),
    (UNSEEN_UNSEEN, "corner_distance_to_bowl", "farthest", "closest"),
    (UNSEEN_UNSEEN, "line", "diagonal", "vertical"),
])
def test_shallow_ignores_the_relation(split, template, a, b) -> None:
    """Swapping the relation's words leaves the shallow program as it was."""
    episode = next(e for e in episodes(split, template) if a in e.instruction)
    assert shallow_program(episode.instruction.replace(a, b)) == shallow_program(
        episode.instruction)


def test_shallow_reads_the_nouns() -> None:
    episode = episodes(SEEN_SEEN, "pick_place", 1)[0]
    block, target = episode.attributes["block"], episode.attributes["target"]
    assert shallow_program(episode.instruction) == f"put_first_on_second('{block}', '{target}')\n"
    assert "put_first_on_second" not in shallow_program("wave at the camera")


@pytest.mark.parametrize("name", ["random", "shallow"])
def test_a_baseline_runs_its_program_through_the_sandbox(name, fake_api, make_episode) -> None:
    episode = make_episode("Pick up the red block and place it on the green bowl")
    result = build_strategy(name, {}, None).run(episode, fake_api, None)
    assert result.status == "completed", result.error
    assert len(fake_api.moves) == 1 and result.code is not None
    assert [event.kind for event in result.trace] == ["code"]
