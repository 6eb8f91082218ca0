"""Every magnitude threshold sits between the readings a policy may take, checked in the sim.

A policy may read "a little" as 0.05 or 0.10 m and "a lot" as 0.20 or 0.25 m (CaP's usual
reading of "a lot" lands at 0.200-0.201 m once the block settles), or drop the block in
the bowl (0 m). The block is put at each reading by the real pick-and-place, so the
verdict is on where it settled, not where it was aimed.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from capbench.core.scene import ObjectSpec, SceneSpec
from capbench.policy.api import RobotAPI
from capbench.sim import TabletopEnv
from capbench.tasks import Episode, get_template
from capbench.tasks import tolerances as tol
from capbench.tasks.templates.magnitude_direction_of_bowl import OffsetGoal
from capbench.tasks.vocab import DIRECTION_VECTORS

BOWL = np.array([0.0, -0.45])
SCENE = SceneSpec(objects=(
    ObjectSpec("red block", "block", "red", 0.15, -0.35),
    ObjectSpec("blue bowl", "bowl", "blue", float(BOWL[0]), float(BOWL[1])),
))
# reading (m) -> (passes "a little", passes "a lot")
READINGS = {0.0: (False, False), 0.05: (True, False), 0.10: (True, False),
            0.20: (False, True), 0.25: (False, True)}


@pytest.fixture(scope="module")
def env() -> Iterator[TabletopEnv]:
    environment = TabletopEnv()
    yield environment
    environment.close()


def episode(direction: str, magnitude: str) -> Episode:
    goal = OffsetGoal("red block", "blue bowl", direction, magnitude)
    return Episode(id=f"threshold/{direction}/{magnitude}", suite="test", split="test",
                   template="magnitude_direction_of_bowl", index=0, seed=0,
                   instruction="", attributes={}, scene=SCENE, goal=goal)


def test_the_ranges_leave_every_reading_clear_of_a_bound():
    bounds = (*tol.A_LITTLE_RANGE, *tol.A_LOT_RANGE)
    assert all(abs(r - b) >= 0.025 - 1e-9 for r in READINGS for b in bounds)


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["left", "bottom"])
def test_magnitude_verdicts_at_each_reading(env, direction):
    template = get_template("magnitude_direction_of_bowl")
    unit = np.array(DIRECTION_VECTORS[direction])
    for reading, (little, lot) in READINGS.items():
        env.reset(SCENE)
        api = RobotAPI(env)
        api.put_first_on_second("red block", [float(v) for v in BOWL + reading * unit])
        final = env.state()
        settled = float(np.linalg.norm(np.array(final.pose("red block").position[:2]) - BOWL))
        verdicts = (template.check(episode(direction, "a little"), final).success,
                    template.check(episode(direction, "a lot"), final).success)
        assert verdicts == (little, lot), f"{direction} {reading} m settled at {settled:.4f} m"
