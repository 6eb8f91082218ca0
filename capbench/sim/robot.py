"""The UR5e and its gripper inside one PyBullet client: joint motion, grasping, contacts.

Motion is cheap in Python on purpose: a move is one IK solve and one motor command per
joint (synchronised maximum velocities, so the joints arrive together along a straight
line in joint space), then plain `stepSimulation` calls with a convergence check every
few steps. Every loop is capped in simulation steps, never in wall time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from capbench.sim import kinematics as kin
from capbench.sim.physics import FINGER_TRAVEL, Physics

ASSETS = Path(__file__).parent / "assets"
ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 7))
FINGER_JOINTS = ("left_finger_joint", "right_finger_joint")


@dataclass(frozen=True)
class Motion:
    reached: bool  # converged within tolerance
    stopped: bool  # ended early because `stop_when` fired
    steps: int


class Stepper:
    """Advances the world; counts steps, times only `stepSimulation`, grabs GIF frames.

    Frames are spaced in simulated time, `frame_every` steps of the base time step apart,
    so a GIF plays evenly when fast moves take coarser steps (docs/sim.md).
    """

    def __init__(self, client: int, timestep: float) -> None:
        self.client = client
        self.timestep = timestep  # the base step, which frame spacing is counted in
        self.dt = timestep  # the step being taken now
        self.steps = 0
        self.seconds = 0.0
        self.frame_every = 0
        self.frames: list[np.ndarray] = []
        self.grab: Callable[[], np.ndarray] | None = None
        self._since_frame = 0.0  # base steps of simulated time since the last frame

    def start_frames(self, every: int, grab: Callable[[], np.ndarray] | None) -> None:
        self.frame_every, self.frames, self.grab, self._since_frame = every, [], grab, 0.0

    def step(self, n: int) -> None:
        client = self.client
        if self.frame_every and self.grab is not None:
            advance = self.dt / self.timestep
            for _ in range(n):
                start = time.perf_counter()
                pb.stepSimulation(physicsClientId=client)
                self.seconds += time.perf_counter() - start
                self.steps += 1
                self._since_frame += advance
                while self._since_frame >= self.frame_every - 1e-9:
                    self._since_frame -= self.frame_every
                    self.frames.append(self.grab())
            return
        start = time.perf_counter()
        for _ in range(n):
            pb.stepSimulation(physicsClientId=client)
        self.seconds += time.perf_counter() - start
        self.steps += n


class Robot:
    """Arm and gripper of one loaded `ur5e_gripper.urdf`."""

    def __init__(self, client: int, stepper: Stepper, physics: Physics) -> None:
        self.client = client
        self.stepper = stepper
        self.params = params = physics.motion
        self.physics = physics
        self.dt = dt = physics.timestep
        # The controller's timing is in simulated seconds, so it is the same at any time step.
        self.check_every = max(1, round(params.check_interval_s / dt))
        self.gripper_steps = round(params.gripper_s / dt)
        self.body = pb.loadURDF(str(ASSETS / "ur5e_gripper.urdf"), [0, 0, 0], useFixedBase=True,
                                physicsClientId=client)
        index = {pb.getJointInfo(self.body, j, physicsClientId=client)[1].decode(): j
                 for j in range(pb.getNumJoints(self.body, physicsClientId=client))}
        self.arm = [index[name] for name in ARM_JOINTS]
        self.fingers = [index[name] for name in FINGER_JOINTS]
        self.tcp_link = index["tcp_joint"]
        for joint, q in zip(self.arm, kin.HOME_Q, strict=True):
            pb.resetJointState(self.body, joint, q, 0.0, physicsClientId=client)
        self.gripping = False
        self._command_arm(kin.HOME_Q, np.full(6, params.joint_speed))
        self._open_fingers()

    # --- state -------------------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        states = pb.getJointStates(self.body, self.arm, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def tcp_position(self) -> np.ndarray:
        link = pb.getLinkState(self.body, self.tcp_link, computeForwardKinematics=True,
                               physicsClientId=self.client)
        return np.array(link[4])

    def finger_gap(self) -> float:
        states = pb.getJointStates(self.body, self.fingers, physicsClientId=self.client)
        return 2 * FINGER_TRAVEL - (states[0][0] + states[1][0])

    def held_body(self) -> int | None:
        """The body touched by both fingers, if any."""
        touching = [
            {c[2] for c in pb.getContactPoints(bodyA=self.body, linkIndexA=f,
                                               physicsClientId=self.client) if c[2] != self.body}
            for f in self.fingers
        ]
        both = sorted(touching[0] & touching[1])
        return both[0] if both else None

    # --- motor commands --------------------------------------------------------------
    def _command_arm(self, q: np.ndarray, max_velocity: np.ndarray) -> None:
        for joint, target, force, vmax in zip(self.arm, q, kin.JOINT_EFFORT, max_velocity,
                                              strict=True):
            pb.setJointMotorControl2(self.body, joint, pb.POSITION_CONTROL, targetPosition=target,
                                     force=force, maxVelocity=vmax,
                                     positionGain=self.params.position_gain,
                                     physicsClientId=self.client)

    def _open_fingers(self) -> None:
        for joint in self.fingers:
            pb.setJointMotorControl2(self.body, joint, pb.POSITION_CONTROL, targetPosition=0.0,
                                     force=self.params.grip_force,
                                     maxVelocity=self.params.finger_speed,
                                     physicsClientId=self.client)

    def _squeeze(self) -> None:
        """Push with the left finger; make the right one mirror it.

        URDF mimic joints are ignored by PyBullet, and two force-limited fingers leave a
        grasped block free to slide along the closing axis. The left finger squeezes
        with `grip_force`; the right one is stiffly aimed at the left one's closing, so the
        grip stays symmetric and the block centred on the tool.
        """
        left = pb.getJointState(self.body, self.fingers[0], physicsClientId=self.client)[0]
        p = self.params
        pb.setJointMotorControl2(self.body, self.fingers[0], pb.POSITION_CONTROL,
                                 targetPosition=FINGER_TRAVEL, force=p.grip_force,
                                 maxVelocity=p.finger_speed, physicsClientId=self.client)
        pb.setJointMotorControl2(self.body, self.fingers[1], pb.POSITION_CONTROL,
                                 targetPosition=left, force=p.mirror_force,
                                 maxVelocity=2 * p.finger_speed, physicsClientId=self.client)

    def _advance(self, check_every: int | None = None) -> None:
        self.stepper.step(check_every or self.check_every)
        if self.gripping:
            self._squeeze()

    # --- motions -----------------------------------------------------------------------
    def move_joints(self, q: np.ndarray, *, tool_distance: float, fast: bool,
                    tolerance: float, stop_when: Callable[[], bool] | None = None) -> Motion:
        """Drive the arm to `q` at the fast or the slow tool speed; return when the TCP is
        within `tolerance` metres of where `q` puts it (a wrist joint may sit a little off
        without moving the tool), when `stop_when` fires, or at the step cap."""
        dt = self.physics.move_timestep(fast=fast, holding=self.gripping,
                                        watching=stop_when is not None)
        if dt != self.dt:
            pb.setPhysicsEngineParameter(fixedTimeStep=dt, physicsClientId=self.client)
            self.stepper.dt = dt
        try:
            return self._drive(q, tool_distance, fast, dt, tolerance, stop_when)
        finally:
            if dt != self.dt:
                pb.setPhysicsEngineParameter(fixedTimeStep=self.dt, physicsClientId=self.client)
                self.stepper.dt = self.dt

    def _drive(self, q: np.ndarray, tool_distance: float, fast: bool, dt: float,
               tolerance: float, stop_when: Callable[[], bool] | None) -> Motion:
        p = self.params
        check_every = max(1, round(p.check_interval_s / dt))
        delta = np.abs(q - self.joint_positions())
        tool_speed = p.tool_speed if fast else p.slow_tool_speed
        duration = max(float(delta.max()) / p.joint_speed, tool_distance / tool_speed, 4 * dt)
        self._command_arm(q, np.maximum(delta / duration, p.min_joint_speed))
        goal = kin.tcp_position(q)
        cap = int(np.ceil(duration / dt)) + round(p.extra_s / dt)
        steps = 0
        while steps < cap:
            self._advance(check_every)
            steps += check_every
            if stop_when is not None and stop_when():
                self.hold()
                return Motion(reached=False, stopped=True, steps=steps)
            if np.linalg.norm(self.tcp_position() - goal) < tolerance:
                return Motion(reached=True, stopped=False, steps=steps)
        return Motion(reached=False, stopped=False, steps=steps)

    def hold(self) -> None:
        """Stop where the arm is now."""
        self._command_arm(self.joint_positions(), np.full(6, self.params.joint_speed))

    def set_gripper(self, closed: bool) -> int:
        """Close (squeezing with `grip_force`) or open; return the steps taken."""
        self.gripping = closed
        physics = self.physics
        pb.setPhysicsEngineParameter(
            numSolverIterations=physics.held_iterations if closed else physics.solver_iterations,
            physicsClientId=self.client)
        if closed:
            self._squeeze()
        else:
            self._open_fingers()
        steps = 0
        previous = self.finger_gap()
        while steps < self.gripper_steps:
            self._advance()
            steps += self.check_every
            gap = self.finger_gap()
            if not closed and gap > self.params.released_gap:
                break
            if closed and abs(gap - previous) < self.params.grip_settled:
                break
            previous = gap
        return steps
