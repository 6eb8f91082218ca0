"""The task suite's own programs, and the objects a command names, as the stand-ins see them."""

from __future__ import annotations

import re

from capbench.tasks import Template, match_instruction

# Everyday wordings of a suite instruction (as typed into `capbench try`), and the suite's.
_REWORDINGS = ((re.compile(r"(?:put|place|move) the (\w+ block) (?:on top of|onto|on|into|in) "
                           r"the (\w+ (?:block|bowl))\s*\.?", re.IGNORECASE),
                "Pick up the {} and place it on the {}"),)


def match_wording(instruction: str) -> tuple[Template, dict[str, str]] | None:
    """The template an instruction is worded after, also in an everyday wording of it."""
    for pattern, suite_words in _REWORDINGS:
        found = pattern.fullmatch(instruction.strip())
        if found:
            instruction = suite_words.format(*found.groups())
    return match_instruction(instruction)


def program_for(instruction: str) -> str | None:
    """The task suite's program for an instruction in one of its templates' words."""
    match = match_wording(instruction)
    return None if match is None else match[0].program(match[1])


def unknown_instruction(instruction: str) -> str:
    """What a stand-in writes for an instruction no template words: it says so."""
    return f"say({'the scripted model knows no task worded like: ' + instruction!r})\n"


def mentioned(command: str, names: list[str]) -> list[str]:
    """The scene objects a command names, or all of a kind for "the blocks"/"the bowls"."""
    lowered = command.lower()
    found = [name for name in names if name in lowered]
    for kind in ("block", "bowl"):
        if f"{kind}s" in lowered:
            found += [n for n in names if n.endswith(kind) and n not in found]
    return found
