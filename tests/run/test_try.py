"""`capbench try` as a user runs it: a subprocess, offline, with the scripted stand-in."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from capbench.report import load_run
from capbench.run.config import parse_config
from capbench.run.episode import EpisodeRunner
from capbench.tasks import Cell, build_episode
from tests.run.sessions import REPO, cli_env

CLI = [sys.executable, "-m", "capbench"]


def capbench(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], cwd=REPO, env=cli_env(), capture_output=True,
                          text=True, timeout=300)


@pytest.mark.slow
def test_try_puts_the_red_block_on_the_blue_block_offline_and_writes_a_gif(tmp_path: Path
                                                                          ) -> None:
    out = tmp_path / "run"
    done = capbench("try", "put the red block on the blue block", "--strategy", "cap",
                    "--model", "scripted", "--seed", "1", "--output", str(out))
    assert done.returncode == 0, done.stderr
    text = done.stdout
    # live, in the order it happened: the model's call, its code, then the robot
    calls = text.index("model tabletop_ui"), text.index("code tabletop_ui")
    action = text.index("robot put_first_on_second")
    assert calls[0] < calls[1] < action < text.index("unchecked: no checker")
    gif = Image.open(out / "try.gif")
    assert gif.n_frames > 10
    before, after = (Image.open(out / f"try_{n}.png").convert("RGB") for n in ("before", "after"))
    assert before.tobytes() != after.tobytes()
    for name in ("try.gif", "try_before.png", "try_after.png"):
        assert f"wrote {out / name}" in text
    [record] = load_run(out).records
    assert record.outcome == "unchecked" and record.actions == 1
    final = record.scene_state()
    assert final is not None
    red, blue = final.pose("red block").position, final.pose("blue block").position
    assert abs(red[0] - blue[0]) < 0.01 and abs(red[1] - blue[1]) < 0.01
    assert red[2] == pytest.approx(blue[2] + 0.04, abs=0.005)  # on top of it


@pytest.mark.slow
def test_a_suite_episode_is_the_very_episode_capbench_run_runs_and_is_judged(tmp_path: Path
                                                                           ) -> None:
    episode_id = "seen_attributes_seen_instructions/block_direction_of_bowl/0"
    out = tmp_path / "run"
    done = capbench("try", "--episode", episode_id, "--strategy", "cap", "--model", "scripted",
                    "--output", str(out))
    assert done.returncode == 0, done.stderr
    assert "success:" in done.stdout
    [record] = load_run(out).records
    config = parse_config({"name": "x", "strategy": {"name": "cap"},
                           "llm": {"backend": "scripted", "model": "scripted"},
                           "tasks": {"suite": "table6", "episodes_per_cell": 1}})
    runner = EpisodeRunner(config, "test")
    try:
        direct = runner.run(build_episode("table6", 0, Cell(*episode_id.split("/")[:2]), 0))
    finally:
        runner.close()
    assert record.id == direct.id and record.outcome == direct.outcome == "success"
    assert record.code == direct.code and record.final_state == direct.final_state
    assert record.trace == direct.trace


@pytest.mark.slow
def test_a_cassette_replays_with_no_key_and_no_network(tmp_path: Path) -> None:
    """The demo's cassette answers its own episode: the replay backend needs nothing else."""
    done = capbench("try", "--config", "configs/demo.yaml", "--episode",
                    "seen_attributes_seen_instructions/block_direction_of_bowl/0",
                    "--output", str(tmp_path / "run"))
    assert done.returncode == 0, done.stderr
    [record] = load_run(tmp_path / "run").records
    assert record.outcome == "success"
    assert record.usage.calls == record.usage.replayed_calls > 0


def test_the_oracle_refuses_an_instruction_outside_the_suite(tmp_path: Path) -> None:
    done = capbench("try", "wave at the camera", "--strategy", "oracle", "--output",
                    str(tmp_path / "run"))
    assert done.returncode == 2
    assert "the oracle strategy knows only the suite's instructions" in done.stderr
    assert not (tmp_path / "run").exists()  # refused before anything was written


@pytest.mark.parametrize(("args", "message"), [
    (["--model", "scripted", "--seed", "1", "--episode", "a/b/0"], "choose one scene"),
    (["--model", "scripted", "--episode", "pick_place/0"], "write SPLIT/TEMPLATE/INDEX"),
    (["--strategy", "cap"], "needs --model"),
    (["--config", "configs/demo.yaml", "--model", "scripted"], "not both"),
    (["--model", "scripted", "--split", "nowhere"], "--split 'nowhere'"),
    (["--model", "scripted", "--blocks", "9"], "ask for fewer blocks"),
])
def test_mistakes_name_the_fix(tmp_path: Path, args: list[str], message: str) -> None:
    done = capbench("try", "stack the blocks", *args, "--output", str(tmp_path / "run"))
    assert done.returncode == 2, done.stdout
    assert message in done.stderr
