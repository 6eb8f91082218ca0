"""Shared helpers for task tests: hand-built final states and a physics-free robot API.

`KinematicAPI` teleports objects where `put_first_on_second` says, stacking blocks that
land on blocks; it lets the oracle programs be proven logically correct without PyBullet.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from capbench.core.scene import (
    BLOCK_SIZE,
    CORNERS,
    NORMALIZED_X,
    NORMALIZED_Y,
    SIDES,
    ObjectPose,
    SceneSpec,
    SceneState,
)
from capbench.tasks import Cell, Episode, build_episode

UPRIGHT = (0.0, 0.0, 0.0, 1.0)


def state_from(scene: SceneSpec, moves: Mapping[str, Sequence[float]] | None = None) -> SceneState:
    """The scene at rest where it spawned, with some objects moved to (x, y[, z])."""
    moves = moves or {}
    poses = []
    for obj in scene.objects:
        rest = BLOCK_SIZE / 2 if obj.kind == "block" else 0.0
        x, y, *z = moves.get(obj.name, (obj.x, obj.y))
        poses.append(ObjectPose(obj.name, obj.kind, (x, y, z[0] if z else rest), UPRIGHT))
    return SceneState(objects=tuple(poses))


class KinematicAPI:
    """CaP's API names over teleported objects: enough to run oracle programs without physics."""

    def __init__(self, scene: SceneSpec) -> None:
        self.kinds = {o.name: o.kind for o in scene.objects}
        self.poses = {
            o.name: np.array([o.x, o.y, BLOCK_SIZE / 2 if o.kind == "block" else 0.0])
            for o in scene.objects
        }
        self.actions = 0

    def state(self) -> SceneState:
        return SceneState(
            objects=tuple(
                ObjectPose(n, self.kinds[n], tuple(float(v) for v in p), UPRIGHT)  # type: ignore[arg-type]
                for n, p in self.poses.items()
            )
        )

    def get_obj_names(self) -> list[str]:
        return list(self.poses)

    def get_obj_pos(self, name: str) -> np.ndarray:
        return self.poses[name][:2].copy()

    def denormalize_xy(self, pt: Sequence[float]) -> np.ndarray:
        return np.array(
            [
                NORMALIZED_X[0] + pt[0] * (NORMALIZED_X[1] - NORMALIZED_X[0]),
                NORMALIZED_Y[0] + pt[1] * (NORMALIZED_Y[1] - NORMALIZED_Y[0]),
            ]
        )

    def get_corner_positions(self) -> np.ndarray:
        return np.array(list(CORNERS.values()))

    def get_side_positions(self) -> np.ndarray:
        order = ("top side", "right side", "bottom side", "left side")
        return np.array([SIDES[s] for s in order])

    def put_first_on_second(self, obj: str, target: Any) -> None:
        self.actions += 1
        where = self.poses[target][:2] if isinstance(target, str) else np.asarray(target)[:2]
        below = [
            n
            for n, p in self.poses.items()
            if n != obj and self.kinds[n] == "block" and np.linalg.norm(p[:2] - where) < 0.03
        ]
        self.poses[obj] = np.array([where[0], where[1], BLOCK_SIZE / 2 + BLOCK_SIZE * len(below)])

    def say(self, msg: str) -> None:
        pass

    def namespace(self) -> dict[str, Any]:
        names = [
            "get_obj_names",
            "get_obj_pos",
            "denormalize_xy",
            "get_corner_positions",
            "get_side_positions",
            "put_first_on_second",
            "say",
        ]
        return {"np": np, **{name: getattr(self, name) for name in names}}


def find_episode(split: str, template: str, accept: Any = None, limit: int = 200) -> Episode:
    """The first episode of a cell (suite seed 0) for which `accept(episode)` holds."""
    for index in range(limit):
        episode = build_episode("test", 0, Cell(split, template), index)
        if accept is None or accept(episode):
            return episode
    raise AssertionError(f"no episode of {split}/{template} satisfies the condition")


def xy_of(episode: Episode, name: str) -> np.ndarray:
    """An object's spawn position in the episode's scene."""
    obj = next(o for o in episode.scene.objects if o.name == name)
    return np.array([obj.x, obj.y])


def run_kinematic(episode: Episode, program: str) -> bool:
    """Whether `program`, run through the sandbox on a `KinematicAPI`, strictly succeeds."""
    from capbench.isolation.check import execute
    from capbench.tasks import get_template

    api = KinematicAPI(episode.scene)
    if execute(program, api.namespace()).status != "completed":
        return False
    return get_template(episode.template).check(episode, api.state()).success
