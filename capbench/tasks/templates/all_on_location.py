"""`all_on_location`: "Put all the blocks on the {place}" (a corner or a side)."""

from __future__ import annotations

from capbench.core.scene import SceneState
from capbench.tasks import checks
from capbench.tasks.relations import AllOnLocationGoal, BlocksToPlace


class AllOnLocation(BlocksToPlace):
    id = "all_on_location"
    text = "Put all the blocks on the {place}"
    seen_instruction = True

    def judge(self, goal: AllOnLocationGoal, final: SceneState) -> tuple[bool, str]:
        return checks.every(self.at_place(goal, final))

    def subgoals(self, goal: AllOnLocationGoal, final: SceneState) -> tuple[bool, ...]:
        return tuple(ok for ok, _ in self.at_place(goal, final))
