"""`mismatched_bowls`: "Put the blocks in the bowls with mismatched colors".

Three blocks and three bowls of exactly their colours (CaP's demo default), so a
one-to-one mismatch exists. Success asks each block in a bowl of another colour, one
block per bowl: "the bowls" are as many as the blocks, as in `matching_bowls`, and a
tower of blocks in one bowl is not what was asked (docs/tasks.md, "Deviations from CaP").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.core.scene import SceneSpec, SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import Layout, pick_colors
from capbench.tasks.snippets import BLOCK_NAMES, lines
from capbench.tasks.vocab import Vocabulary


@dataclass(frozen=True)
class MismatchGoal:
    blocks: tuple[str, ...]
    bowls: tuple[str, ...]


# Blocks (and bowls) of a scene: CaP's demo default of three of each. Any one-to-one guess
# that ignores colour is a random permutation, right when it has no fixed point: 1/3 of
# the time at three, the least at any size (3/8 at four, 11/30 at five).
MISMATCH_BLOCKS = 3


def _color(name: str) -> str:
    return name.split(" ")[0]


class MismatchedBowls(TemplateBase):
    id = "mismatched_bowls"
    text = "Put the blocks in the bowls with mismatched colors"
    seen_instruction = False
    slots = {}

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        colors = pick_colors(rng, vocab, MISMATCH_BLOCKS)
        return Layout(tuple(colors), tuple(colors[int(i)] for i in rng.permutation(len(colors))))

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample:
        goal = MismatchGoal(tuple(scene.names("block")), tuple(scene.names("bowl")))
        return Sample(self.text, {}, scene, goal)

    def _per_block(self, goal: MismatchGoal, final: SceneState) -> list[checks.Verdict]:
        """Each block in a bowl (its nearest) of another colour that no earlier block took."""
        bowls = {bowl: checks.xy(final, bowl) for bowl in goal.bowls}
        taken: dict[str, str] = {}
        verdicts = []
        for block in goal.blocks:
            bowl = checks.nearest(checks.xy(final, block), bowls)
            ok, reason = checks.in_bowl(final, block, bowl)
            if not ok:
                verdicts.append((False, f"{block} is in no bowl ({reason})"))
            elif _color(bowl) == _color(block):
                verdicts.append((False, f"{block} is in the {bowl}, which matches its colour"))
            elif bowl in taken:
                verdicts.append((False, f"{block} and {taken[bowl]} share the {bowl}"))
            else:
                taken[bowl] = block
                verdicts.append((True, reason))
        return verdicts

    def judge(self, goal: MismatchGoal, final: SceneState) -> tuple[bool, str]:
        return checks.every(self._per_block(goal, final))

    def subgoals(self, goal: MismatchGoal, final: SceneState) -> tuple[bool, ...]:
        return tuple(ok for ok, _ in self._per_block(goal, final))

    def movers(self, goal: MismatchGoal) -> tuple[str, ...]:
        return goal.blocks

    def program(self, attributes: Mapping[str, str]) -> str:
        # Rotating through the blocks' colours gives every block another block's colour.
        return lines(
            BLOCK_NAMES,
            "for i in range(len(block_names)):",
            "    next_color = block_names[(i + 1) % len(block_names)].split(' ')[0]",
            "    put_first_on_second(block_names[i], next_color + ' bowl')",
        )
