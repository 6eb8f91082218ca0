"""`pick_place`: "Pick up the {block} and place it on the {target}" (a block or a bowl)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.scene import SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import choose, spawn_random
from capbench.tasks.snippets import lines
from capbench.tasks.vocab import Vocabulary


@dataclass(frozen=True)
class PickPlaceGoal:
    block: str
    target: str


class PickPlace(TemplateBase):
    id = "pick_place"
    text = "Pick up the {block} and place it on the {target}"
    seen_instruction = True
    slots = {"block": "block", "target": "target"}

    def draw(self, rng: np.random.Generator, vocab: Vocabulary) -> Sample | None:
        scene = spawn_random(rng, vocab, blocks=(2, 5), bowls=(1, 3))
        if scene is None:
            return None
        blocks = scene.names("block")
        block = choose(rng, blocks)
        others = [name for name in scene.names() if name != block]
        target = choose(rng, others)
        attributes = {"block": block, "target": target}
        return Sample(self.instruction(attributes), attributes, scene, PickPlaceGoal(block, target))

    def judge(self, goal: PickPlaceGoal, final: SceneState) -> tuple[bool, str]:
        if goal.target.endswith("bowl"):
            return checks.in_bowl(final, goal.block, goal.target)
        return checks.on_block(final, goal.block, goal.target)

    def movers(self, goal: PickPlaceGoal) -> tuple[str, ...]:
        return (goal.block,)

    def targets(self, goal: PickPlaceGoal, final: SceneState) -> dict[str, np.ndarray | None]:
        return {goal.block: checks.xy(final, goal.target)}

    def program(self, attributes: Mapping[str, str]) -> str:
        return lines(f"put_first_on_second('{attributes['block']}', '{attributes['target']}')")
