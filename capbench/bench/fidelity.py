"""The physics-fidelity check behind `capbench bench fidelity`: is a physics good enough?

A cheaper physics is only worth having if a researcher's numbers do not move. This
measures, for one `Physics` against the fine `REFERENCE` (CaP's 1/480 s step):

- grasps: random pick-and-places over many scenes, and how far each block lands from
  its target;
- a tower: four blocks stacked by the arm, then left alone for a few simulated seconds,
  must still stand;
- drift: the oracle's programs on table6 episodes, run under both physics; how far each
  block's final position is from where the reference put it; and the oracle's strict
  successes;
- rim drops: a block put near a bowl's rim, at a reading of "a little" a policy may take
  (5 cm from the centre), from several starts and directions; where it settles decides
  a magnitude verdict (`tasks/tolerances.py`), so a physics must not land more of them
  outside "a little" than the reference does;
- determinism: the same episodes in a second process end bit-identical;
- cost: steps and CPU per oracle episode against version 1's on the same episodes,
  alternated episode by episode.

It runs the oracle straight through `RobotAPI` and the in-process sandbox (no code
process, no runner), so what it times is the physics and the controller.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from capbench.core.scene import BLOCK_SIZE, SceneSpec
from capbench.sim.env import TabletopEnv
from capbench.sim.physics import PHYSICS, REFERENCE, Physics
from capbench.tasks import SUITES, build_episodes, get_template
from capbench.tasks.tolerances import A_LITTLE_RANGE
from capbench.tasks.vocab import DIRECTION_VECTORS

TOWER_BLOCKS = 4
TOWER_HOLD_S = 3.0  # simulated seconds a finished tower is left alone
TOWER_STANDS_XY = 0.01  # m: the top block's drift from above the bottom one
LANDED_XY = 0.01  # m: a grasp "lands" when the block ends this close to its target
# Rim drops: the threshold test's bowl (tests/tasks/test_thresholds_sim.py), a block put
# at each distance from its centre in each direction, from each start.
RIM_BOWL = (0.0, -0.45)
RIM_READINGS = (0.048, 0.05, 0.052)  # m: about a policy's 5 cm reading of "a little"
RIM_DIRECTIONS = ("top", "left", "bottom", "right")
RIM_STARTS = ((0.15, -0.35), (-0.15, -0.35), (0.15, -0.6), (-0.12, -0.62), (0.2, -0.45))
RIM_ALLOWANCE = 0.05  # of the drops: how many more than the reference's may land outside


@dataclass(frozen=True)
class EpisodeEnd:
    """One oracle episode under one physics: its verdict, cost and where blocks ended."""

    id: str
    success: bool
    steps: int
    cpu_s: float
    blocks: dict[str, tuple[float, float, float]]


@dataclass(frozen=True)
class Fidelity:
    """What `capbench bench fidelity` prints for one physics."""

    physics: Physics
    grasps: int
    grasps_ok: int
    landed_mm_median: float
    landed_mm_max: float
    towers: int
    towers_standing: int
    episodes: int
    oracle_successes: int
    worst_cell: str
    worst_cell_successes: int
    episodes_per_cell: int
    steps_per_episode: float
    cpu_s_per_episode: float
    reference_cpu_s_per_episode: float
    # Version 1 (the physics before any was cheaper) on the same episodes, alternated
    # with this one episode by episode: the CPU ratio holds on a busy machine.
    version1_steps_per_episode: float
    version1_cpu_s_per_episode: float
    drift_mm_median: float
    drift_mm_p99: float
    drift_mm_max: float
    rim_drops: int
    rim_outside: int  # rim drops that settled outside "a little" (A_LITTLE_RANGE)
    rim_settled_m_min: float
    reference_rim_outside: int
    deterministic: bool

    @property
    def rim_ok(self) -> bool:
        return rim_ok(self.rim_outside, self.reference_rim_outside, self.rim_drops)


def oracle_ends(physics: Physics, episodes_per_cell: int, first: int = 0) -> list[EpisodeEnd]:
    """Run the oracle on `episodes_per_cell` episodes of every table6 cell (suite seed 0)."""
    return alternating_ends([physics], episodes_per_cell, first)[0]


def alternating_ends(physics: Sequence[Physics], episodes_per_cell: int,
                     first: int = 0) -> list[list[EpisodeEnd]]:
    """The same oracle episodes under each physics, one episode under each in turn (the
    order reversed every other episode), so that a busy machine slows each alike and
    their CPU per episode compares as a ratio."""
    from capbench.isolation.check import execute
    from capbench.policy.api import RobotAPI

    ends: list[list[EpisodeEnd]] = [[] for _ in physics]
    envs = [TabletopEnv(image_size=64, physics=p) for p in physics]
    episodes = [episode for cell in SUITES["table6"]
                for episode in build_episodes("table6", 0, first + episodes_per_cell,
                                              [cell])[first:]]
    try:
        for n, episode in enumerate(episodes):
            order = list(range(len(envs)))
            for i in order[::-1] if n % 2 else order:
                env = envs[i]
                cpu = time.process_time()
                env.reset(episode.scene)
                api = RobotAPI(env)
                template = get_template(episode.template)
                execute(template.program(episode.attributes), api.namespace())
                final = env.state()
                verdict = template.check(episode, final)
                ends[i].append(EpisodeEnd(
                    id=episode.id, success=verdict.success, steps=env.sim_steps,
                    cpu_s=time.process_time() - cpu,
                    blocks={p.name: p.position for p in final.objects if p.kind == "block"}))
    finally:
        for env in envs:
            env.close()
    return ends


def drift_mm(ends: Sequence[EpisodeEnd], reference: Sequence[EpisodeEnd]) -> list[float]:
    """Each block's xy distance, in mm, from where the reference physics left it."""
    by_id = {end.id: end for end in reference}
    return [float(np.hypot(*(np.subtract(xyz[:2], by_id[end.id].blocks[name][:2])))) * 1000
            for end in ends for name, xyz in end.blocks.items()]


