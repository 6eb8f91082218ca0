"""`all_in_bowl`: "Put the blocks in the {bowl}"."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.core.scene import SceneSpec, SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import Layout, choose, pick_layout_colors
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

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        blocks, bowls = pick_layout_colors(rng, vocab, blocks=(2, 3), bowls=(1, 2))
        return Layout(blocks, bowls, {"bowl": f"{choose(rng, bowls)} bowl"})

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample:
        a = layout.attributes
        goal = AllInBowlGoal(tuple(scene.names("block")), a["bowl"])
        return Sample(self.instruction(a), a, scene, goal)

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
