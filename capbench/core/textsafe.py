"""Model text made inert on a terminal: the one function every printer of model text calls.

A model controls its answer, its code's comments, its exceptions' messages and what it
says. Printed raw, an ESC sequence in any of them can clear the screen, move the cursor,
set the window title or paint a fake "all episodes passed". `terminal_safe` replaces every
C0 and C1 control character except newline and tab, DEL, and the bidirectional overrides
and isolates (U+202A–U+202E, U+2066–U+2069, which reorder what a reader sees) with a
visible escape such as `\\x1b` or `\\u202e`. Everything else, other Unicode included,
passes unchanged. Where the text lands inside a string that rich reads as markup,
`markup_safe` also escapes rich's tags, so `[bold red]` in an answer prints as written.
"""

from __future__ import annotations

import re

from rich.markup import escape

_UNSAFE = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def _escape(match: re.Match[str]) -> str:
    code = ord(match.group())
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def terminal_safe(text: str) -> str:
    """`text` with every control character but newline and tab shown as an escape."""
    return _UNSAFE.sub(_escape, text)


def markup_safe(text: object) -> str:
    """`terminal_safe(str(text))` with rich markup escaped: model text inside a markup string."""
    return escape(terminal_safe(str(text)))
