"""The stand-in's answer to the chain-of-thought prompt (`capbench.policy.strategies.cot`):
reasoning in the prompt's format, then the task suite's program in a fenced block. The
scene's objects are the query's `objects = [...]` line, or what the picture shows."""

from __future__ import annotations

from capbench.llm.base import CallKey, LLMRequest
from capbench.standin.programs import match_wording, mentioned, unknown_instruction
from capbench.standin.reading import Answer, last_query, last_user, objects
from capbench.standin.vision import pictured_names


def answer(request: LLMRequest) -> str:
    prompt = last_user(request)
    instruction, names = last_query(prompt), objects(prompt) or pictured_names(request)
    match = match_wording(instruction)
    if match is None:
        fallback = unknown_instruction(instruction)
        return f"Reasoning:\nPlan: none.\nCode:\n```python\n{fallback}```\n"
    template, attributes = match
    reasoning = (
        "Reasoning:\n"
        f"Objects: the command involves {mentioned(instruction, names) or 'no named object'}"
        f"; the table holds {names}.\n"
        f"Relations: it reads as the task '{template.id}' with {dict(attributes)}.\n"
        "Plan: carry out that task's program through the robot API.\n"
    )
    return f"{reasoning}Code:\n```python\n{template.program(attributes)}```\n"


def respond(part: str, request: LLMRequest, key: CallKey, *, tool_calls: bool) -> Answer:
    """The stand-in answerer `cot` registers (`capbench.standin.Answerer`): one answer."""
    return answer(request), []
