"""`nth_block_from_direction`: "Pick up the {nth} block from the {direction} and place it on
the {place}".

Counting from the left means by increasing x, from the top by decreasing y, and so on.
The nth block is at least `RELATION_MARGIN` from its neighbours in that order.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from capbench.core.scene import SceneSpec
from capbench.tasks import tolerances as tol
from capbench.tasks.base import Sample
from capbench.tasks.relations import CHOICE_BLOCKS, MoveBlockToPlace
from capbench.tasks.scenes import Layout, choose, pick_colors, positions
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

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        place = choose(rng, vocab.places)
        direction = choose(rng, vocab.directions)
        nth = choose(rng, vocab.nths)
        # At least one block beyond the asked one, so that it is never the last in order.
        counts = [n for n in CHOICE_BLOCKS if n >= NTH_INDEX[nth] + 2]
        blocks = pick_colors(rng, vocab, choose(rng, counts))
        bowls = pick_colors(rng, vocab, choose(rng, (0, 1)))
        attributes = {"nth": nth, "direction": direction, "place": place}
        return Layout(tuple(blocks), tuple(bowls), attributes, (PLACE_POSITIONS[place],))

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample | None:
        rank = NTH_INDEX[layout.attributes["nth"]]
        unit = DIRECTION_VECTORS[layout.attributes["direction"]]
        # Position along the direction, negated: the block farthest toward it comes first.
        scores = {name: -float(np.dot(xy, unit)) for name, xy in positions(scene, "block").items()}
        order = sorted(scores, key=scores.__getitem__)
        neighbours = [order[i] for i in (rank - 1, rank + 1) if 0 <= i < len(order)]
        if any(abs(scores[order[rank]] - scores[n]) < tol.RELATION_MARGIN for n in neighbours):
            return None
        return self.sample_for(layout, scene, order[rank])

    def program(self, attributes: Mapping[str, str]) -> str:
        return lines(
            BLOCK_NAMES,
            f"ordered_block_names = {SORT_CALL[attributes['direction']]}",
            place_pos(attributes["place"]),
            f"put_first_on_second(ordered_block_names[{NTH_INDEX[attributes['nth']]}], place_pos)",
        )
