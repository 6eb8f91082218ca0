"""`stack_on_location`: "Stack all the blocks on the {place}": one tower, standing there.

Scenes, goal and oracle are `all_on_location`'s (that oracle already builds one tower at
the place, see `relations.BlocksToPlace`); here the tower itself is judged too.
"""

from __future__ import annotations

from capbench.core.scene import SceneState
from capbench.tasks import checks
from capbench.tasks.relations import AllOnLocationGoal, BlocksToPlace


class StackOnLocation(BlocksToPlace):
    id = "stack_on_location"
    text = "Stack all the blocks on the {place}"
    seen_instruction = False

    def judge(self, goal: AllOnLocationGoal, final: SceneState) -> tuple[bool, str]:
        return checks.every([checks.tower(final, goal.blocks), *self.at_place(goal, final)])

    def subgoals(self, goal: AllOnLocationGoal, final: SceneState) -> tuple[bool, ...]:
        """Each block at the place, and each block but the lowest stacked on another."""
        at_place = [ok for ok, _ in self.at_place(goal, final)]
        return (*at_place, *checks.stacked(final, goal.blocks))
