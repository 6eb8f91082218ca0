"""What a run writes to disk: one `EpisodeRecord` per finished episode, a JSON line each.

Pydantic models with a schema `version`, so reports can read old runs and refuse
incompatible ones. Outcomes are a closed set (docs/architecture.md): the first five are
the policy's doing and count as not successful unless `success`; `llm_error` and
`infra_error` are not the policy's fault, are reported apart and are retryable.

Version 2 made `success` strict (the goal holds and nothing else moved), kept the
goal-only verdict as `lenient`, and added `failure_kind`, `error_type` and `repairs`.
Version 3 added `suite_version` and `physics_version` (capbench/core/versions.py); older
records read as version 1 of both. Version 1 records are upgraded as they are read (see
`EpisodeRecord._upgrade`). `perception` is optional (None: ground truth, as every record
before it), so records with and without it read alike and the version stays 3.

`unchecked` is only for `capbench try` / `chat`: the code ran to its end, but the
instruction is not a suite episode, so no checker judges it; a benchmark run never has it.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field, model_validator

from capbench.core.scene import ObjectPose, ObjectSpec, SceneSpec, SceneState
from capbench.core.versions import LEGACY_VERSION, PHYSICS_VERSION, SUITE_VERSION
from capbench.tasks.grading import POLICY_STATUS_KINDS, FailureKind, error_type_of

RECORD_VERSION = 3
# Versions this capbench reads: older ones are upgraded on read.
READABLE_VERSIONS: frozenset[int] = frozenset({1, 2, 3})

Outcome = Literal[
    "success", "failure", "code_error", "rejected", "timeout", "llm_error", "infra_error",
    "unchecked",
]
# The outcomes of a benchmark run (`unchecked` is interactive only).
OUTCOMES: tuple[Outcome, ...] = (
    "success", "failure", "code_error", "rejected", "timeout", "llm_error", "infra_error"
)
RETRYABLE_OUTCOMES: frozenset[str] = frozenset({"llm_error", "infra_error"})
# The failure kind of an llm_error/infra_error that no run stop cut off.
_STOP_KINDS: dict[str, FailureKind] = {"llm_error": "provider", "infra_error": "infra"}
# No attempt of the policy, so out of a report's n: the retryable outcomes, and `unchecked`
# (no checker judged it: neither a success nor a failure).
NOT_ATTEMPTS: frozenset[str] = RETRYABLE_OUTCOMES | {"unchecked"}

TraceKind = Literal["llm_call", "handoff", "code", "sandbox_error", "action", "say", "note"]


class ObjectRecord(BaseModel):
    """An object of the initial scene."""

    name: str
    kind: Literal["block", "bowl"]
    color: str
    x: float
    y: float

    @classmethod
    def from_spec(cls, spec: ObjectSpec) -> ObjectRecord:
        return cls(name=spec.name, kind=spec.kind, color=spec.color, x=spec.x, y=spec.y)

    def to_spec(self) -> ObjectSpec:
        return ObjectSpec(name=self.name, kind=self.kind, color=self.color, x=self.x, y=self.y)


class PoseRecord(BaseModel):
    """An object's pose in the final state."""

    name: str
    kind: Literal["block", "bowl"]
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]

    @classmethod
    def from_pose(cls, pose: ObjectPose) -> PoseRecord:
        return cls(name=pose.name, kind=pose.kind, position=pose.position,
                   orientation=pose.orientation)

    def to_pose(self) -> ObjectPose:
        return ObjectPose(name=self.name, kind=self.kind, position=self.position,
                          orientation=self.orientation)


class TraceEvent(BaseModel):
    """One step of a strategy's work: an LLM call, a handoff, code, an error, an action."""

    kind: TraceKind
    name: str = Field(description="Who acted: the LMP or agent name, or the API function.")
    detail: dict[str, Any] = Field(default_factory=dict)


class Usage(BaseModel):
    """LLM usage summed over an episode's calls."""

    calls: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float | None = Field(
        default=0.0, description="Sum of call costs; None when any call's cost is unknown."
    )
    replayed_calls: int = Field(default=0, description="Calls answered from a cassette.")
    latency_s: float = 0.0


class Timings(BaseModel):
    """Wall seconds spent in the episode, split by where."""

    total_s: float = 0.0
    llm_s: float = 0.0
    sim_s: float = 0.0


class KindScore(BaseModel):
    """The camera's detector on one kind of object in one view, against the truth."""

    objects: int = Field(default=0, description="Objects of the kind in the scene.")
    missed: int = Field(default=0, description="Objects not found within 5 cm of where they "
                        "are (sim/perception.py MATCH_RADIUS).")
    false_detections: int = Field(default=0, description="Detections of the kind that found "
                                  "no object of their name there.")
    errors_mm: list[float] = Field(default_factory=list, description="xy error of each object "
                                   "found, mm.")

    def plus(self, other: KindScore) -> KindScore:
        """Both views' figures together."""
        return KindScore(objects=self.objects + other.objects, missed=self.missed + other.missed,
                         false_detections=self.false_detections + other.false_detections,
                         errors_mm=self.errors_mm + other.errors_mm)


