"""The robot API that model-written code sees: CaP's names and conventions.

Keeping CaP's names (`get_obj_pos` returns xy, `put_first_on_second` takes names or
points, corners ordered TL, TR, BL, BR) lets CaP-style prompts transfer unchanged.
Mistakes the code can act on raise narrow `CapbenchError`s (unknown name, target off
the table, action budget); a grasp that fails physically does not raise: it is logged
in `action_log`, and the task checker judges the final state. Every object name, place
and bound comes from the API's `ObjectSource` (`policy/perception.py`): the simulator's
truth, or the camera's detector, whose misses and errors the code then lives with.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from capbench.core.errors import ActionBudgetError, UnknownObjectError, WorkspaceError
from capbench.core.scene import (
    BLOCK_SIZE,
    COLORS,
    CORNERS,
    NORMALIZED_X,
    NORMALIZED_Y,
    SIDES,
    Perception,
    SceneSpec,
)
from capbench.policy.perception import ObjectSource, object_source
from capbench.results.observe import TraceLog
from capbench.results.record import TraceEvent
from capbench.sim import ActionResult, TabletopEnv
from capbench.sim.camera import top_view_png
from capbench.sim.env import BOWL_FLOOR, check_workspace
from capbench.tasks.suites import PerceptionNoise

ACTION_BUDGET = 20  # robot actions per episode, the one definition
# What `say` keeps of one episode, in UTF-8 bytes, so that a record can always be written.
MAX_SAY_BYTES = 64 * 1024
_SAY_CUT = "[say output truncated]"
# Corners and sides in CaP's order, from normalized coordinates.
_CORNER_ORDER = (("top left corner", (0, 1)), ("top right corner", (1, 1)),
                 ("bottom left corner", (0, 0)), ("bottom right corner", (1, 0)))
_SIDE_ORDER = (("top side", (0.5, 1)), ("right side", (1, 0.5)),
               ("bottom side", (0.5, 0)), ("left side", (0, 0.5)))

Point = Sequence[float] | np.ndarray


class RobotAPI:
    """CaP's perception and action primitives over one `TabletopEnv` episode.

    `settled`, when given, blocks until the env has been reset to `scene` (the runner
    resets it while the first model call is out): every use of the simulator waits on it,
    while under ground truth the names and colours come from `scene` at once. `perception`
    picks the object source; under `camera` the names too wait for the reset and a look.

    `noise` (the perception-noise suites) shifts every position the code can read, in
    `get_obj_pos` and `get_bbox`, by the object's seeded offset; actions on an object by
    name still find it where the object source sees it, as the robot's own grasp would
    (docs/suites.md).
    """

    def __init__(self, env: TabletopEnv, *, action_budget: int = ACTION_BUDGET,
                 scene: SceneSpec | None = None,
                 settled: Callable[[], object] | None = None,
                 perception: Perception = "ground_truth",
                 noise: PerceptionNoise | None = None) -> None:
        self._env = env
        self._settled = settled
        self._noise = noise
        self.action_budget = action_budget
        self.actions = 0
        self.said: list[str] = []
        self.action_log: list[ActionResult] = []
        self.trace: list[TraceEvent] = TraceLog()
        self.objects: ObjectSource = object_source(perception, lambda: self.env,
                                                   scene or env.scene)
        # The noise's per-object stream is the object's place in the scene as sampled.
        self._scene_names = tuple((scene or env.scene).names())

    @property
    def env(self) -> TabletopEnv:
        """The simulator, once it holds this episode's scene."""
        if self._settled is not None:
            self._settled()
        return self._env

    def namespace(self) -> dict[str, Any]:
        """The names generated code may use."""
        functions = (
            self.get_obj_names, self.get_obj_pos, self.is_obj_visible, self.get_bbox,
            self.get_color, self.denormalize_xy, self.get_corner_positions,
            self.get_side_positions, self.get_corner_name, self.get_side_name,
            self.put_first_on_second, self.get_robot_pos, self.goto_pos, self.say,
        )
        names: dict[str, Any] = {f.__name__: f for f in functions}
        names["np"] = np
        return names

    def top_view_png(self, size: int) -> bytes:
        """The table from the top camera, as PNG bytes, once the scene has settled: what
        `observation: image` shows the model. Not in `namespace`: model code cannot
        render."""
        return top_view_png(self.env.client, size)

    # --- perception --------------------------------------------------------------------
    def get_obj_names(self) -> list[str]:
        return list(self.objects.kinds())

    def get_obj_pos(self, name: str) -> np.ndarray:
        """The object's current (x, y) in metres, as perceived."""
        key = self._resolve(name)
        return self.objects.seen(key).position[:2] + self._offset(key)

    def is_obj_visible(self, name: str) -> bool:
        """True if the object is in the scene and still on the table."""
        key = _normalize(name) if isinstance(name, str) else None
        return key in self.objects.kinds() and self.objects.visible(key)

    def get_bbox(self, name: str) -> np.ndarray:
        """[xmin, ymin, zmin, xmax, ymax, zmax] of the object now."""
        key = self._resolve(name)
        seen, shift = self.objects.seen(key), np.append(self._offset(key), 0.0)
        return np.concatenate([seen.low + shift, seen.high + shift])

    def get_color(self, name: str) -> tuple[int, int, int]:
        return COLORS[self.objects.seen(self._resolve(name)).color]

    # --- named places --------------------------------------------------------------------
    def denormalize_xy(self, pt: Point) -> np.ndarray:
        """Map [0, 1]^2 onto the square x in [-0.25, 0.25], y in [-0.75, -0.25]."""
        u, v = np.asarray(pt, dtype=float).reshape(-1)[:2]
        return np.array([NORMALIZED_X[0] + u * (NORMALIZED_X[1] - NORMALIZED_X[0]),
                         NORMALIZED_Y[0] + v * (NORMALIZED_Y[1] - NORMALIZED_Y[0])])

    def get_corner_positions(self) -> np.ndarray:
        """(4, 2): top left, top right, bottom left, bottom right."""
        return np.array([self.denormalize_xy(uv) for _, uv in _CORNER_ORDER])

    def get_side_positions(self) -> np.ndarray:
        """(4, 2): top, right, bottom, left."""
        return np.array([self.denormalize_xy(uv) for _, uv in _SIDE_ORDER])

    def get_corner_name(self, pos: Point) -> str:
        return _nearest(pos, CORNERS)

    def get_side_name(self, pos: Point) -> str:
        return _nearest(pos, SIDES)

    # --- actions -----------------------------------------------------------------------
    def put_first_on_second(self, obj: str | Point, target: str | Point) -> None:
        """Pick `obj` (a name or an xy) and put it on `target`.

        A block target: on top of it; a bowl: into it; an xy: on the table (or whatever
        is there) at that point; an xyz: with the grasped point at that height, lowering
        until contact.
        """
        pick = self._pick_point(obj)
        place = self._place_point(target, obj)
        self._spend("put_first_on_second")
        result = self.env.pick_place(pick, place)
        self._log("put_first_on_second", {"pick": pick.tolist(), "place": place.tolist()}, result)

    def get_robot_pos(self) -> np.ndarray:
        return self.env.tool_position()

    def goto_pos(self, xyz: Point) -> None:
        target = check_workspace(xyz)
        self._spend("goto_pos")
        self._log("goto_pos", {"target": target.tolist()}, self.env.move_to(target))

    def say(self, msg: str) -> None:
        """Speak `msg`; past `MAX_SAY_BYTES` in an episode the rest is dropped, marked once."""
        room = MAX_SAY_BYTES - sum(len(m.encode()) for m in self.said)
        if room <= 0:
            return
        text = str(msg)
        if len(text.encode()) > room:
            text = text.encode()[:room].decode(errors="ignore") + _SAY_CUT
        self.said.append(text)
        self.trace.append(TraceEvent(kind="say", name="say", detail={"message": text}))

    # --- helpers -----------------------------------------------------------------------
    def _offset(self, key: str) -> np.ndarray:
        """The perception error on object `key` now: zero without noise; with it, drawn anew
        after each robot action (`PerceptionNoise`)."""
        if self._noise is None:
            return np.zeros(2)
        return self._noise.offset(self._scene_names.index(key), self.actions)

    def _resolve(self, name: str) -> str:
        key = _normalize(name) if isinstance(name, str) else None
        known = self.objects.kinds()
        if key not in known:
            raise UnknownObjectError(
                f"no object named {name!r}; the scene has: {', '.join(known)}"
            )
        return key

    def _spend(self, action: str) -> None:
        if self.actions >= self.action_budget:
            raise ActionBudgetError(
                f"{action}: the episode's budget of {self.action_budget} robot actions is spent"
            )
        self.actions += 1

    def _log(self, action: str, args: dict[str, Any], result: ActionResult) -> None:
        self.action_log.append(result)
        self.trace.append(TraceEvent(kind="action", name=action, detail={
            **args, "ok": result.ok, "reason": result.reason, "steps": result.steps,
        }))

    def _pick_point(self, obj: str | Point) -> np.ndarray:
        if isinstance(obj, str):
            return self.objects.seen(self._resolve(obj)).position.copy()
        x, y = _xy(obj)
        found = self._top_block(x, y, margin=0.0)
        z = found[1] - BLOCK_SIZE / 2 if found else BLOCK_SIZE / 2
        return check_workspace((x, y, z))

    def _place_point(self, target: str | Point, moving: str | Point) -> np.ndarray:
        """Where the grasped point should end: just above what is already at the target,
        so that the slow, straight last stretch of the descent is the one that meets it."""
        if isinstance(target, str):
            seen = self.objects.seen(self._resolve(target))
            x, y, z = seen.position
            base = z + BOWL_FLOOR if seen.kind == "bowl" else float(seen.high[2])
        else:
            point = np.asarray(target, dtype=float).reshape(-1)
            if point.shape == (3,):
                return check_workspace(point)
            (x, y), base = _xy(point), 0.0
        if isinstance(moving, str):
            held = self._resolve(moving)
        else:
            below = self._top_block(*_xy(moving), margin=0.0)
            held = below[0] if below else None
        found = self._top_block(x, y, margin=BLOCK_SIZE / 2, exclude=held)
        support = max(base, found[1]) if found else base
        return check_workspace((x, y, support + BLOCK_SIZE / 2))

    def _top_block(self, x: float, y: float, *, margin: float,
                   exclude: str | None = None) -> tuple[str, float] | None:
        """The highest block whose footprint, grown by `margin`, covers (x, y): name, top z."""
        best: tuple[str, float] | None = None
        for name, kind in self.objects.kinds().items():
            if kind != "block" or name == exclude:
                continue
            seen = self.objects.seen(name)
            low, high = seen.low, seen.high
            inside = (low[0] - margin <= x <= high[0] + margin
                      and low[1] - margin <= y <= high[1] + margin)
            if inside and (best is None or high[2] > best[1]):
                best = (name, float(high[2]))
        return best


def _normalize(name: str) -> str:
    """CaP's lenient names: 'the red_block ' -> 'red block'."""
    key = " ".join(name.replace("_", " ").strip().lower().split())
    return key[4:] if key.startswith("the ") else key


def _xy(point: Point) -> tuple[float, float]:
    values = np.asarray(point, dtype=float).reshape(-1)
    if values.shape[0] not in (2, 3):
        raise WorkspaceError(f"a position must be (x, y) or (x, y, z) in metres, got {point!r}")
    return float(values[0]), float(values[1])


def _nearest(pos: Point, places: dict[str, tuple[float, float]]) -> str:
    x, y = np.asarray(pos, dtype=float).reshape(-1)[:2]
    return min(places, key=lambda n: (places[n][0] - x) ** 2 + (places[n][1] - y) ** 2)
