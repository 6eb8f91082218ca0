"""`mismatched_bowls`: "Put the blocks in the bowls with mismatched colors".

The bowls have exactly the blocks' colours (two or three of each), so a one-to-one
mismatch exists. Success asks only that each block ends in a bowl of another colour:
the instruction does not say one block per bowl.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.scene import SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import pick_colors, spawn
from capbench.tasks.snippets import BLOCK_NAMES, lines
from capbench.tasks.vocab import Vocabulary


@dataclass(frozen=True)
class MismatchGoal:
    blocks: tuple[str, ...]
    bowls: tuple[str, ...]


def _color(name: str) -> str:
    return name.split(" ")[0]


class MismatchedBowls(TemplateBase):
    id = "mismatched_bowls"
    text = "Put the blocks in the bowls with mismatched colors"
    seen_instruction = False
    slots = {}

    def draw(self, rng: np.random.Generator, vocab: Vocabulary) -> Sample | None:
        colors = pick_colors(rng, vocab, int(rng.integers(2, 4)))
        scene = spawn(rng, colors, [colors[int(i)] for i in rng.permutation(len(colors))])
        if scene is None:
            return None
        goal = MismatchGoal(tuple(scene.names("block")), tuple(scene.names("bowl")))
        return Sample(self.text, {}, scene, goal)

    def _per_block(self, goal: MismatchGoal, final: SceneState) -> list[checks.Verdict]:
        """Each block in a bowl (its nearest) of another colour."""
        bowls = {bowl: checks.xy(final, bowl) for bowl in goal.bowls}
        verdicts = []
        for block in goal.blocks:
            bowl = checks.nearest(checks.xy(final, block), bowls)
            ok, reason = checks.in_bowl(final, block, bowl)
            if not ok:
                verdicts.append((False, f"{block} is in no bowl ({reason})"))
            elif _color(bowl) == _color(block):
                verdicts.append((False, f"{block} is in the {bowl}, which matches its colour"))
            else:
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
