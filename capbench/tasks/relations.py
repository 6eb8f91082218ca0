"""What several templates share: "move the resolved block to a named place", "all the blocks
on a named place", and the oracle's arg-extreme call.

Templates import these from here, never from each other, so each template file depends
only on shared modules.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.core.scene import SceneSpec, SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import Layout, choose, pick_layout_colors
from capbench.tasks.snippets import BLOCK_NAMES, STACK_ON_PREVIOUS, lines, place_pos
from capbench.tasks.vocab import PLACE_POSITIONS, Vocabulary

# The numpy call generated code would write for "closest" / "farthest".
ARG_EXTREME = {"closest": "np.argmin", "farthest": "np.argmax"}
# Blocks in a scene where a relation picks one of them: any guess that ignores the
# relation is right about 1/k of the time with k blocks, so k is the split's whole palette
# (one more than CaP's demo allows; docs/tasks.md, "Scene sizes").
CHOICE_BLOCKS = (5,)


def block_and_bowl(rng: np.random.Generator, vocab: Vocabulary,
                   words: Mapping[str, tuple[str, ...]]) -> Layout:
    """One to three blocks and one or two bowls, the block to move and the bowl it is placed
    relative to, and one word per slot of `words` (the block is named: its count is free)."""
    blocks, bowls = pick_layout_colors(rng, vocab, blocks=(1, 2, 3), bowls=(1, 2))
    attributes = {"block": f"{choose(rng, blocks)} block", "bowl": f"{choose(rng, bowls)} bowl"}
    attributes |= {slot: choose(rng, options) for slot, options in words.items()}
    return Layout(blocks, bowls, attributes)


@dataclass(frozen=True)
class MoveToPlaceGoal:
    """Move `block` (resolved at sampling time) to the named `place`."""

    block: str
    place: str


class MoveBlockToPlace(TemplateBase):
    """Templates that pick one block (chosen by a relation) and put it on a named place."""

    def judge(self, goal: MoveToPlaceGoal, final: SceneState) -> tuple[bool, str]:
        return checks.at_place(final, goal.block, goal.place, PLACE_POSITIONS[goal.place])

    def movers(self, goal: MoveToPlaceGoal) -> tuple[str, ...]:
        return (goal.block,)

    def targets(self, goal: MoveToPlaceGoal, final: SceneState) -> dict[str, np.ndarray | None]:
        return {goal.block: np.array(PLACE_POSITIONS[goal.place])}

    @staticmethod
    def around_bowl(rng: np.random.Generator, vocab: Vocabulary, slot: str,
                    words: tuple[str, ...]) -> Layout:
        """`CHOICE_BLOCKS` blocks, one or two bowls, the relation's word (`slot` from
        `words`), the bowl it is anchored on, and the place kept clear."""
        place = choose(rng, vocab.places)
        word = choose(rng, words)
        blocks, bowls = pick_layout_colors(rng, vocab, blocks=CHOICE_BLOCKS, bowls=(1, 2))
        attributes = {slot: word, "bowl": f"{choose(rng, bowls)} bowl", "place": place}
        return Layout(blocks, bowls, attributes, (PLACE_POSITIONS[place],))

    def sample_for(self, layout: Layout, scene: SceneSpec, block: str) -> Sample:
        """The episode that moves `block` (the relation's answer) to the layout's place."""
        a = layout.attributes
        return Sample(self.instruction(a), a, scene, MoveToPlaceGoal(block, a["place"]))


@dataclass(frozen=True)
class AllOnLocationGoal:
    blocks: tuple[str, ...]
    place: str


class BlocksToPlace(TemplateBase):
    """Templates that bring every block to one named place (the checker says in what shape)."""

    slots = {"place": "place"}

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        place = choose(rng, vocab.places)
        blocks, bowls = pick_layout_colors(rng, vocab, blocks=(2, 3, 4), bowls=(0, 1, 2))
        return Layout(blocks, bowls, {"place": place}, (PLACE_POSITIONS[place],))

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample:
        a = layout.attributes
        goal = AllOnLocationGoal(tuple(scene.names("block")), a["place"])
        return Sample(self.instruction(a), a, scene, goal)

    def at_place(self, goal: AllOnLocationGoal, final: SceneState) -> list[checks.Verdict]:
        """One verdict per block: it lies at the place."""
        point = PLACE_POSITIONS[goal.place]
        return [checks.at_place(final, block, goal.place, point) for block in goal.blocks]

    def movers(self, goal: AllOnLocationGoal) -> tuple[str, ...]:
        return goal.blocks

    def targets(self, goal: AllOnLocationGoal, final: SceneState) -> dict[str, np.ndarray | None]:
        return {block: np.array(PLACE_POSITIONS[goal.place]) for block in goal.blocks}

    def program(self, attributes: Mapping[str, str]) -> str:
        # One tower at the place: lowering a block onto a point where another already
        # stands knocks it over more often than stacking by name.
        return lines(
            place_pos(attributes["place"]),
            BLOCK_NAMES,
            "put_first_on_second(block_names[0], place_pos)",
            STACK_ON_PREVIOUS,
        )
