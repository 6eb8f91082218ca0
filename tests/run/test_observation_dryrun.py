"""`capbench run --dry-run` prices the pictures of `observation: image` by their pixels.

The base64 text of a picture is thousands of characters; a model counts the picture by
its tiles (255 tokens for the 512-pixel top view). The dry run, measured with litellm's
tokenizer for a spending backend and with the estimate otherwise, must count the tiles.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

from capbench.run.config import parse_config
from capbench.run.dryrun import estimate

REPO = Path(__file__).resolve().parents[2]
CELL = "seen_attributes_seen_instructions/pick_place"


def config(backend: str, mode: str) -> dict[str, Any]:
    llm: dict[str, Any] = {"backend": backend, "model": "openai/gpt-4o"}
    if backend != "scripted":
        llm |= {"api_base": "http://127.0.0.1:9/v1",
                "prices": {"openai/gpt-4o": {"prompt": 2.5, "completion": 10.0}}}
    return {"name": "priced", "strategy": {"name": "cot"}, "llm": llm,
            "tasks": {"cells": [CELL], "episodes_per_cell": 2}, "observation": mode}


@pytest.mark.parametrize("backend", ["scripted", "openai"])
def test_a_dry_run_counts_each_picture_by_its_tiles(backend: str) -> None:
    (listed,) = estimate(parse_config(config(backend, "objects"))).models
    pictured_estimate = estimate(parse_config(config(backend, "image")))
    (pictured,) = pictured_estimate.models
    assert pictured.calls == listed.calls == 2
    extra = (pictured.prompt_tokens - listed.prompt_tokens) / pictured.calls
    # the picture's 255, plus the note on its orientation (and, in the estimate, the
    # picture's digest as text), less the objects line; its base64 would be 1,600 more
    assert 255 < extra < 255 + 200, extra
    assert pictured_estimate.image_tokens == 255
    if backend != "scripted":
        assert pictured.cost_usd is not None and pictured.cost_usd > listed.cost_usd


def test_the_dry_run_says_what_a_picture_counts(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    done = subprocess.run(
        ["capbench", "run", "configs/ci.yaml", "--dry-run", "--set", "strategy.name=cot",
         "--set", "observation=image", "--limit", "2"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    said = " ".join(done.stdout.split())
    assert "a picture counts 255 prompt tokens in each call that shows it" in said
