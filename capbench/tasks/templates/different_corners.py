"""`different_corners`: "Put all the blocks in different corners" (two to four blocks)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.core.scene import CORNERS, SceneSpec, SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import Layout, pick_layout_colors
from capbench.tasks.snippets import BLOCK_NAMES, lines
from capbench.tasks.vocab import Vocabulary


@dataclass(frozen=True)
class DifferentCornersGoal:
    blocks: tuple[str, ...]


class DifferentCorners(TemplateBase):
    id = "different_corners"
    text = "Put all the blocks in different corners"
    seen_instruction = False
    slots = {}

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        blocks, bowls = pick_layout_colors(rng, vocab, blocks=(2, 3, 4), bowls=(0, 1, 2))
        return Layout(blocks, bowls, {}, tuple(CORNERS.values()))

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample:
        return Sample(self.text, {}, scene, DifferentCornersGoal(tuple(scene.names("block"))))

    def _per_block(self, goal: DifferentCornersGoal, final: SceneState) -> list[checks.Verdict]:
        """Each block at a corner no earlier block took."""
        taken: dict[str, str] = {}
        verdicts = []
        for block in goal.blocks:
            corner = checks.nearest(checks.xy(final, block), CORNERS)
            ok, reason = checks.at_place(final, block, corner, CORNERS[corner])
            if not ok:
                verdicts.append((False, f"{block} is at no corner ({reason})"))
            elif corner in taken:
                verdicts.append((False, f"{block} and {taken[corner]} share the {corner}"))
            else:
                taken[corner] = block
                verdicts.append((True, reason))
        return verdicts

    def judge(self, goal: DifferentCornersGoal, final: SceneState) -> tuple[bool, str]:
        return checks.every(self._per_block(goal, final))

    def subgoals(self, goal: DifferentCornersGoal, final: SceneState) -> tuple[bool, ...]:
        return tuple(ok for ok, _ in self._per_block(goal, final))

    def movers(self, goal: DifferentCornersGoal) -> tuple[str, ...]:
        return goal.blocks

    def program(self, attributes: Mapping[str, str]) -> str:
        return lines(
            BLOCK_NAMES,
            "corner_positions = get_corner_positions()",
            "for block_name, corner_pos in zip(block_names, corner_positions):",
            "    put_first_on_second(block_name, corner_pos)",
        )
