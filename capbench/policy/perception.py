"""Where the robot API's objects come from: the seam between the API and what it perceives.

`RobotAPI` asks an `ObjectSource` for the objects it may name and for each one's place and
bounds; it never reads the simulator's objects itself. `GroundTruth` answers from the
simulator (CaP's simulated setting, and the default); `CameraView` answers from the top
camera's RGB-D image through `capbench.sim.perception`'s detector, so objects it misses
are missing and positions carry its error (docs/perception.md). A source that changes
what the API sees, such as noise on positions, wraps another source.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from capbench.core.scene import (
    BLOCK_SIZE,
    WORKSPACE_X,
    WORKSPACE_Y,
    ObjectKind,
    Perception,
    SceneSpec,
)
from capbench.results.record import PerceptionRecord
from capbench.sim import TabletopEnv
from capbench.sim.perception import Detection, look, score


@dataclass(frozen=True)
class Seen:
    """One object as the robot perceives it: a block's centre or a bowl's base, and its
    axis-aligned bounds, in metres."""

    kind: ObjectKind
    color: str
    position: np.ndarray
    low: np.ndarray
    high: np.ndarray


class ObjectSource(Protocol):
    """What the robot API knows of the objects on the table."""

    def kinds(self) -> dict[str, ObjectKind]:
        """The objects the API may name now, in order, with their kinds."""
        ...

    def seen(self, name: str) -> Seen:
        """`name` (one of `kinds()`) as perceived now."""
        ...

    def visible(self, name: str) -> bool:
        """Whether `name` (one of `kinds()`) is on the table now."""
        ...

    def report(self) -> PerceptionRecord | None:
        """What the episode's record keeps of this source (None: nothing to say)."""
        ...


class GroundTruth:
    """The simulator's own objects: names from the scene at once (a prompt needs no reset
    to finish), places from the simulator once it holds the scene."""

    def __init__(self, env: Callable[[], TabletopEnv], scene: SceneSpec) -> None:
        self._env = env
        self._kinds: dict[str, ObjectKind] = {o.name: o.kind for o in scene.objects}
        self._colors = {o.name: o.color for o in scene.objects}

    def kinds(self) -> dict[str, ObjectKind]:
        return dict(self._kinds)

    def seen(self, name: str) -> Seen:
        env = self._env()
        low, high = env.object_aabb(name)
        return Seen(kind=self._kinds[name], color=self._colors[name],
                    position=np.array(env.state().pose(name).position), low=low, high=high)

    def visible(self, name: str) -> bool:
        x, y, z = self._env().state().pose(name).position
        on_table = WORKSPACE_X[0] <= x <= WORKSPACE_X[1] and WORKSPACE_Y[0] <= y <= WORKSPACE_Y[1]
        return on_table and z > -BLOCK_SIZE

    def report(self) -> PerceptionRecord | None:
        return None


class CameraView:
    """Objects as the top camera's detector finds them, read again whenever the scene has
    changed since the last look (the cache key is the simulator's state and the arm's
    position, so queries between two actions cost one render)."""

    def __init__(self, env: Callable[[], TabletopEnv]) -> None:
        self._env = env
        self._key: tuple[float, ...] | None = None
        self._found: dict[str, Detection] = {}
        self._record = PerceptionRecord()

    def kinds(self) -> dict[str, ObjectKind]:
        return {name: d.kind for name, d in self._look().items()}

    def seen(self, name: str) -> Seen:
        found = self._look()[name]
        return Seen(kind=found.kind, color=found.color, position=np.array(found.position),
                    low=np.array(found.low), high=np.array(found.high))

    def visible(self, name: str) -> bool:
        return name in self._look()

    def report(self) -> PerceptionRecord:
        return self._record.model_copy(deep=True)

    def _look(self) -> dict[str, Detection]:
        env = self._env()
        self._record.queries += 1
        state = env.state()
        key = tuple(v for pose in state.objects for v in (*pose.position, *pose.orientation))
        key += tuple(env.tool_position())
        if key != self._key:
            start = time.thread_time()
            detections = look(env.client)
            self._found = {d.name: d for d in detections}
            self._key = key
            record = self._record
            scores = score(detections, state)
            if record.frames == 0:
                record.first_view = scores
            record.every_view = {kind: record.every_view[kind].plus(s)
                                 if kind in record.every_view else s
                                 for kind, s in scores.items()}
            record.frames += 1
            record.cpu_s += time.thread_time() - start
        return self._found


def object_source(perception: Perception, env: Callable[[], TabletopEnv],
                  scene: SceneSpec) -> ObjectSource:
    """The source a config's `perception` names, over the env `env()` returns once it
    holds `scene`."""
    if perception == "camera":
        return CameraView(env)
    return GroundTruth(env, scene)
