"""The scripted backend: a deterministic stand-in model for tests, demos and cassettes.

It is not a language model and says so: every answer's `model` is
"scripted/<strategy>" and costs 0.0 USD. It recognises the prompt it answers from the
`Role: <strategy>/<part>` line that starts every capbench system message, reads the
instruction and the scene's object names from the prompt (never the episode's goal),
and answers as a capable model would: top-level code from the task suite's
`match_instruction` + `program`, CaP sub-LMP answers (few-shot examples whose query it
sees again, group and name look-ups, named places, fgen from the examples), CoT
reasoning followed by code, and the multi-agent chain's tool calls (or, without tools,
their JSON arguments). Token counts are estimates (4 characters a token).
"""

from __future__ import annotations

import ast
import json
import re
from collections.abc import Callable
from typing import Any

from capbench.llm.base import CallKey, LLMRequest, LLMResponse, ToolCall, Usage
from capbench.tasks import match_instruction
from capbench.tasks.vocab import PLACE_NORMALIZED

_ROLE = re.compile(r"^Role: (\w+)/(\w+)", re.MULTILINE)
_OBJECTS = re.compile(r"^objects = (\[.*\])\s*$", re.MULTILINE)
_QUERY = re.compile(r"^# (.+?)\.?\s*$", re.MULTILINE)
_DEFINE = re.compile(r"^# define function: (.+?)\.?\s*$", re.MULTILINE)
_CONTEXT_LINE = {"command": re.compile(r"^Command: (.*)$", re.MULTILINE),
                 "objects": re.compile(r"^Scene objects: (.*)$", re.MULTILINE)}
_PLACES = {**PLACE_NORMALIZED, "middle": (0.5, 0.5)}

Answer = tuple[str | None, list[ToolCall]]


def _text(message: dict[str, Any]) -> str:
    content = message.get("content")
    return content if isinstance(content, str) else ""


def _last_user(request: LLMRequest) -> str:
    users = [_text(m) for m in request.messages if m.get("role") == "user"]
    return users[-1] if users else ""


def _objects(text: str) -> list[str]:
    found = _OBJECTS.findall(text)
    if not found:
        return []
    try:
        names = ast.literal_eval(found[-1])
    except (ValueError, SyntaxError):
        return []
    return [str(n) for n in names]


def _last_query(text: str) -> str:
    queries = _QUERY.findall(text)
    return queries[-1].strip() if queries else ""


def program_for(instruction: str) -> str | None:
    """The task suite's program for an instruction in one of its templates' words."""
    match = match_instruction(instruction)
    return None if match is None else match[0].program(match[1])


def _unknown_instruction(instruction: str) -> str:
    return f"say({'the scripted model knows no task worded like: ' + instruction!r})\n"


def _example_code(prompt: str, query_line: str) -> str | None:
    """The code a few-shot example gives for exactly this query line, if one does."""
    lines = prompt.splitlines()
    for i, line in enumerate(lines):
        if line.strip() == query_line:
            body = []
            for follow in lines[i + 1:]:
                if follow.startswith(("# ", "objects = [")) or not follow.strip():
                    break
                body.append(follow)
            return "\n".join(body) + "\n" if body else None
    return None


def mentioned(command: str, objects: list[str]) -> list[str]:
    """The scene objects a command names, or all of a kind for "the blocks"/"the bowls"."""
    text = command.lower()
    names = [name for name in objects if name in text]
    for kind in ("block", "bowl"):
        if f"{kind}s" in text:
            names += [n for n in objects if n.endswith(kind) and n not in names]
    return names


def object_expressions(command: str, objects: list[str]) -> dict[str, str]:
    """The ObjectParser's record: each named object, and "the blocks"/"the bowls" groups."""
    text = command.lower()
    found = {name: repr(name) for name in objects if name in text}
    for kind in ("block", "bowl"):
        if f"{kind}s" in text:
            found[f"the {kind}s"] = f"[name for name in get_obj_names() if {kind!r} in name]"
    return found


def named_places(command: str) -> dict[str, str]:
    """Each named place a command mentions, as a `denormalize_xy` expression."""
    text = command.lower()
    return {place: f"denormalize_xy([{u}, {v}])" for place, (u, v) in _PLACES.items()
            if place in text}


# ---- Code as Policies' LMPs ----------------------------------------------------------

def _cap(role: str, request: LLMRequest) -> Answer:
    prompt = _last_user(request)
    if role == "tabletop_ui":
        instruction = _last_query(prompt)
        return program_for(instruction) or _unknown_instruction(instruction), []
    if role == "fgen":
        signatures = _DEFINE.findall(prompt)
        return _fgen(prompt, signatures[-1] if signatures else ""), []
    query = _last_query(prompt)
    code = _example_code(prompt.rsplit("\n", 1)[0], f"# {query}.")
    return code or _SUB_LMPS.get(role, _no_idea)(query, _objects(prompt)), []


