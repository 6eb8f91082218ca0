"""`magnitude_direction_of_bowl`: "Pick up the {block} and place it {magnitude} to the
{direction} of the {bowl}".

"A little" is `A_LITTLE_RANGE` from the bowl's centre, "a lot" `A_LOT_RANGE`, in both
cases within `DIRECTION_CONE` of the direction. The sampler keeps the point at every
natural reading (`A_LITTLE_PROBES`, `A_LOT_PROBES`) reachable and free of other objects.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.core.scene import SceneSpec, SceneState
from capbench.tasks import checks
from capbench.tasks import tolerances as tol
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.relations import block_and_bowl
from capbench.tasks.scenes import Layout, is_clear, positions, reachable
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

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        return block_and_bowl(rng, vocab, {"direction": vocab.directions,
                                           "magnitude": vocab.magnitudes})

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample | None:
        a = layout.attributes
        unit = np.array(DIRECTION_VECTORS[a["direction"]])
        for reading in PROBES[a["magnitude"]]:
            probe = positions(scene)[a["bowl"]] + reading * unit
            if not (reachable(probe) and is_clear(scene, probe, exclude=[a["block"], a["bowl"]])):
                return None
        goal = OffsetGoal(a["block"], a["bowl"], a["direction"], a["magnitude"])
        return Sample(self.instruction(a), a, scene, goal)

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
        low, high = tol.A_LOT_RANGE if goal.magnitude == "a lot" else tol.A_LITTLE_RANGE
        if not low <= gap <= high:
            return False, f"{where}: not {goal.magnitude} (needs {low}-{high} m)"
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