def grasps(physics: Physics, tries: int) -> tuple[int, list[float]]:
    """Random pick-and-places (a block to a free spot); how many were ok, and where
    each block landed from its target (mm)."""
    from capbench.report.media import random_scene

    ok, landed = 0, []
    with TabletopEnv(image_size=64, physics=physics) as env:
        for i in range(tries):
            scene = random_scene(1000 + i, 3, 1)
            state = env.reset(scene)
            block = scene.names("block")[0]
            target = _free_spot(scene, np.random.default_rng(i))
            result = env.pick_place(state.pose(block).position,
                                    (target[0], target[1], BLOCK_SIZE / 2))
            ok += result.ok
            end = env.state().pose(block).position
            landed.append(float(np.hypot(end[0] - target[0], end[1] - target[1])) * 1000)
    return ok, landed


def towers(physics: Physics, count: int) -> int:
    """Towers of four blocks stacked by the arm that still stand after `TOWER_HOLD_S`."""
    from capbench.report.media import random_scene

    standing = 0
    with TabletopEnv(image_size=64, physics=physics) as env:
        for i in range(count):
            scene = random_scene(2000 + i, TOWER_BLOCKS, 0)
            env.reset(scene)
            names = scene.names("block")
            for below, above in zip(names, names[1:], strict=False):
                top = env.state().pose(below).position
                env.pick_place(env.state().pose(above).position,
                               (top[0], top[1], top[2] + BLOCK_SIZE))
            env.idle(TOWER_HOLD_S)
            final = env.state()
            base, peak = final.pose(names[0]).position, final.pose(names[-1]).position
            standing += bool(
                np.hypot(peak[0] - base[0], peak[1] - base[1]) < TOWER_STANDS_XY
                and peak[2] > BLOCK_SIZE * (TOWER_BLOCKS - 0.6))
    return standing


def rim_drops(physics: Physics) -> list[float]:
    """Where a block put near the bowl's rim settles: its distance (m) from the bowl's
    centre, for each reading, direction and start (`RIM_*`), by the robot API's own
    placement (the one a policy's `put_first_on_second` makes)."""
    from capbench.core.scene import ObjectSpec
    from capbench.policy.api import RobotAPI

    bowl = np.array(RIM_BOWL)
    settled = []
    with TabletopEnv(image_size=64, physics=physics) as env:
        for reading in RIM_READINGS:
            for direction in RIM_DIRECTIONS:
                target = bowl + reading * np.array(DIRECTION_VECTORS[direction])
                for x, y in RIM_STARTS:
                    env.reset(SceneSpec(objects=(
                        ObjectSpec("red block", "block", "red", x, y),
                        ObjectSpec("blue bowl", "bowl", "blue", *RIM_BOWL))))
                    RobotAPI(env).put_first_on_second("red block", [float(v) for v in target])
                    end = env.state().pose("red block").position
                    settled.append(float(np.hypot(end[0] - bowl[0], end[1] - bowl[1])))
    return settled


