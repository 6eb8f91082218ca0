"""Replaying a recorded episode's robot actions reproduces it, and `capbench render episode`."""

from __future__ import annotations

import subprocess
from pathlib import Path

from PIL import Image

from capbench.policy.api import RobotAPI
from capbench.results.record import EpisodeRecord, ObjectRecord, PoseRecord
from capbench.sim import TabletopEnv
from capbench.sim.replay import replay_episode

REPO = Path(__file__).resolve().parents[2]


def test_replaying_the_recorded_actions_reproduces_the_final_state(env, make_scene) -> None:
    scene = make_scene(("red", "block", -0.1, -0.4), ("blue", "block", 0.1, -0.6),
                       ("green", "bowl", 0.1, -0.35))
    env.reset(scene)
    api = RobotAPI(env)
    api.put_first_on_second("red block", "green bowl")
    api.goto_pos([0.0, -0.5, 0.2])
    api.put_first_on_second("blue block", "red block")
    record = EpisodeRecord(
        id="s/t/0", suite="x", split="s", template="t", index=0, seed=0, instruction="demo",
        scene=[ObjectRecord.from_spec(o) for o in scene.objects], strategy="oracle",
        model="oracle", outcome="success", success=True, reason="ok",
        final_state=[PoseRecord.from_pose(p) for p in env.state().objects], trace=api.trace,
    )
    record = EpisodeRecord.model_validate_json(record.model_dump_json())  # as read from disk
    with TabletopEnv(image_size=64) as fresh:
        replay = replay_episode(fresh, record, every_n_steps=48)
    assert replay.actions == 3
    assert replay.deviation_m == 0.0  # bit-identical, not merely close
    assert len(replay.frames) > 10 and replay.frames[0].shape == (64, 64, 3)


def test_render_episode_writes_a_gif_and_says_it_reproduces_the_run(tmp_path: Path) -> None:
    run = tmp_path / "run"
    subprocess.run(["capbench", "run", "configs/oracle_table6.yaml", "--limit", "1",
                    "--workers", "1", "--output", str(run), "--no-progress"],
                   cwd=REPO, check=True, capture_output=True, timeout=300)
    episode = "seen_attributes_seen_instructions/pick_place/0"
    shown = subprocess.run(["capbench", "render", "episode", str(run), episode, "--output",
                            str(tmp_path / "img"), "--image-size", "64", "--every", "48"],
                           cwd=REPO, capture_output=True, text=True, timeout=300)
    assert shown.returncode == 0, shown.stderr
    assert "reproduces the recorded final state" in " ".join(shown.stdout.split())
    gif = Image.open(tmp_path / "img" / "seen_attributes_seen_instructions__pick_place__0.gif")
    assert gif.n_frames > 5
    missing = subprocess.run(["capbench", "render", "episode", str(run), "no/such/1"],
                             cwd=REPO, capture_output=True, text=True, timeout=300)
    assert missing.returncode == 1 and "ids look like" in missing.stderr
