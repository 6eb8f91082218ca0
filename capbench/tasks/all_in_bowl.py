"""`all_in_bowl`: "Put the blocks in the {bowl}"."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.scene import SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import choose, spawn_random
from capbench.tasks.snippets import BLOCK_NAMES, STACK_ON_PREVIOUS, lines
from capbench.tasks.vocab import Vocabulary


@dataclass(frozen=True)
class AllInBowlGoal:
    blocks: tuple[str, ...]
    bowl: str


class AllInBowl(TemplateBase):
    id = "all_in_bowl"
    text = "Put the blocks in the {bowl}"
    seen_instruction = True
    slots = {"bowl": "bowl"}

    def draw(self, rng: np.random.Generator, vocab: Vocabulary) -> Sample | None:
        scene = spawn_random(rng, vocab, blocks=(2, 4), bowls=(1, 3))
        if scene is None:
            return None
        bowls = scene.names("bowl")
        bowl = choose(rng, bowls)
        attributes = {"bowl": bowl}
        goal = AllInBowlGoal(tuple(scene.names("block")), bowl)
        return Sample(self.instruction(attributes), attributes, scene, goal)

    def judge(self, goal: AllInBowlGoal, final: SceneState) -> tuple[bool, str]:
        return checks.every(checks.in_bowl(final, block, goal.bowl) for block in goal.blocks)

    def subgoals(self, goal: AllInBowlGoal, final: SceneState) -> tuple[bool, ...]:
        return tuple(checks.in_bowl(final, block, goal.bowl)[0] for block in goal.blocks)

    def movers(self, goal: AllInBowlGoal) -> tuple[str, ...]:
        return goal.blocks

    def targets(self, goal: AllInBowlGoal, final: SceneState) -> dict[str, np.ndarray | None]:
        return {block: checks.xy(final, goal.bowl) for block in goal.blocks}

    def program(self, attributes: Mapping[str, str]) -> str:
        # Stack by name inside the bowl, as `all_on_location` does at a place.
        return lines(
            BLOCK_NAMES,
            f"put_first_on_second(block_names[0], '{attributes['bowl']}')",
            STACK_ON_PREVIOUS,
        )
