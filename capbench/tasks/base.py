"""The task contract: episodes, check results and the `Template` protocol.

A template is one instruction pattern (CaP Table VI row). It samples a scene, an
instruction and the ground-truth goal from an episode's own `np.random.Generator`,
judges a final state against that goal, recovers attributes from instruction text, and
writes the oracle program that solves it through the robot API. `TemplateBase` holds
what every template shares, so each template file only says what is particular to it.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal, Protocol

import numpy as np

from capbench.core.errors import SceneError
from capbench.core.scene import ObjectPose, SceneSpec, SceneState
from capbench.tasks import tolerances as tol
from capbench.tasks.grading import FailureKind, Movement, classify_state
from capbench.tasks.scenes import Layout, arrange, spawn_points
from capbench.tasks.vocab import (
    ALL_COLORS,
    DIRECTION_VECTORS,
    DISTANCES,
    LINES,
    MAGNITUDES,
    NTH_INDEX,
    PLACE_POSITIONS,
    Vocabulary,
)

SlotKind = Literal[
    "block", "bowl", "target", "place", "direction", "distance", "magnitude", "nth", "line"
]

_BLOCKS = tuple(f"{c} block" for c in ALL_COLORS)
_BOWLS = tuple(f"{c} bowl" for c in ALL_COLORS)
# Every value a slot may hold in any split: what `parse` accepts.
SLOT_VALUES: dict[SlotKind, tuple[str, ...]] = {
    "block": _BLOCKS,
    "bowl": _BOWLS,
    "target": _BLOCKS + _BOWLS,
    "place": tuple(PLACE_POSITIONS),
    "direction": tuple(DIRECTION_VECTORS),
    "distance": DISTANCES,
    "magnitude": MAGNITUDES,
    "nth": tuple(NTH_INDEX),
    "line": LINES,
}


@dataclass(frozen=True)
class Episode:
    """One benchmark item: the same (suite seed, split, template, index) always gives this."""

    id: str
    suite: str
    split: str
    template: str
    index: int
    seed: int
    instruction: str
    attributes: Mapping[str, str]
    scene: SceneSpec
    goal: Any
    # The σ (metres, per axis) of the Gaussian noise on every position the robot API
    # reports in this episode: 0 but on the perception-noise suites (docs/suites.md).
    perception_noise_m: float = 0.0


@dataclass(frozen=True)
class CheckResult:
    """The checker's verdict on a final state.

    `success` is strict: the goal holds (`lenient`) and nothing is in `disturbed` (objects
    the instruction did not ask to move that moved anyway). `kind` says why a
    non-success failed, and is None for a success.
    """

    success: bool
    lenient: bool
    reason: str
    disturbed: tuple[str, ...] = ()
    kind: FailureKind | None = None


@dataclass(frozen=True)
class Sample:
    """What a template samples for one episode."""

    instruction: str
    attributes: Mapping[str, str]
    scene: SceneSpec
    goal: Any


class Template(Protocol):
    """One instruction pattern with its sampler, checker and oracle."""

    id: str
    text: str
    seen_instruction: bool
    slots: Mapping[str, SlotKind]

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout: ...

    def sample(self, rng: np.random.Generator, vocab: Vocabulary) -> Sample: ...

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample | None: ...

    def judge(self, goal: Any, final: SceneState) -> tuple[bool, str]: ...

    def targets(self, goal: Any, final: SceneState) -> dict[str, np.ndarray | None]: ...

    def check(self, episode: Episode, final: SceneState) -> CheckResult: ...

    def parse(self, instruction: str) -> dict[str, str] | None: ...

    def program(self, attributes: Mapping[str, str]) -> str: ...

    def movers(self, goal: Any) -> tuple[str, ...]: ...


class TemplateBase(ABC):
    """Shared machinery: bounded resampling, text parsing, strict grading and failure kinds.

    A template says what it asks (`judge`), which objects may move (`movers`), and, where
    it can, where each should end (`targets`) and its separate goals (`subgoals`);
    `check` turns that into a strict verdict, a lenient one and a failure kind.
    """

    id: str
    text: str
    seen_instruction: bool
    slots: Mapping[str, SlotKind]

    @abstractmethod
    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        """What the scene holds and what the instruction says, before any position is drawn."""

    @abstractmethod
    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample | None:
        """The episode on one draw of positions; None when the instruction would be ambiguous
        there (or the scene breaks the template's guarantees)."""

    @abstractmethod
    def judge(self, goal: Any, final: SceneState) -> tuple[bool, str]:
        """Whether `final` achieves `goal`, and a short human-readable reason."""

    @abstractmethod
    def movers(self, goal: Any) -> tuple[str, ...]:
        """The objects the instruction asks to move: all others must stay put."""

    def targets(self, goal: Any, final: SceneState) -> dict[str, np.ndarray | None]:
        """Where each mover should end (xy); None where only a shape is asked (a tower, a line)."""
        return dict.fromkeys(self.movers(goal))

    def subgoals(self, goal: Any, final: SceneState) -> tuple[bool, ...]:
        """Whether each separate goal of the instruction holds; one for a single goal.

        Multi-goal templates override it, so that "partly done" can be told apart.
        """
        return (self.judge(goal, final)[0],)

    @abstractmethod
    def program(self, attributes: Mapping[str, str]) -> str:
        """The oracle: CaP-style code through the robot API that carries out the instruction."""

    def sample(self, rng: np.random.Generator, vocab: Vocabulary) -> Sample:
        """The layout once, then positions until the instruction is unambiguous.

        Only positions are redrawn, never the layout: a rejection can no more shrink a
        scene than change its instruction (docs/tasks.md, "Scene sizes"). A draw whose goal
        already holds in the spawned scene is rejected too: the robot must have something
        to do. The cap turns a template whose constraints cannot be met into an error.
        """
        layout = self.layout(rng, vocab)
        n = len(layout.blocks) + len(layout.bowls)
        for _ in range(0, tol.MAX_SAMPLE_ATTEMPTS, tol.ARRANGEMENTS_PER_SPAWN):
            points = spawn_points(rng, n, layout.keep_clear)
            if points is None:
                continue
            # Every object obeys the same spawn rule, so each arrangement of the points over
            # the objects is a draw of positions as likely as the first, at no spawn cost.
            for order in (rng.permutation(n) for _ in range(tol.ARRANGEMENTS_PER_SPAWN)):
                scene = arrange([points[int(i)] for i in order], layout.blocks, layout.bowls)
                sample = self.resolve(layout, scene)
                if sample is not None and not self.judge(sample.goal,
                                                         resting_state(sample.scene))[0]:
                    return sample
        raise SceneError(
            f"template {self.id!r} found no unambiguous placement of {len(layout.blocks)} "
            f"blocks and {len(layout.bowls)} bowls in {tol.MAX_SAMPLE_ATTEMPTS} position draws; "
            "its sampling constraints are too tight"
        )

    def instruction(self, attributes: Mapping[str, str]) -> str:
        return self.text.format(**attributes)

    @cached_property
    def _pattern(self) -> re.Pattern[str]:
        return frame_pattern(self.text)

    def parse(self, instruction: str) -> dict[str, str] | None:
        """The attributes of an instruction in this template's words, or None if it is not one."""
        return parse_frame(self._pattern, self.slots, instruction)

    def check(self, episode: Episode, final: SceneState) -> CheckResult:
        movers = self.movers(episode.goal)
        movement = Movement.between(episode.scene, final)
        disturbed = movement.disturbed(movers)
        names = set(final.names())
        missing = [o.name for o in episode.scene.objects if o.name not in names]
        if missing:
            kind: FailureKind = "wrong_place" if set(missing) & set(movers) else "wrong_object"
            return CheckResult(False, False, f"final state lacks {', '.join(missing)}",
                               disturbed, kind)
        goal_met, reason = self.judge(episode.goal, final)
        failure = classify_state(
            goal_met=goal_met, subgoals=self.subgoals(episode.goal, final), movers=movers,
            movement=movement, targets=self.targets(episode.goal, final), final=final,
        )
        if goal_met and disturbed:
            reason += (f"; but {', '.join(disturbed)} moved more than {tol.DISTURBED_XY} m, "
                       "which the instruction did not ask for")
        return CheckResult(goal_met and not disturbed, goal_met, reason, disturbed, failure)


def frame_regex(frame: str) -> str:
    """The regex of an instruction frame ("Put the blocks in the {bowl}"): its words as
    written, each slot a lazy group."""
    parts = re.split(r"\{(\w+)\}", frame)
    return "".join(
        re.escape(part) if i % 2 == 0 else f"(?P<{part}>.+?)" for i, part in enumerate(parts)
    )


def frame_pattern(frame: str) -> re.Pattern[str]:
    """A whole instruction in a frame's words (any case), with an optional full stop."""
    return re.compile(rf"\s*{frame_regex(frame)}\s*\.?\s*", re.IGNORECASE)


def parse_frame(pattern: re.Pattern[str], slots: Mapping[str, SlotKind],
                instruction: str) -> dict[str, str] | None:
    """The attributes of `instruction` read with a frame's pattern, or None unless it fits
    and every slot holds a value that slot may hold."""
    match = pattern.fullmatch(instruction)
    if match is None:
        return None
    attributes = {slot: value.strip().lower() for slot, value in match.groupdict().items()}
    for slot, value in attributes.items():
        if value not in SLOT_VALUES[slots[slot]]:
            return None
    return attributes


def resting_state(scene: SceneSpec) -> SceneState:
    """The scene as spawned and settled: blocks on the table, bowls on it, all upright."""
    return SceneState(
        objects=tuple(
            ObjectPose(
                o.name, o.kind, (o.x, o.y, tol.BLOCK_REST_Z if o.kind == "block" else 0.0),
                (0.0, 0.0, 0.0, 1.0),
            )
            for o in scene.objects
        )
    )
