"""`TabletopEnv`: CaP's simulated tabletop (UR5e, gripper, blocks, bowls) in PyBullet DIRECT.

One env owns one PyBullet client and never shares it. Everything is capped in simulation
steps and the physics parameters are pinned, so the same scene and the same actions give
bit-identical poses in any process (and after any number of earlier resets).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pybullet as pb

from capbench.core.errors import SceneError, UnknownObjectError, WorkspaceError
from capbench.core.scene import (
    BLOCK_SIZE,
    BOWL_DIAMETER,
    COLORS,
    WORKSPACE_X,
    WORKSPACE_Y,
    ObjectPose,
    SceneSpec,
    SceneState,
)
from capbench.sim import kinematics as kin
from capbench.sim.camera import Camera, render
from capbench.sim.physics import CURRENT, Physics
from capbench.sim.robot import ASSETS, Motion, Robot, Stepper

TIMESTEP = CURRENT.timestep
TOOL_Z = (0.0, 0.25)  # TCP heights reachable top-down over the whole workspace
HOVER_Z = 0.2  # CaP's hover height, above a four-block tower with a block in hand
MIN_GRASP_Z = 0.022  # keeps the finger tips 3 mm above the table
APPROACH_GAP = 0.015  # the last, slow and contact-checked stretch of a descent
# Arrival tolerances of the TCP (m): waypoints in the air, the end of the fast part of a
# descent, and grasp / place / move_to targets.
COARSE, APPROACH, FINE = 0.01, 0.004, 0.0005
PLACE_OVERSHOOT = 0.02  # how far below the requested height lowering may go before contact
EMPTY_GRASP = "grasp closed on nothing"
BOWL_HEIGHT = 0.045
BOWL_FLOOR = 0.006


@dataclass(frozen=True)
class ActionResult:
    """What one robot action did. `ok=False` is a physical failure, not an exception."""

    ok: bool
    reason: str
    steps: int


class TabletopEnv:
    """The tabletop scene with a UR5e; see docs/sim.md."""

    def __init__(self, *, image_size: int = 240, physics: Physics = CURRENT) -> None:
        self.image_size = image_size
        self.physics = physics
        self.params = physics.motion
        self.client = pb.connect(pb.DIRECT)
        self._stepper = Stepper(self.client, physics.timestep)
        self._robot: Robot | None = None
        self._bodies: dict[str, int] = {}
        self._scene = SceneSpec(objects=())

    # --- lifecycle ---------------------------------------------------------------------
    def reset(self, scene: SceneSpec) -> SceneState:
        """Build `scene` from scratch, put the arm at home and let everything settle."""
        validate_scene(scene)
        client = self.client
        pb.resetSimulation(physicsClientId=client)
        physics = self.physics
        pb.setPhysicsEngineParameter(
            fixedTimeStep=physics.timestep, numSolverIterations=physics.solver_iterations,
            numSubSteps=0,
            deterministicOverlappingPairs=1, enableConeFriction=1, physicsClientId=client,
        )
        pb.setGravity(0, 0, -9.81, physicsClientId=client)
        pb.loadURDF(str(ASSETS / "table.urdf"), useFixedBase=True, physicsClientId=client)
        self._stepper.steps, self._stepper.seconds = 0, 0.0  # a recording carries on
        self._robot = Robot(client, self._stepper, physics)
        self._bodies = {}
        for obj in scene.objects:
            if obj.kind == "block":
                body = pb.loadURDF(str(ASSETS / "block.urdf"), [obj.x, obj.y, BLOCK_SIZE / 2],
                                   physicsClientId=client)
            else:
                body = pb.loadURDF(str(ASSETS / "bowl.urdf"), [obj.x, obj.y, 0.0],
                                   useFixedBase=True, physicsClientId=client)
            rgba = [c / 255 for c in COLORS[obj.color]] + [1.0]
            pb.changeVisualShape(body, -1, rgbaColor=rgba, physicsClientId=client)
            self._bodies[obj.name] = body
        self._scene = scene
        self._stepper.step(physics.settle_steps)
        return self.state()

    def close(self) -> None:
        if self.client >= 0:
            pb.disconnect(physicsClientId=self.client)
            self.client = -1

    def __enter__(self) -> TabletopEnv:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def idle(self, seconds: float) -> None:
        """Let the world run for `seconds` of simulated time with the arm as commanded."""
        self._stepper.step(round(seconds / self.physics.timestep))

    # --- counters ----------------------------------------------------------------------
    @property
    def sim_steps(self) -> int:
        return self._stepper.steps

    @property
    def physics_seconds(self) -> float:
        return self._stepper.seconds

    # --- state -------------------------------------------------------------------------
    @property
    def scene(self) -> SceneSpec:
        return self._scene

    def state(self) -> SceneState:
        poses = []
        for obj in self._scene.objects:
            pos, orn = pb.getBasePositionAndOrientation(self._bodies[obj.name],
                                                        physicsClientId=self.client)
            poses.append(ObjectPose(name=obj.name, kind=obj.kind, position=tuple(pos),
                                    orientation=tuple(orn)))
        return SceneState(objects=tuple(poses))

    def set_state(self, state: SceneState) -> None:
        """Teleport objects to recorded poses (for pictures; physics is not stepped)."""
        for pose in state.objects:
            body = self._body(pose.name)
            pb.resetBasePositionAndOrientation(body, pose.position, pose.orientation,
                                               physicsClientId=self.client)
            pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def object_aabb(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds of an object's true geometry (no collision margin)."""
        pos, orn = pb.getBasePositionAndOrientation(self._body(name), physicsClientId=self.client)
        kind = next(o.kind for o in self._scene.objects if o.name == name)
        if kind == "block":
            half = np.full(3, BLOCK_SIZE / 2)
            local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                              for sz in (-1, 1)]) * half
        else:
            r = BOWL_DIAMETER / 2
            local = np.array([[sx * r, sy * r, z] for sx in (-1, 1) for sy in (-1, 1)
                              for z in (0.0, BOWL_HEIGHT)])
        rot = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
        corners = local @ rot.T + np.array(pos)
        return corners.min(axis=0), corners.max(axis=0)

    def tool_position(self) -> np.ndarray:
        return self._arm().tcp_position()

    # --- actions -----------------------------------------------------------------------
    def move_to(self, xyz: np.ndarray | tuple[float, float, float]) -> ActionResult:
        """Move the tool to `xyz`, pointing down, keeping the gripper as it is."""
        target = check_workspace(xyz)
        start = self.sim_steps
        reason = self._move(target, "fast", FINE)
        return ActionResult(ok=reason is None, reason=reason or "ok", steps=self.sim_steps - start)

    def pick_place(self, pick_xyz: np.ndarray | tuple[float, float, float],
                   place_xyz: np.ndarray | tuple[float, float, float]) -> ActionResult:
        """CaP's sequence: hover, descend, close, lift, move, lower until contact, open, retreat.

        `pick_xyz` is the point to grasp (an object's centre); `place_xyz` is where the
        grasped point should end up. Lowering stops at first contact of the held object.
        """
        pick, place = check_workspace(pick_xyz), check_workspace(place_xyz)
        start = self.sim_steps
        reason = self._pick_place(pick, place)
        if reason is not None and reason != EMPTY_GRASP:
            # Leave a clean state for the next action: let go and rise where the tool is.
            self._arm().set_gripper(closed=False)
            self._move(_at(self.tool_position(), HOVER_Z), "fast", COARSE)
        return ActionResult(ok=reason is None, reason=reason or "ok", steps=self.sim_steps - start)

    def _pick_place(self, pick: np.ndarray, place: np.ndarray) -> str | None:
        robot = self._arm()
        if (reason := self._move(_at(pick, HOVER_Z), "fast", COARSE)) is not None:
            return reason
        if (reason := self._descend(_at(pick, max(float(pick[2]), MIN_GRASP_Z)))) is not None:
            return reason
        robot.set_gripper(closed=True)
        held = robot.held_body()
        if robot.finger_gap() < self.params.empty_gap or held is None:
            robot.set_gripper(closed=False)
            self._move(_at(pick, HOVER_Z), "fast", COARSE)
            return EMPTY_GRASP
        for target in (_at(pick, HOVER_Z), _at(place, HOVER_Z)):
            if (reason := self._move(target, "fast", COARSE)) is not None:
                return reason
        if robot.held_body() != held:
            robot.set_gripper(closed=False)
            return "object slipped from the gripper while moving"
        low = _at(place, max(float(place[2]) - PLACE_OVERSHOOT, MIN_GRASP_Z))
        self._descend(low, stop_when=lambda: self._touches_other(held), approach_z=place[2])
        robot.set_gripper(closed=False)
        # Retreat to within 4 mm of hover height: the top camera's near plane clips the arm.
        return self._move(_at(place, HOVER_Z), "fast", APPROACH)

    def _descend(self, target: np.ndarray, *, stop_when: Callable[[], bool] | None = None,
                 approach_z: float | None = None) -> str | None:
        """Come down fast to just above `approach_z` (default: the target), then slowly.

        Joint-space moves bow a few mm off the vertical; keeping the slow, contact-checked
        last stretch short keeps it straight above the target.
        """
        z = float(target[2] if approach_z is None else approach_z) + APPROACH_GAP
        if z < HOVER_Z:
            reason = self._move(_at(target, z), "fast", APPROACH, stop_when)
            if reason is not None or (stop_when is not None and stop_when()):
                return reason
        return self._move(target, "slow", FINE, stop_when)

    def _move(self, target: np.ndarray, speed: Literal["fast", "slow"], tolerance: float,
              stop_when: Callable[[], bool] | None = None) -> str | None:
        """Move the TCP to `target` (within `tolerance` m); None on success, else why not."""
        robot = self._arm()
        solution = kin.solve_ik(target)
        if not solution.ok():
            return (f"no arm pose reaches {_fmt(target)} "
                    f"(IK residual {solution.position_error * 1000:.1f} mm)")
        motion: Motion = robot.move_joints(
            solution.q, tool_distance=float(np.linalg.norm(target - robot.tcp_position())),
            fast=speed == "fast", tolerance=tolerance, stop_when=stop_when,
        )
        if motion.reached or motion.stopped:
            return None
        return f"arm did not reach {_fmt(target)} within {motion.steps} steps"

    def _touches_other(self, held: int) -> bool:
        robot = self._arm().body
        contacts = pb.getContactPoints(bodyA=held, physicsClientId=self.client)
        return any(c[2] != robot for c in contacts)

    # --- pictures ----------------------------------------------------------------------
    def render(self, camera: Camera = "top") -> np.ndarray:
        return render(self.client, camera, self.image_size)

    def start_recording(self, every_n_steps: int = 24, camera: Camera = "front") -> None:
        """Grab a frame from `camera` every `every_n_steps` time steps of simulated time
        (counted in `physics.timestep`, whatever step a fast move takes; rendering never
        steps)."""
        if every_n_steps < 1:
            raise ValueError("every_n_steps must be at least 1")
        self._stepper.start_frames(every_n_steps, lambda: self.render(camera))

    def stop_recording(self) -> list[np.ndarray]:
        frames = self._stepper.frames
        self._stepper.start_frames(0, None)
        return frames

    # --- helpers -----------------------------------------------------------------------
    def _arm(self) -> Robot:
        if self._robot is None:
            raise SceneError("the env has no scene yet: call reset(scene) first")
        return self._robot

    def _body(self, name: str) -> int:
        if name not in self._bodies:
            raise UnknownObjectError(
                f"no object named {name!r}; the scene has: {', '.join(self._bodies) or 'nothing'}"
            )
        return self._bodies[name]