class PerceptionRecord(BaseModel):
    """Where an episode's robot API got objects from, when not the simulator's truth."""

    source: Literal["camera"] = "camera"
    frames: int = Field(default=0, description="Top views rendered and read (one per scene "
                        "state the API was asked about).")
    queries: int = Field(default=0, description="Times the robot API asked what it sees; "
                         "`frames` of them needed a new view.")
    cpu_s: float = Field(default=0.0, description="CPU seconds spent rendering and detecting.")
    first_view: dict[str, KindScore] = Field(
        default_factory=dict, description="The detector on the episode's first view (the "
        "scene as it starts), per kind; empty when the API was never asked.")
    every_view: dict[str, KindScore] = Field(
        default_factory=dict, description="The detector on every view of the episode, summed "
        "per kind: later views hold stacks and blocks in bowls (a block under another counts "
        "as missed).")


class EpisodeRecord(BaseModel):
    """One finished episode, as appended to `episodes.jsonl`."""

    version: int = RECORD_VERSION
    id: str = Field(description="'<split>/<template>/<index>', unique within a run.")
    suite: str
    split: str
    template: str
    index: int
    seed: int = Field(description="The episode's own seed, derived from the suite seed.")
    suite_version: int = Field(
        default=SUITE_VERSION, description="The task suite's version (capbench/core/versions.py).")
    physics_version: int = Field(
        default=PHYSICS_VERSION, description="The physics' version (capbench/core/versions.py).")
    instruction: str
    scene: list[ObjectRecord]
    strategy: str
    model: str = Field(description="The model string the strategy used ('scripted/...'), or the "
                       "strategy's name when it asks no model ('oracle', 'random', 'shallow').")
    outcome: Outcome
    success: bool = Field(
        description="Strict: the goal holds and no object the instruction did not ask to move "
        "was displaced (outcome 'success').")
    lenient: bool = Field(
        default=False, description="Goal only, ignoring collateral moves (closest to CaP's check).")
    failure_kind: FailureKind | None = Field(
        default=None, description="Why a non-success failed (for llm_error/infra_error: "
        "provider, infra, or the run stop that cut it off: budget, circuit_breaker, "
        "interrupted); None for a success and for version-1 failures that cannot be told "
        "apart.")
    error_type: str | None = Field(
        default=None, description="The exception class of a code_error, e.g. 'NameError'.")
    repairs: int = Field(
        default=0, ge=0, description="Times the policy re-wrote its code after an error.")
    reason: str = Field(description="Why the checker (or the sandbox, or the runner) decided.")
    disturbed: list[str] = Field(
        default_factory=list, description="Objects not asked to move that moved more than the "
        "disturbance tolerance (tasks/tolerances.py DISTURBED_XY)."
    )
    start_state: list[PoseRecord] | None = Field(
        default=None, description="Poses when the episode began, when that was not a fresh "
        "reset of `scene` (a later instruction of a `capbench chat` session).")
    final_state: list[PoseRecord] | None = None
    code: str | None = Field(default=None, description="The final code the policy ran.")
    trace: list[TraceEvent] = Field(default_factory=list)
    usage: Usage = Field(default_factory=Usage)
    timings: Timings = Field(default_factory=Timings)
    sim_steps: int = 0
    actions: int = Field(default=0, description="Robot actions (pick-and-place, goto) taken.")
    worker: str | None = None
    perception: PerceptionRecord | None = Field(
        default=None, description="Camera perception's figures; None under ground truth.")

    @model_validator(mode="before")
    @classmethod
    def _upgrade(cls, data: Any) -> Any:
        """Read an older record as this version.

        Before version 3 no record named its suite or physics: both are version 1.
        A version-1 record is read as version 2 first: its goal-only `success` becomes `lenient`.

        Strict success is that and nothing `disturbed` (version 1 listed objects moved more
        than 3 cm, coarser than today's 1 cm). A failure kind follows from the outcome where
        it can: version 1 did not record which goal failed, so a plain `failure` stays
        unclassified (None). The result says version 3, so writing it back (a resumed run)
        does not upgrade it twice.
        """
        if not isinstance(data, dict) or data.get("version") not in (1, 2):
            return data
        legacy = {"suite_version": LEGACY_VERSION, "physics_version": LEGACY_VERSION}
        if data.get("version") == 2:
            return {**data, **legacy, "version": RECORD_VERSION}
        data = {**data, **legacy, "version": RECORD_VERSION}
        lenient = bool(data.get("success"))
        disturbed = bool(data.get("disturbed"))
        data["lenient"] = lenient
        data["success"] = lenient and not disturbed
        if data.get("outcome") == "success" and disturbed:
            data["outcome"], data["failure_kind"] = "failure", "collateral"
        else:
            data["failure_kind"] = {**POLICY_STATUS_KINDS, **_STOP_KINDS}.get(
                str(data.get("outcome")))
        if data.get("outcome") == "code_error":
            data["error_type"] = error_type_of(data.get("reason"))
        return data

    def scene_spec(self) -> SceneSpec:
        return SceneSpec(objects=tuple(o.to_spec() for o in self.scene))

    def scene_state(self) -> SceneState | None:
        if self.final_state is None:
            return None
        return SceneState(objects=tuple(p.to_pose() for p in self.final_state))

    def start_scene_state(self) -> SceneState | None:
        if self.start_state is None:
            return None
        return SceneState(objects=tuple(p.to_pose() for p in self.start_state))
