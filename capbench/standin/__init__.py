"""Stand-in models: deterministic answerers of capbench's own prompts, for tests and demos.

They live above the strategies they imitate (they read the prompts the strategies build
and write the task suite's programs), so the LLM layer knows nothing of them: `register`
adds the `scripted` backend kind to `capbench.llm.build_backend`, and the layer that builds
backends for a run calls it. `ScriptedBackend` is not a language model and says so: every
answer's `model` is "scripted/<strategy>" and costs 0.0 USD. It recognises the prompt from
the `Role: <strategy>/<part>` line that starts every capbench system message, reads the
instruction and the scene's objects from the prompt (never the episode's goal), and
answers as a capable model would: one answerer per strategy (`cap`, `cot`,
`multi_agent`). Shown the top view instead of the object list, it names what it sees by
colour (`vision.py`). Token counts are estimates (4 characters a token, and OpenAI's
count for an image).
"""

from __future__ import annotations

from capbench.llm import BackendSpec, register_backend
from capbench.llm.base import CallKey, LLMRequest, LLMResponse, Usage
from capbench.llm.content import prompt_image_tokens
from capbench.standin import cap, cot, multi_agent
from capbench.standin.reading import role, text

__all__ = ["ScriptedBackend", "register"]

_NOT_OURS = ("# the scripted model answers only capbench's strategy prompts, whose system "
             "message starts with a 'Role:' line\n")


def _tokens(value: str) -> int:
    return (len(value) + 3) // 4


class ScriptedBackend:
    """A deterministic, free stand-in model that answers capbench's own prompts.

    `tool_calls=False` makes it a model that cannot call tools: offered tools, the
    multi-agent chain's agents answer in text instead.
    """

    name = "scripted"

    def __init__(self, *, tool_calls: bool = True) -> None:
        self.tool_calls = tool_calls

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        found = role(request)
        strategy, part = found if found else ("unknown", "")
        calls = []
        if strategy == "cap":
            content: str | None = cap.answer(part, request)
        elif strategy == "cot":
            content = cot.answer(request)
        elif strategy == "multi_agent":
            content, calls = multi_agent.answer(part, request, key, tool_calls=self.tool_calls)
        else:
            content = _NOT_OURS
        prompt = "".join(text(m) for m in request.messages)
        completion = (content or "") + "".join(c.arguments for c in calls)
        prompt_tokens = _tokens(prompt) + prompt_image_tokens(request.messages)
        return LLMResponse(
            content=content, tool_calls=calls,
            finish_reason="tool_calls" if calls else "stop",
            model=f"scripted/{strategy}",
            usage=Usage(prompt_tokens=prompt_tokens, completion_tokens=_tokens(completion)),
            cost_usd=0.0, latency_s=0.0,
        )


def _scripted(spec: BackendSpec) -> ScriptedBackend:
    return ScriptedBackend()


def register() -> None:
    """Make `llm.backend: scripted` buildable (idempotent)."""
    register_backend("scripted", _scripted)