def check_workspace(xyz: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """`xyz` as a float array, or WorkspaceError naming the bounds it breaks."""
    point = np.asarray(xyz, dtype=float).reshape(-1)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise WorkspaceError(f"a target must be three finite numbers (x, y, z), got {xyz!r}")
    for value, (low, high), axis in zip(point, (WORKSPACE_X, WORKSPACE_Y, TOOL_Z), "xyz",
                                        strict=True):
        if not low <= value <= high:
            raise WorkspaceError(
                f"target {_fmt(point)} is outside the workspace: {axis} must be in "
                f"[{low}, {high}] (x in {list(WORKSPACE_X)}, y in {list(WORKSPACE_Y)}, "
                f"z in {list(TOOL_Z)} m)"
            )
    return point


def validate_scene(scene: SceneSpec) -> None:
    """Raise `SceneError` for duplicate names, unknown kinds or colours, objects off the
    workspace or overlapping: what `reset` refuses."""
    names = [o.name for o in scene.objects]
    if len(set(names)) != len(names):
        raise SceneError(f"object names must be unique, got {names}")
    radius = {"block": BLOCK_SIZE * 0.75, "bowl": BOWL_DIAMETER / 2}
    for i, obj in enumerate(scene.objects):
        if obj.kind not in radius:
            raise SceneError(f"{obj.name!r}: kind must be 'block' or 'bowl', got {obj.kind!r}")
        if obj.color not in COLORS:
            raise SceneError(f"{obj.name!r}: unknown colour {obj.color!r}; known: "
                             f"{', '.join(COLORS)}")
        if not (WORKSPACE_X[0] <= obj.x <= WORKSPACE_X[1]
                and WORKSPACE_Y[0] <= obj.y <= WORKSPACE_Y[1]):
            raise SceneError(f"{obj.name!r} at ({obj.x:.3f}, {obj.y:.3f}) is off the workspace "
                             f"x in {list(WORKSPACE_X)}, y in {list(WORKSPACE_Y)}")
        for other in scene.objects[:i]:
            gap = float(np.hypot(obj.x - other.x, obj.y - other.y))
            if gap < radius[obj.kind] + radius[other.kind]:
                raise SceneError(f"{obj.name!r} and {other.name!r} overlap "
                                 f"({gap:.3f} m apart)")


def _at(point: np.ndarray, z: float) -> np.ndarray:
    return np.array([point[0], point[1], z])


def _fmt(point: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in point) + ")"
