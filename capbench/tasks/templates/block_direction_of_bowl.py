"""`block_direction_of_bowl`: "Pick up the block to the {direction} of the {bowl} and place it
on the {place}".

Exactly one block lies on the named side of the bowl, every block at least
`RELATION_MARGIN` from the bowl along that axis, so "to the left" never hinges on a hair.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from capbench.core.scene import SceneSpec
from capbench.tasks import tolerances as tol
from capbench.tasks.base import Sample
from capbench.tasks.relations import MoveBlockToPlace
from capbench.tasks.scenes import Layout, positions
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

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        return self.around_bowl(rng, vocab, "direction", vocab.directions)

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample | None:
        direction, bowl = layout.attributes["direction"], layout.attributes["bowl"]
        bowl_xy = positions(scene)[bowl]
        offsets = {
            name: float(np.dot(xy - bowl_xy, DIRECTION_VECTORS[direction]))
            for name, xy in positions(scene, "block").items()
        }
        if any(abs(o) < tol.RELATION_MARGIN for o in offsets.values()):
            return None
        on_side = [name for name, o in offsets.items() if o > 0]
        if len(on_side) != 1 or not self._has_decoys(layout, scene, on_side[0]):
            return None
        return self.sample_for(layout, scene, on_side[0])

    @staticmethod
    def _has_decoys(layout: Layout, scene: SceneSpec, answer: str) -> bool:
        """With two bowls, a block a reading that mixes up the bowls falls for: another block
        on the named side of the other bowl."""
        where = positions(scene)
        unit = np.array(DIRECTION_VECTORS[layout.attributes["direction"]])
        blocks = [name for name in scene.names("block") if name != answer]
        return all(
            any(float(np.dot(where[b] - where[other], unit)) >= tol.RELATION_MARGIN
                for b in blocks)
            for other in scene.names("bowl") if other != layout.attributes["bowl"]
        )

    def program(self, attributes: Mapping[str, str]) -> str:
        return lines(
            f"bowl_pos = get_obj_pos('{attributes['bowl']}')",
            BLOCK_NAMES,
            "side_block_names = [name for name in block_names"
            f" if {SIDE_TEST[attributes['direction']]}]",
            place_pos(attributes["place"]),
            "put_first_on_second(side_block_names[0], place_pos)",
        )
