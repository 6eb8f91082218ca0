"""A minimal Swarm-style agent loop (after OpenAI's `swarm`) over capbench's LLM interface.

An `Agent` has a name, instructions (rendered from the shared context variables), a
model and functions. The active agent is asked with the shared history; each tool call
it makes runs the named function, whose `Result(value, agent, context_variables)`
answers the call, updates the context and, when `agent` is set, hands off. The loop ends
when the agent answers without tool calls, when `until(context)` holds, or after
`max_turns` model calls. `answer_with_arguments` drives the same functions without tool
calling: the agent answers with its function's JSON arguments instead.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from capbench.llm.base import ToolCall
from capbench.policy.answers import json_object_text
from capbench.policy.lmp import Session

ContextVariables = dict[str, Any]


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
                  context: ContextVariables) -> Result:
    """Run one tool call; a bad name or bad arguments is answered, not raised."""
    function = agent.function(name)
    if function is None:
        known = ", ".join(f.name for f in agent.functions)
        return Result(f"error: {agent.name} has no function {name!r}; it has: {known}")
    try:
        args = json.loads(arguments or "{}")
    except json.JSONDecodeError as exc:
        return Result(f"error: the arguments of {name} are not JSON ({exc})")
    if not isinstance(args, dict):
        return Result(f"error: the arguments of {name} must be a JSON object")
    try:
        result = function.call(context, **args)
    except TypeError as exc:
        return Result(f"error: bad arguments for {name}: {exc}")
    if result.agent is not None:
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
        max_turns: int) -> Agent:
    """Swarm's loop with tool calling; returns the agent active at the end."""
    for _ in range(max_turns):
        system = {"role": "system", "content": agent.instructions(context)}
        tools = [f.schema() for f in agent.functions]
        response = session.ask(agent.name, [system, *messages], tools=tools)
        messages.append(_assistant_message(response.content, response.tool_calls))
        if not response.tool_calls:
            return agent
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
    arguments = json_object_text(response.content or "")
    result = call_function(session, agent, function.name, arguments, context)
    messages.append({"role": "user", "content": f"{function.name} returned: {result.value}"})
    context.update(result.context_variables)
    return result
