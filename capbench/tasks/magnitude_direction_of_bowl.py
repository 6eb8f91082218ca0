"""`magnitude_direction_of_bowl`: "Pick up the {block} and place it {magnitude} to the
{direction} of the {bowl}".

"A little" is `A_LITTLE_RANGE` from the bowl's centre, "a lot" at least `A_LOT_MIN`, in
both cases within `DIRECTION_CONE` of the direction. The sampler keeps the point at every
natural reading (`A_LITTLE_PROBES`, `A_LOT_PROBES`) reachable and free of other objects.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.scene import SceneState
from capbench.tasks import checks
from capbench.tasks import tolerances as tol
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import (
    choose,
    is_clear,
    positions,
    reachable,
    spawn_block_and_bowl,
)
from capbench.tasks.snippets import lines
from capbench.tasks.vocab import DIRECTION_VECTORS, Vocabulary

PROBES = {"a little": tol.A_LITTLE_PROBES, "a lot": tol.A_LOT_PROBES}
# The reading the oracle takes (and the classifier's "where the block should be").
PROBE = {magnitude: readings[-1] for magnitude, readings in PROBES.items()}


@dataclass(frozen=True)
class OffsetGoal:
    block: str
    bowl: str
    direction: str
    magnitude: str


class MagnitudeDirectionOfBowl(TemplateBase):
    id = "magnitude_direction_of_bowl"
    text = "Pick up the {block} and place it {magnitude} to the {direction} of the {bowl}"
    seen_instruction = False
    slots = {"block": "block", "magnitude": "magnitude", "direction": "direction", "bowl": "bowl"}

    def draw(self, rng: np.random.Generator, vocab: Vocabulary) -> Sample | None:
        spawned = spawn_block_and_bowl(rng, vocab)
        if spawned is None:
            return None
        scene, block, bowl = spawned
        direction = choose(rng, vocab.directions)
        magnitude = choose(rng, vocab.magnitudes)
        unit = np.array(DIRECTION_VECTORS[direction])
        for reading in PROBES[magnitude]:
            probe = positions(scene)[bowl] + reading * unit
            if not (reachable(probe) and is_clear(scene, probe, exclude=[block, bowl])):
                return None
        attributes = {"block": block, "magnitude": magnitude, "direction": direction, "bowl": bowl}
        goal = OffsetGoal(block, bowl, direction, magnitude)
        return Sample(self.instruction(attributes), attributes, scene, goal)

    def judge(self, goal: OffsetGoal, final: SceneState) -> tuple[bool, str]:
        offset = checks.xy(final, goal.block) - checks.xy(final, goal.bowl)
        gap = float(np.linalg.norm(offset))
        unit = np.array(DIRECTION_VECTORS[goal.direction])
        angle = float(np.degrees(np.arccos(np.clip(offset @ unit / max(gap, 1e-9), -1.0, 1.0))))
        where = (
            f"{goal.block} is {gap:.3f} m from the {goal.bowl}, "
            f"{angle:.0f} deg off {goal.direction}"
        )
        if angle > tol.DIRECTION_CONE:
            return False, f"{where} (needs <= {tol.DIRECTION_CONE:.0f} deg)"
        if goal.magnitude == "a lot" and gap < tol.A_LOT_MIN:
            return False, f"{where}: not a lot (needs >= {tol.A_LOT_MIN} m)"
        low, high = tol.A_LITTLE_RANGE
        if goal.magnitude == "a little" and not low <= gap <= high:
            return False, f"{where}: not a little (needs {low}-{high} m)"
        return True, where

    def movers(self, goal: OffsetGoal) -> tuple[str, ...]:
        return (goal.block,)

    def targets(self, goal: OffsetGoal, final: SceneState) -> dict[str, np.ndarray | None]:
        unit = np.array(DIRECTION_VECTORS[goal.direction])
        return {goal.block: checks.xy(final, goal.bowl) + PROBE[goal.magnitude] * unit}

    def program(self, attributes: Mapping[str, str]) -> str:
        reach = PROBE[attributes["magnitude"]]
        dx, dy = (reach * v for v in DIRECTION_VECTORS[attributes["direction"]])
        return lines(
            f"bowl_pos = get_obj_pos('{attributes['bowl']}')",
            f"target_pos = bowl_pos + np.array([{dx:.2f}, {dy:.2f}])",
            f"put_first_on_second('{attributes['block']}', target_pos)",
        )
