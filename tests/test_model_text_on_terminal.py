"""Model text is inert on a terminal: the bytes `show`, `report`, `try`, `chat` and `run` emit.

A fake provider answers with ESC/CSI/OSC sequences, BEL, CR, backspace, a C1 CSI, a
right-to-left override and rich markup, in the answer's prose, in a code comment, in
what the code says and in the message of the exception it raises. The real CLI runs in
a subprocess and what reaches its stdout and stderr is read as bytes: no control
character but newline and tab, no bidi override, and the hostile text visible, escaped.
With escaping switched off (`terminal_safe` and the markup escape made identities in the
same CLI) the same commands do emit the raw bytes and rich reads the markup, so these
tests can fail.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from capbench.results.rundir import CONFIG_FILE, EPISODES_FILE, MANIFEST_FILE  # noqa: E402
from tests.llm.fakes import Reply, chat_body, fake_openai  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CONTROLS = "\x1b[2J\x1b[H\x1b]0;pwned\x07\x08\x9b31m\u202e"
FAKE_PASS = "[bold green]40/40 episodes SUCCESS[/]"
HOSTILE_CODE = (f"# {CONTROLS} a comment {FAKE_PASS}\n"
                "say('\\x1b[2J said \\x07\\x08\\r\\u202e [bold red]said[/]')\n"
                "raise ValueError('\\x1b]0;title\\x07 \\x9b2J \\u202e boom [bold green]ok[/]')\n")
HOSTILE_ANSWER = f"{CONTROLS}\r{FAKE_PASS}\n```python\n{HOSTILE_CODE}```\n"
# C0 and C1 controls but newline and tab, DEL, bidi overrides and isolates.
UNSAFE = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
# The same CLI with both escapes made identities: what a printer without them shows.
UNESCAPED_CLI = ("import re, capbench.core.textsafe as t; t._UNSAFE = re.compile('(?!)'); "
                 "t.escape = lambda s: s; from capbench.cli import app; app(prog_name='capbench')")
INSTRUCTION = "put the red block on the blue block"


def hostile_model(body: dict[str, Any]) -> Reply:
    return Reply(body=chat_body(HOSTILE_ANSWER, model=body["model"]))


def env() -> dict[str, str]:
    clean = {k: v for k, v in os.environ.items()
             if not k.endswith("_API_KEY") and k not in ("FORCE_COLOR", "NO_COLOR")}
    clean.update(PYTHONPATH=str(REPO), COLUMNS="200", TERM="dumb", OPENAI_API_KEY="sk-fake",
                 LITELLM_LOCAL_MODEL_COST_MAP="True")
    return clean


def cli(*args: str, escaped: bool = True, stdin: bytes | None = None,
        cwd: Path = REPO) -> tuple[int, str]:
    """Run capbench; its stdout and stderr as one text, decoded from the raw bytes."""
    head = ["-m", "capbench"] if escaped else ["-c", UNESCAPED_CLI]
    done = subprocess.run([sys.executable, *head, *args], cwd=cwd, env=env(), input=stdin,
                          capture_output=True, timeout=600)
    return done.returncode, (done.stdout + done.stderr).decode("utf-8")


def inert(text: str) -> str:
    found = UNSAFE.search(text)
    assert found is None, (repr(found.group()), text[max(0, found.start() - 80):found.end() + 80])
    return text


@pytest.fixture(scope="module")
def hostile_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, str, str]]:
    """A real `capbench run` of one cap episode against the hostile model: (dir, id, output)."""
    out = tmp_path_factory.mktemp("hostile") / "run"
    with fake_openai(hostile_model) as server:
        code, text = cli("run", str(REPO / "configs" / "ci.yaml"), "--workers", "1",
                         "--limit", "1", "--output", str(out), "--set", "strategy.name=cap",
                         "--set", "llm.backend=litellm", "--set", "llm.model=openai/hostile",
                         "--set", f"llm.api_base={server.api_base}")
    assert code == 0, text
    [line] = (out / EPISODES_FILE).read_text().splitlines()
    yield out, json.loads(line)["id"], text


@pytest.mark.slow
def test_the_record_holds_the_raw_control_characters(hostile_run) -> None:
    out, episode_id, run_output = hostile_run
    record = json.loads((out / EPISODES_FILE).read_text())
    assert record["outcome"] == "code_error"
    assert "\x1b]0;title\x07" in record["reason"] and CONTROLS in record["code"]
    said = [e["detail"]["message"] for e in record["trace"] if e["kind"] == "say"]
    assert said == ["\x1b[2J said \x07\x08\r\u202e [bold red]said[/]"]
    inert(run_output)  # the progress bar and the run summary


@pytest.mark.slow
def test_show_prints_the_answer_code_say_and_error_escaped(hostile_run) -> None:
    out, episode_id, _ = hostile_run
    code, text = cli("show", str(out), episode_id)
    assert code == 0, text
    inert(text)
    assert "\\x1b]0;title\\x07" in text and "\\x9b2J" in text  # the exception, in the panel
    assert "boom [bold green]ok[/] (line" in text  # rich markup printed as written
    assert f"# \\x1b[2J\\x1b[H\\x1b]0;pwned\\x07\\x08\\x9b31m\\u202e a comment {FAKE_PASS}" in text
    assert "\\x1b[2J\\x1b[H" in text.split("llm_call", 1)[1]  # the answer, in the trace
    code, raw = cli("show", str(out), episode_id, escaped=False)
    assert code == 0 and "\x1b]0;title" in raw and "\x1b[2J" in raw
    assert "boom ok (line" in raw  # rich took the exception's tag as markup


def forged_copy(out: Path, tmp_path: Path) -> Path:
    """The run directory as someone might hand it over: names and ids holding controls."""
    forged = tmp_path / "forged"
    shutil.copytree(out, forged)
    config = yaml.safe_load((forged / CONFIG_FILE).read_text())
    config["name"] = f"ci{CONTROLS}"
    config["llm"]["model"] = f"openai/{CONTROLS}{FAKE_PASS}"
    (forged / CONFIG_FILE).write_text(yaml.safe_dump(config))
    manifest = json.loads((forged / MANIFEST_FILE).read_text())  # the label a report shows
    manifest["run"]["label"] = f"cap{CONTROLS} · openai/{CONTROLS}{FAKE_PASS}"
    manifest["run"]["model"] = config["llm"]["model"]
    (forged / MANIFEST_FILE).write_text(json.dumps(manifest))
    record = json.loads((forged / EPISODES_FILE).read_text())
    record["id"] += CONTROLS
    (forged / EPISODES_FILE).write_text(json.dumps(record) + "\n")
    return forged


@pytest.mark.slow
def test_report_in_every_text_format_and_error_messages_are_inert(hostile_run, tmp_path) -> None:
    forged = forged_copy(hostile_run[0], tmp_path)
    for fmt in ("table", "markdown", "csv", "json"):
        code, text = cli("report", str(forged), "--format", fmt)
        assert code == 0, text
        inert(text)
        assert "\\x1b[2J" in text or "\\u001b[2J" in text, fmt
    code, raw = cli("report", str(forged), escaped=False)
    assert code == 0 and "\x1b[2J" in raw
    code, text = cli("show", str(forged), "no/such/0")  # the error lists the forged id
    assert code != 0 and "ids look like" in text
    assert "\\x1b[2J" in inert(text)
    code, raw = cli("show", str(forged), "no/such/0", escaped=False)
    assert code != 0 and "\x1b[2J" in raw


@pytest.mark.slow
def test_try_and_chat_show_each_event_live_escaped(tmp_path: Path) -> None:
    common = ("--strategy", "cap", "--model", "openai/hostile", "--seed", "1",
              "--image-size", "64")
    with fake_openai(hostile_model) as server:
        base = (*common, "--api-base", server.api_base)
        code, tried = cli("try", INSTRUCTION, *base, "--output", str(tmp_path / "try"))
        code_chat, chatted = cli("chat", *base, "--output", str(tmp_path / "chat"),
                                 stdin=f"{INSTRUCTION}\n:quit\n".encode())
        code_raw, raw = cli("try", INSTRUCTION, *base, "--output", str(tmp_path / "raw"),
                            escaped=False)
    for status, text in ((code, tried), (code_chat, chatted)):
        assert status == 0, text
        inert(text)
        assert FAKE_PASS in text  # the answer's panel: markup printed as written
        assert "robot says \\x1b[2J said \\x07\\x08\\x0d\\u202e [bold red]said[/]" in text
        assert "code_error" in text and "\\x1b]0;title\\x07" in text
    assert code_raw == 0 and "\x1b[2J" in raw
    [said] = [line for line in raw.splitlines() if line.startswith("robot says")]
    assert said.endswith(" said")  # rich took the tag in what the code said as markup
