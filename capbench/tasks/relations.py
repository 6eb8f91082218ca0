"""What several templates share: "move the resolved block to a named place", "all the blocks
on a named place", and the oracle's arg-extreme call.

Templates import these from here, never from each other, so each template file depends
only on shared modules.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.scene import SceneSpec, SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import choose, positions, spawn_random
from capbench.tasks.snippets import BLOCK_NAMES, STACK_ON_PREVIOUS, lines, place_pos
from capbench.tasks.vocab import PLACE_POSITIONS, Vocabulary

# The numpy call generated code would write for "closest" / "farthest".
ARG_EXTREME = {"closest": "np.argmin", "farthest": "np.argmax"}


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
    def spawn_around_bowl(rng: np.random.Generator, vocab: Vocabulary,
                          place: str) -> tuple[SceneSpec, str, np.ndarray] | None:
        """A scene kept clear at `place`, the bowl the relation is anchored on, and its xy."""
        scene = spawn_random(rng, vocab, blocks=(2, 5), bowls=(1, 3),
                             keep_clear=[PLACE_POSITIONS[place]])
        if scene is None:
            return None
        bowl = choose(rng, scene.names("bowl"))
        return scene, bowl, positions(scene)[bowl]


@dataclass(frozen=True)
class AllOnLocationGoal:
    blocks: tuple[str, ...]
    place: str


class BlocksToPlace(TemplateBase):
    """Templates that bring every block to one named place (the checker says in what shape)."""

    slots = {"place": "place"}

    def draw(self, rng: np.random.Generator, vocab: Vocabulary) -> Sample | None:
        place = choose(rng, vocab.places)
        scene = spawn_random(rng, vocab, blocks=(2, 5), bowls=(0, 3),
                             keep_clear=[PLACE_POSITIONS[place]])
        if scene is None:
            return None
        attributes = {"place": place}
        goal = AllOnLocationGoal(tuple(scene.names("block")), place)
        return Sample(self.instruction(attributes), attributes, scene, goal)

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