def outside_a_little(settled: Sequence[float]) -> int:
    """How many settle distances a magnitude checker would not call "a little"."""
    low, high = A_LITTLE_RANGE
    return sum(not low <= d <= high for d in settled)


def rim_ok(outside: int, reference_outside: int, drops: int) -> bool:
    """No more rim drops outside "a little" than the reference's, plus `RIM_ALLOWANCE`
    of the drops: drops there are chaotic under every physics, the reference included
    (docs/sim.md has the counts)."""
    return outside <= reference_outside + RIM_ALLOWANCE * drops


def _free_spot(scene: SceneSpec, rng: np.random.Generator) -> tuple[float, float]:
    """A point in CaP's named square at least 8 cm from every object of `scene`."""
    for _ in range(1000):
        x, y = rng.uniform(-0.2, 0.2), rng.uniform(-0.7, -0.3)
        if all(np.hypot(x - o.x, y - o.y) > 0.08 for o in scene.objects):
            return float(x), float(y)
    raise RuntimeError("no free spot on the table")


def deterministic(version: int, episodes_per_cell: int) -> bool:
    """Do the same oracle episodes end bit-identical in this process and a fresh one?"""
    here = [asdict(end) | {"cpu_s": 0.0} for end in oracle_ends(PHYSICS[version],
                                                                 episodes_per_cell)]
    code = ("import json, sys; from dataclasses import asdict; "
            "from capbench.bench.fidelity import oracle_ends; "
            "from capbench.sim.physics import PHYSICS; "
            f"print(json.dumps([asdict(e) | {{'cpu_s': 0.0}} "
            f"for e in oracle_ends(PHYSICS[{version}], {episodes_per_cell})]))")
    there = json.loads(subprocess.run([sys.executable, "-c", code], check=True,
                                      capture_output=True, text=True).stdout)
    return json.loads(json.dumps(here)) == there


def measure(version: int, *, episodes_per_cell: int, tries: int, tower_count: int) -> Fidelity:
    """Every figure of the fidelity check for physics `version` (see the module docstring)."""
    physics = PHYSICS[version]
    ok, landed = grasps(physics, tries)
    if version == 1:
        ends = version1 = oracle_ends(physics, episodes_per_cell)
    else:
        ends, version1 = alternating_ends([physics, PHYSICS[1]], episodes_per_cell)
    reference = oracle_ends(REFERENCE, episodes_per_cell)
    drift = drift_mm(ends, reference)
    rim = rim_drops(physics)
    per_cell: dict[str, int] = {}
    for end in ends:
        cell = end.id.rsplit("/", 1)[0]
        per_cell[cell] = per_cell.get(cell, 0) + end.success
    worst = min(per_cell, key=lambda c: per_cell[c])
    return Fidelity(
        physics=physics, grasps=tries, grasps_ok=ok,
        landed_mm_median=statistics.median(landed), landed_mm_max=max(landed),
        towers=tower_count, towers_standing=towers(physics, tower_count),
        episodes=len(ends), oracle_successes=sum(e.success for e in ends),
        worst_cell=worst, worst_cell_successes=per_cell[worst],
        episodes_per_cell=episodes_per_cell,
        steps_per_episode=statistics.mean(e.steps for e in ends),
        cpu_s_per_episode=statistics.mean(e.cpu_s for e in ends),
        reference_cpu_s_per_episode=statistics.mean(e.cpu_s for e in reference),
        version1_steps_per_episode=statistics.mean(e.steps for e in version1),
        version1_cpu_s_per_episode=statistics.mean(e.cpu_s for e in version1),
        drift_mm_median=statistics.median(drift), drift_mm_p99=float(np.percentile(drift, 99)),
        drift_mm_max=max(drift), rim_drops=len(rim), rim_outside=outside_a_little(rim),
        rim_settled_m_min=min(rim), reference_rim_outside=outside_a_little(rim_drops(REFERENCE)),
        deterministic=deterministic(version, 1),
    )
