"""`nth_block_from_direction`: "Pick up the {nth} block from the {direction} and place it on
the {place}".

Counting from the left means by increasing x, from the top by decreasing y, and so on.
The nth block is at least `RELATION_MARGIN` from its neighbours in that order.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from capbench.tasks import tolerances as tol
from capbench.tasks.base import Sample
from capbench.tasks.relations import MoveBlockToPlace, MoveToPlaceGoal
from capbench.tasks.scenes import choose, pick_colors, positions, spawn
from capbench.tasks.snippets import BLOCK_NAMES, lines, place_pos
from capbench.tasks.vocab import DIRECTION_VECTORS, NTH_INDEX, PLACE_POSITIONS, Vocabulary

# How generated code would order blocks "from the <direction>" (first = index 0).
SORT_CALL = {
    "left": "sorted(block_names, key=lambda name: get_obj_pos(name)[0])",
    "right": "sorted(block_names, key=lambda name: get_obj_pos(name)[0], reverse=True)",
    "top": "sorted(block_names, key=lambda name: get_obj_pos(name)[1], reverse=True)",
    "bottom": "sorted(block_names, key=lambda name: get_obj_pos(name)[1])",
}


class NthBlockFromDirection(MoveBlockToPlace):
    id = "nth_block_from_direction"
    text = "Pick up the {nth} block from the {direction} and place it on the {place}"
    seen_instruction = True
    slots = {"nth": "nth", "direction": "direction", "place": "place"}

    def draw(self, rng: np.random.Generator, vocab: Vocabulary) -> Sample | None:
        place = choose(rng, vocab.places)
        direction = choose(rng, vocab.directions)
        nth = choose(rng, vocab.nths)
        rank = NTH_INDEX[nth]
        scene = spawn(
            rng,
            pick_colors(rng, vocab, int(rng.integers(max(3, rank + 1), 5))),
            pick_colors(rng, vocab, int(rng.integers(0, 2))),
            keep_clear=[PLACE_POSITIONS[place]],
        )
        if scene is None:
            return None
        # Position along the direction, negated: the block farthest toward it comes first.
        scores = {
            name: -float(np.dot(xy, DIRECTION_VECTORS[direction]))
            for name, xy in positions(scene, "block").items()
        }
        order = sorted(scores, key=scores.__getitem__)
        neighbours = [order[i] for i in (rank - 1, rank + 1) if 0 <= i < len(order)]
        if any(abs(scores[order[rank]] - scores[n]) < tol.RELATION_MARGIN for n in neighbours):
            return None
        attributes = {"nth": nth, "direction": direction, "place": place}
        goal = MoveToPlaceGoal(order[rank], place)
        return Sample(self.instruction(attributes), attributes, scene, goal)

    def program(self, attributes: Mapping[str, str]) -> str:
        return lines(
            BLOCK_NAMES,
            f"ordered_block_names = {SORT_CALL[attributes['direction']]}",
            place_pos(attributes["place"]),
            f"put_first_on_second(ordered_block_names[{NTH_INDEX[attributes['nth']]}], place_pos)",
        )
