"""`capbench chat` driven through a terminal (pexpect), as a person types into it.

Two models: the scripted stand-in, and a fake OpenAI-compatible server whose answers
depend on what it is sent, so that the only way the robot can put a block back is that
the model was shown the first instruction, where things stood then, and the code it wrote.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pexpect
import pytest

from capbench.report import load_run
from tests.llm.fakes import Reply, chat_body, fake_openai
from tests.run.sessions import REPO, SCENE, cli_env

START = {o["name"]: (o["x"], o["y"]) for o in SCENE}


class Chat:
    """A `capbench chat` process in a pseudo-terminal."""

    def __init__(self, *args: str) -> None:
        self.child = pexpect.spawn(sys.executable, ["-m", "capbench", "chat", *args], cwd=REPO,
                                   env=cli_env(), encoding="utf-8", timeout=180,
                                   dimensions=(50, 200))
        self.child.expect_exact("chat> ")

    def send(self, line: str) -> str:
        """Type `line`; return everything printed until the next prompt."""
        self.child.sendline(line)
        self.child.expect_exact("chat> ")
        return self.child.before

    def say(self, instruction: str) -> str:
        """An instruction; returns the id its turn was recorded under."""
        found = re.search(r"recorded as (\S+)", self.send(instruction))
        assert found, self.child.before
        return found.group(1)

    def quit(self) -> str:
        self.child.sendline(":quit")
        self.child.expect(pexpect.EOF)
        self.child.close()
        assert self.child.exitstatus == 0, self.child.before
        return self.child.before


def tabletop_prompts(record: Any) -> list[str]:
    return [e.detail["messages"][-1]["content"] for e in record.trace
            if e.kind == "llm_call" and e.name == "tabletop_ui"]


def xy(record: Any, name: str) -> np.ndarray:
    return np.array(record.scene_state().pose(name).position[:2])


@pytest.mark.slow
def test_a_scripted_session_keeps_its_scene_and_shows_the_model_what_came_before(
        tmp_path: Path, scene_file: Path) -> None:
    out, saved = tmp_path / "run", tmp_path / "saved.json"
    chat = Chat("--strategy", "cap", "--model", "scripted", "--scene", str(scene_file),
                "--output", str(out))
    first = chat.say("Pick up the red block and place it on the blue bowl")
    assert "robot put_first_on_second" in chat.child.before
    second = chat.say("Pick up the green block and place it on the yellow bowl")
    third = chat.say("Pick up the red block and place it on the yellow bowl")
    scene = chat.send(":scene")
    gif = chat.send(":gif")
    chat.send(f":save {saved}")
    chat.send(":reset")
    after_reset = chat.send(":scene")
    assert "unknown command" in chat.send(":dance")
    assert "run directory" in chat.quit()

    records = {r.id: r for r in load_run(out).records}
    assert list(records) == [first, second, third]
    turn1, turn2, turn3 = records.values()
    # the scene persisted: turn 2 began where turn 1 left the red block (in the blue bowl)
    assert turn1.start_state is None and turn2.start_state is not None
    start2 = {p.name: p.position for p in turn2.start_state}
    assert np.allclose(start2["red block"][:2], xy(turn1, "red block"), atol=1e-6)
    assert np.linalg.norm(xy(turn1, "red block") - START["blue bowl"]) < 0.06
    # turn 3's model saw turns 1 and 2: their instructions, scenes and code, in order
    prompt = tabletop_prompts(turn3)[0]
    at = 0
    for text in (f"# {turn1.instruction}.", *turn1.code.splitlines()[1:],
                 f"# {turn2.instruction}.", *turn2.code.splitlines()[1:],
                 f"# {turn3.instruction}."):
        at = prompt.index(text, at) + len(text)  # each after the one before
    assert "# where they were: red block (-0.150, -0.350)" in prompt
    assert "# where they were" not in tabletop_prompts(turn1)[0]  # nothing came before it
    # both blocks end in the yellow bowl
    assert np.linalg.norm(xy(turn3, "red block") - START["yellow bowl"]) < 0.06
    assert "red block" in scene and "session-1.gif" in gif and "mm from" not in gif
    assert (out / "session-1.gif").is_file() and (out / "session-1_after.png").is_file()
    saved_scene = json.loads(saved.read_text())
    assert len(saved_scene["objects"]) == len(saved_scene["final_state"]) == 4
    assert "red block  x -0.150  y -0.350" in after_reset
    # the run directory opens in `capbench show` and `render episode`, like any run's
    env = cli_env()
    shown = subprocess.run([sys.executable, "-m", "capbench", "show", str(out), third],
                           cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert shown.returncode == 0 and turn3.instruction in shown.stdout, shown.stderr
    rendered = subprocess.run([sys.executable, "-m", "capbench", "render", "episode", str(out),
                               second, "--output", str(tmp_path / "pics")], cwd=REPO, env=env,
                              capture_output=True, text=True, timeout=120)
    assert rendered.returncode == 0, rendered.stderr
    assert "the replay reproduces the recorded final state" in rendered.stdout


_QUERY = re.compile(r"^# (.+?)\.?$", re.MULTILINE)
# One earlier exchange as the strategy shows it: scene comment, instruction, first code line.
_EXCHANGE = re.compile(r"^# where they were: (.*)\n# (.*)\.\nput_first_on_second\('(\w+ \w+)'",
                       re.MULTILINE)


def referring_model(body: dict[str, Any]) -> Reply:
    """A model that can resolve "the first block you moved" only from the session history."""
    prompt = body["messages"][-1]["content"]
    query = _QUERY.findall(prompt)[-1]
    if query.startswith("put the ") and " in the " in query:
        block, bowl = query.removeprefix("put the ").split(" in the ")
        return Reply(body=chat_body(f"put_first_on_second('{block}', '{bowl}')"))
    history = _EXCHANGE.findall(prompt)
    if not history:
        return Reply(body=chat_body("say('which block do you mean?')"))
    where, _, block = history[0]
    x, y = re.search(rf"{block} \(([-\d.]+), ([-\d.]+)\)", where).groups()
    return Reply(body=chat_body(f"put_first_on_second('{block}', [{x}, {y}])"))


@pytest.mark.slow
def test_the_third_instruction_refers_back_to_the_first_through_a_real_provider(
        tmp_path: Path, scene_file: Path) -> None:
    out = tmp_path / "run"
    with fake_openai(referring_model) as server:
        chat = Chat("--strategy", "cap", "--model", "openai/fake-model", "--api-base",
                    server.api_base, "--scene", str(scene_file), "--output", str(out))
        ids = [chat.say("put the red block in the blue bowl"),
               chat.say("put the green block in the yellow bowl"),
               chat.say("now put the first block you moved back where it was")]
        chat.send(":reset")  # the control: the same words with no session behind them
        ids.append(chat.say("now put the first block you moved back where it was"))
        chat.quit()
        sent = [r.body["messages"][-1]["content"] for r in server.received]
    turn1, turn2, turn3, control = (load_run(out).record(i) for i in ids)
    assert len(sent) == 4
    assert "put the red block in the blue bowl" in sent[2]
    assert "put_first_on_second('red block', 'blue bowl')" in sent[2]
    assert turn3.code.splitlines()[-1] == "put_first_on_second('red block', [-0.150, -0.350])"
    assert np.linalg.norm(xy(turn1, "red block") - START["blue bowl"]) < 0.06
    assert np.linalg.norm(xy(turn3, "red block") - START["red block"]) < 0.01
    assert np.linalg.norm(xy(turn3, "green block") - START["yellow bowl"]) < 0.06
    assert "put the red block" not in sent[3] and control.actions == 0
    assert control.trace[-1].detail == {"message": "which block do you mean?"}


@pytest.mark.slow
def test_ctrl_c_ends_the_session_keeping_what_finished(tmp_path: Path, scene_file: Path) -> None:
    out = tmp_path / "run"
    chat = Chat("--strategy", "cap", "--model", "scripted", "--scene", str(scene_file),
                "--output", str(out))
    chat.say("Pick up the red block and place it on the blue bowl")
    chat.child.sendintr()
    chat.child.expect(pexpect.EOF)
    chat.child.close()
    assert chat.child.exitstatus == 130
    run = load_run(out)
    assert run.status == "interrupted" and len(run.records) == 1
