"""The robustness suites and camera perception driven by a local model over HTTP.

A local OpenAI-compatible server (started here, on 127.0.0.1) answers every chat completion
as the scripted stand-in would, so cot runs through the openai backend on table6, on the
clutter and noise suites and under camera perception, as a researcher's `api_base` run
does; `capbench report` then pairs each suite run with the table6 run.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from capbench.results import rundir
from capbench.results.record import EpisodeRecord
from tests.llm.fakes import answer_as_scripted_model, fake_openai

REPO = Path(__file__).resolve().parents[2]
CELLS = ["seen_attributes_seen_instructions/pick_place",
         "seen_attributes_seen_instructions/block_distance_to_bowl"]
RUNS = {  # run name -> the settings that make it
    "table6": {"tasks": {"suite": "table6"}},
    "clutter": {"tasks": {"suite": "clutter"}},
    "noise_20mm": {"tasks": {"suite": "noise_20mm"}},
    "camera": {"tasks": {"suite": "table6"}, "perception": "camera"},
}
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def _config(name: str, api_base: str, out: Path) -> dict[str, Any]:
    settings = RUNS[name]
    return {
        "name": f"local_{name}",
        "strategy": {"name": "cot"},
        "llm": {"backend": "openai", "model": "openai/local-scripted", "api_base": api_base,
                "prices": {"openai/local-scripted": {"prompt": 1.0, "completion": 2.0}}},
        "tasks": {**settings["tasks"], "episodes_per_cell": 2, "seed": 0, "cells": CELLS},
        **({"perception": settings["perception"]} if "perception" in settings else {}),
        "execution": {"workers": 1, "in_flight": 2, "episode_time_limit_s": 120},
        "output": {"dir": str(out)},
    }


def _capbench(*args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    return subprocess.run([sys.executable, "-m", "capbench", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=600)


def _records(directory: Path) -> dict[str, EpisodeRecord]:
    return {r.id: r for r in rundir.read_records(directory / rundir.EPISODES_FILE)[0]}


def test_suites_and_camera_perception_run_over_a_local_model_and_report_paired(
        tmp_path: Path) -> None:
    with fake_openai(answer_as_scripted_model) as server:
        for name in RUNS:
            path = tmp_path / f"{name}.yaml"
            path.write_text(json.dumps(_config(name, server.api_base, tmp_path / name)))
            done = _capbench("run", str(path), "--no-progress")
            assert done.returncode == 0, done.stderr
        prompts = [json.dumps(r.body["messages"]) for r in server.received
                   if r.body.get("max_tokens") != 1]
    records = {name: _records(tmp_path / name) for name in RUNS}
    n = len(CELLS) * 2
    for name, by_id in records.items():
        assert len(by_id) == n
        assert all(r.model == "openai/local-scripted" and r.usage.calls == 1
                   for r in by_id.values()), name
        assert {r.outcome for r in by_id.values()} <= {"success", "failure", "code_error"}
        assert by_id.keys() == records["table6"].keys()  # the same episodes, paired
    assert len(prompts) == n * len(RUNS)  # one model call per episode, all over HTTP
    # clutter: the model is shown the extra objects, and the strict checker kept them still
    for episode_id, record in records["clutter"].items():
        assert len(record.scene) > len(records["table6"][episode_id].scene)
    assert all(r.outcome == "success" for r in records["table6"].values())
    assert all(r.perception is not None for r in records["camera"].values())

    report = _capbench("report", *(str(tmp_path / name) for name in RUNS), "--format", "json")
    assert report.returncode == 0, report.stderr
    data = json.loads(report.stdout)
    tables = {t["suite"]: t for t in data["suites"]}
    assert set(tables) == {"clutter", "noise_20mm"}
    for table in tables.values():
        (entry,) = table["runs"]
        assert entry["overall"]["pairs"] == n
