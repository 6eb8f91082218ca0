"""`all_on_location`: "Put all the blocks on the {place}" (a corner or a side)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.scene import SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import choose, spawn_random
from capbench.tasks.snippets import BLOCK_NAMES, STACK_ON_PREVIOUS, lines, place_pos
from capbench.tasks.vocab import PLACE_POSITIONS, Vocabulary


@dataclass(frozen=True)
class AllOnLocationGoal:
    blocks: tuple[str, ...]
    place: str


class AllOnLocation(TemplateBase):
    id = "all_on_location"
    text = "Put all the blocks on the {place}"
    seen_instruction = True
    slots = {"place": "place"}

    def draw(self, rng: np.random.Generator, vocab: Vocabulary) -> Sample | None:
        place = choose(rng, vocab.places)
        scene = spawn_random(rng, vocab, blocks=(2, 5), bowls=(0, 3),
                             keep_clear=[PLACE_POSITIONS[place]])
        if scene is None:
            return None
        attributes = {"place": place}
        goal = AllOnLocationGoal(tuple(scene.names("block")), place)
        return Sample(self.instruction(attributes), attributes, scene, goal)

    def judge(self, goal: AllOnLocationGoal, final: SceneState) -> tuple[bool, str]:
        point = PLACE_POSITIONS[goal.place]
        return checks.every(checks.at_place(final, b, goal.place, point) for b in goal.blocks)

    def movers(self, goal: AllOnLocationGoal) -> tuple[str, ...]:
        return goal.blocks

    def program(self, attributes: Mapping[str, str]) -> str:
        # One tower at the place: lowering a block onto a point where another already
        # stands knocks it over more often than stacking by name.
        return lines(
            place_pos(attributes["place"]),
            BLOCK_NAMES,
            "put_first_on_second(block_names[0], place_pos)",
            STACK_ON_PREVIOUS,
        )
