"""`stack_on_location`: "Stack all the blocks on the {place}": one tower, standing there."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.scene import SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import pick_colors, spawn
from capbench.tasks.snippets import BLOCK_NAMES, STACK_ON_PREVIOUS, lines, place_pos
from capbench.tasks.vocab import PLACE_POSITIONS, Vocabulary


@dataclass(frozen=True)
class StackOnLocationGoal:
    blocks: tuple[str, ...]
    place: str


class StackOnLocation(TemplateBase):
    id = "stack_on_location"
    text = "Stack all the blocks on the {place}"
    seen_instruction = False
    slots = {"place": "place"}

    def draw(self, rng: np.random.Generator, vocab: Vocabulary) -> Sample | None:
        place = vocab.places[int(rng.integers(len(vocab.places)))]
        scene = spawn(
            rng,
            pick_colors(rng, vocab, int(rng.integers(2, 5))),
            pick_colors(rng, vocab, int(rng.integers(0, 3))),
            keep_clear=[PLACE_POSITIONS[place]],
        )
        if scene is None:
            return None
        attributes = {"place": place}
        goal = StackOnLocationGoal(tuple(scene.names("block")), place)
        return Sample(self.instruction(attributes), attributes, scene, goal)

    def judge(self, goal: StackOnLocationGoal, final: SceneState) -> tuple[bool, str]:
        point = PLACE_POSITIONS[goal.place]
        return checks.every(
            [checks.tower(final, goal.blocks)]
            + [checks.at_place(final, block, goal.place, point) for block in goal.blocks]
        )

    def movers(self, goal: StackOnLocationGoal) -> tuple[str, ...]:
        return goal.blocks

    def program(self, attributes: Mapping[str, str]) -> str:
        return lines(
            place_pos(attributes["place"]),
            BLOCK_NAMES,
            "put_first_on_second(block_names[0], place_pos)",
            STACK_ON_PREVIOUS,
        )
