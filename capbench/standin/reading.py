"""What the stand-in models read from a request: the role, the query, the scene's objects.

Every capbench system message starts with `Role: <strategy>/<part>` (see
`capbench.policy.lmp.role_header`); the rest follows CaP's format, `objects = [...]` and a
`# instruction.` comment, or the multi-agent context block.
"""

from __future__ import annotations

import re
from typing import Any

from capbench.isolation.modeltext import ModelTextError, literal
from capbench.llm.base import LLMRequest, ToolCall
from capbench.llm.content import message_text

# A stand-in's answer to one request: its text, and the tool calls it makes.
Answer = tuple[str | None, list[ToolCall]]

_ROLE = re.compile(r"^Role: (\w+)/(\w+)", re.MULTILINE)
_OBJECTS = re.compile(r"^objects = (\[.*\])\s*$", re.MULTILINE)
_QUERY = re.compile(r"^# (.+?)\.?\s*$", re.MULTILINE)


def text(message: dict[str, Any]) -> str:
    """A message's text; of a message with an image, its text parts."""
    return message_text(message)


def role(request: LLMRequest) -> tuple[str, str] | None:
    """(strategy, part) from the first system message's `Role:` line, if it has one."""
    system = next((text(m) for m in request.messages if m.get("role") == "system"), "")
    found = _ROLE.search(system)
    return (found.group(1), found.group(2)) if found else None


def last_user(request: LLMRequest) -> str:
    users = [text(m) for m in request.messages if m.get("role") == "user"]
    return users[-1] if users else ""


def conversation(request: LLMRequest) -> str:
    """The user and assistant messages as one script: a few-shot prompt sent whole
    (`fewshot: script`) or as example turns (`fewshot: turns`) reads the same."""
    return "\n".join(text(m).rstrip("\n") for m in request.messages
                     if m.get("role") in ("user", "assistant"))


def objects(prompt: str) -> list[str]:
    """The object names of the last `objects = [...]` line of `prompt`."""
    found = _OBJECTS.findall(prompt)
    if not found:
        return []
    try:
        names = literal(found[-1], "the objects line")
    except ModelTextError:
        return []
    return [str(n) for n in names] if isinstance(names, list) else []


def last_query(prompt: str) -> str:
    """The text of the last `# query.` comment of `prompt`."""
    queries = _QUERY.findall(prompt)
    return queries[-1].strip() if queries else ""
