"""terminal_safe: the bytes that could steer a terminal come out as visible escapes."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

from capbench.core.textsafe import markup_safe, terminal_safe


@pytest.mark.parametrize(("raw", "shown"), [
    ("\x1b[2J\x1b[H", "\\x1b[2J\\x1b[H"),            # clear screen, cursor home
    ("\x1b]0;pwned\x07", "\\x1b]0;pwned\\x07"),      # OSC window title, BEL
    ("ok\rFAIL", "ok\\x0dFAIL"),                     # carriage return overwrites a line
    ("abc\x08\x08", "abc\\x08\\x08"),                # backspace
    ("\x9b31m", "\\x9b31m"),                         # C1 CSI
    ("\x7f", "\\x7f"),
    ("user\u202etxt.exe", "user\\u202etxt.exe"),     # right-to-left override
    ("\u2066x\u2069", "\\u2066x\\u2069"),            # isolates
])
def test_control_characters_become_visible_escapes(raw: str, shown: str) -> None:
    assert terminal_safe(raw) == shown


def test_newline_tab_and_other_unicode_pass_unchanged() -> None:
    text = "line one\n\tindented — 40 % ✓ 日本"
    assert terminal_safe(text) == text


def test_markup_safe_prints_rich_tags_as_written() -> None:
    console = Console(file=io.StringIO(), force_terminal=True, color_system="truecolor")
    answer = "[bold red]40/40 SUCCESS[/] \x1b[2J"
    console.print(f"[bold]answer[/] {markup_safe(answer)}", highlight=False)
    shown = console.file.getvalue()
    assert "[bold red]40/40 SUCCESS[/] \\x1b[2J" in shown
    assert "\x1b[1;31m" not in shown  # the answer's tag styled nothing
