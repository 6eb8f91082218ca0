"""Replaying a recorded episode's robot actions, to see what the robot actually did.

An episode record's trace holds every robot action with the points the robot API resolved
(`put_first_on_second`: `pick` and `place`; `goto_pos`: `target`). The simulator is
deterministic given the same commands in the same order, so commanding them again on the
recorded scene reproduces the episode, frame by frame, with neither the model nor the
generated code. How far the replayed final state lands from the recorded one is measured,
so a replay that does not reproduce its episode says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capbench.results.record import EpisodeRecord
from capbench.sim.camera import Camera
from capbench.sim.env import TabletopEnv


@dataclass(frozen=True)
class Replay:
    """The frames of a replayed episode and how well it reproduced the record."""

    frames: list[np.ndarray]  # frames[0]: the scene before the first action
    actions: int
    deviation_m: float | None  # largest replayed-vs-recorded position gap; None: no record


def replay_episode(env: TabletopEnv, record: EpisodeRecord, *, every_n_steps: int = 12,
                   camera: Camera = "front") -> Replay:
    """Reset `env` to the record's scene, command its recorded actions, grab frames.

    The first frame is the settled scene before any action (the episode's "before"). An
    episode that began where another left off (its `start_state`) begins there again.
    """
    env.reset(record.scene_spec())
    start = record.start_scene_state()
    if start is not None:
        env.set_state(start)
    before = env.render(camera)
    env.start_recording(every_n_steps=every_n_steps, camera=camera)
    actions = 0
    for event in record.trace:
        if event.kind != "action":
            continue
        if event.name == "put_first_on_second":
            env.pick_place(event.detail["pick"], event.detail["place"])
        elif event.name == "goto_pos":
            env.move_to(event.detail["target"])
        else:
            continue
        actions += 1
    frames = [before, *env.stop_recording()]
    return Replay(frames=frames, actions=actions, deviation_m=_deviation(env, record))


def _deviation(env: TabletopEnv, record: EpisodeRecord) -> float | None:
    recorded = record.scene_state()
    if recorded is None:
        return None
    now = env.state()
    return max(
        float(np.linalg.norm(np.subtract(now.pose(p.name).position, p.position)))
        for p in recorded.objects
    )
