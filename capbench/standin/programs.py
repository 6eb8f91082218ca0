"""The task suite's own programs, and the objects a command names, as the stand-ins see them."""

from __future__ import annotations

from capbench.tasks import match_instruction


def program_for(instruction: str) -> str | None:
    """The task suite's program for an instruction in one of its templates' words."""
    match = match_instruction(instruction)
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
