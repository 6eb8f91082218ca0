"""Measured speed of the simulator: what `capbench bench sim` prints.

Wall time is `time.perf_counter`; CPU time is `time.process_time`, which a busy machine
inflates less, so both are reported. The physics share is the time spent inside
`stepSimulation` over the wall time of the pick-and-place calls.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass

import pybullet as pb

from capbench.core.scene import BLOCK_SIZE, SceneSpec
from capbench.sim.env import BOWL_FLOOR, TIMESTEP, TabletopEnv


@dataclass(frozen=True)
class SimBenchmark:
    timestep: float
    raw_steps_per_s: float  # bare stepSimulation on the first scene, wall clock
    pick_places: int
    failed: int  # pick-and-places whose ActionResult was not ok
    median_steps: float
    median_wall_s: float
    median_cpu_s: float
    physics_share: float  # of the pick-and-places' wall time


def measure(scenes: Sequence[SceneSpec], *, raw_steps: int = 2000) -> SimBenchmark:
    """Time raw stepping on `scenes[0]`, then one pick-and-place per scene.

    Each scene's first block goes into its first bowl, or onto its second block.
    """
    if not scenes:
        raise ValueError("measure needs at least one scene")
    steps, walls, cpus = [], [], []
    physics = failed = 0.0
    with TabletopEnv(image_size=64) as env:
        env.reset(scenes[0])
        start = time.perf_counter()
        for _ in range(raw_steps):
            pb.stepSimulation(physicsClientId=env.client)
        raw_rate = raw_steps / (time.perf_counter() - start)
        for scene in scenes:
            state = env.reset(scene)
            blocks, bowls = scene.names("block"), scene.names("bowl")
            if not blocks or len(blocks) + len(bowls) < 2:
                raise ValueError("each bench scene needs a block and a bowl or a second block")
            target = (bowls or blocks[1:])[0]
            place = state.pose(target).position
            place_z = BOWL_FLOOR + BLOCK_SIZE / 2 if target in bowls else place[2] + BLOCK_SIZE
            pick = state.pose(blocks[0]).position
            steps0, physics0 = env.sim_steps, env.physics_seconds
            wall0, cpu0 = time.perf_counter(), time.process_time()
            result = env.pick_place(pick, (place[0], place[1], place_z))
            walls.append(time.perf_counter() - wall0)
            cpus.append(time.process_time() - cpu0)
            physics += env.physics_seconds - physics0
            steps.append(env.sim_steps - steps0)
            failed += not result.ok
    return SimBenchmark(
        timestep=TIMESTEP, raw_steps_per_s=raw_rate, pick_places=len(scenes), failed=int(failed),
        median_steps=statistics.median(steps), median_wall_s=statistics.median(walls),
        median_cpu_s=statistics.median(cpus), physics_share=physics / sum(walls),
    )
