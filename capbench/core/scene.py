"""The tabletop's vocabulary: workspace geometry, colours, and scene/state value types.

Shared by the simulator (which builds and reads scenes) and the task suite (which samples
scenes and judges final states). Pure data, no PyBullet: anything may import it.
Facts are CaP's demo conventions (docs/tasks.md, docs/sim.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

# Table workspace (metres, robot base at the origin). left = -x, right = +x, top = +y.
WORKSPACE_X = (-0.3, 0.3)
WORKSPACE_Y = (-0.8, -0.2)
# Objects spawn inside this box.
SPAWN_X = (-0.2, 0.2)
SPAWN_Y = (-0.7, -0.3)
SPAWN_MIN_SEPARATION = 0.15
# denormalize_xy maps [0, 1]^2 onto this square.
NORMALIZED_X = (-0.25, 0.25)
NORMALIZED_Y = (-0.75, -0.25)

BLOCK_SIZE = 0.04
BOWL_DIAMETER = 0.14

COLORS: dict[str, tuple[int, int, int]] = {
    "blue": (78, 121, 167),
    "red": (255, 87, 89),
    "green": (89, 169, 79),
    "orange": (242, 142, 43),
    "yellow": (237, 201, 72),
    "purple": (176, 122, 161),
    "pink": (255, 157, 167),
    "cyan": (118, 183, 178),
    "brown": (156, 117, 95),
    "gray": (186, 176, 172),
}

CORNERS: dict[str, tuple[float, float]] = {
    "top left corner": (-0.25, -0.25),
    "top right corner": (0.25, -0.25),
    "bottom left corner": (-0.25, -0.75),
    "bottom right corner": (0.25, -0.75),
}
SIDES: dict[str, tuple[float, float]] = {
    "top side": (0.0, -0.25),
    "bottom side": (0.0, -0.75),
    "left side": (-0.25, -0.5),
    "right side": (0.25, -0.5),
}
MIDDLE = (0.0, -0.5)

ObjectKind = Literal["block", "bowl"]
# Where the robot API's objects come from: the simulator, or the top camera's detector
# (docs/perception.md).
Perception = Literal["ground_truth", "camera"]


@dataclass(frozen=True)
class ObjectSpec:
    """One object of a scene as sampled: `name` is "<colour> <kind>", e.g. "red block"."""

    name: str
    kind: ObjectKind
    color: str
    x: float
    y: float

    @property
    def rgb(self) -> tuple[int, int, int]:
        return COLORS[self.color]


@dataclass(frozen=True)
class SceneSpec:
    """Everything needed to build a scene: the objects, in spawn order."""

    objects: tuple[ObjectSpec, ...]

    def names(self, kind: ObjectKind | None = None) -> list[str]:
        return [o.name for o in self.objects if kind is None or o.kind == kind]


@dataclass(frozen=True)
class ObjectPose:
    """Where an object is: position (x, y, z) and orientation quaternion (x, y, z, w).

    A block's position is its centre (z = 0.02 resting on the table); a bowl's is the
    centre of its base (z = 0 on the table).
    """

    name: str
    kind: ObjectKind
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]


@dataclass(frozen=True)
class SceneState:
    """A snapshot of every object's pose; what checkers judge."""

    objects: tuple[ObjectPose, ...]

    def pose(self, name: str) -> ObjectPose:
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise KeyError(name)

    def names(self, kind: ObjectKind | None = None) -> list[str]:
        return [o.name for o in self.objects if kind is None or o.kind == kind]
