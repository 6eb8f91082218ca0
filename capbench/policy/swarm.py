"""A minimal Swarm-style agent loop (after OpenAI's `swarm`) over capbench's LLM interface.

An `Agent` has a name, instructions (rendered from the shared context variables), a
model and functions. The active agent is asked with the shared history; each tool call
it makes runs the named function, whose `Result(value, agent, context_variables)`
answers the call, updates the context and, when `agent` is set, hands off. An agent that
answers in text instead is passed to `on_text`, which may hand off implicitly (the
multi-agent chain follows its fixed order); otherwise the loop ends there. Tool calls the
model wrote into its text (`{"name": ..., "arguments": ...}`, as chat templates teach) are
run as calls first. It also ends
when `until(context)` holds, or after `max_turns` model calls. `answer_with_arguments`
drives the same functions without tool calling: the agent answers with its function's
arguments instead, which `arguments_from_text` reads out of the answer.
"""

from __future__ import annotations

import ast
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from capbench.isolation.modeltext import (
    ModelTextError,
    decode_json_at,
    literal,
    loads_json,
    parse_python,
)
from capbench.llm.base import ToolCall
from capbench.policy.answers import clean_code, json_object_text, split_last_fenced_block
from capbench.policy.lmp import Session

ContextVariables = dict[str, Any]
TextHandler = Callable[["Agent", str, ContextVariables], "Result | None"]


@dataclass(frozen=True)
class Result:
    """What a function returns: its answer, the agent to hand off to, context updates."""

    value: str
    agent: Agent | None = None
    context_variables: ContextVariables = field(default_factory=dict)


@dataclass(frozen=True)
class Function:
    """A tool: `call(context_variables, **arguments)`; `parameters` is its JSON schema."""

    name: str
    description: str
    parameters: dict[str, Any]
    call: Callable[..., Result]

    def schema(self) -> dict[str, Any]:
        return {"type": "function", "function": {
            "name": self.name, "description": self.description, "parameters": self.parameters}}


@dataclass(frozen=True)
class Agent:
    name: str
    instructions: Callable[[ContextVariables], str]
    model: str
    functions: tuple[Function, ...]

    def function(self, name: str) -> Function | None:
        return next((f for f in self.functions if f.name == name), None)


def call_function(session: Session, agent: Agent, name: str, arguments: str,
                  context: ContextVariables, *, note_handoff: bool = True) -> Result:
    """Run one tool call; a bad name or bad arguments is answered, not raised."""
    function = agent.function(name)
    if function is None:
        known = ", ".join(f.name for f in agent.functions)
        return Result(f"error: {agent.name} has no function {name!r}; it has: {known}")
    try:
        args = loads_json(arguments or "{}", f"the arguments of {name}")
    except ModelTextError as exc:
        return Result(f"error: {exc}")
    if not isinstance(args, dict):
        return Result(f"error: the arguments of {name} must be a JSON object")
    try:
        result = function.call(context, **args)
    except TypeError as exc:
        return Result(f"error: bad arguments for {name}: {exc}")
    if result.agent is not None and note_handoff:
        session.note("handoff", agent.name, to=result.agent.name, via=name,
                     context_keys=sorted(result.context_variables))
    return result


def _assistant_message(content: str | None, calls: Sequence[ToolCall]) -> dict[str, Any]:
    message: dict[str, Any] = {"role": "assistant", "content": content}
    if calls:
        message["tool_calls"] = [
            {"id": c.id, "type": "function", "function": {"name": c.name,
                                                            "arguments": c.arguments}}
            for c in calls]
    return message


def run(session: Session, agent: Agent, messages: list[dict[str, Any]],
        context: ContextVariables, *, until: Callable[[ContextVariables], bool],
        max_turns: int, on_text: TextHandler | None = None) -> Agent:
    """Swarm's loop with tool calling; returns the agent active at the end.

    When the agent answers without a tool call, `on_text(agent, answer, context)` may
    return a `Result` that hands off anyway; its value joins the history as a user message.
    """
    for _ in range(max_turns):
        system = {"role": "system", "content": agent.instructions(context)}
        tools = [f.schema() for f in agent.functions]
        response = session.ask(agent.name, [system, *messages], tools=tools)
        messages.append(_assistant_message(response.content, response.tool_calls))
        if not response.tool_calls:
            text = response.content or ""
            written = tool_calls_in_text(text, agent)
            if written:  # run them as the calls they are; what they record is kept
                results = [call_function(session, agent, c.name, c.arguments, context)
                           for c in written]
                for result in results:
                    context.update(result.context_variables)
                replies = "\n".join(f"{c.name} returned: {r.value}"
                                     for c, r in zip(written, results, strict=True))
                handed = next((r.agent for r in results if r.agent is not None), None)
                if handed is not None:
                    if until(context):
                        return handed
                    messages.append({"role": "user", "content": replies})
                    agent = handed
                    continue
                text = ""  # the text was those calls; there is nothing else to read
            passed = on_text(agent, text, context) if on_text else None
            if passed is None:
                return agent
            context.update(passed.context_variables)
            if passed.agent is None or until(context):
                return passed.agent or agent
            messages.append({"role": "user", "content": passed.value})
            agent = passed.agent
            continue
        next_agent = agent
        for call in response.tool_calls:
            result = call_function(session, agent, call.name, call.arguments, context)
            messages.append({"role": "tool", "tool_call_id": call.id, "content": result.value})
            context.update(result.context_variables)
            next_agent = result.agent or next_agent
        agent = next_agent
        if until(context):
            return agent
    session.note("note", agent.name, outcome=f"stopped after {max_turns} turns")
    return agent


