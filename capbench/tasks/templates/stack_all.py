"""`stack_all`: "Stack all the blocks" into one tower standing on the table."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.core.scene import SceneSpec, SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import Layout, pick_layout_colors
from capbench.tasks.snippets import BLOCK_NAMES, STACK_ON_PREVIOUS, lines
from capbench.tasks.vocab import Vocabulary


@dataclass(frozen=True)
class StackGoal:
    blocks: tuple[str, ...]


class StackAll(TemplateBase):
    id = "stack_all"
    text = "Stack all the blocks"
    seen_instruction = True
    slots = {}

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        return Layout(*pick_layout_colors(rng, vocab, blocks=(2, 3, 4), bowls=(0, 1, 2)))

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample:
        return Sample(self.text, {}, scene, StackGoal(tuple(scene.names("block"))))

    def judge(self, goal: StackGoal, final: SceneState) -> tuple[bool, str]:
        return checks.tower(final, goal.blocks)

    def subgoals(self, goal: StackGoal, final: SceneState) -> tuple[bool, ...]:
        return checks.stacked(final, goal.blocks)

    def movers(self, goal: StackGoal) -> tuple[str, ...]:
        return goal.blocks

    def program(self, attributes: Mapping[str, str]) -> str:
        return lines(BLOCK_NAMES, STACK_ON_PREVIOUS)
