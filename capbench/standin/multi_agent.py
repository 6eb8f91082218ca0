"""The stand-in's answers to the multi-agent chain (`capbench.policy.strategies.multi_agent`).

Each agent reads the command and the scene's objects from the shared context in its
system message (or, when the context lists none, from the picture in the conversation)
and makes its record call, then its handoff. Offered tools, it calls them;
asked for JSON arguments (tool calling off), it answers with them. Built with
`tool_calls=False` it plays a chat model that cannot call tools: it answers in text what
the call would have carried (the UI's summary, the parsers' mappings in a JSON block, the
FunctionGenerator's program in a fenced block), which is what the chain's implicit
handoffs must cope with.
"""

from __future__ import annotations

import json
import re
from typing import Any

from capbench.llm.base import CallKey, LLMRequest, ToolCall
from capbench.standin.programs import program_for, unknown_instruction
from capbench.standin.reading import Answer, objects, text
from capbench.standin.vision import pictured_names
from capbench.tasks.vocab import PLACE_NORMALIZED

_CONTEXT_LINE = {"command": re.compile(r"^Command: (.*)$", re.MULTILINE),
                 "objects": re.compile(r"^Scene objects: (.*)$", re.MULTILINE)}
_PLACES = {**PLACE_NORMALIZED, "middle": (0.5, 0.5)}


def object_expressions(command: str, names: list[str]) -> dict[str, str]:
    """The ObjectParser's record: each named object, and "the blocks"/"the bowls" groups."""
    lowered = command.lower()
    found = {name: repr(name) for name in names if name in lowered}
    for kind in ("block", "bowl"):
        if f"{kind}s" in lowered:
            found[f"the {kind}s"] = f"[name for name in get_obj_names() if {kind!r} in name]"
    return found


def named_places(command: str) -> dict[str, str]:
    """Each named place a command mentions, as a `denormalize_xy` expression."""
    lowered = command.lower()
    return {place: f"denormalize_xy([{u}, {v}])" for place, (u, v) in _PLACES.items()
            if place in lowered}


def _calls(agent: str, command: str, names: list[str]) -> list[tuple[str, dict[str, Any]]]:
    """The calls each agent makes, in order: its record, then its handoff."""
    code = program_for(command) or unknown_instruction(command)
    calls: dict[str, list[tuple[str, dict[str, Any]]]] = {
        "UI": [("transfer_to_object_parser", {"task": command})],
        "ObjectParser": [("parse_objects", {"objects": object_expressions(command, names)}),
                         ("transfer_to_position_parser", {})],
        "PositionParser": [("parse_positions", {"positions": named_places(command)}),
                           ("transfer_to_function_generator", {})],
        "FunctionGenerator": [("write_code", {"code": code}), ("transfer_to_executor", {})],
        "Executor": [("execute_code", {})],
    }
    return calls.get(agent, [])


def _in_text(agent: str, calls: list[tuple[str, dict[str, Any]]]) -> str:
    """What a model that cannot call tools writes instead of `calls`."""
    args = calls[0][1] if calls else {}
    if agent == "UI":
        return f"The task: {args['task']}."
    if agent == "FunctionGenerator":
        return f"Here is the code:\n```python\n{args['code']}```\n"
    if agent == "Executor":
        return "Please run the code on the robot."
    mapping = next(iter(args.values()), {})
    return f"I found these:\n```json\n{json.dumps(mapping, indent=1)}\n```\n"


def answer(agent: str, request: LLMRequest, key: CallKey, *, tool_calls: bool) -> Answer:
    system = text(request.messages[0])
    found = {k: p.findall(system) for k, p in _CONTEXT_LINE.items()}
    command = found["command"][-1].strip() if found["command"] else ""
    names = objects(f"objects = {found['objects'][-1]}") if found["objects"] else []
    names = names or pictured_names(request)
    calls = _calls(agent, command, names)
    if not request.tools:
        return (json.dumps(calls[0][1]) if calls else "{}"), []
    if not tool_calls:
        return _in_text(agent, calls), []
    offered = {t["function"]["name"] for t in request.tools}
    return None, [ToolCall(id=f"call_{key.ordinal}_{i}", name=name, arguments=json.dumps(args))
                  for i, (name, args) in enumerate(calls) if name in offered]
