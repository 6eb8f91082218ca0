"""The offline stand-in's answer to `one_shot`'s prompt: the task suite's program.

capbench's scripted backend calls it for every request whose system message starts with
`Role: one_shot/...`, so the strategy runs end to end with no model and no network. It
reads only the prompt (the instruction's `# ...` line), as a model would.
"""

from __future__ import annotations

from capbench.llm.base import CallKey, LLMRequest
from capbench.standin.programs import program_for, unknown_instruction
from capbench.standin.reading import Answer, last_query, last_user


def answer(part: str, request: LLMRequest, key: CallKey, *, tool_calls: bool) -> Answer:
    """A fenced block with the program of the instruction, or a `say` that it knows none."""
    instruction = last_query(last_user(request))
    code = program_for(instruction) or unknown_instruction(instruction)
    return f"```python\n{code}```\n", []
