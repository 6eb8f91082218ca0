"""Strict and lenient verdicts, and the one failure kind each non-success gets.

A referee checks what the policy was told to do *and* what it was told not to do: an
episode succeeds (strictly) only when its goal holds and no object the instruction did
not ask to move was displaced by more than `DISTURBED_XY`. The goal-only verdict is kept
as `lenient`, the closest to what CaP could check. Every non-success is given exactly one
`FailureKind`; the checker decides the kinds about the final state (here), the episode
runner those about the code (`code_error`, `refused`, `timeout`, and "no code") and
about model use (`model_limit`: past the episode's calls, tokens or fgen functions).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from capbench.core.scene import SceneSpec, SceneState
from capbench.tasks import tolerances as tol

PolicyFailureKind = Literal[
    "no_action", "wrong_object", "wrong_place", "collateral", "partial",
    "code_error", "refused", "timeout", "model_limit",
]
# Why an llm_error or infra_error episode ended: not the policy's doing. `budget`,
# `circuit_breaker` and `interrupted` episodes were cut off by the run stopping, and a
# resume runs them again without being asked.
StopKind = Literal["provider", "infra", "budget", "circuit_breaker", "interrupted"]
FailureKind = Literal[PolicyFailureKind, StopKind]
# The policy's failure kinds: reports break the judged failures down by these.
FAILURE_KINDS: tuple[PolicyFailureKind, ...] = get_args(PolicyFailureKind)
CUT_OFF_KINDS: frozenset[str] = frozenset({"budget", "circuit_breaker", "interrupted"})
# What each kind means, for reports and docs.
FAILURE_KIND_TEXT: dict[FailureKind, str] = {
    "no_action": "no code, no robot action, or nothing moved",
    "wrong_object": "wrong object moved",
    "wrong_place": "right object, wrong place",
    "collateral": "goal met, but other objects moved",
    "partial": "partly done (some of several goals)",
    "code_error": "the code raised an error",
    "refused": "the sandbox refused the code",
    "timeout": "the code ran out of time",
    "model_limit": "past the episode's model calls, tokens or fgen functions",
    "provider": "the model provider failed (after retries)",
    "infra": "capbench's own fault (a worker died, a bug)",
    "budget": "cut off: the run's budget ran out",
    "circuit_breaker": "cut off: the provider kept failing and the run stopped",
    "interrupted": "cut off: the run was interrupted",
}
# The kind of an episode stopped at its limits on model use (`capbench.core.errors.ModelUseLimit`).
MODEL_LIMIT: FailureKind = "model_limit"

# The kind implied by a policy status (and episode outcome) other than completed/success.
POLICY_STATUS_KINDS: dict[str, FailureKind] = {
    "code_error": "code_error", "rejected": "refused", "timeout": "timeout",
}


@dataclass(frozen=True)
class Movement:
    """How far each object's xy moved from where it spawned, and which count as moved."""

    displacement: Mapping[str, float]

    @classmethod
    def between(cls, scene: SceneSpec, final: SceneState) -> Movement:
        present = set(final.names())
        moved = {}
        for spec in scene.objects:
            if spec.name in present:
                x, y, _ = final.pose(spec.name).position
                moved[spec.name] = float(np.hypot(x - spec.x, y - spec.y))
            else:  # gone from the table: as displaced as an object can be
                moved[spec.name] = float("inf")
        return cls(moved)

    def moved(self) -> tuple[str, ...]:
        return tuple(name for name, d in self.displacement.items() if d > tol.DISTURBED_XY)

    def disturbed(self, movers: Sequence[str]) -> tuple[str, ...]:
        """Objects not asked to move that moved more than the tolerance."""
        return tuple(name for name in self.moved() if name not in movers)


def classify_state(
    *,
    goal_met: bool,
    subgoals: Sequence[bool],
    movers: Sequence[str],
    movement: Movement,
    targets: Mapping[str, np.ndarray | None],
    final: SceneState,
) -> FailureKind | None:
    """The failure kind of a completed episode from its final state; None for a success.

    Order matters, so every episode gets exactly one kind: a met goal with strays is
    `collateral`; nothing moved is `no_action`; some of several goals met is `partial`;
    a stray object where a mover should be, or strays while no mover moved, is
    `wrong_object`; anything else is `wrong_place`.
    """
    moved = movement.moved()
    disturbed = movement.disturbed(movers)
    if goal_met:
        return "collateral" if disturbed else None
    if not moved:
        return "no_action"
    if len(subgoals) > 1 and any(subgoals):
        return "partial"
    if disturbed and not set(moved) & set(movers):
        return "wrong_object"
    points = [p for p in targets.values() if p is not None]
    present = set(final.names())
    for name in disturbed:
        if name in present:
            at = np.array(final.pose(name).position[:2])
            if any(np.linalg.norm(at - p) < tol.AT_PLACE_XY for p in points):
                return "wrong_object"
    return "wrong_place"


_ERROR_TYPE = re.compile(r"\b([A-Z][A-Za-z0-9_]*(?:Error|Exception|Exit|Interrupt|Iteration))\b")


def error_type_of(message: str | None) -> str | None:
    """The Python exception class a code error names ("NameError: ..." -> "NameError").

    Errors of nested LMPs are prefixed with the LMP ("parse_obj_name: NameError: ..."),
    so the first exception-like name anywhere counts. None when the error names no type
    (e.g. "its code did not set ret_val").
    """
    if not message:
        return None
    match = _ERROR_TYPE.search(message)
    return match.group(1) if match else None


def classify_policy(status: str, code: str | None,
                    error: str | None) -> tuple[FailureKind | None, str | None]:
    """The failure kind and error type of an episode the checker does not judge.

    The checker judges only code that ran to its end. Otherwise: no code at all (the
    answer held none, the agents wrote none) is `no_action`; code that raised is
    `code_error` with the exception's class; the sandbox's refusal is `refused`; running
    out of time is `timeout`. (None, None) means "completed with code: ask the checker".
    """
    error_type = error_type_of(error) if status == "code_error" else None
    if code is None and status in ("completed", "code_error") and error_type is None:
        return "no_action", None
    return POLICY_STATUS_KINDS.get(status), error_type
