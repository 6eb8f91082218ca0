"""The pinned physics and controller, by version: what a `TabletopEnv` simulates with.

Changing any value is a new physics version (capbench/core/versions.py), since the same
commands then end in other poses. `REFERENCE` is CaP's own 1/480 s step with version 1's
controller, the fine physics that `capbench bench fidelity` measures every version
against (docs/sim.md has the figures behind each choice).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from capbench.core.versions import PHYSICS_VERSION
from capbench.sim.kinematics import JOINT_MAX_VELOCITY

FINGER_TRAVEL = 0.0425  # each finger; the stroke is twice this (85 mm)


@dataclass(frozen=True)
class MotionParams:
    """Speeds, gains and caps of the controller (pinned: they shape the trajectory).

    Times are simulated seconds, so the controller is the same at any time step.
    """

    tool_speed: float = 0.6  # m/s, straight-line estimate used to time a move
    slow_tool_speed: float = 0.25  # m/s, for descending onto a grasp or a placement
    joint_speed: float = JOINT_MAX_VELOCITY  # rad/s cap for the fastest joint
    min_joint_speed: float = 0.05  # rad/s, so a joint that barely moves still catches up
    position_gain: float = 0.3
    check_interval_s: float = 1 / 60  # between convergence / contact checks
    extra_s: float = 1.0  # cap on a move beyond its nominal duration
    grip_force: float = 60.0  # N per finger
    finger_speed: float = 0.2  # m/s
    gripper_s: float = 0.5  # cap on closing or opening
    grip_settled: float = 1e-5  # m: closing ends when the gap changes less than this per check
    released_gap: float = 2 * FINGER_TRAVEL - 1e-3  # m: opening ends at this finger gap
    empty_gap: float = 0.01  # m: fingers closer than this hold nothing
    mirror_force: float = 200.0  # N: the right finger's cap while mirroring the left


@dataclass(frozen=True)
class Physics:
    """Time step, solver effort, settling and controller of one physics version."""

    timestep: float
    solver_iterations: int
    settle_s: float  # simulated seconds stepped after a reset
    # While the gripper is closed the solver works on the stiff finger-block contacts;
    # these are the iterations it gets then (the same as `solver_iterations` unless set).
    held_solver_iterations: int | None = None
    # The step of fast moves, where the tool crosses the air and only the arm's motors
    # (and a held block) are solved; None: `timestep`. Grasping, releasing, the slow
    # contact-checked stretches and settling always step at `timestep`.
    fast_timestep: float | None = None
    held_fast_timestep: float | None = None  # the same while a block is held; None: timestep
    # The step of a fast move that watches for the held block's first contact (the fast
    # part of lowering a block onto something); None: `timestep`.
    watched_fast_timestep: float | None = None
    motion: MotionParams = field(default_factory=MotionParams)

    @property
    def settle_steps(self) -> int:
        return round(self.settle_s / self.timestep)

    @property
    def held_iterations(self) -> int:
        return self.held_solver_iterations or self.solver_iterations

    def move_timestep(self, *, fast: bool, holding: bool, watching: bool = False) -> float:
        """The step of one move: fast or slow, with a block in the gripper or not, watching
        for the held block's first contact or not. A watched move ends on a contact that
        may come early (a bowl's rim under a placement): at a coarse step the stiff grip
        pushes the block down past the rim instead of letting it ride up in the fingers
        (docs/sim.md, "Rim drops, and version 3 as it is")."""
        if not fast:
            return self.timestep
        if watching:
            return self.watched_fast_timestep or self.timestep
        return (self.held_fast_timestep if holding else self.fast_timestep) or self.timestep


VERSION_1 = Physics(timestep=1 / 240, solver_iterations=50, settle_s=100 / 240)
PHYSICS: dict[int, Physics] = {
    1: VERSION_1,
    # Half the steps and fewer solver iterations where no block is held, at version 1's
    # drift from the reference (docs/sim.md, "Physics versions").
    2: Physics(
        timestep=1 / 240, solver_iterations=30, held_solver_iterations=50, settle_s=10 / 240,
        motion=MotionParams(tool_speed=1.0, grip_settled=1e-4, released_gap=0.065)),
    # Version 2 with its fast moves through the air (with or without a block in hand) at
    # 1/120 s; grasping, releasing and every move that watches for contact (all of
    # lowering a block) stay at 1/240 s (docs/sim.md, "Why version 3").
    3: Physics(
        timestep=1 / 240, solver_iterations=30, held_solver_iterations=50, settle_s=10 / 240,
        fast_timestep=1 / 120, held_fast_timestep=1 / 120,
        motion=MotionParams(tool_speed=1.0, grip_settled=1e-4, released_gap=0.065)),
}
REFERENCE = Physics(timestep=1 / 480, solver_iterations=50, settle_s=100 / 240)
CURRENT = PHYSICS[PHYSICS_VERSION]
