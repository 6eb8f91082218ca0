"""`observation: image` end to end: a fake vision model checks the picture each call sends.

The fake server (`tests.llm.vision`) decodes the PNG of every request and looks for each
object of the episode's scene where the scene has it. Whole runs go through `capbench
run` over real HTTP, through litellm and through the openai backend, then through
`capbench report`; a strict replay of the run's cassette answers every call again with no
server. The check itself is shown to fail on a blank picture and on another episode's.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from capbench.llm.content import image_part, images, text_part
from capbench.results.record import EpisodeRecord
from capbench.run.config import load_config
from capbench.run.episode import plan_episodes
from capbench.sim.png import encode_png
from tests.llm.vision import (
    VisionServer,
    picture_problems,
    rendered_scene,
    scenes_by_instruction,
    vision_server,
)

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "ci.yaml"
EPISODES = 4


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    return subprocess.run(["capbench", *args], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=600)


def _episodes() -> list:
    return plan_episodes(load_config(CONFIG), EPISODES)


def test_the_check_passes_the_scene_and_fails_a_blank_or_another_scenes_picture() -> None:
    first, second = _episodes()[:2]
    picture = rendered_scene(first.scene, 512)
    assert picture_problems(first.scene, picture) == []
    assert picture_problems(first.scene, rendered_scene(first.scene, 256)) == []
    blank = encode_png(np.full((512, 512, 3), 255, dtype=np.uint8))
    assert len(picture_problems(first.scene, blank)) == len(first.scene.objects)
    assert picture_problems(first.scene, rendered_scene(second.scene, 512))
    assert picture_problems(first.scene, b"not a png")


def test_the_server_answers_a_missing_or_wrong_picture_with_a_program_that_fails() -> None:
    """The run's success depends on the check: a request without the scene's picture
    gets code that only says what was wrong."""
    first, second = _episodes()[:2]
    server = VisionServer(scenes_by_instruction([first]))

    def body(*pictures: bytes) -> dict:
        parts = [text_part("The table:"), *map(image_part, pictures),
                 text_part(f"# {first.instruction}.")]
        return {"model": "vision-fake", "messages": [
            {"role": "system", "content": "Role: cot/cot\nWrite code."},
            {"role": "user", "content": parts if pictures else f"# {first.instruction}."}]}

    good = server.respond(body(rendered_scene(first.scene, 512)))
    wrong = server.respond(body(rendered_scene(second.scene, 512)))
    missing = server.respond(body())
    said = [reply.body["choices"][0]["message"]["content"] for reply in (good, wrong, missing)]
    assert "the picture is wrong" not in said[0] and "put_first_on_second" in said[0]
    assert "the picture is wrong" in said[1] and "looks" in said[1]
    assert "the request holds no picture" in said[2]
    assert [bool(c.problems) for c in server.checked] == [False, True, True]


def _records(directory: Path) -> list[EpisodeRecord]:
    lines = (directory / "episodes.jsonl").read_text().splitlines()
    return sorted((EpisodeRecord.model_validate_json(line) for line in lines), key=lambda r: r.id)


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize(("backend", "strategy"), [
    ("litellm", "cot"), ("openai", "cot"), ("openai", "multi_agent")])
def test_a_run_shows_the_model_the_scene_it_is_asked_about(
        tmp_path: Path, backend: str, strategy: str) -> None:
    cassette = tmp_path / "calls.jsonl"
    episodes = _episodes()
    with vision_server(scenes_by_instruction(episodes)) as (vision, server):
        settings = [
            "--set", f"strategy.name={strategy}", "--set", "observation=image",
            "--set", f"llm.backend={backend}", "--set", "llm.model=openai/vision-fake",
            "--set", f"llm.api_base={server.api_base}",
            "--set", f"llm.cassette={cassette}", "--set", "llm.cassette_mode=record",
            "--limit", str(EPISODES), "--no-progress",
        ]
        run = run_cli("run", str(CONFIG), *settings, "--output", str(tmp_path / "live"))
        assert run.returncode == 0, run.stderr
        bodies = [r.body for r in server.received if r.body.get("max_tokens") != 1]
    live = _records(tmp_path / "live")
    assert [r.outcome for r in live] == ["success"] * EPISODES, [r.reason for r in live]
    assert len(vision.checked) == sum(r.usage.calls for r in live) > 0
    assert all(c.pictures == 1 and not c.problems for c in vision.checked), vision.checked
    assert not any(c.listed_objects for c in vision.checked)  # the picture alone
    # What was sent is a PNG, and what is kept is its digest: never the bytes.
    sent = {hashlib.sha256(png).hexdigest(): png for body in bodies for png in images(body)}
    assert all(png.startswith(b"\x89PNG") for png in sent.values())
    for path in (tmp_path / "live" / "episodes.jsonl", cassette):
        text = path.read_text()
        assert "base64" not in text
        assert all(digest in text for digest in sent)
    kept = [part for r in live for e in r.trace if e.kind == "llm_call"
            for m in e.detail["messages"] if isinstance(m.get("content"), list)
            for part in m["content"] if part["type"] == "image_url"]
    assert {p["image_url"]["sha256"] for p in kept} == set(sent)
    assert all(p["image_url"]["bytes"] == len(sent[p["image_url"]["sha256"]]) for p in kept)

    # A strict replay renders the same pictures, so every call matches, with no server.
    replay = run_cli("run", str(CONFIG), "--set", f"strategy.name={strategy}",
                     "--set", "observation=image", "--set", "llm.backend=replay",
                     "--set", "llm.model=openai/vision-fake", "--set", f"llm.cassette={cassette}",
                     "--limit", str(EPISODES), "--no-progress",
                     "--output", str(tmp_path / "replayed"))
    assert replay.returncode == 0, replay.stderr
    replayed = _records(tmp_path / "replayed")
    assert [(r.id, r.outcome, r.code) for r in replayed] == [
        (r.id, r.outcome, r.code) for r in live]
    assert all(r.usage.replayed_calls == r.usage.calls for r in replayed)

    report = run_cli("report", str(tmp_path / "live"), "--format", "json")
    assert report.returncode == 0, report.stderr
    labels = [run["label"] for run in json.loads(report.stdout)["runs"]]
    assert labels == [f"{strategy} (api_doc, image) · openai/vision-fake"]


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize(("strategy", "mode"), [("cap", "image"), ("multi_agent", "both")])
def test_the_scripted_model_answers_these_episodes_through_run_and_report(
        tmp_path: Path, strategy: str, mode: str) -> None:
    run = run_cli("run", str(CONFIG), "--set", f"strategy.name={strategy}",
                  "--set", f"observation={mode}", "--limit", "3", "--no-progress",
                  "--output", str(tmp_path / "run"))
    assert run.returncode == 0, run.stderr
    records = _records(tmp_path / "run")
    assert [r.outcome for r in records] == ["success"] * 3, [r.reason for r in records]
    assert all(r.model == "scripted" for r in records)
    answered = {e.detail["model"] for r in records for e in r.trace if e.kind == "llm_call"}
    assert answered == {f"scripted/{strategy}"}  # labelled: not a real model
    report = run_cli("report", str(tmp_path / "run"), "--format", "json")
    assert report.returncode == 0, report.stderr
    (label,) = [run["label"] for run in json.loads(report.stdout)["runs"]]
    assert ("image + objects" if mode == "both" else "image") in label
