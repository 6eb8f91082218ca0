"""The contract over the whole registry (STYLE.md §8): same seed, same episode; the oracle
succeeds in the simulator; the checker rejects near misses (here: doing nothing, and
the oracle's own result with its first block moved off target)."""

from __future__ import annotations

import numpy as np
import pytest

from capbench.core.scene import ObjectPose, SceneState
from capbench.tasks import SUITES, TEMPLATES, build_episode, build_episodes, get_template

from .helpers import KinematicAPI, state_from

CELLS = SUITES["table6"]


@pytest.mark.parametrize("template_id", TEMPLATES)
def test_every_template_is_registered_in_a_table6_cell(template_id):
    assert any(cell.template == template_id for cell in CELLS)


@pytest.mark.parametrize("cell", CELLS, ids=lambda c: f"{c.split}/{c.template}")
def test_same_seed_same_episode(cell):
    assert build_episode("table6", 3, cell, 5) == build_episode("table6", 3, cell, 5)


@pytest.mark.parametrize("cell", CELLS, ids=lambda c: f"{c.split}/{c.template}")
def test_doing_nothing_fails(cell):
    for index in range(10):
        episode = build_episode("table6", 0, cell, index)
        result = get_template(cell.template).check(episode, state_from(episode.scene))
        assert not result.success, f"{episode.id} is solved before the robot acts"


def _shift(state: SceneState, name: str, dx: float) -> SceneState:
    def moved(pose: ObjectPose) -> ObjectPose:
        if pose.name != name:
            return pose
        x, y, z = pose.position
        return ObjectPose(name, pose.kind, (x + dx, y, z), pose.orientation)

    return SceneState(objects=tuple(moved(p) for p in state.objects))


@pytest.mark.parametrize("cell", CELLS, ids=lambda c: f"{c.split}/{c.template}")
def test_oracle_result_nudged_off_target_fails(cell):
    """The oracle's kinematic result passes; moving one moved block 0.2 m away fails."""
    for episode in build_episodes("table6", 0, 5, [cell]):
        api = KinematicAPI(episode.scene)
        template = get_template(episode.template)
        exec(template.program(episode.attributes), api.namespace())
        final = api.state()
        assert template.check(episode, final).success
        moved = [o.name for o in episode.scene.objects
                 if not np.allclose(final.pose(o.name).position[:2], (o.x, o.y))]
        # Move a block 0.2 m toward the table's middle and drop it onto the table.
        name = moved[0]
        x = final.pose(name).position[0]
        nudged = _shift(final, name, -0.2 if x > 0 else 0.2)
        assert not template.check(episode, nudged).success, episode.id
