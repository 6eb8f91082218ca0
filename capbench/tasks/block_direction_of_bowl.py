"""`block_direction_of_bowl`: "Pick up the block to the {direction} of the {bowl} and place it
on the {place}".

Exactly one block lies on the named side of the bowl, every block at least
`RELATION_MARGIN` from the bowl along that axis, so "to the left" never hinges on a hair.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from capbench.tasks import tolerances as tol
from capbench.tasks.base import Sample
from capbench.tasks.relations import MoveBlockToPlace, MoveToPlaceGoal
from capbench.tasks.scenes import choose, positions
from capbench.tasks.snippets import BLOCK_NAMES, lines, place_pos
from capbench.tasks.vocab import DIRECTION_VECTORS, Vocabulary

# The test generated code would write for "to the <direction> of" (bowl_pos is the bowl's xy).
SIDE_TEST = {
    "left": "get_obj_pos(name)[0] < bowl_pos[0]",
    "right": "get_obj_pos(name)[0] > bowl_pos[0]",
    "top": "get_obj_pos(name)[1] > bowl_pos[1]",
    "bottom": "get_obj_pos(name)[1] < bowl_pos[1]",
}


class BlockDirectionOfBowl(MoveBlockToPlace):
    id = "block_direction_of_bowl"
    text = "Pick up the block to the {direction} of the {bowl} and place it on the {place}"
    seen_instruction = True
    slots = {"direction": "direction", "bowl": "bowl", "place": "place"}

    def draw(self, rng: np.random.Generator, vocab: Vocabulary) -> Sample | None:
        place = choose(rng, vocab.places)
        direction = choose(rng, vocab.directions)
        spawned = self.spawn_around_bowl(rng, vocab, place)
        if spawned is None:
            return None
        scene, bowl, bowl_xy = spawned
        offsets = {
            name: float(np.dot(xy - bowl_xy, DIRECTION_VECTORS[direction]))
            for name, xy in positions(scene, "block").items()
        }
        if any(abs(o) < tol.RELATION_MARGIN for o in offsets.values()):
            return None
        on_side = [name for name, o in offsets.items() if o > 0]
        if len(on_side) != 1:
            return None
        attributes = {"direction": direction, "bowl": bowl, "place": place}
        goal = MoveToPlaceGoal(on_side[0], place)
        return Sample(self.instruction(attributes), attributes, scene, goal)

    def program(self, attributes: Mapping[str, str]) -> str:
        return lines(
            f"bowl_pos = get_obj_pos('{attributes['bowl']}')",
            BLOCK_NAMES,
            "side_block_names = [name for name in block_names"
            f" if {SIDE_TEST[attributes['direction']]}]",
            place_pos(attributes["place"]),
            "put_first_on_second(side_block_names[0], place_pos)",
        )
