"""Stand-in models: deterministic answerers of capbench's own prompts, for tests and demos.

They live above the strategies they imitate (they read the prompts the strategies build
and write the task suite's programs), so the LLM layer knows nothing of them but where
they live: `capbench.llm.BACKENDS` names `from_spec` here as the `scripted` kind's
factory, imported when the first one is built. `ScriptedBackend` is not a language model
and says so: every answer's `model` is "scripted/<strategy>" and costs 0.0 USD. It
recognises the prompt from the `Role: <strategy>/<part>` line that starts every capbench
system message, reads the instruction and the scene's objects from the prompt (never the
episode's goal), and answers as a capable model would, through the answerer that
strategy's registration names (`StrategySpec.standin`, docs/strategies.md); a plug-in
strategy may name its own. Shown the top view instead of the object list, the built-in
answerers name what they see by colour (`vision.py`). Token counts are estimates (4
characters a token, and OpenAI's count for an image).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from functools import cache

from capbench.core.errors import ConfigError
from capbench.llm import BackendSpec
from capbench.llm.base import CallKey, LLMRequest, LLMResponse, Usage
from capbench.llm.content import prompt_image_tokens
from capbench.standin.reading import Answer, role, text

__all__ = ["Answerer", "ScriptedBackend", "from_spec"]

# How a stand-in answers one request of its strategy: (part, request, key, tool_calls).
Answerer = Callable[..., Answer]

_NOT_OURS = ("# the scripted model answers only capbench's strategy prompts, whose system "
             "message starts with a 'Role:' line\n")


def _tokens(value: str) -> int:
    return (len(value) + 3) // 4


@cache
def answerer(strategy: str) -> Answerer | None:
    """The stand-in answerer strategy `strategy` registers, or None if it has none.

    `strategy` comes from a prompt's `Role:` line: a built-in or entry-point name only,
    never a `module:Class`, so that no text a request carries chooses a module to import.
    """
    from capbench.policy.registry import find_strategy

    if ":" in strategy:
        return None
    try:
        where = find_strategy(strategy).standin
    except ConfigError:
        return None
    if where is None:
        return None
    module, _, name = where.partition(":")
    found: Answerer = getattr(importlib.import_module(module), name)
    return found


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
        respond = answerer(strategy)
        content, calls = ((_NOT_OURS, []) if respond is None
                          else respond(part, request, key, tool_calls=self.tool_calls))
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


def from_spec(spec: BackendSpec) -> ScriptedBackend:
    """The `scripted` kind's factory (`capbench.llm.BACKENDS`)."""
    return ScriptedBackend()
