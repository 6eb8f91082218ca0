"""The README shows only real outputs: its report excerpt is what `capbench report` prints
at 80 columns, and its pictures are the files `capbench show -o` and `capbench try` write,
from the commands it gives (regenerate them with those commands when this fails)."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
pytestmark = pytest.mark.slow


def capbench(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    """The command in an 80-column terminal, run from `cwd`."""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    env.update(PYTHONPATH=str(REPO), COLUMNS="80", NO_COLOR="1", TERM="dumb")
    done = subprocess.run([sys.executable, "-m", "capbench", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    return done


def same_picture(written: Path, shown: str) -> None:
    """`written` by the command and the README's `shown` are the same picture (the renderer
    is deterministic; a little tolerance for another CPU's rounding)."""
    a, b = (np.asarray(Image.open(p).convert("RGB"), dtype=float) for p in (written, REPO / shown))
    assert a.shape == b.shape, (written, shown)
    assert np.abs(a - b).mean() < 0.5, f"{shown} is not what the command writes now"


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder holding the demo's run as `results/demo`, the README's path (the report
    prints it, so its length matters)."""
    where = tmp_path_factory.mktemp("demo")
    capbench("run", str(REPO / "configs" / "demo.yaml"), "--no-progress", "-o", "results/demo",
             cwd=where)
    return where


def test_the_report_excerpt_is_what_the_demo_report_prints(demo: Path) -> None:
    printed = capbench("report", "results/demo", cwd=demo).stdout.splitlines()
    block = re.search(r"at 80 columns it is (\d+) lines:\n\n```\n(.+?)\n```", README, re.DOTALL)
    assert block is not None
    assert int(block.group(1)) == len(printed)
    excerpt = block.group(2).splitlines()
    assert excerpt[-1] == "..." and excerpt[:-1] == printed[:len(excerpt) - 1]


def test_the_episode_picture_is_what_show_writes(demo: Path, tmp_path: Path) -> None:
    command = re.search(r"\(`capbench show results/demo ID --output img/`\)", README)
    assert command is not None
    episode = "unseen_attributes_seen_instructions/block_direction_of_bowl/0"
    shown = capbench("show", "results/demo", episode, "--output", str(tmp_path), cwd=demo)
    instruction = re.search(r"Here \*(.+?)\*, after the run", README, re.DOTALL)
    assert instruction is not None
    words = [w for w in shown.stdout.split() if w != "│"]  # the panel's borders
    assert " ".join(instruction.group(1).split()) in " ".join(words)
    stem = "unseen_attributes_seen_instructions__block_direction_of_bowl__0"
    same_picture(tmp_path / f"{stem}_after.png", "docs/images/episode_after.png")
    same_picture(tmp_path / f"{stem}_before.png", "docs/images/episode_before.png")


def test_the_try_pictures_are_what_the_readmes_try_command_writes(tmp_path: Path) -> None:
    section = README[README.index("### Try one instruction"):]
    command = re.search(r"```bash\n(capbench try .+?)\n```", section)
    assert command is not None
    capbench(*shlex.split(command.group(1))[1:], "--output", str(tmp_path))
    for moment in ("before", "after"):
        assert f"](docs/images/try_{moment}.png)" in section
        same_picture(tmp_path / f"try_{moment}.png", f"docs/images/try_{moment}.png")
