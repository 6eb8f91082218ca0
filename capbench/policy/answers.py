"""Everything that pulls code (or JSON) out of a model's chat answer, in one place.

One fence parser serves every strategy: the sandbox only checks and runs code, it never
guesses where the code in an answer starts. Chat models wrap code in ``` fences, may
repeat the query, start another few-shot example or reason before the code; each
function below trims one of those habits.
"""

from __future__ import annotations

import re
import textwrap

_FENCE = re.compile(r"^[ \t]*```[^\n`]*\n(.*?)(?:^[ \t]*```[^\n]*$|\Z)", re.DOTALL | re.MULTILINE)
_NUMPY_IMPORT = re.compile(r"\s*import\s+numpy\s+as\s+np\s*(#.*)?")
_CODE_MARKER = "Code:"


def fenced_blocks(text: str) -> list[re.Match[str]]:
    """The ``` fenced blocks of `text`, in order; an unclosed last fence runs to the end."""
    return list(_FENCE.finditer(text))


def split_last_fenced_block(text: str) -> tuple[str, str] | None:
    """(text before, contents) of the last fenced block in `text`, if any."""
    blocks = fenced_blocks(text)
    if not blocks:
        return None
    return text[: blocks[-1].start()], blocks[-1].group(1)


def clean_code(text: str) -> str:
    """The code in a chat answer: fenced blocks' contents, minus a leading `import numpy as np`."""
    blocks = fenced_blocks(text)
    body = "".join(block.group(1) for block in blocks) if blocks else text
    kept: list[str] = []
    leading = True
    for line in body.splitlines():
        if line.strip().startswith("```"):
            continue
        if leading and _NUMPY_IMPORT.fullmatch(line):
            continue
        if line.strip() and not line.lstrip().startswith("#"):
            leading = False
        kept.append(line)
    return textwrap.dedent("\n".join(kept)).strip("\n")


def continuation_code(text: str, *, echoes: tuple[str, ...], stops: tuple[str, ...]) -> str:
    """The code of a chat answer to an LMP prompt, as CaP's completion would have been.

    Strips fences and a leading `import numpy as np` (`clean_code`), drops leading lines
    that repeat the prompt's context or query (`echoes`) or start with a stop marker, and
    cuts at the next line starting with a stop marker (the model starting a new example).
    A stop-marked line before any code is the model restating context (`objects = [...]`,
    often garbled or copied from an example); the prompt already set it, and letting the
    answer overwrite it would change the scene the code reads.
    """
    lines = clean_code(text).splitlines()
    while lines and (not lines[0].strip() or lines[0].strip() in echoes
                     or lines[0].startswith(stops)):
        lines.pop(0)
    for i, line in enumerate(lines):
        if i > 0 and any(line.startswith(stop) for stop in stops):
            lines = lines[:i]
            break
    return "\n".join(lines).rstrip() + "\n" if lines else ""


def split_reasoning(answer: str) -> tuple[str, str]:
    """(reasoning, code) of a CoT answer: the last fenced block, else what follows `Code:`."""
    split = split_last_fenced_block(answer)
    if split is None and _CODE_MARKER in answer:
        before, _, after = answer.rpartition(_CODE_MARKER)
        split = before, after
    reasoning, code = split if split is not None else ("", answer)
    return reasoning.strip(), clean_code(code)


def json_object_text(answer: str) -> str:
    """The JSON object in a free-text answer: a fenced block, else the outermost braces."""
    split = split_last_fenced_block(answer)
    if split is not None:
        return split[1]
    start, end = answer.find("{"), answer.rfind("}")
    return answer[start : end + 1] if 0 <= start < end else answer
