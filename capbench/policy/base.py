"""The strategy contract: given an episode's instruction and the robot API, act.

A strategy is told a `Brief`: the instruction, the scene's object names and the episode's
id and seed, never its goal (docs/strategies.md). It writes (or, for the oracle, scripts)
code, runs it in the sandbox against the robot API and returns what happened. It never
judges success: the task's checker does that on the final state. `LLMError` propagates
to the runner (outcome `llm_error`); everything the code does wrong is folded into
`PolicyResult`.

In an interactive session (`capbench chat`) a model strategy also gets the session's
earlier `Exchange`s, as CaP's `maintain_session` appended past code to its prompt, so
"now put it back" has something to refer to. A benchmark episode has none.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Protocol

from capbench.isolation.check import PolicyStatus
from capbench.llm.content import without_image_bytes
from capbench.results.record import TraceEvent

if TYPE_CHECKING:
    from capbench.llm.base import CallLog, EpisodeLLM
    from capbench.policy.api import RobotAPI
    from capbench.tasks.base import Episode


@dataclass(frozen=True)
class TemplateKey:
    """The episode's template and attributes: the answer key only the oracle is handed
    (its registration says `reads_template`), to pick the task suite's own program."""

    template: str
    attributes: Mapping[str, str]


@dataclass(frozen=True)
class Brief:
    """What a strategy is told of an episode: what any policy may read, and nothing more.

    `objects` are the scene's object names as the robot API lists them; `id` and `seed`
    let a seeded baseline draw per episode (the id names the split and the template, which
    the instruction's words give away anyway; never the goal). `key` is None for every
    strategy but the one registered to read the template (the oracle). The goal is not
    here, nor reachable from here: a `Brief` holds only strings, ints and the key.
    """

    id: str
    seed: int
    instruction: str
    objects: tuple[str, ...]
    key: TemplateKey | None = None

    @classmethod
    def of(cls, episode: Episode, *, reads_template: bool = False) -> Brief:
        """The brief of `episode`; with the template key only when `reads_template`."""
        key = (TemplateKey(episode.template, MappingProxyType(dict(episode.attributes)))
               if reads_template else None)
        return cls(id=episode.id, seed=episode.seed, instruction=episode.instruction,
                   objects=tuple(episode.scene.names()), key=key)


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

    def run(self, brief: Brief, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult: ...


@dataclass(frozen=True)
class Exchange:
    """An earlier instruction of the session: where the objects stood, and the code it ran."""

    instruction: str
    positions: tuple[tuple[str, float, float], ...]  # (name, x, y) when it was given
    code: str | None

    def scene_lines(self) -> str:
        """CaP's `objects = [...]` line, and a comment with where each object stood."""
        names = [name for name, _, _ in self.positions]
        where = ", ".join(f"{name} ({x:.3f}, {y:.3f})" for name, x, y in self.positions)
        return f"objects = {names}\n# where they were: {where}"

    def code_text(self) -> str:
        """The code, less the `objects = [...]` header `cap` runs it with (shown already)."""
        lines = (self.code or "").rstrip().splitlines()
        if lines and lines[0].startswith("objects = ["):
            lines = lines[1:]
        return "\n".join(lines) + "\n" if lines else "# (no code ran)\n"


def history_messages(history: Sequence[Exchange]) -> list[dict[str, Any]]:
    """Earlier exchanges as chat turns: the scene and instruction, then the code."""
    messages: list[dict[str, Any]] = []
    for exchange in history:
        messages.append({"role": "user",
                         "content": f"{exchange.scene_lines()}\n# {exchange.instruction}."})
        messages.append({"role": "assistant",
                         "content": f"```python\n{exchange.code_text()}```"})
    return messages


def with_history(strategy: Strategy, history: Sequence[Exchange]) -> Strategy:
    """`strategy` showing its model `history`; one that asks no model (the oracle) as is."""
    keeps = dataclasses.is_dataclass(strategy) and "history" in {
        f.name for f in dataclasses.fields(strategy)}
    if not history or not keeps:
        return strategy
    return dataclasses.replace(strategy, history=tuple(history))


def llm_call_event(call: CallLog) -> TraceEvent:
    """The trace entry for one LLM call (messages, answer, tokens, cost); an image in the
    messages is kept as its digest (sha256 and size), never its bytes."""
    response = call.response
    detail: dict[str, Any] = {
        "model": response.model,
        "messages": without_image_bytes(call.request.messages),
        "content": response.content,
        "tool_calls": [tc.model_dump() for tc in response.tool_calls],
        "prompt_tokens": response.usage.prompt_tokens,
        "completion_tokens": response.usage.completion_tokens,
        "cost_usd": response.cost_usd,
        "latency_s": response.latency_s,
        "replayed": response.replayed,
    }
    if response.unusable is not None:
        detail["unusable"] = response.unusable
    return TraceEvent(kind="llm_call", name=call.caller, detail=detail)
