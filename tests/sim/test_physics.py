"""Physics versions: what each one steps at, and that a coarser fast move keeps the rest."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from capbench.sim import TabletopEnv
from capbench.sim.physics import PHYSICS

PICK, PLACE = (0.1, -0.4, 0.02), (-0.1, -0.6, 0.02)


def test_only_fast_moves_leave_the_base_step() -> None:
    for physics in PHYSICS.values():
        for holding in (False, True):
            assert physics.move_timestep(fast=False, holding=holding) == physics.timestep
            # Lowering a block watches for its first contact: never coarser than the base.
            assert physics.move_timestep(fast=True, holding=holding, watching=True) == (
                physics.timestep)
    for version in (1, 2):
        assert PHYSICS[version].move_timestep(fast=True, holding=True) == 1 / 240
    assert PHYSICS[3].move_timestep(fast=True, holding=False) == 1 / 120
    assert PHYSICS[3].move_timestep(fast=True, holding=True) == 1 / 120


def _pick_place(version: int, make_scene, every: int = 0) -> tuple[int, np.ndarray, int]:
    """Steps, where the block ended, and GIF frames of one pick-and-place."""
    with TabletopEnv(image_size=16, physics=PHYSICS[version]) as env:
        env.reset(make_scene(("red", "block", PICK[0], PICK[1])))
        if every:
            env.start_recording(every_n_steps=every)
        result = env.pick_place(PICK, PLACE)
        frames = env.stop_recording() if every else []
        assert result.ok, result.reason
        # Whatever the move stepped at, the world is back at the base step.
        assert pb.getPhysicsEngineParameters(physicsClientId=env.client)["fixedTimeStep"] == (
            PHYSICS[version].timestep)
        return result.steps, np.array(env.state().pose("red block").position), len(frames)


@pytest.mark.slow
def test_version_3_crosses_the_air_in_fewer_steps_and_lands_where_version_2_does(
        make_scene) -> None:
    steps2, end2, _ = _pick_place(2, make_scene)
    steps3, end3, _ = _pick_place(3, make_scene)
    assert steps3 < 0.8 * steps2
    # 0.9 mm here (2.0 mm when version 3 lowered at 1/120 s); docs/sim.md has the drift
    # over many episodes.
    assert np.linalg.norm(end3[:2] - end2[:2]) < 3e-3
    assert np.linalg.norm(end3[:2] - PLACE[:2]) < 5e-3


@pytest.mark.slow
def test_frames_are_spaced_in_simulated_time_not_steps(make_scene) -> None:
    """A GIF plays evenly: version 3's coarser steps give as many frames as version 2's
    steps over the same simulated motion (counting steps, it would give about a third fewer)."""
    steps2, _, frames2 = _pick_place(2, make_scene, every=12)
    steps3, _, frames3 = _pick_place(3, make_scene, every=12)
    assert steps3 < 0.8 * steps2
    assert abs(frames3 - frames2) <= 0.1 * frames2
    assert frames3 > steps3 / 12 * 1.15
