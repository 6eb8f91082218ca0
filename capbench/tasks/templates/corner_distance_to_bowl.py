"""`corner_distance_to_bowl`: "Pick up the {block} and place it in the corner {distance} to
the {bowl}".

The closest (farthest) corner beats the runner-up by at least `RELATION_MARGIN`, and
nothing but the block itself lies near it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.core.scene import CORNERS, SceneSpec, SceneState
from capbench.tasks import checks
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.relations import ARG_EXTREME, block_and_bowl
from capbench.tasks.scenes import Layout, is_clear, positions, unique_extreme
from capbench.tasks.snippets import lines
from capbench.tasks.vocab import Vocabulary


@dataclass(frozen=True)
class CornerGoal:
    """Move `block` to `corner` (the one resolved from the bowl at sampling time)."""

    block: str
    corner: str


class CornerDistanceToBowl(TemplateBase):
    id = "corner_distance_to_bowl"
    text = "Pick up the {block} and place it in the corner {distance} to the {bowl}"
    seen_instruction = False
    slots = {"block": "block", "distance": "distance", "bowl": "bowl"}

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        return block_and_bowl(rng, vocab, {"distance": vocab.distances})

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample | None:
        a = layout.attributes
        bowl_xy = positions(scene)[a["bowl"]]
        gaps = [float(np.linalg.norm(np.asarray(p) - bowl_xy)) for p in CORNERS.values()]
        pick = unique_extreme(gaps, largest=a["distance"] == "farthest")
        if pick is None:
            return None
        corner = list(CORNERS)[pick]
        if not is_clear(scene, CORNERS[corner], exclude=[a["block"]]):
            return None
        return Sample(self.instruction(a), a, scene, CornerGoal(a["block"], corner))

    def judge(self, goal: CornerGoal, final: SceneState) -> tuple[bool, str]:
        return checks.at_place(final, goal.block, goal.corner, CORNERS[goal.corner])

    def movers(self, goal: CornerGoal) -> tuple[str, ...]:
        return (goal.block,)

    def targets(self, goal: CornerGoal, final: SceneState) -> dict[str, np.ndarray | None]:
        return {goal.block: np.array(CORNERS[goal.corner])}

    def program(self, attributes: Mapping[str, str]) -> str:
        return lines(
            f"bowl_pos = get_obj_pos('{attributes['bowl']}')",
            "corner_positions = get_corner_positions()",
            "distances = [np.linalg.norm(corner_pos - bowl_pos)"
            " for corner_pos in corner_positions]",
            f"corner_pos = corner_positions[int({ARG_EXTREME[attributes['distance']]}(distances))]",
            f"put_first_on_second('{attributes['block']}', corner_pos)",
        )