def tool_calls_in_text(answer: str, agent: Agent) -> list[ToolCall]:
    """Tool calls a model wrote as text, `{"name": ..., "arguments": {...}}` (bare, fenced
    or in `<tool_call>` tags), for functions `agent` has: the form chat templates teach,
    when the server does not turn it into a tool call."""
    found: list[ToolCall] = []
    at = answer.find("{")
    while at >= 0:
        try:
            value, end = decode_json_at(answer, at)
        except ModelTextError as exc:
            if exc.limit:
                return []  # too long, or a value too deep, to read calls out of
            at = answer.find("{", at + 1)
            continue
        arguments = value.get("arguments") if isinstance(value, dict) else None
        if isinstance(arguments, str):
            arguments = _object_in(arguments)
        if (isinstance(value, dict) and agent.function(str(value.get("name"))) is not None
                and isinstance(arguments, dict)):
            found.append(ToolCall(id=f"text_{len(found)}", name=str(value["name"]),
                                  arguments=json.dumps(arguments)))
        at = answer.find("{", end)
    return found


def _object_in(answer: str) -> dict[str, Any] | None:
    """The mapping a free-text answer holds, written as JSON or as a Python dict literal."""
    text = json_object_text(answer)
    for parse in (loads_json, literal):
        try:
            value = parse(text)
        except ModelTextError:
            continue
        if isinstance(value, dict):
            return value
    return None


def _code_in(answer: str) -> str | None:
    """The program a free-text answer holds: its last fenced block, or the whole answer
    when that is Python that calls something (prose does not parse)."""
    split = split_last_fenced_block(answer)
    code = clean_code(split[1] if split is not None else answer)
    try:
        tree = parse_python(code)
    except ModelTextError:
        return code if split is not None and code.strip() else None
    return code if any(isinstance(node, ast.Call) for node in ast.walk(tree)) else None


def arguments_from_text(function: Function, answer: str) -> dict[str, Any] | None:
    """`function`'s arguments as a model wrote them in text, if it wrote them at all.

    A JSON (or Python) object whose keys are the function's parameters is taken as is. For
    a one-parameter function the answer may also carry the value alone: a mapping for an
    object parameter, a program (fenced, or plain Python) for `code`, the text itself for
    any other string.
    """
    properties = function.parameters.get("properties", {})
    found = _object_in(answer)
    if found is not None and {"name", "arguments"} <= set(found):  # a call written out
        if found["name"] != function.name:
            return None  # a call of another function carries none of this one's arguments
        found = found["arguments"]
        found = _object_in(found) if isinstance(found, str) else found
        return found if isinstance(found, dict) and set(found) <= set(properties) else None
    if found is not None and found and set(found) <= set(properties):
        return found
    if len(properties) != 1:
        return None
    name, schema = next(iter(properties.items()))
    if schema.get("type") == "object":
        return {name: found} if found else None
    if name == "code":
        code = _code_in(answer)
        return {name: code} if code else None
    return {name: answer.strip()} if answer.strip() else None


def answer_with_arguments(session: Session, agent: Agent, function: Function,
                          messages: list[dict[str, Any]], context: ContextVariables, *,
                          no_tools: str) -> Result:
    """Without tool calling: ask `agent` for `function`'s JSON arguments, then call it.

    `no_tools` tells the model how to answer; its `{function}` becomes the function's
    schema. The answer and the function's reply join the shared history.
    """
    schema = json.dumps(function.schema()["function"], indent=1)
    system = f"{agent.instructions(context)}\n\n{no_tools.replace('{function}', schema)}"
    response = session.ask(agent.name, [{"role": "system", "content": system}, *messages])
    messages.append({"role": "assistant", "content": response.content})
    found = arguments_from_text(function, response.content or "")
    arguments = json.dumps(found) if found is not None else json_object_text(
        response.content or "")
    result = call_function(session, agent, function.name, arguments, context)
    messages.append({"role": "user", "content": f"{function.name} returned: {result.value}"})
    context.update(result.context_variables)
    return result
