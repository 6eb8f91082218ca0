"""The strategy contract: given an episode's instruction and the robot API, act.

A strategy writes (or, for the oracle, scripts) code, runs it in the sandbox against
the robot API and returns what happened. It never judges success: the task's checker
does that on the final state. `LLMError` propagates to the runner (outcome
`llm_error`); everything the code does wrong is folded into `PolicyResult`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol

from capbench.record import TraceEvent

if TYPE_CHECKING:
    from capbench.llm.base import CallLog, EpisodeLLM
    from capbench.policy.api import RobotAPI
    from capbench.tasks.base import Episode

# "completed": the code ran to its end (the checker decides success);
# "code_error": it raised; "rejected": the sandbox refused it; "timeout": it ran too long.
PolicyStatus = Literal["completed", "code_error", "rejected", "timeout"]


@dataclass
class PolicyResult:
    """What a strategy did: `repairs` counts the times it re-wrote its code after an error
    (a success with 0 repairs is a first-attempt success)."""

    status: PolicyStatus
    code: str | None = None
    error: str | None = None
    trace: list[TraceEvent] = field(default_factory=list)
    repairs: int = 0


class Strategy(Protocol):
    """One way of turning an instruction into robot behaviour."""

    name: str

    def run(self, episode: Episode, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult: ...


def llm_call_event(call: CallLog) -> TraceEvent:
    """The trace entry for one LLM call (messages, answer, tokens, cost)."""
    response = call.response
    detail: dict[str, Any] = {
        "model": response.model,
        "messages": call.request.messages,
        "content": response.content,
        "tool_calls": [tc.model_dump() for tc in response.tool_calls],
        "prompt_tokens": response.usage.prompt_tokens,
        "completion_tokens": response.usage.completion_tokens,
        "cost_usd": response.cost_usd,
        "latency_s": response.latency_s,
        "replayed": response.replayed,
    }
    return TraceEvent(kind="llm_call", name=call.caller, detail=detail)
