"""`pick_place`: "Pick up the {block} and place it on the {target}" (a block or a bowl)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.core.scene import SceneSpec, SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import Layout, choose, pick_layout_colors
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

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        blocks, bowls = pick_layout_colors(rng, vocab, blocks=(2, 3, 4), bowls=(1, 2))
        block = f"{choose(rng, blocks)} block"
        others = [f"{c} block" for c in blocks if f"{c} block" != block]
        target = choose(rng, others + [f"{c} bowl" for c in bowls])
        return Layout(blocks, bowls, {"block": block, "target": target})

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample:
        a = layout.attributes
        return Sample(self.instruction(a), a, scene, PickPlaceGoal(a["block"], a["target"]))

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
