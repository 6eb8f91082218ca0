"""`stack_on_location`: "Stack all the blocks on the {place}": one tower, standing there.

Scenes, goal and oracle are `all_on_location`'s (whose oracle already builds one tower at
the place); only the instruction and the checker differ: here the tower itself is judged.
"""

from __future__ import annotations

from capbench.scene import SceneState
from capbench.tasks import checks
from capbench.tasks.all_on_location import AllOnLocation, AllOnLocationGoal
from capbench.tasks.vocab import PLACE_POSITIONS


class StackOnLocation(AllOnLocation):
    id = "stack_on_location"
    text = "Stack all the blocks on the {place}"
    seen_instruction = False

    def judge(self, goal: AllOnLocationGoal, final: SceneState) -> tuple[bool, str]:
        point = PLACE_POSITIONS[goal.place]
        return checks.every(
            [checks.tower(final, goal.blocks)]
            + [checks.at_place(final, block, goal.place, point) for block in goal.blocks]
        )
