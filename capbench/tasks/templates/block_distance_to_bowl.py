"""`block_distance_to_bowl`: "Pick up the block {distance} to the {bowl} and place it on the
{place}".

The closest (farthest) block beats the runner-up by at least `RELATION_MARGIN`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from capbench.core.scene import SceneSpec
from capbench.tasks.base import Sample
from capbench.tasks.relations import ARG_EXTREME, MoveBlockToPlace
from capbench.tasks.scenes import Layout, positions, unique_extreme
from capbench.tasks.snippets import BLOCK_NAMES, lines, place_pos
from capbench.tasks.vocab import Vocabulary


class BlockDistanceToBowl(MoveBlockToPlace):
    id = "block_distance_to_bowl"
    text = "Pick up the block {distance} to the {bowl} and place it on the {place}"
    seen_instruction = True
    slots = {"distance": "distance", "bowl": "bowl", "place": "place"}

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        return self.around_bowl(rng, vocab, "distance", vocab.distances)

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample | None:
        bowl_xy = positions(scene)[layout.attributes["bowl"]]
        blocks = positions(scene, "block")
        gaps = [float(np.linalg.norm(xy - bowl_xy)) for xy in blocks.values()]
        pick = unique_extreme(gaps, largest=layout.attributes["distance"] == "farthest")
        if pick is None:
            return None
        return self.sample_for(layout, scene, list(blocks)[pick])

    def program(self, attributes: Mapping[str, str]) -> str:
        return lines(
            f"bowl_pos = get_obj_pos('{attributes['bowl']}')",
            BLOCK_NAMES,
            "distances = [np.linalg.norm(get_obj_pos(name) - bowl_pos) for name in block_names]",
            f"block_name = block_names[int({ARG_EXTREME[attributes['distance']]}(distances))]",
            place_pos(attributes["place"]),
            "put_first_on_second(block_name, place_pos)",
        )
