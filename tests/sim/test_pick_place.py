"""Real physics: the grasp holds, placements are accurate, towers stand, bowls catch blocks."""

from __future__ import annotations

import numpy as np
import pytest

from capbench.core.scene import BLOCK_SIZE, NORMALIZED_X, NORMALIZED_Y
from capbench.sim import TabletopEnv
from capbench.sim.env import BOWL_FLOOR

TRIES = 100
TOLERANCE = 0.015


def _reachable_point(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(*NORMALIZED_X), rng.uniform(*NORMALIZED_Y)])


@pytest.mark.slow
def test_random_pick_and_place_lands_within_tolerance(env: TabletopEnv, make_scene) -> None:
    rng = np.random.default_rng(2024)
    errors = []
    for _ in range(TRIES):
        start = _reachable_point(rng)
        target = _reachable_point(rng)
        while np.linalg.norm(target - start) < 0.06:
            target = _reachable_point(rng)
        state = env.reset(make_scene(("red", "block", *start)))
        env.pick_place(state.pose("red block").position, (*target, BLOCK_SIZE / 2))
        final = np.array(env.state().pose("red block").position)
        errors.append(np.linalg.norm(final[:2] - target))
        assert abs(final[2] - BLOCK_SIZE / 2) < 2e-3  # resting on the table
    landed = np.mean(np.array(errors) < TOLERANCE)
    assert landed >= 0.99, f"only {landed:.0%} within {TOLERANCE} m; worst {max(errors):.4f} m"


def test_a_tower_of_four_blocks_stands(env: TabletopEnv, make_scene) -> None:
    colors = ["red", "blue", "green", "yellow"]
    xs = [-0.15, -0.05, 0.05, 0.15]
    env.reset(make_scene(*[(c, "block", x, -0.35) for c, x in zip(colors, xs, strict=True)],
                         ("cyan", "bowl", 0.2, -0.65)))
    base = np.array([0.0, -0.6])
    for level, color in enumerate(colors):
        pick = env.state().pose(f"{color} block").position
        place = (*base, BLOCK_SIZE / 2 + level * BLOCK_SIZE)
        assert env.pick_place(pick, place).ok
    env._stepper.step(480)  # two more seconds: a leaning tower would fall
    for level, color in enumerate(colors):
        x, y, z = env.state().pose(f"{color} block").position
        assert abs(z - (BLOCK_SIZE / 2 + level * BLOCK_SIZE)) < 3e-3, color
        assert np.linalg.norm(np.array([x, y]) - base) < 0.01, color


def test_a_block_placed_in_a_bowl_ends_inside_it(env: TabletopEnv, make_scene) -> None:
    env.reset(make_scene(("red", "block", 0.15, -0.35), ("green", "bowl", 0.0, -0.6)))
    pick = env.state().pose("red block").position
    assert env.pick_place(pick, (0.0, -0.6, BOWL_FLOOR + BLOCK_SIZE / 2)).ok
    x, y, z = env.state().pose("red block").position
    assert np.hypot(x, y + 0.6) < 0.01
    low, high = env.object_aabb("green bowl")
    assert abs(z - (BOWL_FLOOR + BLOCK_SIZE / 2)) < 3e-3  # resting on the bowl's floor
    assert low[2] < z < high[2]  # below the rim: inside, not perched on it