def _fgen(prompt: str, signature: str) -> str:
    name = re.sub(r"^.*?=\s*", "", signature).split("(")[0].strip()
    defs = re.findall(rf"^def {re.escape(name)}\(.*?(?=^\S|\Z)", prompt, re.MULTILINE | re.S)
    if defs:
        return defs[0].rstrip() + "\n"
    return (f"def {name}(*args, **kwargs):\n"
            f"    raise NotImplementedError('the scripted model cannot write {name}()')\n")


def _parse_obj_name(query: str, objects: list[str]) -> str:
    """A plain name or group; relations ("the block left of ...") it leaves unresolved."""
    text = re.sub(r"^(all )?the ", "", query.lower().strip())
    if text in objects:
        return f"ret_val = {text!r}\n"
    if text in ("blocks", "bowls"):
        return f"ret_val = [name for name in objects if {text[:-1]!r} in name]\n"
    return "ret_val = None\n"


def _parse_position(query: str, objects: list[str]) -> str:
    places = named_places(query)
    if len(places) == 1:
        return f"ret_val = {next(iter(places.values()))}\n"
    return "ret_val = None\n"


def _no_idea(query: str, objects: list[str]) -> str:
    return "ret_val = None\n"


_SUB_LMPS: dict[str, Callable[[str, list[str]], str]] = {
    "parse_obj_name": _parse_obj_name,
    "parse_position": _parse_position,
    "transform_shape_pts": lambda query, objects: "new_shape_pts = shape_pts\n",
}


# ---- chain of thought -----------------------------------------------------------------

def _cot(role: str, request: LLMRequest) -> Answer:
    prompt = _last_user(request)
    instruction, objects = _last_query(prompt), _objects(prompt)
    match = match_instruction(instruction)
    if match is None:
        fallback = _unknown_instruction(instruction)
        return f"Reasoning:\nPlan: none.\nCode:\n```python\n{fallback}```\n", []
    template, attributes = match
    reasoning = (
        "Reasoning:\n"
        f"Objects: the command involves {mentioned(instruction, objects) or 'no named object'}"
        f"; the table holds {objects}.\n"
        f"Relations: it reads as the task '{template.id}' with {dict(attributes)}.\n"
        "Plan: carry out that task's program through the robot API.\n"
    )
    return f"{reasoning}Code:\n```python\n{template.program(attributes)}```\n", []


# ---- the multi-agent chain ------------------------------------------------------------

def _chain_arguments(agent: str, command: str, objects: list[str]) -> list[tuple[str, dict]]:
    """The calls each agent makes, in order: its record, then its handoff."""
    calls: dict[str, list[tuple[str, dict[str, Any]]]] = {
        "UI": [("transfer_to_object_parser", {"task": command})],
        "ObjectParser": [("parse_objects", {"objects": object_expressions(command, objects)}),
                         ("transfer_to_position_parser", {})],
        "PositionParser": [("parse_positions", {"positions": named_places(command)}),
                           ("transfer_to_function_generator", {})],
        "FunctionGenerator": [("write_code", {"code": program_for(command)
                                              or _unknown_instruction(command)}),
                              ("transfer_to_executor", {})],
        "Executor": [("execute_code", {})],
    }
    return calls.get(agent, [])


def _multi_agent(role: str, request: LLMRequest, key: CallKey) -> Answer:
    system = _text(request.messages[0])
    found = {k: p.findall(system) for k, p in _CONTEXT_LINE.items()}
    command = found["command"][-1].strip() if found["command"] else ""
    objects = _objects(f"objects = {found['objects'][-1]}") if found["objects"] else []
    calls = _chain_arguments(role, command, objects)
    if not request.tools:
        return (json.dumps(calls[0][1]) if calls else "{}"), []
    offered = {t["function"]["name"] for t in request.tools}
    return None, [ToolCall(id=f"call_{key.ordinal}_{i}", name=name, arguments=json.dumps(args))
                  for i, (name, args) in enumerate(calls) if name in offered]


def _tokens(text: str) -> int:
    return (len(text) + 3) // 4


class ScriptedBackend:
    """A deterministic, free stand-in model that answers capbench's own prompts."""

    name = "scripted"

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        system = next((_text(m) for m in request.messages if m.get("role") == "system"), "")
        role = _ROLE.search(system)
        strategy = role.group(1) if role else "unknown"
        if strategy == "cap":
            content, calls = _cap(role.group(2), request)
        elif strategy == "cot":
            content, calls = _cot(role.group(2), request)
        elif strategy == "multi_agent":
            content, calls = _multi_agent(role.group(2), request, key)
        else:
            content, calls = ("# the scripted model answers only capbench's strategy prompts, "
                              "whose system message starts with a 'Role:' line\n"), []
        prompt = "".join(_text(m) for m in request.messages)
        completion = (content or "") + "".join(c.arguments for c in calls)
        return LLMResponse(
            content=content, tool_calls=calls,
            finish_reason="tool_calls" if calls else "stop",
            model=f"scripted/{strategy}",
            usage=Usage(prompt_tokens=_tokens(prompt), completion_tokens=_tokens(completion)),
            cost_usd=0.0, latency_s=0.0,
        )
