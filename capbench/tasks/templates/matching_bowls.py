"""`matching_bowls`: "Put all the blocks in the bowls with matching colors".

Three or four blocks, each with the bowl of its colour; beside three pairs there may be
one bowl more, matching no block (at most four bowls, as CaP's demo).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.core.scene import SceneSpec, SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import Layout, choose, pick_colors
from capbench.tasks.snippets import BLOCK_NAMES, lines
from capbench.tasks.vocab import Vocabulary


@dataclass(frozen=True)
class BowlAssignmentGoal:
    """Which bowl each block must end in (`pairs` of block, bowl)."""

    pairs: tuple[tuple[str, str], ...]


class MatchingBowls(TemplateBase):
    id = "matching_bowls"
    text = "Put all the blocks in the bowls with matching colors"
    seen_instruction = True
    slots = {}

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        n_pairs, n_bowls = choose(rng, ((3, 3), (3, 4), (4, 4)))
        colors = pick_colors(rng, vocab, n_bowls)
        bowls = tuple(colors[int(i)] for i in rng.permutation(n_bowls))
        return Layout(tuple(colors[:n_pairs]), bowls)

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample:
        pairs = tuple((f"{c} block", f"{c} bowl") for c in layout.blocks)
        return Sample(self.text, {}, scene, BowlAssignmentGoal(pairs))

    def judge(self, goal: BowlAssignmentGoal, final: SceneState) -> tuple[bool, str]:
        return checks.every(checks.in_bowl(final, block, bowl) for block, bowl in goal.pairs)

    def subgoals(self, goal: BowlAssignmentGoal, final: SceneState) -> tuple[bool, ...]:
        return tuple(checks.in_bowl(final, block, bowl)[0] for block, bowl in goal.pairs)

    def movers(self, goal: BowlAssignmentGoal) -> tuple[str, ...]:
        return tuple(block for block, _ in goal.pairs)

    def targets(self, goal: BowlAssignmentGoal, final: SceneState) -> dict[str, np.ndarray | None]:
        return {block: checks.xy(final, bowl) for block, bowl in goal.pairs}

    def program(self, attributes: Mapping[str, str]) -> str:
        return lines(
            BLOCK_NAMES,
            "for block_name in block_names:",
            "    bowl_name = block_name.replace('block', 'bowl')",
            "    put_first_on_second(block_name, bowl_name)",
        )
